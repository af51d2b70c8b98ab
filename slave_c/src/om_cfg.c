/* om_cfg.c - wheel configuration defaults and validation (see om_cfg.h, docs/slave.md). */
#include "omni/om_cfg.h"

#include <math.h>
#include <stddef.h>

void om_cfg_default(om_wheel_config_t *c) {
    c->config_id = 0u;
    c->kp = 0.02f;
    c->ki = 0.6f;
    c->kd = 0.0f;
    c->kv = 0.025f; /* 1 duty per 40 rad/s no-load wheel speed */
    c->ks = 0.01f;
    c->d_filter_hz = 100.0f;
    c->i_limit = 0.5f;
    c->duty_limit = 1.0f;
    c->accel_limit = 400.0f;
    c->max_speed = 32.0f;
    c->counts_per_rev = 2048.0f;
    c->speed_filter_hz = 200.0f;
    c->ramp_ms = 200u;
    c->disable_ms = 500u;
    c->report_hz = 100u;
    c->flags = 0u;
    c->encoder_bits = 32u;
    c->stall_duty = 0.6f;
    c->stall_ms = 300u;
}

/* One float field's rule: lo <= v <= hi, or lo < v when lo_open. */
typedef struct {
    const char *name;
    size_t offset;
    float lo;
    float hi;
    int lo_open;
} om_cfg_rule_t;

#define OM_CFG_RULE(field, lo, hi, open) {#field, offsetof(om_wheel_config_t, field), lo, hi, open}

static const om_cfg_rule_t om_cfg_float_rules[] = {
    OM_CFG_RULE(kp, 0.0f, 100.0f, 0),
    OM_CFG_RULE(ki, 0.0f, 1000.0f, 0),
    OM_CFG_RULE(kd, 0.0f, 10.0f, 0),
    OM_CFG_RULE(kv, 0.0f, 10.0f, 0),
    OM_CFG_RULE(ks, 0.0f, 1.0f, 0),
    OM_CFG_RULE(d_filter_hz, 0.0f, 10000.0f, 1),
    OM_CFG_RULE(i_limit, 0.0f, 1.0f, 0),
    OM_CFG_RULE(duty_limit, 0.0f, 1.0f, 1),
    OM_CFG_RULE(accel_limit, 0.0f, 1.0e5f, 1),
    OM_CFG_RULE(max_speed, 0.0f, 1000.0f, 1),
    OM_CFG_RULE(counts_per_rev, 1.0f, 1.0e7f, 0),
    OM_CFG_RULE(speed_filter_hz, 0.0f, 10000.0f, 0),
    OM_CFG_RULE(stall_duty, 0.0f, 1.0f, 1),
};

static om_err_t om_cfg_fail(const char **bad_field, const char *name, om_err_t rc) {
    if (bad_field != NULL) {
        *bad_field = name;
    }
    return rc;
}

om_err_t om_cfg_check(const om_wheel_config_t *c, const char **bad_field) {
    if (bad_field != NULL) {
        *bad_field = NULL;
    }
    if (c == NULL) {
        return OM_ERR_ARG;
    }
    for (size_t i = 0; i < sizeof om_cfg_float_rules / sizeof om_cfg_float_rules[0]; i++) {
        const om_cfg_rule_t *r = &om_cfg_float_rules[i];
        const float *v = (const float *)(const void *)((const char *)c + r->offset);
        const int low_bad = r->lo_open ? !(*v > r->lo) : !(*v >= r->lo);
        if (!isfinite(*v) || low_bad || !(*v <= r->hi)) {
            return om_cfg_fail(bad_field, r->name, OM_ERR_CFG_RANGE);
        }
    }
    if (c->ramp_ms < 10u || c->ramp_ms > 60000u) {
        return om_cfg_fail(bad_field, "ramp_ms", OM_ERR_CFG_RANGE);
    }
    if (c->disable_ms < 10u || c->disable_ms > 60000u) {
        return om_cfg_fail(bad_field, "disable_ms", OM_ERR_CFG_RANGE);
    }
    if (c->disable_ms <= c->ramp_ms) {
        return om_cfg_fail(bad_field, "disable_ms", OM_ERR_CFG_ORDER);
    }
    if (c->report_hz < 1u || c->report_hz > 1000u) {
        return om_cfg_fail(bad_field, "report_hz", OM_ERR_CFG_RANGE);
    }
    if ((c->flags & (uint8_t) ~(OM_CONFIG_INVERT_MOTOR | OM_CONFIG_INVERT_ENCODER | OM_CONFIG_WATCHDOG_PID_RAMP)) != 0u) {
        return om_cfg_fail(bad_field, "flags", OM_ERR_CFG_RANGE);
    }
    if (c->encoder_bits != 16u && c->encoder_bits != 32u) {
        return om_cfg_fail(bad_field, "encoder_bits", OM_ERR_CFG_RANGE);
    }
    if (c->stall_ms < 10u || c->stall_ms > 60000u) {
        return om_cfg_fail(bad_field, "stall_ms", OM_ERR_CFG_RANGE);
    }
    return OM_OK;
}
