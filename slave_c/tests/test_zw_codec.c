/* test_zw_codec.c - primitive and message encoders/decoders, with the golden
 * byte sequences of zenoh-wire.md §10 and §16. */
#include <string.h>

#include "unity.h"
#include "zw_codec.h"

void setUp(void) {}
void tearDown(void) {}

/* zid of the §16.1 run, wire order */
static const uint8_t ZID161[16] = {0x47, 0x29, 0x62, 0x2a, 0xd1, 0x56, 0xe8, 0x36,
                                   0x41, 0x0e, 0x3f, 0xac, 0x20, 0xcd, 0xd6, 0x01};

/* §16.1 InitAck body (after the 4a 00 prefix) */
static const uint8_t INIT_ACK[] = {
    0xe1, 0x09, 0xf0, 0x0b, 0x14, 0xc3, 0x86, 0x0a, 0xbd, 0x1f, 0x35, 0xe7, 0xce, 0x94, 0x35,
    0x42, 0x83, 0x9b, 0xd6, 0x0a, 0x00, 0x08, 0x31, 0x30, 0x53, 0x97, 0x75, 0xb6, 0x31, 0x2c,
    0xc3, 0x57, 0x26, 0x91, 0xc3, 0x91, 0xcc, 0xa0, 0xe0, 0xdc, 0x39, 0x45, 0x11, 0x71, 0xd8,
    0x5f, 0x5e, 0xd7, 0x7b, 0x49, 0xef, 0x78, 0xf4, 0xb2, 0x53, 0x7e, 0x93, 0x3f, 0x60, 0xc8,
    0x2c, 0x8b, 0x49, 0x51, 0xd4, 0x65,
    0xc0, 0xc1, 0xc2, 0xc3, 0xc4, 0xc5, /* cookie tail: the §16.1 log shows only 43 of 49 bytes */
    0x27, 0x01};

static void check_zint(uint64_t v, const uint8_t *bytes, size_t n) {
    uint8_t buf[16];
    zw_writer_t w = zw_writer(buf, sizeof(buf));
    TEST_ASSERT_EQUAL_INT(ZW_OK, zw_w_zint(&w, v));
    TEST_ASSERT_EQUAL_size_t(n, w.len);
    TEST_ASSERT_EQUAL_HEX8_ARRAY(bytes, buf, n);
    TEST_ASSERT_EQUAL_size_t(n, zw_zint_len(v));
    zw_reader_t r = zw_reader(bytes, n);
    uint64_t out = 0;
    TEST_ASSERT_EQUAL_INT(ZW_OK, zw_r_zint(&r, UINT64_MAX, &out));
    TEST_ASSERT_EQUAL_UINT64(v, out);
    TEST_ASSERT_EQUAL_size_t(n, r.pos);
}

void test_zint_GoldenValues_RoundTrip(void) {
    check_zint(0, (const uint8_t[]){0x00}, 1);
    check_zint(127, (const uint8_t[]){0x7f}, 1);
    check_zint(128, (const uint8_t[]){0x80, 0x01}, 2);
    check_zint(300, (const uint8_t[]){0xac, 0x02}, 2);
    check_zint(2048, (const uint8_t[]){0x80, 0x10}, 2);
    check_zint((1u << 28) - 1u, (const uint8_t[]){0xff, 0xff, 0xff, 0x7f}, 4);
    check_zint(74554103u, (const uint8_t[]){0xf7, 0xb5, 0xc6, 0x23}, 4);
    check_zint(UINT64_MAX, (const uint8_t[]){0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff},
               9);
}

void test_zint_Truncated_Rejected(void) {
    const uint8_t b[] = {0x80, 0x80};
    zw_reader_t r = zw_reader(b, sizeof(b));
    uint64_t v;
    TEST_ASSERT_EQUAL_INT(ZW_ERR_TRUNCATED, zw_r_zint(&r, UINT64_MAX, &v));
    r = zw_reader(b, 0);
    TEST_ASSERT_EQUAL_INT(ZW_ERR_TRUNCATED, zw_r_zint(&r, UINT64_MAX, &v));
}

void test_zint_OverBound_Malformed(void) {
    const uint8_t b[] = {0x80, 0x80, 0x04}; /* 65536 */
    zw_reader_t r = zw_reader(b, sizeof(b));
    uint64_t v;
    TEST_ASSERT_EQUAL_INT(ZW_ERR_MALFORMED, zw_r_zint(&r, 0xFFFFu, &v));
}

