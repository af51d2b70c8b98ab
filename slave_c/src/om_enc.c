/* om_enc.c - encoder speed estimator and stall detector (see om_enc.h). */
#include "omni/om_enc.h"

#include <math.h>

#include "omni/om_pid.h"

#define OM_TWO_PI 6.28318530718f

void om_enc_reset(om_enc_t *enc) {
    enc->position = 0;
    enc->still_ns = 0;
    enc->omega = 0.0f;
    enc->pending = 0;
    enc->last_raw = 0;
    enc->has_raw = false;
    enc->stalled = false;
}

void om_enc_rebase(om_enc_t *enc) {
    enc->has_raw = false;
    enc->pending = 0;
}

int32_t om_enc_delta(uint32_t prev, uint32_t now, uint8_t bits) {
    uint32_t d = now - prev; /* modular: exact for any wrap */
    if (bits == 16u) {
        d &= 0xFFFFu;
        return (d >= 0x8000u) ? (int32_t)d - 0x10000 : (int32_t)d;
    }
    /* Two's-complement reinterpretation without implementation-defined conversion. */
    return (d <= 0x7FFFFFFFu) ? (int32_t)d : -(int32_t)(~d) - 1;
}

int32_t om_enc_update(om_enc_t *enc, const om_enc_params_t *p, uint32_t raw, float dt_s) {
    if (!enc->has_raw) {
        enc->last_raw = raw;
        enc->has_raw = true;
        enc->pending = 0;
        return 0;
    }
    int32_t delta = om_enc_delta(enc->last_raw, raw, p->bits);
    enc->last_raw = raw;
    if (p->invert) {
        /* -(-2^31) does not fit: check before negating (UBSan found the old order) */
        delta = (delta == INT32_MIN) ? INT32_MAX : -delta;
    }
    enc->position += delta;

    if (!(dt_s > OM_PID_DT_MIN_S) || !isfinite(dt_s)) {
        /* Saturating carry: this many counts in zero time only happens with a broken counter. */
        const int64_t carry = (int64_t)enc->pending + delta;
        enc->pending = (carry > INT32_MAX) ? INT32_MAX : (carry < INT32_MIN ? INT32_MIN : (int32_t)carry);
        return delta;
    }
    const float counts = (float)enc->pending + (float)delta;
    enc->pending = 0;
    const float w_raw = counts * (OM_TWO_PI / p->counts_per_rev) / dt_s;
    if (isfinite(w_raw)) {
        enc->omega += om_pid_lpf_alpha(p->filter_hz, dt_s) * (w_raw - enc->omega);
    }
    return delta;
}

bool om_enc_stall_check(om_enc_t *enc, const om_enc_params_t *p, float duty, int32_t delta,
                        int64_t dt_ns) {
    if (p->stall_ms == 0u || enc->stalled) {
        return enc->stalled;
    }
    if (delta == 0 && fabsf(duty) > p->stall_duty && dt_ns > 0) {
        enc->still_ns = dt_ns > INT64_MAX - enc->still_ns ? INT64_MAX : enc->still_ns + dt_ns; /* no wrap */
        if (enc->still_ns >= (int64_t)p->stall_ms * 1000000) {
            enc->stalled = true;
        }
    } else if (delta != 0 || fabsf(duty) <= p->stall_duty) {
        enc->still_ns = 0;
    }
    return enc->stalled;
}

void om_enc_clear_stall(om_enc_t *enc) {
    enc->stalled = false;
    enc->still_ns = 0;
}
