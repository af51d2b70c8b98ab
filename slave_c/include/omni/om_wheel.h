/* om_wheel.h - the wheel core: setpoint intake, watchdog, estimator, controller, configuration
 * and state report of one wheel slave.
 *
 * Pure: time comes in as an argument (ns of the slave's clock: monotonic in realtime, the sim
 * tick's stamp in lockstep), no clock reads, no I/O, no heap. The app feeds received payloads in
 * (om_wheel_setpoint_rx, om_wheel_config_rx), calls om_wheel_step once per control period with
 * the raw encoder counter, drives the motor with the result and publishes om_wheel_report.
 *
 * Watchdog (age = now - time of the last accepted setpoint):
 *   age >= ramp_ms    -> mode RAMPING, FAULT_WATCHDOG_RAMP: duty 0 at once with the driver on
 *                        (the driver's brake), or, with OM_CONFIG_WATCHDOG_PID_RAMP, the target
 *                        slews to 0 at accel_limit under the PID
 *   age >= disable_ms -> mode DISABLED, FAULT_WATCHDOG_DISABLE (latched): duty 0, driver off
 * Latched faults (WATCHDOG_DISABLE, ENCODER_STALL) keep the motor disabled until a fresh setpoint
 * carrying OM_SETPOINT_CLEAR_FAULTS. FAULT_WATCHDOG_RAMP clears on any fresh setpoint.
 *
 * Setpoint acceptance, in order (docs/slave.md "Setpoints"):
 *   undecodable -> rx_bad_length / rx_bad_version / rx_bad_value
 *   |omega| > max_speed -> rx_bad_value, FAULT_SETPOINT_RANGE (until the next accepted setpoint)
 *   stamp check on and now - stamp_ns > ramp_ms -> rx_stale
 *   seq not newer than the last applied (serial-number order), while the previous stream is
 *   alive (its last setpoint younger than ramp_ms) -> rx_stale. A stream that went silent for
 *   ramp_ms, or a lost session (om_wheel_session_lost), lets a restarted master begin again at 1.
 */
#ifndef OMNI_OM_WHEEL_H
#define OMNI_OM_WHEEL_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "omni/om_cfg.h"
#include "omni/om_enc.h"
#include "omni/om_err.h"
#include "omni/om_msg.h"
#include "omni/om_pid.h"