void test_zint_WriterFull_Overflow(void) {
    uint8_t buf[1];
    zw_writer_t w = zw_writer(buf, sizeof(buf));
    TEST_ASSERT_EQUAL_INT(ZW_ERR_OVERFLOW, zw_w_zint(&w, 300));
    TEST_ASSERT_EQUAL_size_t(0, w.len);
}

void test_bytes_LengthPastEnd_Truncated(void) {
    const uint8_t b[] = {0x05, 'a', 'b'};
    zw_reader_t r = zw_reader(b, sizeof(b));
    const uint8_t *p;
    size_t n;
    TEST_ASSERT_EQUAL_INT(ZW_ERR_TRUNCATED, zw_r_bytes(&r, 0xFFFF, &p, &n));
}

void test_ext_Encodings_Decoded(void) {
    /* unit (more), z64 = 300 (more), zbuf "ab" (last) */
    const uint8_t b[] = {0x82, 0xa7, 0xac, 0x02, 0x43, 0x02, 'a', 'b'};
    zw_reader_t r = zw_reader(b, sizeof(b));
    zw_ext_t e;
    bool more;
    TEST_ASSERT_EQUAL_INT(ZW_OK, zw_r_ext(&r, &e, &more));
    TEST_ASSERT_EQUAL_HEX8(0x02, e.header);
    TEST_ASSERT_TRUE(more);
    TEST_ASSERT_EQUAL_INT(ZW_OK, zw_r_ext(&r, &e, &more));
    TEST_ASSERT_EQUAL_HEX8(0x27, e.header);
    TEST_ASSERT_EQUAL_UINT64(300, e.value);
    TEST_ASSERT_EQUAL_INT(ZW_OK, zw_r_ext(&r, &e, &more));
    TEST_ASSERT_EQUAL_HEX8(0x43, e.header);
    TEST_ASSERT_EQUAL_size_t(2, e.body_len);
    TEST_ASSERT_EQUAL_MEMORY("ab", e.body, 2);
    TEST_ASSERT_FALSE(more);
    TEST_ASSERT_EQUAL_size_t(0, zw_r_left(&r));
}

void test_ext_ReservedEncoding_Malformed(void) {
    const uint8_t b[] = {0x61};
    zw_reader_t r = zw_reader(b, sizeof(b));
    zw_ext_t e;
    bool more;
    TEST_ASSERT_EQUAL_INT(ZW_ERR_MALFORMED, zw_r_ext(&r, &e, &more));
}

void test_skipExts_UnknownMandatory_UnsupportedButSkipped(void) {
    const uint8_t b[] = {0xb3, 0x05, 0x12, 0xff};
    zw_reader_t r = zw_reader(b, sizeof(b));
    TEST_ASSERT_EQUAL_INT(ZW_ERR_UNSUPPORTED, zw_r_skip_exts(&r)); /* 0x33 ok, 0x12 not */
    TEST_ASSERT_EQUAL_size_t(3, r.pos);
    const uint8_t ok[] = {0x33, 0x07};
    r = zw_reader(ok, sizeof(ok));
    TEST_ASSERT_EQUAL_INT(ZW_OK, zw_r_skip_exts(&r));
}

/* §16.1's InitSyn (captured without QoS) with the QoS extension of §5.2 before Patch. */
void test_initSyn_Golden161WithQos_Matches(void) {
    const uint8_t expect[] = {0xc1, 0x09, 0xf2, 0x47, 0x29, 0x62, 0x2a, 0xd1, 0x56, 0xe8,
                              0x36, 0x41, 0x0e, 0x3f, 0xac, 0x20, 0xcd, 0xd6, 0x01, 0x0a,
                              0x00, 0x08, 0x81, 0x27, 0x01}; /* QoS (unit, more), Patch = 1 */
    uint8_t buf[64];
    zw_writer_t w = zw_writer(buf, sizeof(buf));
    TEST_ASSERT_EQUAL_INT(ZW_OK, zw_enc_init_syn(&w, ZID161, 16, 2048, false));
    TEST_ASSERT_EQUAL_size_t(sizeof(expect), w.len);
    TEST_ASSERT_EQUAL_HEX8_ARRAY(expect, buf, sizeof(expect));
}

