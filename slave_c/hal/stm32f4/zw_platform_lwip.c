/* zw_platform_lwip.c - zw's platform contract (zw_platform.h) on lwIP's BSD socket API.
 *
 * Without an RTOS, lwIP must be polled: every wait below calls om_board_net_poll() between
 * non-blocking lwip_poll() checks. Host names are not resolved (numeric IPv4 only): the endpoint
 * is baked into the image; add lwip_getaddrinfo here when DNS is wanted.
 */
#include <string.h>

#include "lwip_port.h"
#include "om_board.h"
#include "omni/zw_platform.h"
#include "stm32f4_regs.h"

#if defined(OM_HAVE_LWIP)
#define OM_LWIP_ERRNO() errno
#else
#define OM_LWIP_ERRNO() lwip_port_errno()
#endif

/* Parse dotted-quad IPv4 into network byte order. */
static int om_parse_ipv4(const char *s, uint32_t *out) {
    uint32_t v = 0;
    for (int part = 0; part < 4; part++) {
        uint32_t n = 0;
        int digits = 0;
        while (*s >= '0' && *s <= '9' && digits < 4) {
            n = n * 10u + (uint32_t)(*s++ - '0');
            digits++;
        }
        if (digits == 0 || n > 255u || (part < 3 && *s++ != '.')) {
            return -1;
        }
        v = (v << 8) | n;
    }
    if (*s != '\0') {
        return -1;
    }
    /* big-endian bytes in memory, whatever the CPU order */
    const uint8_t b[4] = {(uint8_t)(v >> 24), (uint8_t)(v >> 16), (uint8_t)(v >> 8), (uint8_t)v};
    memcpy(out, b, sizeof b);
    return 0;
}

/* Wait until fd is ready for events, polling the stack; returns revents or 0 on timeout. */
static short om_wait(int fd, short events, uint32_t timeout_ms) {
    const uint64_t end = om_board_now_ms() + timeout_ms;
    for (;;) {
        struct pollfd p = {fd, events, 0};
        om_board_net_poll();
        if (lwip_poll(&p, 1u, 0) > 0 && p.revents != 0) {
            return p.revents;
        }
        if (om_board_now_ms() >= end) {
            return 0;
        }
    }
}

zw_result_t zw_plat_tcp_connect(zw_plat_sock_t *sock, const char *host, uint16_t port,
                                uint32_t timeout_ms) {
    sock->fd = -1;
    struct sockaddr_in sa;
    memset(&sa, 0, sizeof sa);
    if (om_parse_ipv4(host, &sa.sin_addr.s_addr) != 0) {
        return ZW_ERR_RESOLVE;
    }
    sa.sin_len = (uint8_t)sizeof sa;
    sa.sin_family = AF_INET;
    const uint8_t pb[2] = {(uint8_t)(port >> 8), (uint8_t)port};
    memcpy(&sa.sin_port, pb, sizeof pb);
    const int fd = lwip_socket(AF_INET, SOCK_STREAM, 0);
    if (fd < 0) {
        return ZW_ERR_CONNECT;
    }
    const int one = 1;
    (void)lwip_setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, (socklen_t)sizeof one);
    (void)lwip_fcntl(fd, F_SETFL, lwip_fcntl(fd, F_GETFL, 0) | O_NONBLOCK);
    if (lwip_connect(fd, (const struct sockaddr *)(const void *)&sa, (socklen_t)sizeof sa) != 0) {
        if (OM_LWIP_ERRNO() != EINPROGRESS) {
            (void)lwip_close(fd);
            return ZW_ERR_CONNECT;
        }
        const short ev = om_wait(fd, POLLOUT, timeout_ms);
        int err = 0;
        socklen_t len = (socklen_t)sizeof err;
        if (ev == 0) {
            (void)lwip_close(fd);
            return ZW_ERR_TIMEOUT;
        }
        if ((ev & (POLLERR | POLLHUP | POLLNVAL)) != 0 ||
            lwip_getsockopt(fd, SOL_SOCKET, SO_ERROR, &err, &len) != 0 || err != 0) {
            (void)lwip_close(fd);
            return ZW_ERR_CONNECT;
        }
    }
    sock->fd = fd;
    return ZW_OK;
}

zw_result_t zw_plat_serial_open(zw_plat_sock_t *sock, const char *device, uint32_t baudrate) {
    (void)device;
    (void)baudrate;
    sock->fd = -1;
    return ZW_ERR_UNSUPPORTED; /* this port's link is lwIP's TCP */
}

zw_result_t zw_plat_send(zw_plat_sock_t *sock, const uint8_t *buf, size_t len, uint32_t timeout_ms) {
    const uint64_t end = om_board_now_ms() + timeout_ms;
    while (len > 0u) {
        const ssize_t n = lwip_send(sock->fd, buf, len, MSG_DONTWAIT);
        if (n > 0) {
            buf += n;
            len -= (size_t)n;
            continue;
        }
        const int e = OM_LWIP_ERRNO();
        if (n < 0 && e != EWOULDBLOCK && e != EAGAIN && e != EINTR) {
            return ZW_ERR_IO;
        }
        const uint64_t now = om_board_now_ms();
        if (now >= end || om_wait(sock->fd, POLLOUT, (uint32_t)(end - now)) == 0) {
            return ZW_ERR_TIMEOUT;
        }
    }
    return ZW_OK;
}

zw_result_t zw_plat_recv(zw_plat_sock_t *sock, uint8_t *buf, size_t cap, uint32_t timeout_ms,
                         size_t *got) {
    *got = 0u;
    if (timeout_ms > 0u && om_wait(sock->fd, POLLIN, timeout_ms) == 0) {
        return ZW_OK;
    }
    om_board_net_poll();
    const ssize_t n = lwip_recv(sock->fd, buf, cap, MSG_DONTWAIT);
    if (n > 0) {
        *got = (size_t)n;
        return ZW_OK;
    }
    if (n == 0) {
        return ZW_ERR_PEER_CLOSED;
    }
    const int e = OM_LWIP_ERRNO();
    return (e == EWOULDBLOCK || e == EAGAIN || e == EINTR) ? ZW_OK : ZW_ERR_IO;
}

void zw_plat_close(zw_plat_sock_t *sock) {
    if (sock->fd >= 0) {
        (void)lwip_close(sock->fd);
        sock->fd = -1;
    }
}

uint64_t zw_plat_now_ms(void) {
    return om_board_now_ms();
}

void zw_plat_sleep_ms(uint32_t ms) {
    const uint64_t end = om_board_now_ms() + ms;
    while (om_board_now_ms() < end) {
        om_board_net_poll();
        __asm volatile("wfi"); /* SysTick wakes us every control period */
    }
}

zw_result_t zw_plat_random(uint8_t *buf, size_t len) {
    /* Session ids must differ between boards and boots, not be secret: the unique device id
     * mixed with the cycle counter (boot timing jitters with the network) through xorshift.
     * Boards with the RNG clocked (PLL48CK) can read RNG->DR here instead. */
    uint32_t x = OM_UID[0] ^ (OM_UID[1] * 2654435761u) ^ (OM_UID[2] * 40503u) ^ OM_DWT->CYCCNT;
    for (size_t i = 0; i < len; i++) {
        x ^= x << 13;
        x ^= x >> 17;
        x ^= x << 5;
        x += OM_DWT->CYCCNT;
        buf[i] = (uint8_t)(x >> 24);
    }
    return ZW_OK;
}
