/* test_om_msg.c - the generated C codecs against the golden vectors in schemas/vectors/.
 *
 * The same files are read by tests/test_messages.py, so both languages agree byte for byte.
 * Run from the repository root (ctest sets the working directory).
 */
#define _POSIX_C_SOURCE 200809L /* strtok_r: host-only test code */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "omni/om_msg.h"
#include "unity.h"

#define LINE_MAX_LEN 4096

void setUp(void) {}
void tearDown(void) {}

static int hexval(char c) {
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    return -1;
}

/* Parse lowercase hex into buf; "-" is zero bytes. Returns the byte count or -1. */
static int parse_hex(const char *hex, uint8_t *buf, size_t cap) {
    if (strcmp(hex, "-") == 0) return 0;
    size_t n = strlen(hex);
    if (n % 2 != 0 || n / 2 > cap) return -1;
    for (size_t i = 0; i < n / 2; i++) {
        int hi = hexval(hex[2 * i]);
        int lo = hexval(hex[2 * i + 1]);
        if (hi < 0 || lo < 0) return -1;
        buf[i] = (uint8_t)(hi * 16 + lo);
    }
    return (int)(n / 2);
}

static const om_field_desc_t *find_field(const om_msg_desc_t *d, const char *name) {
    for (size_t i = 0; i < d->field_count; i++) {
        if (strcmp(d->fields[i].name, name) == 0) return &d->fields[i];
    }
    return NULL;
}

/* Compare one decoded struct field with its expected text value. */
static void check_field(const om_msg_desc_t *d, const void *msg, const char *kv, const char *ctx) {
    char name[64];
    const char *eq = strchr(kv, '=');
    TEST_ASSERT_NOT_NULL_MESSAGE(eq, ctx);
    size_t nl = (size_t)(eq - kv);
    TEST_ASSERT_TRUE_MESSAGE(nl < sizeof name, ctx);
    memcpy(name, kv, nl);
    name[nl] = '\0';
    const char *val = eq + 1;
    const om_field_desc_t *f = find_field(d, name);
    TEST_ASSERT_NOT_NULL_MESSAGE(f, ctx);
    const uint8_t *p = (const uint8_t *)msg + f->offset;
    char m[256];
    snprintf(m, sizeof m, "%s field %s", ctx, name);
    switch (f->type) {
    case OM_T_U8: { uint8_t v; memcpy(&v, p, 1); TEST_ASSERT_EQUAL_UINT64_MESSAGE(strtoull(val, NULL, 10), v, m); break; }
    case OM_T_U16: { uint16_t v; memcpy(&v, p, 2); TEST_ASSERT_EQUAL_UINT64_MESSAGE(strtoull(val, NULL, 10), v, m); break; }
    case OM_T_U32: { uint32_t v; memcpy(&v, p, 4); TEST_ASSERT_EQUAL_UINT64_MESSAGE(strtoull(val, NULL, 10), v, m); break; }
    case OM_T_I16: { int16_t v; memcpy(&v, p, 2); TEST_ASSERT_EQUAL_INT64_MESSAGE(strtoll(val, NULL, 10), v, m); break; }
    case OM_T_I32: { int32_t v; memcpy(&v, p, 4); TEST_ASSERT_EQUAL_INT64_MESSAGE(strtoll(val, NULL, 10), v, m); break; }
    case OM_T_I64: { int64_t v; memcpy(&v, p, 8); TEST_ASSERT_EQUAL_INT64_MESSAGE(strtoll(val, NULL, 10), v, m); break; }
    case OM_T_F32: {
        float v;
        memcpy(&v, p, 4);
        float want = (float)strtod(val, NULL);
        /* Bitwise equality: the vectors are exact, including -0.0 and subnormals. */
        TEST_ASSERT_EQUAL_MEMORY_MESSAGE(&want, &v, 4, m);
        break;
    }
    case OM_T_F64: {
        double v;
        memcpy(&v, p, 8);
        double want = strtod(val, NULL);
        TEST_ASSERT_EQUAL_MEMORY_MESSAGE(&want, &v, 8, m);
        break;
    }
    default: TEST_FAIL_MESSAGE(m);
    }
}

