/* test_zw_sha3.c - SHA3-256 on the FIPS 202 example messages ("", "abc", the 448-bit message,
 * 200 bytes of 0xA3) and longer inputs across block edges, HMAC-SHA3-256 on the NIST
 * example keys (shorter than the block and longer than it) and on a usrpwd-shaped input. The
 * expected digests were computed with Python's hashlib.sha3_256 and hmac. */
#include <string.h>

#include "unity.h"
#include "zw_sha3.h"

void setUp(void) {}
void tearDown(void) {}

static void hex(const char *s, uint8_t *out, size_t n) {
    for (size_t i = 0; i < n; i++) {
        unsigned v = 0;
        for (int k = 0; k < 2; k++) {
            const char c = s[2 * i + (size_t)k];
            v = v * 16u + (unsigned)(c <= '9' ? c - '0' : c - 'a' + 10);
        }
        out[i] = (uint8_t)v;
    }
}

static void check_sha3(const uint8_t *msg, size_t len, const char *want_hex) {
    uint8_t want[32];
    uint8_t got[32];
    hex(want_hex, want, sizeof want);
    zw_sha3_256(msg, len, got);
    TEST_ASSERT_EQUAL_HEX8_ARRAY(want, got, 32);
    /* the same fed in uneven pieces */
    zw_sha3_t h;
    zw_sha3_256_init(&h);
    size_t off = 0;
    for (size_t step = 1; off < len; step = step * 3u + 1u) {
        const size_t n = step < len - off ? step : len - off;
        zw_sha3_256_update(&h, msg + off, n);
        off += n;
    }
    zw_sha3_256_final(&h, got);
    TEST_ASSERT_EQUAL_HEX8_ARRAY(want, got, 32);
}

static void test_sha3_256_fipsExamples(void) {
    check_sha3((const uint8_t *)"", 0, "a7ffc6f8bf1ed76651c14756a061d662f580ff4de43b49fa82d80a4b80f8434a");
    check_sha3((const uint8_t *)"abc", 3, "3a985da74fe225b2045c172d6bd390bd855f086e3e9d525b46bfe24511431532");
    const char *m448 = "abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq";
    check_sha3((const uint8_t *)m448, strlen(m448), "41c0dba2a9d6240849100376a8235e2c82e1b9998a999e21db32dd97496d3376");
    uint8_t a3[200];
    memset(a3, 0xA3, sizeof a3);
    check_sha3(a3, sizeof a3, "79f38adec5c20307a98ef76e8324afbfd46cfd81b22e3973c65fa1bd9de31787");
}

static void test_sha3_256_manyBlocks(void) {
    uint8_t m[768];
    for (size_t i = 0; i < sizeof m; i++) {
        m[i] = (uint8_t)i;
    }
    check_sha3(m, sizeof m, "c043b2b15d405c9f4cd92fdaef420eba6201d328fb34ec0e2c16e4981b9e4b39");
}

static void check_hmac(const uint8_t *key, size_t key_len, const char *msg, const char *want_hex) {
    uint8_t want[32];
    uint8_t got[32];
    hex(want_hex, want, sizeof want);
    zw_hmac_sha3_256(key, key_len, msg, strlen(msg), got);
    TEST_ASSERT_EQUAL_HEX8_ARRAY(want, got, 32);
}

static void test_hmac_sha3_256_nistKeys(void) {
    uint8_t key[200];
    for (size_t i = 0; i < sizeof key; i++) {
        key[i] = (uint8_t)i;
    }
    check_hmac(key, 32, "Sample message for keylen<blocklen",
               "4fe8e202c4f058e8dddc23d8c34e467343e23555e24fc2f025d598f558f67205");
    check_hmac(key, 200, "Sample message for keylen=blocklen",
               "39cebf782a8fe10675d8db33d1ec6e26cd90da3d48d81b4ef1c58f8e9e90bbf7");
}

static void test_hmac_sha3_256_usrpwdShape(void) {
    /* usrpwd: key = the router's u64 nonce, 8 bytes little-endian; message = the password */
    const uint8_t nonce[8] = {0x88, 0x77, 0x66, 0x55, 0x44, 0x33, 0x22, 0x11};
    check_hmac(nonce, sizeof nonce, "hunter2-long-random-password",
               "5ad90c03473a6c80fcf0e8f986dd85a7073633b02ffeb4bc9b795d677e55bf31");
}

int main(void) {
    UNITY_BEGIN();
    RUN_TEST(test_sha3_256_fipsExamples);
    RUN_TEST(test_sha3_256_manyBlocks);
    RUN_TEST(test_hmac_sha3_256_nistKeys);
    RUN_TEST(test_hmac_sha3_256_usrpwdShape);
    return UNITY_END();
}
