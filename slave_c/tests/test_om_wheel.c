/* test_om_wheel.c - the wheel core: watchdog stages, recovery, setpoint intake, report. */
#include <math.h>
#include <string.h>

#include "omni/om_cfg.h"
#include "omni/om_wheel.h"
#include "unity.h"

#define MS 1000000LL

static om_wheel_t w;
static om_wheel_out_t out;
static double plant_pos; /* counts: a wheel whose speed follows 40 rad/s per unit duty */
static bool plant_stuck;
static bool plant_lag;       /* the speed follows with a 100 ms lag (a wheel with inertia) */
static double plant_omega;   /* rad/s, with plant_lag */
static int64_t now;

/* The schema's defaults with the gains this plant is tuned for: it answers a duty within the
 * same millisecond (no inertia), where the robot files' gains (kp 0.08, ki 1.0, tuned on the
 * simulator's motors) ring. */
static om_wheel_config_t plant_config(void) {
    om_wheel_config_t c;
    om_cfg_default(&c);
    c.kp = 0.02f;
    c.ki = 0.6f;
    return c;
}

void setUp(void) {
    const om_wheel_config_t c = plant_config();
    TEST_ASSERT_EQUAL_INT(OM_OK, om_wheel_init(&w, 2u, &c));
    memset(&out, 0, sizeof out);
    plant_pos = 1000.0;
    plant_stuck = false;
    plant_lag = false;
    plant_omega = 0.0;
    now = 0;
}
void tearDown(void) {}

static om_err_t send(uint32_t seq, float omega, uint8_t flags) {
    om_wheel_setpoint_t sp = {.seq = seq, .stamp_ns = now, .omega = omega, .flags = flags};
    uint8_t buf[OM_WHEEL_SETPOINT_SIZE];
    TEST_ASSERT_EQUAL_INT(OM_WHEEL_SETPOINT_SIZE, om_wheel_setpoint_pack(&sp, buf, sizeof buf));
    return om_wheel_setpoint_rx(&w, now, buf, sizeof buf);
}

/* Advance 1 ms: the plant integrates the last drive, then the wheel steps. */
static void tick(void) {
    const float d = out.enabled ? out.duty : 0.0f;
    if (plant_lag) {
        plant_omega += (40.0 * (double)d - plant_omega) * 0.001 / 0.1;
        plant_pos += plant_omega * 0.001 * 2048.0 / 6.283185307179586;
    } else if (!plant_stuck) {
        plant_pos += 40.0 * (double)d * 0.001 * 2048.0 / 6.283185307179586;
    }
    now += MS;
    om_wheel_step(&w, now, (uint32_t)(int64_t)floor(plant_pos), &out);
}

/* Run for ms milliseconds, sending a fresh setpoint every 10 ms when seq != NULL. */
static void run(int ms, uint32_t *seq, float omega, uint8_t flags) {
    for (int i = 0; i < ms; i++) {
        if (seq != NULL && i % 10 == 0) {
            TEST_ASSERT_EQUAL_INT(OM_OK, send(++*seq, omega, flags));
        }
        tick();
    }
}

static om_wheel_state_t state(void) {
    om_wheel_state_t st;
    om_wheel_report(&w, &st);
    return st;
}

void test_om_wheel_step_NoSetpoint_IdleMotorOff(void) {
    run(1000, NULL, 0.0f, 0u);
    TEST_ASSERT_EQUAL_UINT8(OM_MODE_IDLE, w.mode);
    TEST_ASSERT_FALSE(out.enabled);
    TEST_ASSERT_EQUAL_FLOAT(0.0f, out.duty);
    TEST_ASSERT_EQUAL_UINT16(0u, state().faults); /* the watchdog is not armed yet */
}

void test_om_wheel_step_FreshSetpoints_TracksSetpoint(void) {
    uint32_t seq = 0;
    run(600, &seq, 10.0f, OM_SETPOINT_ENABLE);
    const om_wheel_state_t st = state();
    TEST_ASSERT_EQUAL_UINT8(OM_MODE_RUNNING, st.mode);
    TEST_ASSERT_TRUE(out.enabled);
    TEST_ASSERT_EQUAL_FLOAT(10.0f, st.omega_target);
    TEST_ASSERT_FLOAT_WITHIN(1.5f, 10.0f, st.omega_measured); /* 3.3 counts per ms: quantised */
    TEST_ASSERT_EQUAL_UINT32(seq, st.setpoint_seq);
    TEST_ASSERT_EQUAL_UINT8(2u, st.wheel);
    TEST_ASSERT_TRUE(st.position > 1900 && st.position < 2000); /* ~10 rad/s * 0.6 s */
}

/* Run at 10 rad/s, stop sending, and step to one tick before the ramp_ms age; returns the time
 * of the last setpoint. */
static int64_t run_then_silence_to_ramp(void) {
    uint32_t seq = 0;
    run(500, &seq, 10.0f, OM_SETPOINT_ENABLE);
    const int64_t last = now - 10 * MS; /* the last setpoint was sent at the start of step 490 */
    while (now < last + 199 * MS) {
        tick();
        TEST_ASSERT_EQUAL_UINT8(OM_MODE_RUNNING, w.mode);
        TEST_ASSERT_TRUE(out.duty > 0.1f);
    }
    return last;
}