void test_initAck_Golden161_Decoded(void) {
    zw_reader_t r = zw_reader(INIT_ACK, sizeof(INIT_ACK));
    zw_init_ack_t a;
    TEST_ASSERT_EQUAL_INT(ZW_OK, zw_dec_init_ack(&r, &a));
    TEST_ASSERT_EQUAL_HEX8(0x09, a.version);
    TEST_ASSERT_EQUAL_UINT8(0, a.whatami);
    TEST_ASSERT_EQUAL_UINT8(16, a.zid_len);
    TEST_ASSERT_EQUAL_HEX8(0x0b, a.zid[0]);
    TEST_ASSERT_EQUAL_HEX8(0xd6, a.zid[15]);
    TEST_ASSERT_EQUAL_HEX8(0x0a, a.resolution);
    TEST_ASSERT_EQUAL_UINT16(2048, a.batch_size);
    TEST_ASSERT_EQUAL_size_t(49, a.cookie_len);
    TEST_ASSERT_EQUAL_HEX8(0x30, a.cookie[0]);
    TEST_ASSERT_EQUAL_UINT8(1, a.patch);
    TEST_ASSERT_FALSE(a.qos);
    TEST_ASSERT_EQUAL_size_t(0, zw_r_left(&r));
}

void test_initAck_EveryTruncation_Rejected(void) {
    for (size_t n = 0; n + 2u < sizeof(INIT_ACK); n++) { /* the last 2 bytes are the ext */
        zw_reader_t r = zw_reader(INIT_ACK, n);
        zw_init_ack_t a;
        TEST_ASSERT_TRUE(zw_dec_init_ack(&r, &a) < 0);
    }
}

void test_initAck_NotAck_Protocol(void) {
    const uint8_t syn[] = {0x01, 0x09, 0x02, 0x2a, 0x00};
    zw_reader_t r = zw_reader(syn, sizeof(syn));
    zw_init_ack_t a;
    TEST_ASSERT_EQUAL_INT(ZW_ERR_PROTOCOL, zw_dec_init_ack(&r, &a));
}

void test_openSyn_Golden161_Matches(void) {
    uint8_t buf[128];
    zw_writer_t w = zw_writer(buf, sizeof(buf));
    const uint8_t *cookie = INIT_ACK + 23;
    TEST_ASSERT_EQUAL_INT(ZW_OK, zw_enc_open_syn(&w, 2000, 74554103u, cookie, 49, NULL, NULL, 0u));
    const uint8_t head[] = {0x42, 0x02, 0xf7, 0xb5, 0xc6, 0x23, 0x31};
    TEST_ASSERT_EQUAL_size_t(0x38, w.len);
    TEST_ASSERT_EQUAL_HEX8_ARRAY(head, buf, sizeof(head));
    TEST_ASSERT_EQUAL_HEX8_ARRAY(cookie, buf + 7, 49);
}

void test_openSyn_LeaseNotWholeSeconds_Milliseconds(void) {
    uint8_t buf[16];
    zw_writer_t w = zw_writer(buf, sizeof(buf));
    TEST_ASSERT_EQUAL_INT(ZW_OK, zw_enc_open_syn(&w, 1500, 0, NULL, 0, NULL, NULL, 0u));
    const uint8_t expect[] = {0x02, 0xdc, 0x0b, 0x00, 0x00};
    TEST_ASSERT_EQUAL_size_t(sizeof(expect), w.len);
    TEST_ASSERT_EQUAL_HEX8_ARRAY(expect, buf, sizeof(expect));
}

/* usrpwd (../shared/zenoh-security.md): InitSyn offers it with Auth = ZBuf[ 0x02 ]. */
void test_initSyn_WithAuth_OffersUsrpwd(void) {
    uint8_t buf[64];
    zw_writer_t w = zw_writer(buf, sizeof(buf));
    TEST_ASSERT_EQUAL_INT(ZW_OK, zw_enc_init_syn(&w, ZID161, 16, 2048, true));
    const uint8_t tail[] = {0x81, 0xc3, 0x01, 0x02, 0x27, 0x01}; /* QoS, Auth (more), Patch */
    TEST_ASSERT_EQUAL_size_t(22u + sizeof(tail), w.len);
    TEST_ASSERT_EQUAL_HEX8_ARRAY(tail, buf + 22, sizeof(tail));
}

