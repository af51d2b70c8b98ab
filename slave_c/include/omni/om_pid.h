/* om_pid.h - wheel velocity controller: PID with feed-forward, and a setpoint slew limiter.
 *
 * A pure function of (state, inputs, dt): no clock, no I/O, no heap. PX4's PID is the model:
 *
 *   e      = w_sp - w                                  [rad/s]
 *   u_ff   = kv * w_sp + ks * sign(w_sp)               [duty]
 *   u_p    = kp * e                                    [duty]
 *   d      = LPF_fc( d w / dt )                        [rad/s^2]   derivative on measurement
 *   u_d    = -kd * d                                   [duty]      (no kick on setpoint steps)
 *   I     += ki * e * dt, |I| <= i_limit               [duty]      (stored in duty units)
 *   u      = clamp(u_ff + u_p + I + u_d, +-out_limit)  [duty]
 *
 * Anti-windup is conditional integration: I does not grow while the output is saturated in the
 * direction I would push it; it may always shrink, so the loop recovers as soon as the error
 * changes sign. Every float input is checked with isfinite: a non-finite setpoint, measurement or
 * dt yields duty 0 and leaves the state untouched. dt <= OM_PID_DT_MIN_S skips integration and the
 * derivative (the output is still computed); dt is clamped to OM_PID_DT_MAX_S.
 */
#ifndef OMNI_OM_PID_H
#define OMNI_OM_PID_H

#include <stdbool.h>

#include "omni/om_err.h"

#ifdef __cplusplus
extern "C" {
#endif

#define OM_PID_DT_MIN_S 1.0e-6f /* s: smaller steps integrate nothing */
#define OM_PID_DT_MAX_S 0.1f    /* s: longer gaps are treated as this long */

/** Gains and limits (validated by om_cfg_check before they get here). */
typedef struct {
    float kp;          /**< duty per rad/s of error */
    float ki;          /**< duty per rad of integrated error (duty/(rad/s)/s) */
    float kd;          /**< duty per rad/s^2, applied to the measurement */
    float kv;          /**< duty per rad/s of setpoint (velocity feed-forward) */
    float ks;          /**< duty, times sign(setpoint) (static friction feed-forward) */
    float d_filter_hz; /**< Hz, derivative low-pass cut-off; <= 0 = unfiltered */
    float i_limit;     /**< duty, |integral term| clamp, >= 0 */
    float out_limit;   /**< duty, |output| clamp, in (0, 1] */
} om_pid_params_t;

/** Controller state. Zero-initialised (om_pid_reset) is the idle state. */
typedef struct {
    float integral;  /**< duty: integral term, ki already applied */
    float d_meas;    /**< rad/s^2: filtered derivative of the measurement */
    float prev_meas; /**< rad/s: measurement of the previous step */
    float output;    /**< duty: last output */
    bool has_prev;   /**< prev_meas is valid */
} om_pid_t;

/** Forget everything: integral, derivative history, output. Call on enable/disable. */
void om_pid_reset(om_pid_t *pid);

/**
 * One controller step.
 * @param pid      state, updated
 * @param p        gains and limits
 * @param setpoint wanted speed, rad/s
 * @param measured measured speed, rad/s
 * @param dt_s     time since the previous step, s
 * @return duty in [-out_limit, out_limit]; 0 for a non-finite input (state untouched)
 */
float om_pid_update(om_pid_t *pid, const om_pid_params_t *p, float setpoint, float measured,
                    float dt_s);

/**
 * Slew (acceleration) limit: move current toward target by at most rate * dt.
 * @param current  present value, rad/s
 * @param target   wanted value, rad/s
 * @param rate     limit, rad/s^2 (> 0; <= 0 or non-finite: jump to target)
 * @param dt_s     step, s (non-finite or <= 0: no movement)
 * @return the new value, rad/s; a non-finite target holds current, a non-finite current gives 0
 */
float om_pid_slew(float current, float target, float rate, float dt_s);

/**
 * First-order low-pass coefficient a = 2*pi*fc*dt / (1 + 2*pi*fc*dt), for y += a * (x - y).
 * @param cutoff_hz Hz (<= 0: no filtering, returns 1)
 * @param dt_s      s (>= 0)
 * @return a in [0, 1]
 */
float om_pid_lpf_alpha(float cutoff_hz, float dt_s);

#ifdef __cplusplus
}
#endif

#endif /* OMNI_OM_PID_H */
