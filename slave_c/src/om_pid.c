/* om_pid.c - wheel velocity controller (see om_pid.h for the control law). */
#include "omni/om_pid.h"

#include <math.h>

#define OM_TWO_PI 6.28318530718f

static float clampf(float x, float lim) {
    if (x > lim) {
        return lim;
    }
    if (x < -lim) {
        return -lim;
    }
    return x;
}

static float signf(float x) {
    return (x > 0.0f) ? 1.0f : ((x < 0.0f) ? -1.0f : 0.0f);
}

void om_pid_reset(om_pid_t *pid) {
    pid->integral = 0.0f;
    pid->d_meas = 0.0f;
    pid->prev_meas = 0.0f;
    pid->output = 0.0f;
    pid->has_prev = false;
}

float om_pid_lpf_alpha(float cutoff_hz, float dt_s) {
    if (!(cutoff_hz > 0.0f) || !isfinite(cutoff_hz)) {
        return 1.0f;
    }
    if (!(dt_s > 0.0f)) {
        return 0.0f;
    }
    const float wdt = OM_TWO_PI * cutoff_hz * dt_s;
    return wdt / (1.0f + wdt);
}

float om_pid_update(om_pid_t *pid, const om_pid_params_t *p, float setpoint, float measured,
                    float dt_s) {
    if (!isfinite(setpoint) || !isfinite(measured) || !isfinite(dt_s) || dt_s < 0.0f) {
        return 0.0f; /* safe output; state untouched so one bad sample does not corrupt it */
    }
    if (dt_s > OM_PID_DT_MAX_S) {
        dt_s = OM_PID_DT_MAX_S;
    }
    const bool stepping = dt_s > OM_PID_DT_MIN_S;
    const float err = setpoint - measured;

    float d_meas = pid->d_meas;
    if (stepping && pid->has_prev) {
        const float raw = (measured - pid->prev_meas) / dt_s;
        d_meas += om_pid_lpf_alpha(p->d_filter_hz, dt_s) * (raw - d_meas);
    }

    const float u_ff = p->kv * setpoint + p->ks * signf(setpoint);
    const float u_pd = p->kp * err - p->kd * d_meas;

    /* The clamp also applies when i_limit was lowered by a new configuration. */
    float integral = clampf(pid->integral, p->i_limit);
    if (stepping && p->ki > 0.0f) {
        const float next = clampf(integral + p->ki * err * dt_s, p->i_limit);
        const float u_try = u_ff + u_pd + next;
        const bool saturated = fabsf(u_try) > p->out_limit;
        const bool winding = (next - integral) * u_try > 0.0f;
        if (!(saturated && winding)) {
            integral = next;
        }
    }

    const float out = clampf(u_ff + u_pd + integral, p->out_limit);
    if (!isfinite(out) || !isfinite(integral) || !isfinite(d_meas)) {
        om_pid_reset(pid); /* only reachable with non-finite gains */
        return 0.0f;
    }
    pid->integral = integral;
    pid->d_meas = d_meas;
    if (stepping || !pid->has_prev) {
        pid->prev_meas = measured;
        pid->has_prev = true;
    }
    pid->output = out;
    return out;
}

float om_pid_slew(float current, float target, float rate, float dt_s) {
    if (!isfinite(current)) {
        return 0.0f;
    }
    if (!isfinite(target)) {
        return current;
    }
    if (!(rate > 0.0f) || !isfinite(rate)) {
        return target;
    }
    if (!(dt_s > 0.0f) || !isfinite(dt_s)) {
        return current;
    }
    const float step = rate * dt_s;
    const float diff = target - current;
    if (diff > step) {
        return current + step;
    }
    if (diff < -step) {
        return current - step;
    }
    return target;
}