/* InitAck's Auth carries the router's nonce as sub-extension 0x22 (z64). */
void test_initAck_WithAuthNonce_Decoded(void) {
    uint8_t ack[sizeof(INIT_ACK) + 16];
    memcpy(ack, INIT_ACK, sizeof(INIT_ACK));
    size_t n = sizeof(INIT_ACK) - 2u; /* before Patch */
    const uint8_t auth[] = {0xc3, 0x0a, 0x22, 0x88, 0xef, 0x99, 0xab, 0xc5, 0xe8, 0x8c, 0x91, 0x11};
    memcpy(ack + n, auth, sizeof(auth));
    n += sizeof(auth);
    ack[n++] = 0x27;
    ack[n++] = 0x01;
    zw_reader_t r = zw_reader(ack, n);
    zw_init_ack_t a;
    TEST_ASSERT_EQUAL_INT(ZW_OK, zw_dec_init_ack(&r, &a));
    TEST_ASSERT_TRUE(a.has_nonce);
    TEST_ASSERT_EQUAL_HEX64(0x1122334455667788ull, a.nonce);
    TEST_ASSERT_EQUAL_UINT8(1, a.patch);
    /* a cut nonce is refused, not read past */
    const uint8_t cut[] = {0x22, 0x88, 0xef};
    bool has = false;
    uint64_t v = 0;
    TEST_ASSERT_TRUE(zw_dec_auth_ext(cut, sizeof(cut), &has, &v) < 0);
}

/* OpenSyn's Auth: ZBuf[ 0x42 zbuf( zbytes(user), zbytes(HMAC-SHA3-256(nonce LE, password)) ) ];
 * the expected bytes were made with Python's hmac + hashlib.sha3_256. */
void test_openSyn_WithAuth_UserAndHmac(void) {
    const uint8_t expect[] = {
        0xc2, 0x01, 0x05, 0x00, 0x43, 0x2a, 0x42, 0x28, 0x06, 0x77, 0x68, 0x65, 0x65, 0x6c, 0x31, 0x20,
        0x5a, 0xd9, 0x0c, 0x03, 0x47, 0x3a, 0x6c, 0x80, 0xfc, 0xf0, 0xe8, 0xf9, 0x86, 0xdd, 0x85, 0xa7,
        0x07, 0x36, 0x33, 0xb0, 0x2f, 0xfe, 0xb4, 0xbc, 0x9b, 0x79, 0x5d, 0x67, 0x7e, 0x55, 0xbf, 0x31};
    uint8_t buf[128];
    zw_writer_t w = zw_writer(buf, sizeof(buf));
    TEST_ASSERT_EQUAL_INT(ZW_OK, zw_enc_open_syn(&w, 1000, 5, NULL, 0, "wheel1", "hunter2-long-random-password",
                                                 0x1122334455667788ull));
    TEST_ASSERT_EQUAL_size_t(sizeof(expect), w.len);
    TEST_ASSERT_EQUAL_HEX8_ARRAY(expect, buf, sizeof(expect));
    w = zw_writer(buf, sizeof(buf));
    TEST_ASSERT_EQUAL_INT(ZW_ERR_ARG, zw_enc_open_syn(&w, 1000, 5, NULL, 0, "", "x", 1u));
}

void test_openAck_Golden161_Decoded(void) {
    const uint8_t b[] = {0x62, 0x03, 0xc1, 0xba, 0xb5, 0x54};
    zw_reader_t r = zw_reader(b, sizeof(b));
    zw_open_ack_t a;
    TEST_ASSERT_EQUAL_INT(ZW_OK, zw_dec_open_ack(&r, 0x0FFFFFFFu, &a));
    TEST_ASSERT_EQUAL_UINT32(3000, a.lease_ms);
    TEST_ASSERT_EQUAL_UINT32(177036609u, a.initial_sn);
    for (size_t n = 0; n < sizeof(b); n++) {
        r = zw_reader(b, n);
        TEST_ASSERT_TRUE(zw_dec_open_ack(&r, 0x0FFFFFFFu, &a) < 0);
    }
}

void test_openAck_SnOutsideMask_Malformed(void) {
    const uint8_t b[] = {0x62, 0x03, 0x80, 0x01}; /* sn 128 with 8-bit resolution */
    zw_reader_t r = zw_reader(b, sizeof(b));
    zw_open_ack_t a;
    TEST_ASSERT_EQUAL_INT(ZW_ERR_MALFORMED, zw_dec_open_ack(&r, 0x7Fu, &a));
}

