/* test_om_cfg.c - configuration defaults and validation; refusal keeps the running config. */
#include <math.h>
#include <string.h>

#include "omni/om_cfg.h"
#include "omni/om_wheel.h"
#include "unity.h"

static om_wheel_config_t c;

void setUp(void) {
    om_cfg_default(&c);
    c.config_id = 7u;
}
void tearDown(void) {}

/* Expect field `name` refused with rc, then restore the default. */
static void expect_bad(om_err_t rc, const char *name) {
    const char *field = NULL;
    TEST_ASSERT_EQUAL_INT(rc, om_cfg_check(&c, &field));
    TEST_ASSERT_NOT_NULL(field);
    TEST_ASSERT_EQUAL_STRING(name, field);
    setUp();
}

void test_om_cfg_check_Defaults_Accepted(void) {
    const char *field = "x";
    TEST_ASSERT_EQUAL_INT(OM_OK, om_cfg_check(&c, &field));
    TEST_ASSERT_NULL(field);
    c.config_id = 0u;
    TEST_ASSERT_EQUAL_INT(OM_OK, om_cfg_check(&c, NULL));
}

void test_om_cfg_check_Null_ArgError(void) {
    TEST_ASSERT_EQUAL_INT(OM_ERR_ARG, om_cfg_check(NULL, NULL));
}