typedef struct {
    int valid;
    int invalid_length;
    int invalid_version;
    int invalid_value;
} counts_t;

static counts_t run_vector_file(const om_msg_desc_t *d) {
    char path[256];
    snprintf(path, sizeof path, "schemas/vectors/%s.txt", d->name);
    FILE *fp = fopen(path, "r");
    TEST_ASSERT_NOT_NULL_MESSAGE(fp, path);
    counts_t c = {0, 0, 0, 0};
    static char line[LINE_MAX_LEN];
    uint8_t buf[OM_MSG_MAX_SIZE * 2 + 8];
    uint8_t out[OM_MSG_MAX_SIZE * 2 + 8];
    _Alignas(8) uint8_t msg[256];
    _Alignas(8) uint8_t untouched[256];
    TEST_ASSERT_TRUE(d->struct_size <= sizeof msg);
    while (fgets(line, sizeof line, fp) != NULL) {
        if (line[0] == '#' || line[0] == '\n') continue;
        line[strcspn(line, "\n")] = '\0';
        char ctx[128];
        char *save = NULL;
        char *kind = strtok_r(line, " ", &save);
        TEST_ASSERT_NOT_NULL(kind);
        if (strcmp(kind, "valid") == 0) {
            char *name = strtok_r(NULL, " ", &save);
            char *hex = strtok_r(NULL, " ", &save);
            snprintf(ctx, sizeof ctx, "%s/%s", d->name, name);
            int n = parse_hex(hex, buf, sizeof buf);
            TEST_ASSERT_EQUAL_INT_MESSAGE((int)d->size, n, ctx);
            memset(msg, 0, sizeof msg);
            TEST_ASSERT_EQUAL_INT_MESSAGE(OM_OK, d->unpack(msg, buf, (size_t)n), ctx);
            size_t fields_seen = 0;
            for (char *kv = strtok_r(NULL, " ", &save); kv != NULL; kv = strtok_r(NULL, " ", &save)) {
                check_field(d, msg, kv, ctx);
                fields_seen++;
            }
            TEST_ASSERT_EQUAL_size_t_MESSAGE(d->field_count, fields_seen, ctx);
            /* Encode what was decoded: the same bytes come back. */
            memset(out, 0xAA, sizeof out);
            TEST_ASSERT_EQUAL_INT_MESSAGE((int)d->size, d->pack(msg, out, sizeof out), ctx);
            TEST_ASSERT_EQUAL_HEX8_ARRAY_MESSAGE(buf, out, d->size, ctx);
            TEST_ASSERT_EQUAL_HEX8_MESSAGE(0xAA, out[d->size], ctx); /* no write past the size */
            /* A buffer one byte short is refused, and nothing is written. */
            memset(out, 0xAA, sizeof out);
            TEST_ASSERT_EQUAL_INT_MESSAGE(OM_ERR_BUFFER, d->pack(msg, out, d->size - 1), ctx);
            TEST_ASSERT_EQUAL_HEX8_MESSAGE(0xAA, out[0], ctx);
            c.valid++;
        } else if (strcmp(kind, "invalid") == 0) {
            char *reason = strtok_r(NULL, " ", &save);
            char *name = strtok_r(NULL, " ", &save);
            char *hex = strtok_r(NULL, " ", &save);
            snprintf(ctx, sizeof ctx, "%s/%s/%s", d->name, reason, name);
            int n = parse_hex(hex, buf, sizeof buf);
            TEST_ASSERT_TRUE_MESSAGE(n >= 0, ctx);
            om_err_t want = OM_ERR_MSG_LENGTH;
            if (strcmp(reason, "length") == 0) {
                c.invalid_length++;
            } else if (strcmp(reason, "version") == 0) {
                want = OM_ERR_MSG_VERSION;
                c.invalid_version++;
            } else if (strcmp(reason, "value") == 0) {
                want = OM_ERR_MSG_VALUE;
                c.invalid_value++;
            } else {
                TEST_FAIL_MESSAGE(ctx);
            }
            memset(msg, 0x5C, sizeof msg);
            memcpy(untouched, msg, sizeof msg);
            TEST_ASSERT_EQUAL_INT_MESSAGE(want, d->unpack(msg, buf, (size_t)n), ctx);
            TEST_ASSERT_EQUAL_MEMORY_MESSAGE(untouched, msg, d->struct_size, ctx); /* unchanged on error */
        } else {
            TEST_FAIL_MESSAGE(kind);
        }
    }
    fclose(fp);
    return c;
}