void test_snMask_ResolutionCodes(void) {
    TEST_ASSERT_EQUAL_HEX32(0x7F, zw_sn_mask_for(0x08));
    TEST_ASSERT_EQUAL_HEX32(0x3FFF, zw_sn_mask_for(0x09));
    TEST_ASSERT_EQUAL_HEX32(0x0FFFFFFF, zw_sn_mask_for(0x0a));
}

void test_declare_Golden10_Encoded(void) {
    uint8_t buf[64];
    zw_writer_t w = zw_writer(buf, sizeof(buf));
    TEST_ASSERT_EQUAL_INT(ZW_OK, zw_enc_declare(&w, ZW_D_KEYEXPR, 1, "demo/raw/out", 12));
    const uint8_t k[] = {0x1e, 0x20, 0x01, 0x00, 0x0c, 'd', 'e', 'm', 'o', '/', 'r', 'a', 'w', '/', 'o', 'u', 't'};
    TEST_ASSERT_EQUAL_size_t(sizeof(k), w.len);
    TEST_ASSERT_EQUAL_HEX8_ARRAY(k, buf, sizeof(k));
    w = zw_writer(buf, sizeof(buf));
    TEST_ASSERT_EQUAL_INT(ZW_OK, zw_enc_declare(&w, ZW_D_SUBSCRIBER, 1, "demo/**", 7));
    const uint8_t s[] = {0x1e, 0x22, 0x01, 0x00, 0x07, 'd', 'e', 'm', 'o', '/', '*', '*'};
    TEST_ASSERT_EQUAL_HEX8_ARRAY(s, buf, sizeof(s));
    w = zw_writer(buf, sizeof(buf));
    TEST_ASSERT_EQUAL_INT(ZW_OK, zw_enc_undeclare(&w, ZW_U_SUBSCRIBER, 1));
    TEST_ASSERT_EQUAL_INT(ZW_OK, zw_enc_undeclare(&w, ZW_U_KEYEXPR, 1));
    const uint8_t u[] = {0x1e, 0x03, 0x01, 0x1e, 0x01, 0x01};
    TEST_ASSERT_EQUAL_size_t(sizeof(u), w.len);
    TEST_ASSERT_EQUAL_HEX8_ARRAY(u, buf, sizeof(u));
}

void test_declare_Golden165_Decoded(void) {
    const uint8_t k[] = {0x21, 0x08, 0x20, 0x03, 0x00, 0x0a, 'd', 'e', 'm', 'o', '/', 'o', 't', 'h', 'e', 'r'};
    zw_reader_t r = zw_reader(k, sizeof(k));
    zw_declare_t d;
    TEST_ASSERT_EQUAL_INT(ZW_OK, zw_dec_declare(&r, 0x9e, &d));
    TEST_ASSERT_EQUAL_UINT8(ZW_D_KEYEXPR, d.decl_id);
    TEST_ASSERT_EQUAL_UINT32(3, d.id);
    TEST_ASSERT_EQUAL_UINT16(0, d.scope);
    TEST_ASSERT_EQUAL_size_t(10, d.suffix_len);
    TEST_ASSERT_EQUAL_MEMORY("demo/other", d.suffix, 10);
    const uint8_t s[] = {0x01, 0x21, 0x08, 0x62, 0x01, 0x03, 0x03, '/', '*', '*'};
    r = zw_reader(s, sizeof(s));
    TEST_ASSERT_EQUAL_INT(ZW_OK, zw_dec_declare(&r, 0xbe, &d));
    TEST_ASSERT_TRUE(d.has_interest);
    TEST_ASSERT_EQUAL_UINT32(1, d.interest_id);
    TEST_ASSERT_EQUAL_UINT8(ZW_D_SUBSCRIBER, d.decl_id);
    TEST_ASSERT_EQUAL_UINT16(3, d.scope);
    const uint8_t f[] = {0x01, 0x21, 0x08, 0x1a};
    r = zw_reader(f, sizeof(f));
    TEST_ASSERT_EQUAL_INT(ZW_OK, zw_dec_declare(&r, 0xbe, &d));
    TEST_ASSERT_EQUAL_UINT8(ZW_D_FINAL, d.decl_id);
    for (size_t n = 0; n < sizeof(k); n++) {
        r = zw_reader(k, n);
        TEST_ASSERT_TRUE(zw_dec_declare(&r, 0x9e, &d) < 0);
    }
}