static void expect_disabled_at_500(int64_t last) {
    tick(); /* age 500 ms */
    const om_wheel_state_t st = state();
    TEST_ASSERT_EQUAL_UINT8(OM_MODE_DISABLED, st.mode);
    TEST_ASSERT_BITS_HIGH(OM_FAULT_WATCHDOG_DISABLE | OM_FAULT_WATCHDOG_RAMP, st.faults);
    TEST_ASSERT_FALSE(out.enabled);
    TEST_ASSERT_EQUAL_FLOAT(0.0f, out.duty);
    TEST_ASSERT_EQUAL_FLOAT(0.0f, st.integrator);
    TEST_ASSERT_EQUAL_INT64(last + 500 * MS, now);
}

void test_om_wheel_step_SetpointsStop_BrakeAtRampThenDisableInTimeOrder(void) {
    const int64_t last = run_then_silence_to_ramp();
    tick(); /* age 200 ms: duty 0 in this very step, the driver stays on (brake) */
    TEST_ASSERT_EQUAL_UINT8(OM_MODE_RAMPING, w.mode);
    TEST_ASSERT_BITS_HIGH(OM_FAULT_WATCHDOG_RAMP, w.faults);
    TEST_ASSERT_BITS_LOW(OM_FAULT_WATCHDOG_DISABLE, w.faults);
    TEST_ASSERT_TRUE(out.enabled);
    TEST_ASSERT_EQUAL_FLOAT(0.0f, out.duty);
    TEST_ASSERT_EQUAL_FLOAT(0.0f, w.target);
    TEST_ASSERT_EQUAL_FLOAT(0.0f, state().integrator);
    while (now < last + 499 * MS) {
        tick();
        TEST_ASSERT_EQUAL_UINT8(OM_MODE_RAMPING, w.mode);
        TEST_ASSERT_TRUE(out.enabled);
        TEST_ASSERT_EQUAL_FLOAT(0.0f, out.duty);
    }
    expect_disabled_at_500(last);
}

void test_om_wheel_step_PidRampFlag_TargetSlewsToZeroUnderThePid(void) {
    om_wheel_config_t c = *om_wheel_config(&w);
    c.config_id = 5u;
    c.flags = OM_CONFIG_WATCHDOG_PID_RAMP;
    TEST_ASSERT_EQUAL_INT(OM_OK, om_wheel_config_apply(&w, &c, NULL));
    const int64_t last = run_then_silence_to_ramp();
    tick(); /* age 200 ms */
    TEST_ASSERT_EQUAL_UINT8(OM_MODE_RAMPING, w.mode);
    TEST_ASSERT_BITS_HIGH(OM_FAULT_WATCHDOG_RAMP, w.faults);
    TEST_ASSERT_TRUE(out.enabled);
    TEST_ASSERT_FLOAT_WITHIN(1e-3f, 9.6f, w.target); /* 400 rad/s^2 for 1 ms */
    TEST_ASSERT_TRUE(out.duty > 0.1f);                /* the loop is still closed */
    for (int i = 0; i < 30; i++) {
        tick();
    }
    TEST_ASSERT_EQUAL_FLOAT(0.0f, w.target);
    while (now < last + 499 * MS) {
        tick();
        TEST_ASSERT_EQUAL_UINT8(OM_MODE_RAMPING, w.mode);
        TEST_ASSERT_TRUE(out.enabled);
    }
    expect_disabled_at_500(last);
}

void test_om_wheel_setpoint_rx_AfterDisable_RecoversOnlyWithClearFaults(void) {
    uint32_t seq = 0;
    run(100, &seq, 10.0f, OM_SETPOINT_ENABLE);
    run(600, NULL, 0.0f, 0u);
    TEST_ASSERT_EQUAL_UINT8(OM_MODE_DISABLED, w.mode);
    run(50, &seq, 10.0f, OM_SETPOINT_ENABLE); /* fresh but no clear: stays latched */
    TEST_ASSERT_EQUAL_UINT8(OM_MODE_DISABLED, w.mode);
    TEST_ASSERT_FALSE(out.enabled);
    TEST_ASSERT_BITS_LOW(OM_FAULT_WATCHDOG_RAMP, w.faults);
    TEST_ASSERT_BITS_HIGH(OM_FAULT_WATCHDOG_DISABLE, w.faults);
    run(10, &seq, 10.0f, OM_SETPOINT_ENABLE | OM_SETPOINT_CLEAR_FAULTS);
    TEST_ASSERT_EQUAL_UINT8(OM_MODE_RUNNING, w.mode);
    TEST_ASSERT_TRUE(out.enabled);
    TEST_ASSERT_EQUAL_UINT16(0u, w.faults);
}

void test_om_wheel_setpoint_rx_FreshSetpointDuringRamp_RunsAgain(void) {
    uint32_t seq = 0;
    run(100, &seq, 10.0f, OM_SETPOINT_ENABLE);
    run(300, NULL, 0.0f, 0u);
    TEST_ASSERT_EQUAL_UINT8(OM_MODE_RAMPING, w.mode);
    TEST_ASSERT_EQUAL_FLOAT(0.0f, out.duty);
    run(20, &seq, 5.0f, OM_SETPOINT_ENABLE);
    TEST_ASSERT_EQUAL_UINT8(OM_MODE_RUNNING, w.mode);
    TEST_ASSERT_BITS_LOW(OM_FAULT_WATCHDOG_RAMP, w.faults);
    TEST_ASSERT_TRUE(out.duty > 0.0f); /* the loop closes again */
    TEST_ASSERT_FLOAT_WITHIN(0.5f, 5.0f, w.target);
}

