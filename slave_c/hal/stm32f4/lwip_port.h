/* lwip_port.h - the lwIP socket API subset zw_platform_lwip.c uses.
 *
 * With lwIP in the build (-DOM_HAVE_LWIP, lwIP's include dirs and lwipopts.h with
 * LWIP_SOCKET=1, LWIP_SOCKET_POLL=1, LWIP_SO_RCVTIMEO optional), lwIP's own header is used.
 * Without it (CI, a board bring-up without Ethernet) the declarations below stand in, and
 * lwip_stub.c implements them as "no network": the firmware then runs, keeps its motor idle and
 * keeps retrying the connection. The constants match lwIP 2.1's sockets.h.
 */
#ifndef OMNI_LWIP_PORT_H
#define OMNI_LWIP_PORT_H

#if defined(OM_HAVE_LWIP)
#include "lwip/errno.h"
#include "lwip/inet.h"
#include "lwip/sockets.h"
#else
#include <stddef.h>
#include <stdint.h>

typedef uint32_t socklen_t;
typedef long ssize_t;
struct in_addr {
    uint32_t s_addr; /* network byte order */
};
struct sockaddr {
    uint8_t sa_len;
    uint8_t sa_family;
    char sa_data[14];
};
struct sockaddr_in {
    uint8_t sin_len;
    uint8_t sin_family;
    uint16_t sin_port; /* network byte order */
    struct in_addr sin_addr;
    char sin_zero[8];
};
struct pollfd {
    int fd;
    short events;
    short revents;
};
typedef unsigned int nfds_t;

#define AF_INET 2
#define SOCK_STREAM 1
#define IPPROTO_TCP 6
#define TCP_NODELAY 0x01
#define SOL_SOCKET 0xfff
#define SO_ERROR 0x1007
#define F_GETFL 3
#define F_SETFL 4
#define O_NONBLOCK 1
#define MSG_DONTWAIT 0x08
#define POLLIN 0x1
#define POLLOUT 0x2
#define POLLERR 0x4
#define POLLNVAL 0x8
#define POLLHUP 0x200
#define EINPROGRESS 115
#define EWOULDBLOCK 11
#define EAGAIN 11
#define EINTR 4

int lwip_socket(int domain, int type, int protocol);
int lwip_connect(int s, const struct sockaddr *name, socklen_t namelen);
ssize_t lwip_send(int s, const void *dataptr, size_t size, int flags);
ssize_t lwip_recv(int s, void *mem, size_t len, int flags);
int lwip_close(int s);
int lwip_fcntl(int s, int cmd, int val);
int lwip_setsockopt(int s, int level, int optname, const void *optval, socklen_t optlen);
int lwip_getsockopt(int s, int level, int optname, void *optval, socklen_t *optlen);
int lwip_poll(struct pollfd *fds, nfds_t nfds, int timeout);
int lwip_port_errno(void); /* errno of the last failed lwip_* call */
#endif

#endif /* OMNI_LWIP_PORT_H */