#ifdef __cplusplus
extern "C" {
#endif

/** A setpoint dropped as old: sequence not newer, or stamp older than ramp_ms. */
#define OM_ERR_WHEEL_STALE (-310)

/** What to do with the motor after a step. */
typedef struct {
    float duty;   /**< [-1, 1], as the driver sees it (motor inversion applied) */
    bool enabled; /**< false: driver off, motor coasts (duty is then 0) */
} om_wheel_out_t;

/** Lockstep: setpoints a wheel holds for their tick (a master sends one a period). */
#define OM_WHEEL_HELD_MAX 4u

/** One wheel. Fields are the core's own; read them through om_wheel_report. */
typedef struct {
    om_wheel_config_t cfg; /* running configuration */
    om_pid_params_t pid_p;
    om_enc_params_t enc_p;
    om_pid_t pid;
    om_enc_t enc;

    /* setpoint stream */
    int64_t sp_fresh_ns; /* slave time the last accepted setpoint counts from */
    float sp_omega;      /* rad/s, last accepted (0 once forgotten) */
    uint32_t sp_seq;     /* seq of the last accepted setpoint */
    uint8_t sp_flags;
    bool sp_valid;  /* sp_omega may be used (cleared by session loss) */
    bool seq_known; /* sp_seq is a bound for new setpoints */
    bool armed;     /* at least one setpoint accepted: the watchdog runs */
    bool stamp_check;
    bool hold_ahead;               /* lockstep: a setpoint takes effect after its own stamp */
    uint8_t held_n;                /* setpoints stamped after the last step, in arrival order */
    om_wheel_setpoint_t held[OM_WHEEL_HELD_MAX];
    int64_t rx_stamp_ns;           /* stamps of the last two setpoints taken (applied or held) */
    int64_t rx_prev_stamp_ns;
    uint16_t loop_hz; /* the control step rate this wheel is stepped at, fixed (0: not fixed) */

    /* control */
    int64_t now_ns;  /* time of the last step */
    int64_t next_report_ns;
    float target;    /* rad/s after slew/ramp */
    float duty;      /* forward-positive duty of the last step */
    bool enabled;
    bool pid_on;     /* the velocity loop ran in the last step (a flag change must not fake it) */
    bool stepped;    /* now_ns is valid */
    uint8_t mode;
    uint8_t wheel;
    uint16_t faults;

    /* open-loop test (WheelTest) */
    int64_t test_until_ns; /* the test runs while now < this (0: none) */
    float test_duty;
    uint32_t test_seq;
    bool test_seq_known;

    /* report */
    uint32_t report_seq;
    uint32_t config_refused_id;
    int16_t config_error;
    uint32_t rx_bad_length;
    uint32_t rx_bad_version;
    uint32_t rx_bad_value;
    uint32_t rx_stale;
} om_wheel_t;

/**
 * Initialise wheel number `wheel` (1-based) with configuration *cfg (om_cfg_default() when NULL).
 * @return OM_OK, OM_ERR_ARG (w NULL or wheel 0), or om_cfg_check's error for a bad *cfg
 */
OM_MUST_USE om_err_t om_wheel_init(om_wheel_t *w, uint8_t wheel, const om_wheel_config_t *cfg);

/**
 * Check setpoint stamps against the slave clock (only when both clocks share a time base:
 * lockstep sim time, or one machine's monotonic clock). Off after init.
 */
void om_wheel_set_stamp_check(om_wheel_t *w, bool on);

/**
 * Lockstep (sim time on both sides): a setpoint stamped after the wheel's last step is held and
 * takes effect at the first step after its stamp, never earlier (up to OM_WHEEL_HELD_MAX of them,
 * each in turn; one more makes the oldest act at once, as without the hold). The master steps on the same
 * tick as the slaves, and whether its setpoint beats that tick's encoder to the slave is a race
 * between processes; with the hold the setpoint of period T acts from tick T+1 on, whoever wins.
 * Off after init (on a real clock a setpoint acts on arrival).
 */
void om_wheel_set_hold_ahead(om_wheel_t *w, bool on);

/**
 * Decode and apply a WheelSetpoint payload received at slave time now_ns.
 * @return OM_OK when applied; the codec error, OM_ERR_SETPOINT_RANGE or OM_ERR_WHEEL_STALE when
 *         dropped (and counted)
 */
om_err_t om_wheel_setpoint_rx(om_wheel_t *w, int64_t now_ns, const uint8_t *buf, size_t len);

/** Largest |duty| a WheelTest may ask for (and never above the configuration's duty_limit). */
#define OM_WHEEL_TEST_DUTY_MAX 0.5f
/** Longest WheelTest (ms); a tool keeps a test going by sending the next one in time. */
#define OM_WHEEL_TEST_MS_MAX 2000u

/**
 * Take a WheelTest payload (open-loop motor test) received at slave time now_ns: the motor runs
 * at its duty for duration_ms (mode OM_MODE_TEST) unless a master commands the wheel.
 * @return OM_OK; OM_ERR_MSG_* for a bad payload (counted as rx_bad_*); OM_ERR_SETPOINT_RANGE for
 *         a duty or duration out of range (rx_bad_value); OM_ERR_ARG when the wheel is running
 *         on a master's fresh setpoint, disabled by a fault, or the test is older than the last
 *         (nothing changes: a test never fights a master)
 */
OM_MUST_USE om_err_t om_wheel_test_rx(om_wheel_t *w, int64_t now_ns, const uint8_t *buf, size_t len);

/** Count a payload the codec refused (rc: OM_ERR_MSG_*) in rx_bad_length/_version/_value. */
void om_wheel_count_rx_error(om_wheel_t *w, om_err_t rc);

/** Age (ms) of the newest accepted setpoint at the last step; 65535: none, or older. */
uint16_t om_wheel_setpoint_age_ms(const om_wheel_t *w);

/**
 * The wheel is stepped at a fixed hz (a firmware timer): a configuration for another pid_hz is
 * refused, naming pid_hz. 0 (the default) takes any pid_hz (a host that adopts it).
 */
void om_wheel_set_loop_hz(om_wheel_t *w, uint16_t hz);

/** Apply an already decoded setpoint (same rules and counters as om_wheel_setpoint_rx). */
om_err_t om_wheel_setpoint_apply(om_wheel_t *w, int64_t now_ns, const om_wheel_setpoint_t *sp);

/**
 * Decode, validate and apply a WheelConfig payload. Refused configurations leave the running one
 * unchanged and set config_refused_id, config_error and FAULT_CONFIG_REFUSED; an accepted one
 * clears FAULT_CONFIG_REFUSED and its id is reported as config_id.
 * @param bad_field if not NULL, receives the first bad field's name on refusal (else NULL)
 * @return OM_OK, the codec error (counted as rx_bad_*), OM_ERR_CFG_RANGE or OM_ERR_CFG_ORDER
 */
om_err_t om_wheel_config_rx(om_wheel_t *w, const uint8_t *buf, size_t len, const char **bad_field);

/** Validate and apply an already decoded configuration (config_id 0 is refused). */
om_err_t om_wheel_config_apply(om_wheel_t *w, const om_wheel_config_t *cfg, const char **bad_field);

/**
 * The link to the master was lost: forget the setpoint (a running wheel enters watchdog stage 1
 * at its next step) and the sequence bound (a restarted master may begin again at 1). The
 * watchdog keeps counting from the last setpoint, so the disable stage still follows.
 */
void om_wheel_session_lost(om_wheel_t *w);

/**
 * Set or clear FAULT_HAL (not latched): the hardware layer failed to apply the last drive.
 * While it is set the wheel keeps stepping; the master sees the bit.
 */
void om_wheel_set_hal_fault(om_wheel_t *w, bool fault);

/**
 * One control step at slave time now_ns with raw encoder counter raw: estimator, stall
 * detector, watchdog, slew limit, PID. dt is the difference to the previous step's time (the
 * first step only takes the encoder baseline; a clock going backwards counts as dt = 0).
 * @param out receives the motor command (never NULL)
 */
void om_wheel_step(om_wheel_t *w, int64_t now_ns, uint32_t raw, om_wheel_out_t *out);

/**
 * True when a WheelState is due at now_ns (report_hz of the running configuration); advances
 * the report schedule. Keeps the phase; after a gap longer than one period it restarts from now.
 */
bool om_wheel_report_due(om_wheel_t *w, int64_t now_ns);

/** Fill *st with the wheel's state as of the last step; increments the report sequence. */
void om_wheel_report(om_wheel_t *w, om_wheel_state_t *st);

/** The running configuration (config_id 0 = built-in or file defaults). */
const om_wheel_config_t *om_wheel_config(const om_wheel_t *w);

#ifdef __cplusplus
}
#endif

#endif /* OMNI_OM_WHEEL_H */