/* With the lagging plant: drive at 10 rad/s, then let the setpoints stop for `silent_ms`. */
static void drive_then_silence(uint8_t flags, int silent_ms, uint32_t *seq) {
    plant_lag = true;
    om_wheel_config_t c = *om_wheel_config(&w);
    c.config_id = 6u;
    c.flags = flags;
    TEST_ASSERT_EQUAL_INT(OM_OK, om_wheel_config_apply(&w, &c, NULL));
    run(800, seq, 10.0f, OM_SETPOINT_ENABLE);
    TEST_ASSERT_FLOAT_WITHIN(1.5f, 10.0f, w.enc.omega);
    run(silent_ms, NULL, 0.0f, 0u);
    TEST_ASSERT_EQUAL_UINT8(OM_MODE_RAMPING, w.mode);
}

void test_om_wheel_setpoint_rx_FreshSetpointWhileBraking_ResumesFromMeasuredSpeed(void) {
    uint32_t seq = 0;
    drive_then_silence(0u, 250, &seq); /* 50 ms of brake: the wheel still turns */
    TEST_ASSERT_EQUAL_FLOAT(0.0f, w.target);
    TEST_ASSERT_TRUE(w.enc.omega > 3.0f);
    TEST_ASSERT_EQUAL_INT(OM_OK, send(++seq, 10.0f, OM_SETPOINT_ENABLE));
    tick();
    TEST_ASSERT_EQUAL_UINT8(OM_MODE_RUNNING, w.mode);
    TEST_ASSERT_FLOAT_WITHIN(1e-4f, w.enc.omega + 0.4f, w.target); /* bumpless: one slew step up */
    TEST_ASSERT_TRUE(out.duty > 0.0f);
}

void test_om_wheel_config_apply_RampFlagSetWhileBraking_PidStartsFromMeasuredSpeed(void) {
    uint32_t seq = 0;
    drive_then_silence(0u, 230, &seq);
    om_wheel_config_t c = *om_wheel_config(&w);
    c.config_id = 7u;
    c.flags = OM_CONFIG_WATCHDOG_PID_RAMP;
    TEST_ASSERT_EQUAL_INT(OM_OK, om_wheel_config_apply(&w, &c, NULL));
    tick();
    TEST_ASSERT_EQUAL_UINT8(OM_MODE_RAMPING, w.mode);
    TEST_ASSERT_TRUE(w.enc.omega > 3.0f);
    TEST_ASSERT_FLOAT_WITHIN(1e-4f, w.enc.omega - 0.4f, w.target); /* down from the measured speed */
    TEST_ASSERT_TRUE(out.duty > 0.0f); /* no reverse kick from a loop closing on target 0 */
}

void test_om_wheel_config_apply_RampFlagClearedWhileRamping_BrakesWithCleanController(void) {
    uint32_t seq = 0;
    drive_then_silence(OM_CONFIG_WATCHDOG_PID_RAMP, 215, &seq);
    TEST_ASSERT_TRUE(state().integrator != 0.0f); /* the PID is braking */
    om_wheel_config_t c = *om_wheel_config(&w);
    c.config_id = 8u;
    c.flags = 0u;
    TEST_ASSERT_EQUAL_INT(OM_OK, om_wheel_config_apply(&w, &c, NULL));
    tick();
    TEST_ASSERT_EQUAL_UINT8(OM_MODE_RAMPING, w.mode);
    TEST_ASSERT_TRUE(out.enabled);
    TEST_ASSERT_EQUAL_FLOAT(0.0f, out.duty);
    TEST_ASSERT_EQUAL_FLOAT(0.0f, state().integrator);
}

void test_om_wheel_setpoint_rx_StaleSeq_DroppedAndCounted(void) {
    TEST_ASSERT_EQUAL_INT(OM_OK, send(5u, 3.0f, OM_SETPOINT_ENABLE));
    TEST_ASSERT_EQUAL_INT(OM_ERR_WHEEL_STALE, send(5u, 9.0f, OM_SETPOINT_ENABLE));
    TEST_ASSERT_EQUAL_INT(OM_ERR_WHEEL_STALE, send(4u, 9.0f, OM_SETPOINT_ENABLE));
    TEST_ASSERT_EQUAL_INT(OM_OK, send(6u, 4.0f, OM_SETPOINT_ENABLE));
    const om_wheel_state_t st = state();
    TEST_ASSERT_EQUAL_UINT32(2u, st.rx_stale);
    TEST_ASSERT_EQUAL_UINT32(6u, st.setpoint_seq);
    TEST_ASSERT_EQUAL_FLOAT(4.0f, st.omega_setpoint);
}

void test_om_wheel_setpoint_rx_SeqWrap_NewerAccepted(void) {
    TEST_ASSERT_EQUAL_INT(OM_OK, send(0xFFFFFFFFu, 1.0f, OM_SETPOINT_ENABLE));
    TEST_ASSERT_EQUAL_INT(OM_OK, send(0u, 1.0f, OM_SETPOINT_ENABLE));
    TEST_ASSERT_EQUAL_INT(OM_OK, send(1u, 1.0f, OM_SETPOINT_ENABLE));
}

