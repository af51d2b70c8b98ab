/* test_om_pid.c - velocity controller and slew limiter. */
#include <math.h>

#include "omni/om_pid.h"
#include "unity.h"

static om_pid_t pid;
static om_pid_params_t p;

void setUp(void) {
    om_pid_reset(&pid);
    p = (om_pid_params_t){.kp = 0.02f, .ki = 0.6f, .kd = 0.0f, .kv = 0.025f, .ks = 0.01f,
                          .d_filter_hz = 100.0f, .i_limit = 0.5f, .out_limit = 1.0f};
}
void tearDown(void) {}

static const float DT = 0.001f;

void test_om_pid_update_AllZero_ZeroOutput(void) {
    for (int i = 0; i < 100; i++) {
        TEST_ASSERT_EQUAL_FLOAT(0.0f, om_pid_update(&pid, &p, 0.0f, 0.0f, DT));
    }
    TEST_ASSERT_EQUAL_FLOAT(0.0f, pid.integral);
}

void test_om_pid_update_FeedForwardAlone_KvTimesSetpointPlusKs(void) {
    p.kp = 0.0f;
    p.ki = 0.0f;
    TEST_ASSERT_FLOAT_WITHIN(1e-6f, 0.025f * 10.0f + 0.01f, om_pid_update(&pid, &p, 10.0f, 3.0f, DT));
    TEST_ASSERT_FLOAT_WITHIN(1e-6f, -0.025f * 4.0f - 0.01f, om_pid_update(&pid, &p, -4.0f, 0.0f, DT));
    TEST_ASSERT_FLOAT_WITHIN(1e-6f, 0.0f, om_pid_update(&pid, &p, 0.0f, 5.0f, DT)); /* sign(0) = 0 */
}

void test_om_pid_update_Proportional_KpTimesError(void) {
    p.ki = 0.0f;
    p.kv = 0.0f;
    p.ks = 0.0f;
    TEST_ASSERT_FLOAT_WITHIN(1e-6f, 0.02f * 7.0f, om_pid_update(&pid, &p, 10.0f, 3.0f, DT));
}

void test_om_pid_update_LargeError_OutputClamped(void) {
    p.out_limit = 0.8f;
    TEST_ASSERT_EQUAL_FLOAT(0.8f, om_pid_update(&pid, &p, 1000.0f, 0.0f, DT));
    TEST_ASSERT_EQUAL_FLOAT(-0.8f, om_pid_update(&pid, &p, -1000.0f, 0.0f, DT));
}

void test_om_pid_update_IntegralClamp_HeldAtLimit(void) {
    p.kp = 0.0f;
    p.kv = 0.0f;
    p.ks = 0.0f;
    p.i_limit = 0.3f;
    for (int i = 0; i < 5000; i++) {
        (void)om_pid_update(&pid, &p, 5.0f, 0.0f, DT);
    }
    TEST_ASSERT_FLOAT_WITHIN(1e-6f, 0.3f, pid.integral);
}

void test_om_pid_update_SaturatedOutput_NoWindUpAndFastRecovery(void) {
    /* Motor stalled: the output saturates on feed-forward + P; the integral must not grow. */
    p.i_limit = 1.0f;
    for (int i = 0; i < 10000; i++) {
        TEST_ASSERT_EQUAL_FLOAT(1.0f, om_pid_update(&pid, &p, 40.0f, 0.0f, DT));
    }
    TEST_ASSERT_TRUE(pid.integral < 0.05f);
    /* Wheel overshoots: the integral may shrink right away and the output leaves saturation. */
    const float out = om_pid_update(&pid, &p, 10.0f, 12.0f, DT);
    TEST_ASSERT_TRUE(out < 1.0f);
    TEST_ASSERT_FLOAT_WITHIN(0.05f, 0.025f * 10.0f + 0.01f - 0.04f, out);
}

void test_om_pid_update_ErrorSignFlips_IntegralUnwinds(void) {
    p.kv = 0.0f;
    p.ks = 0.0f;
    for (int i = 0; i < 500; i++) {
        (void)om_pid_update(&pid, &p, 1.0f, 0.0f, DT); /* integral = 0.6 * 1 * 0.5 s = 0.3 */
    }
    TEST_ASSERT_FLOAT_WITHIN(1e-3f, 0.3f, pid.integral);
    for (int i = 0; i < 500; i++) {
        (void)om_pid_update(&pid, &p, 0.0f, 1.0f, DT);
    }
    TEST_ASSERT_FLOAT_WITHIN(1e-3f, 0.0f, pid.integral);
}

