/* test_om_enc.c - encoder speed estimator and stall detector. */
#include <math.h>

#include "omni/om_enc.h"
#include "unity.h"

static om_enc_t enc;
static om_enc_params_t p;
static const float DT = 0.001f;
static const float TWO_PI = 6.2831853f;

void setUp(void) {
    om_enc_reset(&enc);
    p = (om_enc_params_t){.counts_per_rev = 2048.0f, .filter_hz = 0.0f, .stall_duty = 0.6f,
                          .stall_ms = 300u, .bits = 32u, .invert = false};
}
void tearDown(void) {}

void test_om_enc_delta_Wrap32_BothWays(void) {
    TEST_ASSERT_EQUAL_INT32(5, om_enc_delta(0xFFFFFFFEu, 3u, 32u));
    TEST_ASSERT_EQUAL_INT32(-5, om_enc_delta(3u, 0xFFFFFFFEu, 32u));
    TEST_ASSERT_EQUAL_INT32(INT32_MAX, om_enc_delta(0u, 0x7FFFFFFFu, 32u));
    TEST_ASSERT_EQUAL_INT32(INT32_MIN, om_enc_delta(0u, 0x80000000u, 32u));
}

void test_om_enc_delta_Wrap16_BothWaysIgnoringHighBits(void) {
    TEST_ASSERT_EQUAL_INT32(5, om_enc_delta(0xFFFEu, 3u, 16u));
    TEST_ASSERT_EQUAL_INT32(-5, om_enc_delta(3u, 0xFFFEu, 16u));
    TEST_ASSERT_EQUAL_INT32(10, om_enc_delta(0xABCD0000u, 0x1234000Au, 16u));
    TEST_ASSERT_EQUAL_INT32(-32768, om_enc_delta(0u, 0x8000u, 16u));
    TEST_ASSERT_EQUAL_INT32(32767, om_enc_delta(0u, 0x7FFFu, 16u));
}

void test_om_enc_update_FirstReading_BaselineOnly(void) {
    TEST_ASSERT_EQUAL_INT32(0, om_enc_update(&enc, &p, 123456u, DT));
    TEST_ASSERT_EQUAL_INT64(0, enc.position);
    TEST_ASSERT_EQUAL_FLOAT(0.0f, enc.omega);
}

void test_om_enc_update_ConstantRate_SpeedInRadPerSecond(void) {
    uint32_t raw = 0xFFFFFF00u; /* crosses the 32-bit wrap */
    (void)om_enc_update(&enc, &p, raw, DT);
    for (int i = 0; i < 100; i++) {
        raw += 2048u / 64u; /* 1/64 rev per ms */
        (void)om_enc_update(&enc, &p, raw, DT);
    }
    TEST_ASSERT_FLOAT_WITHIN(1e-3f, TWO_PI / 64.0f / DT, enc.omega);
    TEST_ASSERT_EQUAL_INT64(100 * 32, enc.position);
}

void test_om_enc_update_Wrap16Backwards_PositionContinues(void) {
    p.bits = 16u;
    uint16_t raw = 10u;
    (void)om_enc_update(&enc, &p, raw, DT);
    for (int i = 0; i < 1000; i++) {
        raw = (uint16_t)(raw - 100u); /* wraps below zero many times */
        (void)om_enc_update(&enc, &p, raw, DT);
    }
    TEST_ASSERT_EQUAL_INT64(-100000, enc.position);
    TEST_ASSERT_FLOAT_WITHIN(1e-2f, -100.0f * TWO_PI / 2048.0f / DT, enc.omega);
}

void test_om_enc_update_Inverted_NegatesPositionAndSpeed(void) {
    p.invert = true;
    (void)om_enc_update(&enc, &p, 1000u, DT);
    TEST_ASSERT_EQUAL_INT32(-20, om_enc_update(&enc, &p, 1020u, DT));
    TEST_ASSERT_EQUAL_INT64(-20, enc.position);
    TEST_ASSERT_TRUE(enc.omega < 0.0f);
}

/* Regression (found by fuzz_om_msg): a delta of -2^31 on an inverted encoder was negated
 * before the overflow check (signed overflow, undefined behaviour). */