void test_om_wheel_setpoint_rx_SeqRestartAfterSilence_Accepted(void) {
    uint32_t seq = 1000;
    run(100, &seq, 10.0f, OM_SETPOINT_ENABLE);
    TEST_ASSERT_EQUAL_INT(OM_ERR_WHEEL_STALE, send(1u, 2.0f, OM_SETPOINT_ENABLE)); /* stream alive */
    run(200, NULL, 0.0f, 0u);
    TEST_ASSERT_EQUAL_INT(OM_OK, send(1u, 2.0f, OM_SETPOINT_ENABLE)); /* restarted master */
    TEST_ASSERT_EQUAL_UINT32(1u, state().setpoint_seq);
}

void test_om_wheel_session_lost_Running_RampsAndAcceptsRestartedMaster(void) {
    uint32_t seq = 500;
    run(300, &seq, 10.0f, OM_SETPOINT_ENABLE);
    om_wheel_session_lost(&w);
    tick();
    TEST_ASSERT_EQUAL_UINT8(OM_MODE_RAMPING, w.mode);
    TEST_ASSERT_BITS_HIGH(OM_FAULT_WATCHDOG_RAMP, w.faults);
    TEST_ASSERT_TRUE(w.target < 10.0f);
    TEST_ASSERT_EQUAL_FLOAT(0.0f, state().omega_setpoint); /* forgotten */
    run(40, NULL, 0.0f, 0u);
    TEST_ASSERT_EQUAL_FLOAT(0.0f, w.target);
    seq = 0;
    run(20, &seq, 3.0f, OM_SETPOINT_ENABLE); /* new master, seq from 1 */
    TEST_ASSERT_EQUAL_UINT8(OM_MODE_RUNNING, w.mode);
    TEST_ASSERT_EQUAL_UINT32(2u, state().setpoint_seq);
}

void test_om_wheel_session_lost_Idle_StaysOff(void) {
    TEST_ASSERT_EQUAL_INT(OM_OK, send(1u, 0.0f, 0u)); /* master says coast */
    tick();
    om_wheel_session_lost(&w);
    run(100, NULL, 0.0f, 0u);
    TEST_ASSERT_EQUAL_UINT8(OM_MODE_IDLE, w.mode);
    TEST_ASSERT_FALSE(out.enabled);
}

void test_om_wheel_setpoint_rx_BadPayloads_CountedByKind(void) {
    om_wheel_setpoint_t sp = {.seq = 1u, .stamp_ns = 0, .omega = 1.0f, .flags = OM_SETPOINT_ENABLE};
    uint8_t buf[OM_WHEEL_SETPOINT_SIZE + 2];
    TEST_ASSERT_EQUAL_INT(OM_WHEEL_SETPOINT_SIZE, om_wheel_setpoint_pack(&sp, buf, sizeof buf));
    TEST_ASSERT_EQUAL_INT(OM_ERR_MSG_LENGTH, om_wheel_setpoint_rx(&w, 0, buf, OM_WHEEL_SETPOINT_SIZE - 1));
    TEST_ASSERT_EQUAL_INT(OM_ERR_MSG_LENGTH, om_wheel_setpoint_rx(&w, 0, buf, OM_WHEEL_SETPOINT_SIZE + 1));
    TEST_ASSERT_EQUAL_INT(OM_ERR_MSG_LENGTH, om_wheel_setpoint_rx(&w, 0, buf, 0));
    uint8_t bad[OM_WHEEL_SETPOINT_SIZE];
    memcpy(bad, buf, sizeof bad);
    bad[0] = 2u;
    TEST_ASSERT_EQUAL_INT(OM_ERR_MSG_VERSION, om_wheel_setpoint_rx(&w, 0, bad, sizeof bad));
    memcpy(bad, buf, sizeof bad);
    bad[13] = 0x00u; /* omega (offset 1 + 4 + 8) = quiet NaN 0x7FC00000, little-endian */
    bad[14] = 0x00u;
    bad[15] = 0xC0u;
    bad[16] = 0x7Fu;
    TEST_ASSERT_EQUAL_INT(OM_ERR_MSG_VALUE, om_wheel_setpoint_rx(&w, 0, bad, sizeof bad));
    sp.omega = 33.0f; /* max_speed 32 */
    TEST_ASSERT_EQUAL_INT(OM_WHEEL_SETPOINT_SIZE, om_wheel_setpoint_pack(&sp, buf, sizeof buf));
    TEST_ASSERT_EQUAL_INT(OM_ERR_SETPOINT_RANGE, om_wheel_setpoint_rx(&w, 0, buf, OM_WHEEL_SETPOINT_SIZE));
    om_wheel_state_t st = state();
    TEST_ASSERT_EQUAL_UINT32(3u, st.rx_bad_length);
    TEST_ASSERT_EQUAL_UINT32(1u, st.rx_bad_version);
    TEST_ASSERT_EQUAL_UINT32(2u, st.rx_bad_value);
    TEST_ASSERT_EQUAL_UINT32(0u, st.rx_stale);
    TEST_ASSERT_BITS_HIGH(OM_FAULT_SETPOINT_RANGE, st.faults);
    TEST_ASSERT_EQUAL_UINT32(0u, st.setpoint_seq); /* nothing applied */
    run(100, NULL, 0.0f, 0u);
    TEST_ASSERT_EQUAL_UINT8(OM_MODE_IDLE, w.mode);
    TEST_ASSERT_EQUAL_INT(OM_OK, send(2u, 1.0f, OM_SETPOINT_ENABLE));
    TEST_ASSERT_BITS_LOW(OM_FAULT_SETPOINT_RANGE, state().faults);
}