#define BAD_FLOAT(field, value)                                                                  \
    do {                                                                                         \
        c.field = (value);                                                                       \
        expect_bad(OM_ERR_CFG_RANGE, #field);                                                    \
    } while (0)

void test_om_cfg_check_EachFloatOutOfRange_Refused(void) {
    BAD_FLOAT(kp, -0.1f);
    BAD_FLOAT(kp, 101.0f);
    BAD_FLOAT(ki, -1.0f);
    BAD_FLOAT(ki, 1001.0f);
    BAD_FLOAT(kd, -1.0f);
    BAD_FLOAT(kd, 11.0f);
    BAD_FLOAT(kv, -0.01f);
    BAD_FLOAT(kv, 11.0f);
    BAD_FLOAT(ks, -0.01f);
    BAD_FLOAT(ks, 1.5f);
    BAD_FLOAT(d_filter_hz, 0.0f);
    BAD_FLOAT(d_filter_hz, 20000.0f);
    BAD_FLOAT(i_limit, -0.1f);
    BAD_FLOAT(i_limit, 1.1f);
    BAD_FLOAT(duty_limit, 0.0f);
    BAD_FLOAT(duty_limit, 1.01f);
    BAD_FLOAT(accel_limit, 0.0f);
    BAD_FLOAT(accel_limit, 2e5f);
    BAD_FLOAT(max_speed, 0.0f);
    BAD_FLOAT(max_speed, -5.0f);
    BAD_FLOAT(max_speed, 2000.0f);
    BAD_FLOAT(counts_per_rev, 0.0f);
    BAD_FLOAT(counts_per_rev, 0.5f);
    BAD_FLOAT(counts_per_rev, 2e7f);
    BAD_FLOAT(speed_filter_hz, -1.0f);
    BAD_FLOAT(speed_filter_hz, 20000.0f);
    BAD_FLOAT(stall_duty, 0.0f);
    BAD_FLOAT(stall_duty, 1.5f);
}

void test_om_cfg_check_NonFiniteFloats_Refused(void) {
    BAD_FLOAT(kp, NAN);
    BAD_FLOAT(ki, INFINITY);
    BAD_FLOAT(counts_per_rev, -INFINITY);
    BAD_FLOAT(max_speed, NAN);
}

void test_om_cfg_check_EachIntegerOutOfRange_Refused(void) {
    c.ramp_ms = 5u;
    expect_bad(OM_ERR_CFG_RANGE, "ramp_ms");
    c.ramp_ms = 61000u;
    c.disable_ms = 62000u;
    expect_bad(OM_ERR_CFG_RANGE, "ramp_ms");
    c.disable_ms = 61000u;
    expect_bad(OM_ERR_CFG_RANGE, "disable_ms");
    c.report_hz = 0u;
    expect_bad(OM_ERR_CFG_RANGE, "report_hz");
    c.report_hz = 1001u;
    expect_bad(OM_ERR_CFG_RANGE, "report_hz");
    c.flags = 0x08u;
    expect_bad(OM_ERR_CFG_RANGE, "flags");
    c.encoder_bits = 24u;
    expect_bad(OM_ERR_CFG_RANGE, "encoder_bits");
    c.encoder_bits = 0u;
    expect_bad(OM_ERR_CFG_RANGE, "encoder_bits");
    c.stall_ms = 0u;
    expect_bad(OM_ERR_CFG_RANGE, "stall_ms");
}

void test_om_cfg_check_DisableNotAfterRamp_OrderError(void) {
    c.ramp_ms = 500u;
    c.disable_ms = 500u;
    expect_bad(OM_ERR_CFG_ORDER, "disable_ms");
    c.ramp_ms = 600u;
    c.disable_ms = 500u;
    expect_bad(OM_ERR_CFG_ORDER, "disable_ms");
}

void test_om_cfg_check_Boundaries_Accepted(void) {
    c.encoder_bits = 16u;
    c.report_hz = 1000u;
    c.duty_limit = 1.0f;
    c.speed_filter_hz = 0.0f;
    c.flags = OM_CONFIG_INVERT_MOTOR | OM_CONFIG_INVERT_ENCODER | OM_CONFIG_WATCHDOG_PID_RAMP;
    c.ramp_ms = 10u;
    c.disable_ms = 11u;
    TEST_ASSERT_EQUAL_INT(OM_OK, om_cfg_check(&c, NULL));
}

void test_om_wheel_config_apply_Refused_RunningConfigUnchanged(void) {
    om_wheel_t w;
    TEST_ASSERT_EQUAL_INT(OM_OK, om_wheel_init(&w, 1u, NULL));
    TEST_ASSERT_EQUAL_INT(OM_OK, om_wheel_config_apply(&w, &c, NULL)); /* id 7 runs */
    const om_wheel_config_t running = *om_wheel_config(&w);

    om_wheel_config_t bad = c;
    bad.config_id = 8u;
    bad.kp = 1000.0f;
    const char *field = NULL;
    TEST_ASSERT_EQUAL_INT(OM_ERR_CFG_RANGE, om_wheel_config_apply(&w, &bad, &field));
    TEST_ASSERT_EQUAL_STRING("kp", field);
    TEST_ASSERT_EQUAL_MEMORY(&running, om_wheel_config(&w), sizeof running);

    om_wheel_state_t st;
    om_wheel_report(&w, &st);
    TEST_ASSERT_EQUAL_UINT32(7u, st.config_id);
    TEST_ASSERT_EQUAL_UINT32(8u, st.config_refused_id);
    TEST_ASSERT_EQUAL_INT16(OM_ERR_CFG_RANGE, st.config_error);
    TEST_ASSERT_BITS_HIGH(OM_FAULT_CONFIG_REFUSED, st.faults);

    bad.config_id = 9u;
    bad.kp = 0.03f;
    TEST_ASSERT_EQUAL_INT(OM_OK, om_wheel_config_apply(&w, &bad, NULL));
    om_wheel_report(&w, &st);
    TEST_ASSERT_EQUAL_UINT32(9u, st.config_id);
    TEST_ASSERT_EQUAL_UINT32(8u, st.config_refused_id); /* history of the last refusal */
    TEST_ASSERT_BITS_LOW(OM_FAULT_CONFIG_REFUSED, st.faults);
}

void test_om_wheel_config_apply_IdZero_Refused(void) {
    om_wheel_t w;
    TEST_ASSERT_EQUAL_INT(OM_OK, om_wheel_init(&w, 1u, NULL));
    c.config_id = 0u;
    const char *field = NULL;
    TEST_ASSERT_EQUAL_INT(OM_ERR_CFG_RANGE, om_wheel_config_apply(&w, &c, &field));
    TEST_ASSERT_EQUAL_STRING("config_id", field);
}

void test_om_wheel_config_rx_BadPayloads_CountedByKind(void) {
    om_wheel_t w;
    TEST_ASSERT_EQUAL_INT(OM_OK, om_wheel_init(&w, 1u, NULL));
    uint8_t buf[OM_WHEEL_CONFIG_SIZE + 1];
    TEST_ASSERT_EQUAL_INT(OM_WHEEL_CONFIG_SIZE, om_wheel_config_pack(&c, buf, sizeof buf));
    TEST_ASSERT_EQUAL_INT(OM_ERR_MSG_LENGTH, om_wheel_config_rx(&w, buf, OM_WHEEL_CONFIG_SIZE - 1, NULL));
    buf[0] = 99u;
    TEST_ASSERT_EQUAL_INT(OM_ERR_MSG_VERSION, om_wheel_config_rx(&w, buf, OM_WHEEL_CONFIG_SIZE, NULL));
    om_wheel_state_t st;
    om_wheel_report(&w, &st);
    TEST_ASSERT_EQUAL_UINT32(1u, st.rx_bad_length);
    TEST_ASSERT_EQUAL_UINT32(1u, st.rx_bad_version);
    TEST_ASSERT_EQUAL_UINT32(0u, st.config_id);
    TEST_ASSERT_EQUAL_UINT32(0u, st.config_refused_id);
}

int main(void) {
    UNITY_BEGIN();
    RUN_TEST(test_om_cfg_check_Defaults_Accepted);
    RUN_TEST(test_om_cfg_check_Null_ArgError);
    RUN_TEST(test_om_cfg_check_EachFloatOutOfRange_Refused);
    RUN_TEST(test_om_cfg_check_NonFiniteFloats_Refused);
    RUN_TEST(test_om_cfg_check_EachIntegerOutOfRange_Refused);
    RUN_TEST(test_om_cfg_check_DisableNotAfterRamp_OrderError);
    RUN_TEST(test_om_cfg_check_Boundaries_Accepted);
    RUN_TEST(test_om_wheel_config_apply_Refused_RunningConfigUnchanged);
    RUN_TEST(test_om_wheel_config_apply_IdZero_Refused);
    RUN_TEST(test_om_wheel_config_rx_BadPayloads_CountedByKind);
    return UNITY_END();
}
