/* om_wheel.c - the wheel core (see om_wheel.h for the policy, docs/slave.md for the state machine). */
#include "omni/om_wheel.h"

#include <math.h>

#define OM_NS_PER_MS 1000000LL

static void om_wheel_derive(om_wheel_t *w) {
    const om_wheel_config_t *c = &w->cfg;
    w->pid_p.kp = c->kp;
    w->pid_p.ki = c->ki;
    w->pid_p.kd = c->kd;
    w->pid_p.kv = c->kv;
    w->pid_p.ks = c->ks;
    w->pid_p.d_filter_hz = c->d_filter_hz;
    w->pid_p.i_limit = c->i_limit;
    w->pid_p.out_limit = c->duty_limit;
    w->enc_p.counts_per_rev = c->counts_per_rev;
    w->enc_p.filter_hz = c->speed_filter_hz;
    w->enc_p.stall_duty = c->stall_duty;
    w->enc_p.stall_ms = c->stall_ms;
    w->enc_p.bits = c->encoder_bits;
    w->enc_p.invert = (c->flags & OM_CONFIG_INVERT_ENCODER) != 0u;
}

void om_wheel_count_rx_error(om_wheel_t *w, om_err_t rc) {
    if (rc == OM_ERR_MSG_LENGTH) {
        w->rx_bad_length++;
    } else if (rc == OM_ERR_MSG_VERSION) {
        w->rx_bad_version++;
    } else {
        w->rx_bad_value++;
    }
}

/* a - b, saturated: stamps come off the wire, so a difference of two times must not overflow
 * (a wrapped age would make an ancient setpoint look fresh and blind the watchdog). */
static int64_t om_wheel_diff(int64_t a, int64_t b) {
    if (b < 0 && a > INT64_MAX + b) {
        return INT64_MAX;
    }
    if (b > 0 && a < INT64_MIN + b) {
        return INT64_MIN;
    }
    return a - b;
}

/* Serial-number order (RFC 1982): a is newer than b within half the 32-bit space. */
static bool om_wheel_seq_newer(uint32_t a, uint32_t b) {
    const uint32_t d = a - b;
    return d != 0u && d < 0x80000000u;
}

om_err_t om_wheel_init(om_wheel_t *w, uint8_t wheel, const om_wheel_config_t *cfg) {
    if (w == NULL || wheel == 0u) {
        return OM_ERR_ARG;
    }
    om_wheel_config_t c;
    if (cfg != NULL) {
        c = *cfg;
    } else {
        om_cfg_default(&c);
    }
    OM_RETURN_IF_ERR(om_cfg_check(&c, NULL));
    *w = (om_wheel_t){0};
    w->cfg = c;
    w->wheel = wheel;
    w->mode = OM_MODE_IDLE;
    w->next_report_ns = INT64_MIN;
    om_wheel_derive(w);
    om_pid_reset(&w->pid);
    om_enc_reset(&w->enc);
    return OM_OK;
}

void om_wheel_set_stamp_check(om_wheel_t *w, bool on) {
    w->stamp_check = on;
}

/* Apply the held setpoints stamped before `before` (all of them for INT64_MAX), in turn. */
static void om_wheel_release_held(om_wheel_t *w, int64_t before) {
    uint8_t kept = 0;
    const uint8_t n = w->held_n;
    w->held_n = 0; /* applying must not hold them again */
    for (uint8_t i = 0; i < n; i++) {
        if (w->held[i].stamp_ns < before) {
            const bool ahead = w->hold_ahead;
            w->hold_ahead = false;
            (void)om_wheel_setpoint_apply(w, w->now_ns, &w->held[i]);
            w->hold_ahead = ahead;
        } else {
            w->held[kept++] = w->held[i];
        }
    }
    w->held_n = kept;
}

void om_wheel_set_hold_ahead(om_wheel_t *w, bool on) {
    w->hold_ahead = on;
    if (!on && w->held_n != 0u && w->stepped) {
        om_wheel_release_held(w, INT64_MAX); /* a real clock: they act now */
    }
}