void test_om_wheel_setpoint_rx_OldStamp_DroppedWithStampCheck(void) {
    om_wheel_set_stamp_check(&w, true);
    run(1000, NULL, 0.0f, 0u);
    om_wheel_setpoint_t sp = {.seq = 1u, .stamp_ns = now - 201 * MS, .omega = 1.0f, .flags = 1u};
    TEST_ASSERT_EQUAL_INT(OM_ERR_WHEEL_STALE, om_wheel_setpoint_apply(&w, now, &sp));
    sp.stamp_ns = now - 150 * MS;
    TEST_ASSERT_EQUAL_INT(OM_OK, om_wheel_setpoint_apply(&w, now, &sp));
    run(49, NULL, 0.0f, 0u);
    TEST_ASSERT_EQUAL_UINT8(OM_MODE_RUNNING, w.mode);
    tick(); /* the age counts from the stamp: 200 ms now */
    TEST_ASSERT_EQUAL_UINT8(OM_MODE_RAMPING, w.mode);
    TEST_ASSERT_EQUAL_UINT32(1u, state().rx_stale);
}

/* Lockstep: the master's setpoint of period T acts from tick T+1 on, whether it came before or
 * after the slave stepped tick T (two processes race for that). */
/* Lockstep as the slave runs it: stamps checked, setpoints held for their tick, running at 2 rad/s;
 * returns the last seq sent. */
static uint32_t lockstep_running(void) {
    om_wheel_set_stamp_check(&w, true);
    om_wheel_set_hold_ahead(&w, true);
    uint32_t seq = 0;
    run(100, &seq, 2.0f, OM_SETPOINT_ENABLE);
    return seq;
}

void test_om_wheel_setpoint_apply_HoldAhead_ActsOnTheTickAfterItsStampWhoeverWins(void) {
    uint32_t seq = lockstep_running();
    /* Early: the slave has stepped T-1 when the setpoint stamped T arrives. */
    om_wheel_setpoint_t sp = {.seq = ++seq, .stamp_ns = now + MS, .omega = 4.0f, .flags = OM_SETPOINT_ENABLE};
    TEST_ASSERT_EQUAL_INT(OM_OK, om_wheel_setpoint_apply(&w, now, &sp));
    TEST_ASSERT_EQUAL_FLOAT(2.0f, state().omega_setpoint); /* held */
    TEST_ASSERT_EQUAL_INT(OM_ERR_WHEEL_STALE, om_wheel_setpoint_apply(&w, now, &sp)); /* its replay */
    tick(); /* tick T: still the one before */
    TEST_ASSERT_EQUAL_FLOAT(2.0f, state().omega_setpoint);
    tick(); /* tick T+1: this one */
    TEST_ASSERT_EQUAL_FLOAT(4.0f, state().omega_setpoint);
    TEST_ASSERT_EQUAL_UINT32(seq, state().setpoint_seq);
    /* Late: the slave has stepped T already; it acts from T+1, the next step. */
    sp = (om_wheel_setpoint_t){.seq = ++seq, .stamp_ns = now, .omega = 3.0f, .flags = OM_SETPOINT_ENABLE};
    TEST_ASSERT_EQUAL_INT(OM_OK, om_wheel_setpoint_apply(&w, now, &sp));
    TEST_ASSERT_EQUAL_FLOAT(3.0f, state().omega_setpoint);
    /* Two held at once (a clear-faults edge, then the stream): each acts in turn, none is lost. */
    w.faults |= (uint16_t)OM_FAULT_WATCHDOG_DISABLE;
    sp = (om_wheel_setpoint_t){.seq = ++seq, .stamp_ns = now + MS, .omega = 3.0f,
                               .flags = OM_SETPOINT_ENABLE | OM_SETPOINT_CLEAR_FAULTS};
    TEST_ASSERT_EQUAL_INT(OM_OK, om_wheel_setpoint_apply(&w, now, &sp));
    sp = (om_wheel_setpoint_t){.seq = ++seq, .stamp_ns = now + MS, .omega = 3.5f, .flags = OM_SETPOINT_ENABLE};
    TEST_ASSERT_EQUAL_INT(OM_OK, om_wheel_setpoint_apply(&w, now, &sp));
    tick();
    tick();
    TEST_ASSERT_EQUAL_FLOAT(3.5f, state().omega_setpoint);
    TEST_ASSERT_EQUAL_UINT16(0u, w.faults & OM_FAULT_WATCHDOG_DISABLE);
    /* Off (a real clock): a setpoint acts on arrival, and one still held acts at once. */
    sp = (om_wheel_setpoint_t){.seq = ++seq, .stamp_ns = now + MS, .omega = 1.0f, .flags = OM_SETPOINT_ENABLE};
    TEST_ASSERT_EQUAL_INT(OM_OK, om_wheel_setpoint_apply(&w, now, &sp));
    om_wheel_set_hold_ahead(&w, false);
    TEST_ASSERT_EQUAL_FLOAT(1.0f, state().omega_setpoint);
}

/* A held setpoint dies with the session, as the applied one does. */
void test_om_wheel_session_lost_HeldSetpoint_Forgotten(void) {
    uint32_t seq = lockstep_running();
    om_wheel_setpoint_t sp = {.seq = ++seq, .stamp_ns = now + MS, .omega = 4.0f, .flags = OM_SETPOINT_ENABLE};
    TEST_ASSERT_EQUAL_INT(OM_OK, om_wheel_setpoint_apply(&w, now, &sp));
    om_wheel_session_lost(&w);
    tick();
    tick();
    TEST_ASSERT_EQUAL_FLOAT(0.0f, state().omega_setpoint);
    TEST_ASSERT_NOT_EQUAL(OM_MODE_RUNNING, w.mode);
}