void test_declare_UnknownDeclaration_Malformed(void) {
    const uint8_t b[] = {0x15, 0x01};
    zw_reader_t r = zw_reader(b, sizeof(b));
    zw_declare_t d;
    TEST_ASSERT_EQUAL_INT(ZW_ERR_MALFORMED, zw_dec_declare(&r, 0x1e, &d));
}

/* §10: PUSH scope 1 + "/sub", PUT E|Z json;my-schema, source info, attachment */
static const uint8_t PUSH_FULL[] = {
    0x01, 0x04, '/', 's', 'u', 'b', 0xc1, 0x0b, 0x09, 'm', 'y', '-', 's', 'c', 'h', 'e', 'm', 'a',
    0xc1, 0x13, 0xf0, 0x47, 0x29, 0x62, 0x2a, 0xd1, 0x56, 0xe8, 0x36, 0x41, 0x0e, 0x3f, 0xac, 0x20,
    0xcd, 0xd6, 0x01, 0x07, 0x2a, 0x43, 0x09, 'a', 't', 't', '-', 'b', 'y', 't', 'e', 's', 0x09,
    0x00, 0x01, 'b', 'i', 'n', 'a', 'r', 'y', 0xff};

void test_push_Golden10Full_Decoded(void) {
    zw_reader_t r = zw_reader(PUSH_FULL, sizeof(PUSH_FULL));
    zw_push_t p;
    TEST_ASSERT_EQUAL_INT(ZW_OK, zw_dec_push(&r, 0x7d, &p));
    TEST_ASSERT_EQUAL_UINT16(1, p.scope);
    TEST_ASSERT_TRUE(p.mapping_sender);
    TEST_ASSERT_EQUAL_MEMORY("/sub", p.suffix, 4);
    TEST_ASSERT_EQUAL_INT(ZW_SAMPLE_PUT, p.sample.kind);
    TEST_ASSERT_EQUAL_UINT16(5, p.sample.encoding_id);
    TEST_ASSERT_EQUAL_size_t(9, p.sample.schema_len);
    TEST_ASSERT_EQUAL_MEMORY("my-schema", p.sample.schema, 9);
    TEST_ASSERT_EQUAL_size_t(9, p.sample.attachment_len);
    TEST_ASSERT_EQUAL_MEMORY("att-bytes", p.sample.attachment, 9);
    TEST_ASSERT_EQUAL_size_t(9, p.sample.payload_len);
    TEST_ASSERT_EQUAL_MEMORY("\x00\x01" "binary\xff", p.sample.payload, 9);
    TEST_ASSERT_EQUAL_size_t(0, zw_r_left(&r));
}

void test_push_EveryTruncation_Rejected(void) {
    for (size_t n = 0; n < sizeof(PUSH_FULL); n++) {
        zw_reader_t r = zw_reader(PUSH_FULL, n);
        zw_push_t p;
        TEST_ASSERT_TRUE(zw_dec_push(&r, 0x7d, &p) < 0);
    }
}

void test_push_TimestampPutFromRouter_Decoded(void) {
    /* §10: 3d 02 08 "/counter" 61 <ts> 08 13 "hello-from-master-6" */
    uint8_t b[128];
    zw_writer_t w = zw_writer(b, sizeof(b));
    TEST_ASSERT_EQUAL_INT(ZW_OK, zw_w_u8(&w, 0x02));
    TEST_ASSERT_EQUAL_INT(ZW_OK, zw_w_bytes(&w, "/counter", 8));
    TEST_ASSERT_EQUAL_INT(ZW_OK, zw_w_u8(&w, 0x61));
    TEST_ASSERT_EQUAL_INT(ZW_OK, zw_w_zint(&w, 0x6b1fa1b9f4bbfa80ull * 2u));
    TEST_ASSERT_EQUAL_INT(ZW_OK, zw_w_bytes(&w, ZID161, 16));
    TEST_ASSERT_EQUAL_INT(ZW_OK, zw_w_u8(&w, 0x08));
    TEST_ASSERT_EQUAL_INT(ZW_OK, zw_w_bytes(&w, "hello-from-master-6", 19));
    zw_reader_t r = zw_reader(b, w.len);
    zw_push_t p;
    TEST_ASSERT_EQUAL_INT(ZW_OK, zw_dec_push(&r, 0x3d, &p));
    TEST_ASSERT_EQUAL_UINT16(2, p.scope);
    TEST_ASSERT_FALSE(p.mapping_sender);
    TEST_ASSERT_TRUE(p.sample.has_timestamp);
    TEST_ASSERT_EQUAL_UINT16(4, p.sample.encoding_id);
    TEST_ASSERT_EQUAL_MEMORY("hello-from-master-6", p.sample.payload, 19);
}

