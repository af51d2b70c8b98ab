/* bench_om_msg.c - host benchmark of the generated C codecs: ns per pack+unpack per message.
 * Prints "<Message> <ns>" lines for bench/codec. Host-only (uses clock_gettime). */
#define _POSIX_C_SOURCE 200809L
#include <stdio.h>
#include <string.h>
#include <time.h>

#include "omni/om_msg.h"

static double now_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec * 1e9 + (double)ts.tv_nsec;
}

int main(void) {
    const long iters = 2000000;
    for (size_t i = 0; i < OM_MSG_COUNT; i++) {
        const om_msg_desc_t *d = &om_msg_descs[i];
        _Alignas(8) unsigned char msg[256];
        _Alignas(8) unsigned char out[256];
        unsigned char buf[OM_MSG_MAX_SIZE];
        memset(msg, 0, sizeof msg);
        volatile int sink = 0;
        double t0 = now_ns();
        for (long k = 0; k < iters; k++) {
            msg[0] = (unsigned char)k; /* keep the compiler from hoisting the work */
            int n = d->pack(msg, buf, sizeof buf);
            sink += d->unpack(out, buf, (size_t)n);
            sink += out[0];
        }
        double t1 = now_ns();
        printf("%s %.1f\n", d->name, (t1 - t0) / (double)iters);
        (void)sink;
    }
    return 0;
}