/* Regression (found by fuzz_om_msg): now - stamp_ns overflowed for a stamp near INT64_MIN, so an
 * ancient setpoint passed the stamp check and its age wrapped negative: the watchdog never fired. */
void test_om_wheel_setpoint_rx_HugeNegativeStamp_DroppedNoWatchdogWrap(void) {
    om_wheel_set_stamp_check(&w, true);
    run(1000, NULL, 0.0f, 0u);
    om_wheel_setpoint_t sp = {.seq = 1u, .stamp_ns = INT64_MIN + 5, .omega = 5.0f, .flags = 1u};
    TEST_ASSERT_EQUAL_INT(OM_ERR_WHEEL_STALE, om_wheel_setpoint_apply(&w, now, &sp));
    om_wheel_set_stamp_check(&w, false); /* accepted without the check: the watchdog must still run */
    TEST_ASSERT_EQUAL_INT(OM_OK, om_wheel_setpoint_apply(&w, now, &sp));
    run(500, NULL, 0.0f, 0u);
    TEST_ASSERT_EQUAL_UINT8(OM_MODE_DISABLED, w.mode);
    TEST_ASSERT_FALSE(out.enabled);
}

void test_om_wheel_step_EnableCleared_IdleMotorOff(void) {
    uint32_t seq = 0;
    run(200, &seq, 10.0f, OM_SETPOINT_ENABLE);
    run(20, &seq, 10.0f, 0u);
    TEST_ASSERT_EQUAL_UINT8(OM_MODE_IDLE, w.mode);
    TEST_ASSERT_FALSE(out.enabled);
    TEST_ASSERT_EQUAL_FLOAT(0.0f, out.duty);
}

void test_om_wheel_step_InvertMotor_DriverSeesNegatedDuty(void) {
    om_wheel_config_t c = *om_wheel_config(&w);
    c.config_id = 3u;
    c.flags = OM_CONFIG_INVERT_MOTOR;
    TEST_ASSERT_EQUAL_INT(OM_OK, om_wheel_config_apply(&w, &c, NULL));
    uint32_t seq = 0;
    /* The plant sees the driver duty: inverted, so the wheel runs backwards; the encoder too
     * (invert_encoder unset) reads backwards, so the loop still closes on -|omega|... only if the
     * encoder is inverted as well. Here it is not: check the sign relation of one step only. */
    TEST_ASSERT_EQUAL_INT(OM_OK, send(++seq, 10.0f, OM_SETPOINT_ENABLE));
    tick();
    tick();
    TEST_ASSERT_TRUE(w.duty > 0.0f);
    TEST_ASSERT_EQUAL_FLOAT(-w.duty, out.duty);
    TEST_ASSERT_TRUE(state().duty > 0.0f);
}

void test_om_wheel_step_BothInverted_LoopStillTracks(void) {
    om_wheel_config_t c = *om_wheel_config(&w);
    c.config_id = 4u;
    c.flags = OM_CONFIG_INVERT_MOTOR | OM_CONFIG_INVERT_ENCODER;
    TEST_ASSERT_EQUAL_INT(OM_OK, om_wheel_config_apply(&w, &c, NULL));
    uint32_t seq = 0;
    run(600, &seq, 8.0f, OM_SETPOINT_ENABLE);
    TEST_ASSERT_FLOAT_WITHIN(1.5f, 8.0f, state().omega_measured);
    TEST_ASSERT_TRUE(state().position > 0);
}

void test_om_wheel_step_EncoderStall_DisabledUntilClearFaults(void) {
    plant_stuck = true;
    uint32_t seq = 0;
    run(200, &seq, 30.0f, OM_SETPOINT_ENABLE);
    TEST_ASSERT_EQUAL_UINT8(OM_MODE_RUNNING, w.mode);
    run(400, &seq, 30.0f, OM_SETPOINT_ENABLE);
    TEST_ASSERT_EQUAL_UINT8(OM_MODE_DISABLED, w.mode);
    TEST_ASSERT_BITS_HIGH(OM_FAULT_ENCODER_STALL, w.faults);
    TEST_ASSERT_FALSE(out.enabled);
    plant_stuck = false;
    run(10, &seq, 30.0f, OM_SETPOINT_ENABLE | OM_SETPOINT_CLEAR_FAULTS);
    TEST_ASSERT_EQUAL_UINT8(OM_MODE_RUNNING, w.mode);
    TEST_ASSERT_BITS_LOW(OM_FAULT_ENCODER_STALL, w.faults);
}

void test_om_wheel_step_ClockBackwards_NoJumpNoNaN(void) {
    uint32_t seq = 0;
    run(100, &seq, 10.0f, OM_SETPOINT_ENABLE);
    om_wheel_step(&w, now - 50 * MS, (uint32_t)(int64_t)plant_pos, &out);
    TEST_ASSERT_TRUE(isfinite(out.duty));
    TEST_ASSERT_EQUAL_UINT8(OM_MODE_RUNNING, w.mode);
}