om_err_t om_wheel_setpoint_apply(om_wheel_t *w, int64_t now_ns, const om_wheel_setpoint_t *sp) {
    if (!isfinite(sp->omega)) {
        w->rx_bad_value++;
        return OM_ERR_MSG_VALUE;
    }
    if (fabsf(sp->omega) > w->cfg.max_speed) {
        w->rx_bad_value++;
        w->faults |= (uint16_t)OM_FAULT_SETPOINT_RANGE;
        return OM_ERR_SETPOINT_RANGE;
    }
    const int64_t ramp_ns = (int64_t)w->cfg.ramp_ms * OM_NS_PER_MS;
    if (w->stamp_check && w->stepped && om_wheel_diff(now_ns, sp->stamp_ns) > ramp_ns) {
        w->rx_stale++;
        return OM_ERR_WHEEL_STALE;
    }
    if (w->seq_known && !om_wheel_seq_newer(sp->seq, w->sp_seq) &&
        om_wheel_diff(now_ns, w->sp_fresh_ns) < ramp_ns) {
        w->rx_stale++; /* a replay or duplicate while the stream is alive */
        return OM_ERR_WHEEL_STALE;
    }
    if (sp->stamp_ns > w->rx_stamp_ns) { /* (a held one applied later is not news) */
        w->rx_prev_stamp_ns = w->rx_stamp_ns;
        w->rx_stamp_ns = sp->stamp_ns;
    }
    if (w->hold_ahead && w->stepped && sp->stamp_ns > now_ns) {
        if (w->held_n != 0u && !om_wheel_seq_newer(sp->seq, w->held[w->held_n - 1u].seq)) {
            w->rx_stale++; /* a replay of one already waiting */
            return OM_ERR_WHEEL_STALE;
        }
        if (w->held_n == OM_WHEEL_HELD_MAX) {
            /* More than a master sends: the oldest acts now, as it would without the hold. */
            const om_wheel_setpoint_t oldest = w->held[0];
            for (uint8_t i = 1; i < w->held_n; i++) {
                w->held[i - 1u] = w->held[i];
            }
            w->held_n--;
            w->hold_ahead = false;
            (void)om_wheel_setpoint_apply(w, now_ns, &oldest);
            w->hold_ahead = true;
        }
        w->held[w->held_n++] = *sp; /* acts at the first step after its stamp (om_wheel_step) */
        return OM_OK;
    }
    int64_t fresh = now_ns;
    if (w->stamp_check) {
        /* Count from the master's stamp, never from the future of our clock. */
        fresh = (w->stepped && sp->stamp_ns > now_ns) ? now_ns : sp->stamp_ns;
    }
    w->sp_fresh_ns = fresh;
    w->sp_seq = sp->seq;
    w->sp_omega = sp->omega;
    w->sp_flags = sp->flags;
    w->sp_valid = true;
    w->seq_known = true;
    w->armed = true;
    w->faults &= (uint16_t) ~(OM_FAULT_SETPOINT_RANGE | OM_FAULT_WATCHDOG_RAMP);
    if ((sp->flags & OM_SETPOINT_CLEAR_FAULTS) != 0u) {
        w->faults &= (uint16_t) ~(OM_FAULT_WATCHDOG_DISABLE | OM_FAULT_ENCODER_STALL);
        om_enc_clear_stall(&w->enc);
    }
    return OM_OK;
}

om_err_t om_wheel_setpoint_rx(om_wheel_t *w, int64_t now_ns, const uint8_t *buf, size_t len) {
    om_wheel_setpoint_t sp;
    const om_err_t rc = om_wheel_setpoint_unpack(&sp, buf, len);
    if (rc < 0) {
        om_wheel_count_rx_error(w, rc);
        return rc;
    }
    return om_wheel_setpoint_apply(w, now_ns, &sp);
}

void om_wheel_set_loop_hz(om_wheel_t *w, uint16_t hz) {
    w->loop_hz = hz;
}

om_err_t om_wheel_config_apply(om_wheel_t *w, const om_wheel_config_t *cfg, const char **bad_field) {
    const char *field = NULL;
    om_err_t rc;
    if (cfg->config_id == 0u) {
        rc = OM_ERR_CFG_RANGE; /* 0 names the built-in defaults */
        field = "config_id";
    } else {
        rc = om_cfg_check(cfg, &field);
    }
    if (rc == OM_OK && w->loop_hz != 0u && cfg->pid_hz != w->loop_hz) {
        rc = OM_ERR_CFG_RANGE; /* this board's timer steps at loop_hz: gains for another rate would be off */
        field = "pid_hz";
    }
    if (bad_field != NULL) {
        *bad_field = field;
    }
    if (rc < 0) {
        w->config_refused_id = cfg->config_id;
        w->config_error = (int16_t)rc;
        w->faults |= (uint16_t)OM_FAULT_CONFIG_REFUSED;
        return rc;
    }
    const bool rebase = cfg->encoder_bits != w->cfg.encoder_bits ||
                        ((cfg->flags ^ w->cfg.flags) & OM_CONFIG_INVERT_ENCODER) != 0u;
    w->cfg = *cfg;
    om_wheel_derive(w);
    if (rebase) {
        om_enc_rebase(&w->enc);
    }
    if (fabsf(w->sp_omega) > w->cfg.max_speed) {
        w->sp_omega = copysignf(w->cfg.max_speed, w->sp_omega);
    }
    w->faults &= (uint16_t)~OM_FAULT_CONFIG_REFUSED;
    return OM_OK;
}

