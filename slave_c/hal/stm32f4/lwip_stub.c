/* lwip_stub.c - board stub for builds without lwIP: no network, every socket call fails.
 *
 * Linked when OM_HAVE_LWIP is not defined (CI, bring-up without Ethernet). Replace it with lwIP
 * itself plus an ethernetif for the board's PHY, and implement om_board_net_init/poll (see
 * docs/slave.md "STM32F4 port").
 */
#include "lwip_port.h"
#include "om_board.h"

#define OM_ENETDOWN 100

static int g_errno;

int lwip_port_errno(void) {
    return g_errno;
}

int lwip_socket(int domain, int type, int protocol) {
    (void)domain;
    (void)type;
    (void)protocol;
    g_errno = OM_ENETDOWN;
    return -1;
}

int lwip_connect(int s, const struct sockaddr *name, socklen_t namelen) {
    (void)s;
    (void)name;
    (void)namelen;
    g_errno = OM_ENETDOWN;
    return -1;
}

ssize_t lwip_send(int s, const void *dataptr, size_t size, int flags) {
    (void)s;
    (void)dataptr;
    (void)size;
    (void)flags;
    g_errno = OM_ENETDOWN;
    return -1;
}

ssize_t lwip_recv(int s, void *mem, size_t len, int flags) {
    (void)s;
    (void)mem;
    (void)len;
    (void)flags;
    g_errno = OM_ENETDOWN;
    return -1;
}

int lwip_close(int s) {
    (void)s;
    return 0;
}

int lwip_fcntl(int s, int cmd, int val) {
    (void)s;
    (void)cmd;
    (void)val;
    return 0;
}

int lwip_setsockopt(int s, int level, int optname, const void *optval, socklen_t optlen) {
    (void)s;
    (void)level;
    (void)optname;
    (void)optval;
    (void)optlen;
    return 0;
}

int lwip_getsockopt(int s, int level, int optname, void *optval, socklen_t *optlen) {
    (void)s;
    (void)level;
    (void)optname;
    (void)optval;
    (void)optlen;
    return -1;
}

int lwip_poll(struct pollfd *fds, nfds_t nfds, int timeout) {
    (void)fds;
    (void)nfds;
    (void)timeout;
    return 0;
}

bool om_board_net_init(void) {
    return false;
}

void om_board_net_poll(void) {}