void test_om_wheel_report_due_100Hz_EveryTenMilliseconds(void) {
    int n = 0;
    for (int64_t t = 0; t < 1000 * MS; t += MS) {
        n += om_wheel_report_due(&w, t) ? 1 : 0;
    }
    TEST_ASSERT_EQUAL_INT(100, n);
    TEST_ASSERT_TRUE(om_wheel_report_due(&w, 5000 * MS)); /* after a gap: once, then on period */
    TEST_ASSERT_FALSE(om_wheel_report_due(&w, 5001 * MS));
    TEST_ASSERT_TRUE(om_wheel_report_due(&w, 5010 * MS));
}

void test_om_wheel_report_Sequence_IncrementsPerReport(void) {
    TEST_ASSERT_EQUAL_UINT32(1u, state().seq);
    TEST_ASSERT_EQUAL_UINT32(2u, state().seq);
}

static om_err_t send_test(uint32_t seq, float duty, uint16_t ms) {
    om_wheel_test_t t = {.seq = seq, .duty = duty, .duration_ms = ms};
    uint8_t buf[OM_WHEEL_TEST_SIZE];
    TEST_ASSERT_EQUAL_INT(OM_WHEEL_TEST_SIZE, om_wheel_test_pack(&t, buf, sizeof buf));
    return om_wheel_test_rx(&w, now, buf, sizeof buf);
}

void test_om_wheel_test_rx_NoMaster_RunsTheDutyForItsDurationThenStops(void) {
    TEST_ASSERT_EQUAL_INT(OM_OK, send_test(1, 0.25f, 100));
    const double p0 = plant_pos;
    for (int i = 0; i < 99; i++) {
        tick();
        TEST_ASSERT_EQUAL_UINT8(OM_MODE_TEST, w.mode);
        TEST_ASSERT_TRUE(out.enabled);
        TEST_ASSERT_EQUAL_FLOAT(0.25f, out.duty);
    }
    TEST_ASSERT_TRUE(plant_pos > p0 + 100.0); /* the wheel turned forward */
    tick();
    tick();
    TEST_ASSERT_EQUAL_UINT8(OM_MODE_IDLE, w.mode);
    TEST_ASSERT_FALSE(out.enabled);
    TEST_ASSERT_EQUAL_UINT8(OM_MODE_IDLE, state().mode);
}

void test_om_wheel_test_rx_InvertMotor_DriverSeesNegatedDuty(void) {
    om_wheel_config_t c;
    om_cfg_default(&c);
    c.config_id = 9u;
    c.flags = OM_CONFIG_INVERT_MOTOR;
    TEST_ASSERT_EQUAL_INT(OM_OK, om_wheel_config_apply(&w, &c, NULL));
    TEST_ASSERT_EQUAL_INT(OM_OK, send_test(1, 0.2f, 50));
    tick();
    TEST_ASSERT_EQUAL_FLOAT(-0.2f, out.duty);
}

void test_om_wheel_test_rx_MasterCommanding_RefusedAndItsSetpointEndsATest(void) {
    uint32_t seq = 0;
    TEST_ASSERT_EQUAL_INT(OM_OK, send_test(1, 0.3f, 1000));
    tick();
    TEST_ASSERT_EQUAL_UINT8(OM_MODE_TEST, w.mode);
    run(20, &seq, 5.0f, OM_SETPOINT_ENABLE); /* a master arrives: its setpoint wins at once */
    TEST_ASSERT_EQUAL_UINT8(OM_MODE_RUNNING, w.mode);
    TEST_ASSERT_EQUAL_INT(OM_ERR_ARG, send_test(2, 0.3f, 1000));
    run(20, &seq, 5.0f, OM_SETPOINT_ENABLE);
    TEST_ASSERT_EQUAL_UINT8(OM_MODE_RUNNING, w.mode);
}

void test_om_wheel_test_rx_OutOfRangeOrOld_Refused(void) {
    TEST_ASSERT_EQUAL_INT(OM_ERR_SETPOINT_RANGE, send_test(1, 0.6f, 100));
    TEST_ASSERT_EQUAL_INT(OM_ERR_SETPOINT_RANGE, send_test(1, -0.51f, 100));
    TEST_ASSERT_EQUAL_INT(OM_ERR_SETPOINT_RANGE, send_test(1, 0.2f, 0));
    TEST_ASSERT_EQUAL_INT(OM_ERR_SETPOINT_RANGE, send_test(1, 0.2f, 2001));
    TEST_ASSERT_EQUAL_UINT32(4u, state().rx_bad_value);
    TEST_ASSERT_EQUAL_INT(OM_OK, send_test(5, 0.2f, 100));
    TEST_ASSERT_EQUAL_INT(OM_ERR_ARG, send_test(5, 0.2f, 100)); /* not newer */
    TEST_ASSERT_EQUAL_INT(OM_ERR_ARG, send_test(3, 0.2f, 100));
    tick();
    TEST_ASSERT_EQUAL_UINT8(OM_MODE_TEST, w.mode);
}

void test_om_wheel_test_rx_StalledEncoder_DisablesAsForAnyDrive(void) {
    om_wheel_config_t c;
    om_cfg_default(&c);
    c.config_id = 9u;
    c.stall_duty = 0.3f; /* the test's 0.5 is above it */
    TEST_ASSERT_EQUAL_INT(OM_OK, om_wheel_config_apply(&w, &c, NULL));
    plant_stuck = true;
    for (uint32_t k = 1; k <= 5 && w.mode != OM_MODE_DISABLED; k++) { /* keep it going past stall_ms */
        TEST_ASSERT_EQUAL_INT(OM_OK, send_test(k, 0.5f, 200));
        for (int i = 0; i < 100; i++) {
            tick();
        }
    }
    TEST_ASSERT_EQUAL_UINT8(OM_MODE_DISABLED, w.mode);
    TEST_ASSERT_TRUE((state().faults & OM_FAULT_ENCODER_STALL) != 0u);
    TEST_ASSERT_FALSE(out.enabled);
    TEST_ASSERT_EQUAL_INT(OM_ERR_ARG, send_test(9, 0.2f, 100)); /* disabled: no test */
}

