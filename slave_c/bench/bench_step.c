/* bench_step.c - time and count one wheel control step (om_wheel_step) on the host.
 *
 * usage: om_bench_step MODE ITERATIONS   MODE = empty | enc | step | rx
 *   empty: the loop alone (plant model + counter), the baseline
 *   enc:   the loop plus the encoder estimator
 *   step:  the loop plus om_wheel_step (estimator + stall + watchdog + slew + PID), with a
 *          decoded setpoint applied every 10th step (100 Hz master)
 *   rx:    step plus decoding a WheelSetpoint payload and packing a WheelState every step
 * Prints "MODE ITERATIONS ns_per_iter". Host-only: uses clock_gettime.
 */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "omni/om_wheel.h"

static volatile uint32_t sink;

static int64_t now_ns(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

int main(int argc, char **argv) {
    if (argc != 3) {
        fprintf(stderr, "usage: %s empty|enc|step|rx ITERATIONS\n", argv[0]);
        return 2;
    }
    const char *mode = argv[1];
    const long n = strtol(argv[2], NULL, 10);
    const int m = strcmp(mode, "empty") == 0 ? 0 : strcmp(mode, "enc") == 0 ? 1 : strcmp(mode, "step") == 0 ? 2 : 3;

    static om_wheel_t w;
    if (om_wheel_init(&w, 1u, NULL) != OM_OK) {
        return 1;
    }
    om_enc_t enc;
    om_enc_reset(&enc);
    om_wheel_out_t out = {0.0f, false};
    uint8_t sp_buf[OM_WHEEL_SETPOINT_SIZE];
    uint8_t st_buf[OM_WHEEL_STATE_SIZE];
    om_wheel_setpoint_t sp = {.seq = 0u, .stamp_ns = 0, .omega = 10.0f, .flags = OM_SETPOINT_ENABLE};

    uint32_t raw = 0u;
    int64_t t = 0;
    const int64_t t0 = now_ns();
    for (long i = 0; i < n; i++) {
        t += 1000000; /* 1 ms control period */
        raw += (uint32_t)(3 + (i & 1)); /* ~11 rad/s at 2048 counts/rev */
        if (m >= 2 && (i % 10) == 0) {
            sp.seq++;
            sp.stamp_ns = t;
            (void)om_wheel_setpoint_apply(&w, t, &sp);
        }
        if (m == 3) {
            sp.seq++;
            sp.stamp_ns = t;
            if (om_wheel_setpoint_pack(&sp, sp_buf, sizeof sp_buf) < 0) {
                return 1;
            }
            (void)om_wheel_setpoint_rx(&w, t, sp_buf, sizeof sp_buf);
            om_wheel_state_t st;
            om_wheel_report(&w, &st);
            sink = (uint32_t)om_wheel_state_pack(&st, st_buf, sizeof st_buf);
        }
        if (m == 1) {
            sink = (uint32_t)om_enc_update(&enc, &w.enc_p, raw, 0.001f);
        } else if (m >= 2) {
            om_wheel_step(&w, t, raw, &out);
            sink = out.enabled ? 1u : 0u;
        } else {
            sink = raw;
        }
    }
    const int64_t t1 = now_ns();
    printf("%s %ld %.2f\n", mode, n, (double)(t1 - t0) / (double)(n > 0 ? n : 1));
    return 0;
}
