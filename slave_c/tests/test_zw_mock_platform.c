/* test_zw_mock_platform.c - scripted in-memory zw platform for the unit tests. */
#include "test_zw_mock_platform.h"

#include <string.h>

mock_plat_t g_mock;

void mock_reset(void) {
    memset(&g_mock, 0, sizeof(g_mock));
    g_mock.now_ms = 1000u;
}

void mock_rx_push(const uint8_t *p, size_t n) {
    if (n > MOCK_RX_CAP - g_mock.rx_len) {
        n = MOCK_RX_CAP - g_mock.rx_len;
    }
    memcpy(g_mock.rx + g_mock.rx_len, p, n);
    g_mock.rx_len += n;
}

void mock_rx_batch(const uint8_t *body, size_t n) {
    uint8_t pre[2] = {(uint8_t)(n & 0xFFu), (uint8_t)(n >> 8)};
    mock_rx_push(pre, 2u);
    mock_rx_push(body, n);
}

zw_result_t zw_plat_tcp_connect(zw_plat_sock_t *sock, const char *host, uint16_t port,
                                uint32_t timeout_ms) {
    (void)host;
    (void)port;
    (void)timeout_ms;
    g_mock.connects++;
    sock->fd = g_mock.connect_rc == ZW_OK ? 7 : -1;
    return g_mock.connect_rc;
}

zw_result_t zw_plat_unix_connect(zw_plat_sock_t *sock, const char *path, uint32_t timeout_ms) {
    (void)path;
    (void)timeout_ms;
    g_mock.connects++;
    sock->kind = ZW_PLAT_UNIX;
    sock->fd = g_mock.connect_rc == ZW_OK ? 7 : -1;
    return g_mock.connect_rc;
}

zw_result_t zw_plat_serial_open(zw_plat_sock_t *sock, const char *device, uint32_t baudrate) {
    (void)device;
    (void)baudrate;
    g_mock.connects++;
    sock->kind = ZW_PLAT_SERIAL;
    sock->fd = g_mock.connect_rc == ZW_OK ? 7 : -1;
    return g_mock.connect_rc;
}

zw_result_t zw_plat_send(zw_plat_sock_t *sock, const uint8_t *buf, size_t len,
                         uint32_t timeout_ms) {
    (void)timeout_ms;
    if (sock->fd < 0) {
        return ZW_ERR_IO;
    }
    if (g_mock.send_rc != ZW_OK) {
        return g_mock.send_rc;
    }
    if (len <= MOCK_TX_CAP - g_mock.tx_len) {
        memcpy(g_mock.tx + g_mock.tx_len, buf, len);
        g_mock.tx_len += len;
    }
    g_mock.tx_calls++;
    return ZW_OK;
}

zw_result_t zw_plat_recv(zw_plat_sock_t *sock, uint8_t *buf, size_t cap, uint32_t timeout_ms,
                         size_t *got) {
    *got = 0;
    if (sock->fd < 0) {
        return ZW_ERR_IO;
    }
    size_t left = g_mock.rx_len - g_mock.rx_pos;
    if (left == 0u) {
        g_mock.now_ms += timeout_ms; /* time passes while "waiting" */
        return g_mock.rx_eof ? ZW_ERR_PEER_CLOSED : ZW_OK;
    }
    size_t n = left < cap ? left : cap;
    memcpy(buf, g_mock.rx + g_mock.rx_pos, n);
    g_mock.rx_pos += n;
    *got = n;
    return ZW_OK;
}

void zw_plat_close(zw_plat_sock_t *sock) {
    if (sock->fd >= 0) {
        g_mock.closes++;
    }
    sock->fd = -1;
}

uint64_t zw_plat_now_ms(void) { return g_mock.now_ms; }

void zw_plat_sleep_ms(uint32_t ms) { g_mock.now_ms += ms; }

zw_result_t zw_plat_random(uint8_t *buf, size_t len) {
    for (size_t i = 0; i < len; i++) {
        buf[i] = (uint8_t)(0x40u + g_mock.rnd++);
    }
    return ZW_OK;
}