/* A board whose timer is fixed (firmware) refuses a configuration for another PID rate, and
 * the running configuration stays; the same rate is taken; a host (loop_hz 0) takes any. */
void test_om_wheel_config_apply_PidHzNotTheBoardsRate_RefusedNamingPidHz(void) {
    om_wheel_config_t c = plant_config();
    c.config_id = 7u;
    c.pid_hz = 500u;
    om_wheel_set_loop_hz(&w, 200u);
    const char *bad = NULL;
    TEST_ASSERT_EQUAL_INT(OM_ERR_CFG_RANGE, om_wheel_config_apply(&w, &c, &bad));
    TEST_ASSERT_EQUAL_STRING("pid_hz", bad);
    TEST_ASSERT_EQUAL_UINT32(0u, om_wheel_config(&w)->config_id);
    TEST_ASSERT_EQUAL_UINT32(7u, w.config_refused_id);
    c.pid_hz = 200u;
    TEST_ASSERT_EQUAL_INT(OM_OK, om_wheel_config_apply(&w, &c, &bad));
    TEST_ASSERT_EQUAL_UINT32(7u, om_wheel_config(&w)->config_id);
    om_wheel_set_loop_hz(&w, 0u);
    c.config_id = 8u;
    c.pid_hz = 5000u;
    TEST_ASSERT_EQUAL_INT(OM_OK, om_wheel_config_apply(&w, &c, &bad));
}

int main(void) {
    UNITY_BEGIN();
    RUN_TEST(test_om_wheel_test_rx_NoMaster_RunsTheDutyForItsDurationThenStops);
    RUN_TEST(test_om_wheel_test_rx_InvertMotor_DriverSeesNegatedDuty);
    RUN_TEST(test_om_wheel_test_rx_MasterCommanding_RefusedAndItsSetpointEndsATest);
    RUN_TEST(test_om_wheel_test_rx_OutOfRangeOrOld_Refused);
    RUN_TEST(test_om_wheel_test_rx_StalledEncoder_DisablesAsForAnyDrive);
    RUN_TEST(test_om_wheel_step_NoSetpoint_IdleMotorOff);
    RUN_TEST(test_om_wheel_step_FreshSetpoints_TracksSetpoint);
    RUN_TEST(test_om_wheel_step_SetpointsStop_BrakeAtRampThenDisableInTimeOrder);
    RUN_TEST(test_om_wheel_step_PidRampFlag_TargetSlewsToZeroUnderThePid);
    RUN_TEST(test_om_wheel_setpoint_rx_AfterDisable_RecoversOnlyWithClearFaults);
    RUN_TEST(test_om_wheel_setpoint_rx_FreshSetpointDuringRamp_RunsAgain);
    RUN_TEST(test_om_wheel_setpoint_rx_FreshSetpointWhileBraking_ResumesFromMeasuredSpeed);
    RUN_TEST(test_om_wheel_config_apply_RampFlagSetWhileBraking_PidStartsFromMeasuredSpeed);
    RUN_TEST(test_om_wheel_config_apply_RampFlagClearedWhileRamping_BrakesWithCleanController);
    RUN_TEST(test_om_wheel_setpoint_rx_StaleSeq_DroppedAndCounted);
    RUN_TEST(test_om_wheel_setpoint_rx_SeqWrap_NewerAccepted);
    RUN_TEST(test_om_wheel_setpoint_rx_SeqRestartAfterSilence_Accepted);
    RUN_TEST(test_om_wheel_session_lost_Running_RampsAndAcceptsRestartedMaster);
    RUN_TEST(test_om_wheel_session_lost_Idle_StaysOff);
    RUN_TEST(test_om_wheel_setpoint_rx_BadPayloads_CountedByKind);
    RUN_TEST(test_om_wheel_setpoint_rx_OldStamp_DroppedWithStampCheck);
    RUN_TEST(test_om_wheel_setpoint_rx_HugeNegativeStamp_DroppedNoWatchdogWrap);
    RUN_TEST(test_om_wheel_step_EnableCleared_IdleMotorOff);
    RUN_TEST(test_om_wheel_step_InvertMotor_DriverSeesNegatedDuty);
    RUN_TEST(test_om_wheel_step_BothInverted_LoopStillTracks);
    RUN_TEST(test_om_wheel_step_EncoderStall_DisabledUntilClearFaults);
    RUN_TEST(test_om_wheel_step_ClockBackwards_NoJumpNoNaN);
    RUN_TEST(test_om_wheel_report_due_100Hz_EveryTenMilliseconds);
    RUN_TEST(test_om_wheel_report_Sequence_IncrementsPerReport);
    RUN_TEST(test_om_wheel_config_apply_PidHzNotTheBoardsRate_RefusedNamingPidHz);
    RUN_TEST(test_om_wheel_setpoint_apply_HoldAhead_ActsOnTheTickAfterItsStampWhoeverWins);
    RUN_TEST(test_om_wheel_session_lost_HeldSetpoint_Forgotten);
    return UNITY_END();
}