void test_om_pid_update_RisingMeasurement_DerivativeOpposes(void) {
    p = (om_pid_params_t){.kd = 0.01f, .d_filter_hz = 0.0f, .out_limit = 1.0f};
    TEST_ASSERT_EQUAL_FLOAT(0.0f, om_pid_update(&pid, &p, 0.0f, 0.0f, DT));
    /* Measurement rises 0.5 rad/s in 1 ms = 500 rad/s^2 -> u_d = -0.01 * 500 = -5 -> clamp -1. */
    p.out_limit = 10.0f;
    TEST_ASSERT_FLOAT_WITHIN(1e-3f, -5.0f, om_pid_update(&pid, &p, 0.0f, 0.5f, DT));
}

void test_om_pid_update_SetpointStep_NoDerivativeKick(void) {
    p = (om_pid_params_t){.kd = 0.01f, .d_filter_hz = 0.0f, .out_limit = 1.0f};
    (void)om_pid_update(&pid, &p, 0.0f, 2.0f, DT);
    TEST_ASSERT_EQUAL_FLOAT(0.0f, om_pid_update(&pid, &p, 30.0f, 2.0f, DT));
}

void test_om_pid_update_FilteredDerivative_RisesGradually(void) {
    p = (om_pid_params_t){.kd = 0.001f, .d_filter_hz = 10.0f, .out_limit = 10.0f};
    (void)om_pid_update(&pid, &p, 0.0f, 0.0f, DT);
    float meas = 0.0f;
    float first = 0.0f;
    for (int i = 0; i < 200; i++) { /* ramp of 100 rad/s^2: steady state u_d = -0.1 */
        meas += 0.1f;
        const float u = om_pid_update(&pid, &p, 0.0f, meas, DT);
        if (i == 0) {
            first = u;
        }
    }
    TEST_ASSERT_TRUE(first > -0.01f && first < 0.0f); /* a = 0.059: first step well below -0.1 */
    TEST_ASSERT_FLOAT_WITHIN(2e-3f, -0.1f, om_pid_update(&pid, &p, 0.0f, meas + 0.1f, DT));
}

void test_om_pid_update_NaNInputs_ZeroOutputStateKept(void) {
    for (int i = 0; i < 100; i++) {
        (void)om_pid_update(&pid, &p, 5.0f, 1.0f, DT);
    }
    const om_pid_t before = pid;
    TEST_ASSERT_EQUAL_FLOAT(0.0f, om_pid_update(&pid, &p, NAN, 1.0f, DT));
    TEST_ASSERT_EQUAL_FLOAT(0.0f, om_pid_update(&pid, &p, 5.0f, NAN, DT));
    TEST_ASSERT_EQUAL_FLOAT(0.0f, om_pid_update(&pid, &p, 5.0f, 1.0f, NAN));
    TEST_ASSERT_EQUAL_FLOAT(0.0f, om_pid_update(&pid, &p, INFINITY, 1.0f, DT));
    TEST_ASSERT_EQUAL_FLOAT(0.0f, om_pid_update(&pid, &p, 5.0f, 1.0f, -DT));
    TEST_ASSERT_EQUAL_MEMORY(&before, &pid, sizeof pid);
    TEST_ASSERT_TRUE(isfinite(om_pid_update(&pid, &p, 5.0f, 1.0f, DT)));
}

void test_om_pid_update_NaNGain_ZeroOutputAndReset(void) {
    p.kp = NAN;
    TEST_ASSERT_EQUAL_FLOAT(0.0f, om_pid_update(&pid, &p, 5.0f, 1.0f, DT));
    TEST_ASSERT_EQUAL_FLOAT(0.0f, pid.integral);
}

void test_om_pid_update_ZeroDt_NoIntegrationNoDerivative(void) {
    p.kd = 0.01f;
    (void)om_pid_update(&pid, &p, 5.0f, 1.0f, DT);
    const float integral = pid.integral;
    const float d = pid.d_meas;
    const float out = om_pid_update(&pid, &p, 5.0f, 3.0f, 0.0f);
    TEST_ASSERT_TRUE(isfinite(out));
    TEST_ASSERT_EQUAL_FLOAT(integral, pid.integral);
    TEST_ASSERT_EQUAL_FLOAT(d, pid.d_meas);
    /* still a P + FF output for the new error */
    TEST_ASSERT_FLOAT_WITHIN(1e-5f, 0.025f * 5.0f + 0.01f + 0.02f * 2.0f + integral - 0.01f * d, out);
}