static int has_float_field(const om_msg_desc_t *d, const char *except) {
    for (size_t i = 0; i < d->field_count; i++) {
        if ((d->fields[i].type == OM_T_F32 || d->fields[i].type == OM_T_F64) &&
            (except == NULL || strcmp(d->fields[i].name, except) != 0)) {
            return 1;
        }
    }
    return 0;
}

void test_unpack_everyVector_matchesFieldsAndRoundTrips(void) {
    for (size_t i = 0; i < OM_MSG_COUNT; i++) {
        const om_msg_desc_t *d = &om_msg_descs[i];
        counts_t c = run_vector_file(d);
        TEST_ASSERT_TRUE_MESSAGE(c.valid >= 4, d->name);
        TEST_ASSERT_TRUE_MESSAGE(c.invalid_length >= 3, d->name);
        TEST_ASSERT_TRUE_MESSAGE(c.invalid_version >= 2, d->name);
        if (has_float_field(d, NULL)) {
            TEST_ASSERT_TRUE_MESSAGE(c.invalid_value >= 1, d->name);
        }
    }
}

void test_unpack_nullArguments_returnsArgError(void) {
    om_twist_t t;
    uint8_t buf[OM_TWIST_SIZE] = {0};
    TEST_ASSERT_EQUAL_INT(OM_ERR_ARG, om_twist_unpack(NULL, buf, sizeof buf));
    TEST_ASSERT_EQUAL_INT(OM_ERR_ARG, om_twist_unpack(&t, NULL, 4));
    TEST_ASSERT_EQUAL_INT(OM_ERR_MSG_LENGTH, om_twist_unpack(&t, NULL, 0));
    TEST_ASSERT_EQUAL_INT(OM_ERR_ARG, om_twist_pack(NULL, buf, sizeof buf));
}

void test_pack_wheelSetpoint_isLittleEndianTuple(void) {
    /* Spelled out by hand: u8 version, u32 seq, i64 stamp, f32 omega, u8 flags. */
    om_wheel_setpoint_t sp = {.seq = 0x01020304u, .stamp_ns = -2, .omega = 1.0f, .flags = OM_SETPOINT_ENABLE};
    uint8_t buf[OM_WHEEL_SETPOINT_SIZE];
    const uint8_t want[OM_WHEEL_SETPOINT_SIZE] = {0x01, 0x04, 0x03, 0x02, 0x01, 0xfe, 0xff, 0xff, 0xff,
                                                  0xff, 0xff, 0xff, 0xff, 0x00, 0x00, 0x80, 0x3f, 0x01};
    TEST_ASSERT_EQUAL_INT(OM_WHEEL_SETPOINT_SIZE, om_wheel_setpoint_pack(&sp, buf, sizeof buf));
    TEST_ASSERT_EQUAL_HEX8_ARRAY(want, buf, sizeof want);
}

void test_descFind_unknownName_returnsNull(void) {
    TEST_ASSERT_NULL(om_msg_desc_find("NoSuchMessage"));
    TEST_ASSERT_NULL(om_msg_desc_find(NULL));
    TEST_ASSERT_NOT_NULL(om_msg_desc_find("WheelState"));
}

int main(void) {
    UNITY_BEGIN();
    RUN_TEST(test_unpack_everyVector_matchesFieldsAndRoundTrips);
    RUN_TEST(test_unpack_nullArguments_returnsArgError);
    RUN_TEST(test_pack_wheelSetpoint_isLittleEndianTuple);
    RUN_TEST(test_descFind_unknownName_returnsNull);
    return UNITY_END();
}
