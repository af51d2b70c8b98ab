/*
 * fuzz_om_msg.c - libFuzzer harness for everything a slave does with untrusted payloads:
 * the generated om_msg unpack functions, WheelConfig validation and the om_wheel intake
 * (setpoints, configs, session loss) interleaved with control steps.
 *
 * Input: a sequence of records, each "op byte + body". op % 4:
 *   0 unpack: next byte picks the message (om_msg_descs), the next byte the body length;
 *     an accepted body must pack back to the same bytes
 *   1 setpoint: OM_WHEEL_SETPOINT_SIZE bytes (or fewer at the end) into om_wheel_setpoint_rx
 *   2 config: OM_WHEEL_CONFIG_SIZE bytes into om_wheel_config_rx
 *   3 step: 2 bytes of dt (units of 100 us, the top bit = session lost first), 4 bytes raw count
 * Invariants checked after every step (abort = finding): duty finite, |duty| <= duty_limit of
 * the running config, duty 0 when disabled, target finite and |target| <= max_speed, mode <= 3,
 * the state report packs and unpacks.
 */
#include <math.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdio.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "omni/om_cfg.h"
#include "omni/om_msg.h"
#include "omni/om_wheel.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

/* An invariant: on violation, name it and abort (libFuzzer keeps the input). */
#define check(ok) check_at((ok) != 0, #ok, __LINE__)
static void check_at(bool ok, const char *what, int line) {
    if (!ok) {
        (void)fprintf(stderr, "fuzz_om_msg.c:%d: invariant violated: %s\n", line, what);
        abort();
    }
}

static void fuzz_unpack(const uint8_t *p, size_t n) {
    if (n < 2u) {
        return;
    }
    const om_msg_desc_t *d = &om_msg_descs[p[0] % OM_MSG_COUNT];
    size_t len = p[1];
    p += 2;
    n -= 2;
    if (len > n) {
        len = n;
    }
    /* Odd-sized heap copy: ASan sees any read past the body. */
    uint8_t *body = malloc(len ? len : 1u);
    check(body != NULL);
    if (len) {
        memcpy(body, p, len);
    }
    uint8_t out[256]; /* every C struct is smaller (checked below) */
    check(d->struct_size <= sizeof out);
    memset(out, 0xA5, sizeof out);
    const om_err_t rc = d->unpack(out, body, len);
    if (rc == OM_OK) {
        check(len == d->size);
        uint8_t again[OM_MSG_MAX_SIZE];
        check(d->pack(out, again, sizeof again) == (int)d->size);
        check(memcmp(again, body, len) == 0);
    } else {
        check(rc == OM_ERR_MSG_LENGTH || rc == OM_ERR_MSG_VERSION || rc == OM_ERR_MSG_VALUE);
        check(rc != OM_ERR_MSG_LENGTH || len != d->size);
    }
    free(body);
}

/* A lower max_speed clamps the setpoint at once, while the target slews down to it at
 * accel_limit (docs/slave.md), so the bound on the target is the largest max_speed seen. */
static float g_max_speed_seen;

static void check_wheel(const om_wheel_t *w, const om_wheel_out_t *out) {
    const om_wheel_config_t *c = om_wheel_config(w);
    check(isfinite(out->duty));
    check(fabsf(out->duty) <= c->duty_limit + 1e-6f);
    check(out->enabled || out->duty == 0.0f);
    check(isfinite(w->target) && fabsf(w->target) <= g_max_speed_seen + 1e-3f);
    check(w->mode <= OM_MODE_DISABLED);
    check(w->mode != OM_MODE_DISABLED || !out->enabled);
    check(om_cfg_check(c, NULL) == OM_OK);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
    static om_wheel_t w;
    if (om_wheel_init(&w, 1u, NULL) != OM_OK) {
        abort();
    }
    g_max_speed_seen = om_wheel_config(&w)->max_speed;
    om_wheel_set_stamp_check(&w, size > 0u && (data[0] & 0x80u) != 0u);
    int64_t now = 0;
    uint32_t raw = 0;
    size_t i = size > 0u ? 1u : 0u;
    while (i < size) {
        const uint8_t op = data[i++];
        const uint8_t *p = data + i;
        size_t n = size - i;
        switch (op % 4u) {
        case 0: {
            size_t used = n < 2u ? n : 2u + (p[1] < n - 2u ? p[1] : n - 2u);
            fuzz_unpack(p, n < used ? n : used);
            i += used;
            break;
        }
        case 1: {
            const size_t len = n < OM_WHEEL_SETPOINT_SIZE ? n : OM_WHEEL_SETPOINT_SIZE;
            (void)om_wheel_setpoint_rx(&w, now, p, len);
            i += len;
            break;
        }
        case 2: {
            const size_t len = n < OM_WHEEL_CONFIG_SIZE ? n : OM_WHEEL_CONFIG_SIZE;
            const char *bad = NULL;
            const uint32_t before = w.cfg.config_id;
            const om_err_t rc = om_wheel_config_rx(&w, p, len, &bad);
            check(rc != OM_OK || bad == NULL);
            check(rc == OM_OK || w.cfg.config_id == before); /* refused: running config kept */
            if (om_wheel_config(&w)->max_speed > g_max_speed_seen) {
                g_max_speed_seen = om_wheel_config(&w)->max_speed;
            }
            i += len;
            break;
        }
        default: {
            if (n < 6u) {
                i = size;
                break;
            }
            const uint16_t d = (uint16_t)(p[0] | (p[1] << 8));
            if (d & 0x8000u) {
                om_wheel_session_lost(&w);
            }
            now += (int64_t)(d & 0x7FFFu) * 100000;
            memcpy(&raw, p + 2, 4);
            om_wheel_out_t out;
            om_wheel_step(&w, now, raw, &out);
            check_wheel(&w, &out);
            if (om_wheel_report_due(&w, now)) {
                om_wheel_state_t st;
                om_wheel_report(&w, &st);
                uint8_t buf[OM_WHEEL_STATE_SIZE];
                check(om_wheel_state_pack(&st, buf, sizeof buf) == OM_WHEEL_STATE_SIZE);
                om_wheel_state_t back;
                check(om_wheel_state_unpack(&back, buf, sizeof buf) == OM_OK);
            }
            i += 6u;
            break;
        }
        }
    }
    return 0;
}