void test_om_pid_reset_AfterRun_AllZero(void) {
    for (int i = 0; i < 100; i++) {
        (void)om_pid_update(&pid, &p, 5.0f, 1.0f, DT);
    }
    om_pid_reset(&pid);
    TEST_ASSERT_EQUAL_FLOAT(0.0f, pid.integral);
    TEST_ASSERT_EQUAL_FLOAT(0.0f, pid.output);
    TEST_ASSERT_FALSE(pid.has_prev);
}

void test_om_pid_slew_StepTarget_LimitedByRate(void) {
    float v = 0.0f;
    for (int i = 0; i < 10; i++) {
        v = om_pid_slew(v, 30.0f, 400.0f, DT); /* 0.4 rad/s per ms */
    }
    TEST_ASSERT_FLOAT_WITHIN(1e-4f, 4.0f, v);
    for (int i = 0; i < 1000; i++) {
        v = om_pid_slew(v, 30.0f, 400.0f, DT);
    }
    TEST_ASSERT_EQUAL_FLOAT(30.0f, v); /* reaches and holds, no overshoot */
    TEST_ASSERT_FLOAT_WITHIN(1e-4f, 29.6f, om_pid_slew(v, -30.0f, 400.0f, DT));
}

void test_om_pid_slew_NonFinite_SafeValues(void) {
    TEST_ASSERT_EQUAL_FLOAT(3.0f, om_pid_slew(3.0f, NAN, 400.0f, DT));
    TEST_ASSERT_EQUAL_FLOAT(0.0f, om_pid_slew(NAN, 3.0f, 400.0f, DT));
    TEST_ASSERT_EQUAL_FLOAT(3.0f, om_pid_slew(3.0f, 5.0f, 400.0f, NAN));
    TEST_ASSERT_EQUAL_FLOAT(3.0f, om_pid_slew(3.0f, 5.0f, 400.0f, 0.0f));
}

void test_om_pid_lpf_alpha_Cutoffs_ExpectedCoefficients(void) {
    TEST_ASSERT_EQUAL_FLOAT(1.0f, om_pid_lpf_alpha(0.0f, DT));
    TEST_ASSERT_EQUAL_FLOAT(0.0f, om_pid_lpf_alpha(100.0f, 0.0f));
    const float wdt = 6.2831853f * 100.0f * DT;
    TEST_ASSERT_FLOAT_WITHIN(1e-6f, wdt / (1.0f + wdt), om_pid_lpf_alpha(100.0f, DT));
}

int main(void) {
    UNITY_BEGIN();
    RUN_TEST(test_om_pid_update_AllZero_ZeroOutput);
    RUN_TEST(test_om_pid_update_FeedForwardAlone_KvTimesSetpointPlusKs);
    RUN_TEST(test_om_pid_update_Proportional_KpTimesError);
    RUN_TEST(test_om_pid_update_LargeError_OutputClamped);
    RUN_TEST(test_om_pid_update_IntegralClamp_HeldAtLimit);
    RUN_TEST(test_om_pid_update_SaturatedOutput_NoWindUpAndFastRecovery);
    RUN_TEST(test_om_pid_update_ErrorSignFlips_IntegralUnwinds);
    RUN_TEST(test_om_pid_update_RisingMeasurement_DerivativeOpposes);
    RUN_TEST(test_om_pid_update_SetpointStep_NoDerivativeKick);
    RUN_TEST(test_om_pid_update_FilteredDerivative_RisesGradually);
    RUN_TEST(test_om_pid_update_NaNInputs_ZeroOutputStateKept);
    RUN_TEST(test_om_pid_update_NaNGain_ZeroOutputAndReset);
    RUN_TEST(test_om_pid_update_ZeroDt_NoIntegrationNoDerivative);
    RUN_TEST(test_om_pid_reset_AfterRun_AllZero);
    RUN_TEST(test_om_pid_slew_StepTarget_LimitedByRate);
    RUN_TEST(test_om_pid_slew_NonFinite_SafeValues);
    RUN_TEST(test_om_pid_lpf_alpha_Cutoffs_ExpectedCoefficients);
    return UNITY_END();
}