void test_push_DeleteWithAttachment_Decoded(void) {
    const uint8_t b[] = {0x00, 0x03, 'a', '/', 'b', 0x82, 0x42, 0x02, 'h', 'i'};
    zw_reader_t r = zw_reader(b, sizeof(b));
    zw_push_t p;
    TEST_ASSERT_EQUAL_INT(ZW_OK, zw_dec_push(&r, 0x3d, &p));
    TEST_ASSERT_EQUAL_INT(ZW_SAMPLE_DELETE, p.sample.kind);
    TEST_ASSERT_EQUAL_size_t(2, p.sample.attachment_len);
    TEST_ASSERT_EQUAL_size_t(0, p.sample.payload_len);
}

void test_push_ShmPayload_Unsupported(void) {
    const uint8_t b[] = {0x00, 0x01, 'a', 0x81, 0x12, 0x01, 'x'};
    zw_reader_t r = zw_reader(b, sizeof(b));
    zw_push_t p;
    TEST_ASSERT_EQUAL_INT(ZW_ERR_UNSUPPORTED, zw_dec_push(&r, 0x3d, &p));
    TEST_ASSERT_EQUAL_size_t(sizeof(b), r.pos); /* still skipped whole */
}

void test_push_UnknownBody_Malformed(void) {
    const uint8_t b[] = {0x00, 0x01, 'a', 0x07};
    zw_reader_t r = zw_reader(b, sizeof(b));
    zw_push_t p;
    TEST_ASSERT_EQUAL_INT(ZW_ERR_MALFORMED, zw_dec_push(&r, 0x3d, &p));
}

void test_putHead_EncodingSchemaAttachment_RoundTrip(void) {
    uint8_t b[128];
    zw_writer_t w = zw_writer(b, sizeof(b));
    zw_put_options_t po;
    zw_put_options_default(&po);
    po.has_encoding = true;
    po.encoding_id = 5;
    po.schema = (const uint8_t *)"my-schema";
    po.schema_len = 9;
    po.attachment = (const uint8_t *)"att";
    po.attachment_len = 3;
    TEST_ASSERT_EQUAL_INT(ZW_OK, zw_enc_push_head(&w, 0, "k/x", 3));
    TEST_ASSERT_EQUAL_INT(ZW_OK, zw_enc_put_head(&w, &po, 2));
    TEST_ASSERT_EQUAL_INT(ZW_OK, zw_w_raw(&w, "hi", 2));
    const uint8_t expect[] = {0x3d, 0x00, 0x03, 'k', '/', 'x', 0xc1, 0x0b, 0x09, 'm', 'y', '-', 's',
                              'c', 'h', 'e', 'm', 'a', 0x43, 0x03, 'a', 't', 't', 0x02, 'h', 'i'};
    TEST_ASSERT_EQUAL_size_t(sizeof(expect), w.len);
    TEST_ASSERT_EQUAL_HEX8_ARRAY(expect, b, sizeof(expect));
}

void test_interest_CurrentFuture_Decoded(void) {
    const uint8_t b[] = {0x01, 0x0f};
    zw_reader_t r = zw_reader(b, sizeof(b));
    uint32_t id;
    uint8_t mode;
    TEST_ASSERT_EQUAL_INT(ZW_OK, zw_dec_interest(&r, 0x79, &id, &mode));
    TEST_ASSERT_EQUAL_UINT32(1, id);
    TEST_ASSERT_EQUAL_UINT8(3, mode);
    const uint8_t rk[] = {0x02, 0x3f, 0x00, 0x03, 'a', '/', 'b', 0x21, 0x08};
    r = zw_reader(rk, sizeof(rk));
    TEST_ASSERT_EQUAL_INT(ZW_OK, zw_dec_interest(&r, 0xb9, &id, &mode));
    TEST_ASSERT_EQUAL_size_t(sizeof(rk), r.pos);
}