void test_om_enc_update_InvertedMinDelta_SaturatesNoOverflow(void) {
    p.invert = true;
    p.bits = 32u;
    (void)om_enc_update(&enc, &p, 0x80000000u, DT);
    TEST_ASSERT_EQUAL_INT32(INT32_MAX, om_enc_update(&enc, &p, 0u, DT));
}

void test_om_enc_update_FilterStep_FirstOrderResponse(void) {
    p.filter_hz = 10.0f; /* tau = 15.9 ms */
    uint32_t raw = 0u;
    (void)om_enc_update(&enc, &p, raw, DT);
    const float w_final = 20.0f * TWO_PI / 2048.0f / DT;
    float at_tau = 0.0f;
    for (int i = 1; i <= 200; i++) {
        raw += 20u;
        (void)om_enc_update(&enc, &p, raw, DT);
        TEST_ASSERT_TRUE(enc.omega <= w_final * 1.0001f); /* no overshoot */
        if (i == 16) {
            at_tau = enc.omega;
        }
    }
    TEST_ASSERT_FLOAT_WITHIN(0.05f * w_final, 0.632f * w_final, at_tau);
    TEST_ASSERT_FLOAT_WITHIN(1e-3f * w_final, w_final, enc.omega);
}

void test_om_enc_update_ZeroDt_CountsCarriedIntoNextSpeed(void) {
    (void)om_enc_update(&enc, &p, 0u, DT);
    (void)om_enc_update(&enc, &p, 10u, 0.0f);
    TEST_ASSERT_EQUAL_INT64(10, enc.position);
    TEST_ASSERT_EQUAL_FLOAT(0.0f, enc.omega);
    (void)om_enc_update(&enc, &p, 20u, DT);
    TEST_ASSERT_FLOAT_WITHIN(1e-3f, 20.0f * TWO_PI / 2048.0f / DT, enc.omega);
}

void test_om_enc_stall_check_DrivenAndStill_LatchesAfterStallMs(void) {
    for (int i = 0; i < 299; i++) {
        TEST_ASSERT_FALSE(om_enc_stall_check(&enc, &p, 0.8f, 0, 1000000));
    }
    TEST_ASSERT_TRUE(om_enc_stall_check(&enc, &p, 0.8f, 0, 1000000));
    TEST_ASSERT_TRUE(om_enc_stall_check(&enc, &p, 0.0f, 5, 1000000)); /* latched */
    om_enc_clear_stall(&enc);
    TEST_ASSERT_FALSE(om_enc_stall_check(&enc, &p, 0.8f, 0, 1000000));
}

void test_om_enc_stall_check_MovingOrLowDuty_NoStall(void) {
    for (int i = 0; i < 1000; i++) {
        TEST_ASSERT_FALSE(om_enc_stall_check(&enc, &p, -0.9f, (i % 10 == 0) ? 1 : 0, 1000000));
        TEST_ASSERT_FALSE(om_enc_stall_check(&enc, &p, 0.5f, 0, 1000000));
    }
}

int main(void) {
    UNITY_BEGIN();
    RUN_TEST(test_om_enc_delta_Wrap32_BothWays);
    RUN_TEST(test_om_enc_delta_Wrap16_BothWaysIgnoringHighBits);
    RUN_TEST(test_om_enc_update_FirstReading_BaselineOnly);
    RUN_TEST(test_om_enc_update_ConstantRate_SpeedInRadPerSecond);
    RUN_TEST(test_om_enc_update_Wrap16Backwards_PositionContinues);
    RUN_TEST(test_om_enc_update_Inverted_NegatesPositionAndSpeed);
    RUN_TEST(test_om_enc_update_InvertedMinDelta_SaturatesNoOverflow);
    RUN_TEST(test_om_enc_update_FilterStep_FirstOrderResponse);
    RUN_TEST(test_om_enc_update_ZeroDt_CountsCarriedIntoNextSpeed);
    RUN_TEST(test_om_enc_stall_check_DrivenAndStill_LatchesAfterStallMs);
    RUN_TEST(test_om_enc_stall_check_MovingOrLowDuty_NoStall);
    return UNITY_END();
}