om_err_t om_wheel_config_rx(om_wheel_t *w, const uint8_t *buf, size_t len, const char **bad_field) {
    om_wheel_config_t cfg;
    if (bad_field != NULL) {
        *bad_field = NULL;
    }
    const om_err_t rc = om_wheel_config_unpack(&cfg, buf, len);
    if (rc < 0) {
        om_wheel_count_rx_error(w, rc);
        return rc;
    }
    return om_wheel_config_apply(w, &cfg, bad_field);
}

om_err_t om_wheel_test_rx(om_wheel_t *w, int64_t now_ns, const uint8_t *buf, size_t len) {
    om_wheel_test_t t;
    const om_err_t rc = om_wheel_test_unpack(&t, buf, len);
    if (rc == OM_ERR_MSG_LENGTH) {
        w->rx_bad_length++;
        return rc;
    }
    if (rc == OM_ERR_MSG_VERSION) {
        w->rx_bad_version++;
        return rc;
    }
    if (rc != OM_OK) {
        w->rx_bad_value++;
        return rc;
    }
    const float lim = w->cfg.duty_limit < OM_WHEEL_TEST_DUTY_MAX ? w->cfg.duty_limit : OM_WHEEL_TEST_DUTY_MAX;
    if (!(t.duty >= -lim && t.duty <= lim) || t.duration_ms == 0u || t.duration_ms > OM_WHEEL_TEST_MS_MAX) {
        w->rx_bad_value++;
        return OM_ERR_SETPOINT_RANGE;
    }
    if (w->mode == OM_MODE_RUNNING || w->mode == OM_MODE_DISABLED ||
        (w->test_seq_known && (int32_t)(t.seq - w->test_seq) <= 0)) {
        return OM_ERR_ARG;
    }
    w->test_seq = t.seq;
    w->test_seq_known = true;
    w->test_duty = t.duty;
    w->test_until_ns = now_ns + (int64_t)t.duration_ms * OM_NS_PER_MS;
    return OM_OK;
}

void om_wheel_session_lost(om_wheel_t *w) {
    w->held_n = 0;
    w->rx_stamp_ns = w->rx_prev_stamp_ns = 0;
    w->sp_valid = false;
    w->sp_omega = 0.0f;
    w->seq_known = false;
}

void om_wheel_set_hal_fault(om_wheel_t *w, bool fault) {
    if (fault) {
        w->faults |= (uint16_t)OM_FAULT_HAL;
    } else {
        w->faults &= (uint16_t)~OM_FAULT_HAL;
    }
}

static bool om_wheel_driving(uint8_t mode) {
    return mode == OM_MODE_RUNNING || mode == OM_MODE_RAMPING || mode == OM_MODE_TEST;
}

/* Whether the velocity loop runs in this mode: stage 1 brakes with duty 0 unless configured to ramp. */
static bool om_wheel_pid_runs(const om_wheel_t *w, uint8_t mode) {
    return mode == OM_MODE_RUNNING ||
           (mode == OM_MODE_RAMPING && (w->cfg.flags & OM_CONFIG_WATCHDOG_PID_RAMP) != 0u);
}