void test_skipNetwork_RequestResponseFinalOam_Skipped(void) {
    /* REQUEST rid 5, scope 0 "a", QUERY with params "x=1" */
    const uint8_t req[] = {0x05, 0x00, 0x01, 'a', 0x43, 0x03, 'x', '=', '1'};
    zw_reader_t r = zw_reader(req, sizeof(req));
    TEST_ASSERT_EQUAL_INT(ZW_OK, zw_skip_network(&r, 0x3c));
    TEST_ASSERT_EQUAL_size_t(sizeof(req), r.pos);
    /* RESPONSE rid 5, scope 0 "a", REPLY, PUT payload "v" */
    const uint8_t rsp[] = {0x05, 0x00, 0x01, 'a', 0x04, 0x01, 0x01, 'v'};
    r = zw_reader(rsp, sizeof(rsp));
    TEST_ASSERT_EQUAL_INT(ZW_OK, zw_skip_network(&r, 0x3b));
    TEST_ASSERT_EQUAL_size_t(sizeof(rsp), r.pos);
    /* RESPONSE ERR with encoding */
    const uint8_t err[] = {0x05, 0x00, 0x45, 0x08, 0x02, 'n', 'o'};
    r = zw_reader(err, sizeof(err));
    TEST_ASSERT_EQUAL_INT(ZW_OK, zw_skip_network(&r, 0x1b));
    TEST_ASSERT_EQUAL_size_t(sizeof(err), r.pos);
    const uint8_t fin[] = {0x05};
    r = zw_reader(fin, sizeof(fin));
    TEST_ASSERT_EQUAL_INT(ZW_OK, zw_skip_network(&r, 0x1a));
    const uint8_t oam[] = {0x01, 0x02, 'x', 'y'};
    r = zw_reader(oam, sizeof(oam));
    TEST_ASSERT_EQUAL_INT(ZW_OK, zw_skip_network(&r, 0x5f));
    TEST_ASSERT_EQUAL_size_t(sizeof(oam), r.pos);
    r = zw_reader(req, 5);
    TEST_ASSERT_TRUE(zw_skip_network(&r, 0x3c) < 0);
}

int main(void) {
    UNITY_BEGIN();
    RUN_TEST(test_zint_GoldenValues_RoundTrip);
    RUN_TEST(test_zint_Truncated_Rejected);
    RUN_TEST(test_zint_OverBound_Malformed);
    RUN_TEST(test_zint_WriterFull_Overflow);
    RUN_TEST(test_bytes_LengthPastEnd_Truncated);
    RUN_TEST(test_ext_Encodings_Decoded);
    RUN_TEST(test_ext_ReservedEncoding_Malformed);
    RUN_TEST(test_skipExts_UnknownMandatory_UnsupportedButSkipped);
    RUN_TEST(test_initSyn_Golden161WithQos_Matches);
    RUN_TEST(test_initAck_Golden161_Decoded);
    RUN_TEST(test_initAck_EveryTruncation_Rejected);
    RUN_TEST(test_initAck_NotAck_Protocol);
    RUN_TEST(test_openSyn_Golden161_Matches);
    RUN_TEST(test_openSyn_LeaseNotWholeSeconds_Milliseconds);
    RUN_TEST(test_openAck_Golden161_Decoded);
    RUN_TEST(test_openAck_SnOutsideMask_Malformed);
    RUN_TEST(test_snMask_ResolutionCodes);
    RUN_TEST(test_declare_Golden10_Encoded);
    RUN_TEST(test_declare_Golden165_Decoded);
    RUN_TEST(test_declare_UnknownDeclaration_Malformed);
    RUN_TEST(test_push_Golden10Full_Decoded);
    RUN_TEST(test_push_EveryTruncation_Rejected);
    RUN_TEST(test_push_TimestampPutFromRouter_Decoded);
    RUN_TEST(test_push_DeleteWithAttachment_Decoded);
    RUN_TEST(test_push_ShmPayload_Unsupported);
    RUN_TEST(test_push_UnknownBody_Malformed);
    RUN_TEST(test_putHead_EncodingSchemaAttachment_RoundTrip);
    RUN_TEST(test_initSyn_WithAuth_OffersUsrpwd);
    RUN_TEST(test_initAck_WithAuthNonce_Decoded);
    RUN_TEST(test_openSyn_WithAuth_UserAndHmac);
    RUN_TEST(test_interest_CurrentFuture_Decoded);
    RUN_TEST(test_skipNetwork_RequestResponseFinalOam_Skipped);
    return UNITY_END();
}