void om_wheel_step(om_wheel_t *w, int64_t now_ns, uint32_t raw, om_wheel_out_t *out) {
    int64_t dt_ns = 0;
    if (!w->stepped) {
        w->now_ns = now_ns;
        w->stepped = true;
    } else if (now_ns > w->now_ns) {
        dt_ns = om_wheel_diff(now_ns, w->now_ns);
        w->now_ns = now_ns;
    }
    const float dt_s = (float)dt_ns * 1e-9f;
    if (w->held_n != 0u) {
        om_wheel_release_held(w, w->now_ns); /* their tick has come */
    }

    /* Estimator and stall detector: the duty that drove the motor during this interval. */
    const int32_t delta = om_enc_update(&w->enc, &w->enc_p, raw, dt_s);
    if (om_enc_stall_check(&w->enc, &w->enc_p, w->enabled ? w->duty : 0.0f, delta, dt_ns)) {
        w->faults |= (uint16_t)OM_FAULT_ENCODER_STALL;
    }

    /* Watchdog. */
    const int64_t age_ns = om_wheel_diff(w->now_ns, w->sp_fresh_ns);
    const bool stale = !w->sp_valid || age_ns >= (int64_t)w->cfg.ramp_ms * OM_NS_PER_MS;
    if (w->armed) {
        if (age_ns >= (int64_t)w->cfg.disable_ms * OM_NS_PER_MS) {
            w->faults |= (uint16_t)OM_FAULT_WATCHDOG_DISABLE;
        }
        if (stale) {
            w->faults |= (uint16_t)OM_FAULT_WATCHDOG_RAMP;
        } else {
            w->faults &= (uint16_t)~OM_FAULT_WATCHDOG_RAMP;
        }
    }

    const uint8_t prev = w->mode;
    uint8_t mode;
    if ((w->faults & (OM_FAULT_WATCHDOG_DISABLE | OM_FAULT_ENCODER_STALL)) != 0u) {
        mode = OM_MODE_DISABLED;
    } else if (!w->armed) {
        mode = OM_MODE_IDLE;
    } else if (!stale) {
        mode = ((w->sp_flags & OM_SETPOINT_ENABLE) != 0u) ? OM_MODE_RUNNING : OM_MODE_IDLE;
    } else {
        /* Stage 1 ramps a running wheel down; a wheel that was off stays off. */
        mode = om_wheel_driving(prev) ? OM_MODE_RAMPING : OM_MODE_IDLE;
    }

    /* An open-loop test runs while nothing else drives the wheel; a master's setpoint ends it. */
    if (mode == OM_MODE_RUNNING) {
        w->test_until_ns = 0;
    } else if (mode != OM_MODE_DISABLED && w->test_until_ns != 0 && w->now_ns < w->test_until_ns) {
        mode = OM_MODE_TEST;
    }

    float duty = 0.0f;
    const bool pid_on = om_wheel_pid_runs(w, mode);
    if (pid_on) {
        if (!w->pid_on) {
            /* Bumpless start: from the measured speed, with a clean controller. */
            om_pid_reset(&w->pid);
            const float lim = w->cfg.max_speed;
            const float m = w->enc.omega;
            w->target = (m > lim) ? lim : ((m < -lim) ? -lim : m);
        }
        const float goal = (mode == OM_MODE_RUNNING) ? w->sp_omega : 0.0f;
        w->target = om_pid_slew(w->target, goal, w->cfg.accel_limit, dt_s);
        duty = om_pid_update(&w->pid, &w->pid_p, w->target, w->enc.omega, dt_s);
    } else {
        /* Off, or stage 1 braking: duty 0 with the driver still on shorts the motor (slow decay);
         * or the open-loop test's duty. */
        w->target = 0.0f;
        if (w->pid_on) {
            om_pid_reset(&w->pid);
        }
        if (mode == OM_MODE_TEST) {
            duty = w->test_duty;
        }
    }
    w->pid_on = pid_on;
    w->mode = mode;
    w->duty = duty;
    w->enabled = om_wheel_driving(mode);
    out->duty = ((w->cfg.flags & OM_CONFIG_INVERT_MOTOR) != 0u) ? -duty : duty;
    out->enabled = w->enabled;
}

bool om_wheel_report_due(om_wheel_t *w, int64_t now_ns) {
    if (now_ns < w->next_report_ns) {
        return false;
    }
    const int64_t period = 1000000000LL / (int64_t)w->cfg.report_hz;
    if (w->next_report_ns > INT64_MIN && om_wheel_diff(now_ns, w->next_report_ns) < period) {
        w->next_report_ns = w->next_report_ns > INT64_MAX - period ? INT64_MAX : w->next_report_ns + period;
    } else {
        w->next_report_ns = now_ns > INT64_MAX - period ? INT64_MAX : now_ns + period;
    }
    return true;
}

void om_wheel_report(om_wheel_t *w, om_wheel_state_t *st) {
    st->wheel = w->wheel;
    st->seq = ++w->report_seq;
    st->stamp_ns = w->now_ns;
    st->setpoint_seq = w->sp_seq;
    st->omega_setpoint = w->sp_omega;
    st->omega_target = w->target;
    st->omega_measured = w->enc.omega;
    st->duty = w->duty;
    st->integrator = w->pid.integral;
    st->position = w->enc.position;
    st->faults = w->faults;
    st->mode = w->mode;
    st->config_id = w->cfg.config_id;
    st->config_refused_id = w->config_refused_id;
    st->config_error = w->config_error;
    st->rx_bad_length = w->rx_bad_length;
    st->rx_bad_version = w->rx_bad_version;
    st->rx_bad_value = w->rx_bad_value;
    st->rx_stale = w->rx_stale;
    st->setpoint_age_ms = om_wheel_setpoint_age_ms(w);
}

uint16_t om_wheel_setpoint_age_ms(const om_wheel_t *w) {
    const int64_t age_ms = (w->now_ns - w->sp_fresh_ns) / 1000000;
    return (!w->armed || age_ms < 0 || age_ms >= 65535) ? 65535u : (uint16_t)age_ms;
}

const om_wheel_config_t *om_wheel_config(const om_wheel_t *w) {
    return &w->cfg;
}
