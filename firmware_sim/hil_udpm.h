/* The loop's own LCM transport for plant and controller: LCM's UDP multicast wire format (short
 * messages, "LC02": magic, sequence number, channel, payload), so that lcm-logger and the Python
 * side read and write the same traffic, but on one socket read directly, without LCM's receive
 * thread and its notify pipe, and with a kernel socket filter that drops the other channel (the
 * sender's own messages come back over the loopback, for every process on the port).
 *
 * At 10 kHz LCM's path cost a context switch per message and process (receive thread, pipe, main
 * thread), for every message on the port, each process's own included: the two loop processes
 * saturated their CPU (100% busy, two thirds of it in the kernel) and the kernel's starvation guard
 * then held them for 50 ms. Here a message wakes only the process it is for, and the plant, which
 * never blocks on its socket, wakes for none.
 *
 * No allocation: one static send buffer per process. Group and port are LCM's defaults, the URL of
 * scdd.loop.hil.LCM_URL (ttl 0). */
#ifndef SCDD_HIL_UDPM_H
#define SCDD_HIL_UDPM_H

#include <arpa/inet.h>
#include <linux/filter.h>
#include <netinet/in.h>
#include <sys/socket.h>

#define UDPM_GROUP "239.255.76.67"
#define UDPM_PORT 7667
#define UDPM_MAGIC 0x4c433032u /* "LC02": a message in one datagram */
#define UDPM_RCVBUF (8 * 1024 * 1024)
#define UDPM_MAX 1400 /* LCM's short-message limit */

typedef struct {
    int fd;
    struct sockaddr_in dest;
    uint32_t seq;
    unsigned char send_buf[UDPM_MAX + 64];
} udpm_t;

/* Join the group on the port; only messages of channel `keep` (told from `drop` by the byte at
 * `at` of their names) reach this socket. 0, or -1 with the reason in err. */
static int udpm_open(udpm_t *u, const char *keep, const char *drop, char *err, size_t n)
{
    int one = 1, size = UDPM_RCVBUF, at = 0;
    unsigned char ttl = 0, loop = 1;
    struct sockaddr_in addr;
    struct ip_mreq mreq;
    while (keep[at] && keep[at] == drop[at]) {
        ++at;
    }
    memset(u, 0, sizeof *u);
    u->fd = socket(AF_INET, SOCK_DGRAM, 0);
    if (u->fd < 0) {
        snprintf(err, n, "socket: %s", strerror(errno));
        return -1;
    }
    memset(&addr, 0, sizeof addr);
    addr.sin_family = AF_INET;
    addr.sin_port = htons(UDPM_PORT);
    addr.sin_addr.s_addr = htonl(INADDR_ANY);
    u->dest = addr;
    inet_pton(AF_INET, UDPM_GROUP, &u->dest.sin_addr);
    mreq.imr_multiaddr = u->dest.sin_addr;
    mreq.imr_interface.s_addr = htonl(INADDR_ANY);
    /* SO_RCVBUFFORCE passes net.core.rmem_max where permitted (CAP_NET_ADMIN), else SO_RCVBUF */
    if (setsockopt(u->fd, SOL_SOCKET, SO_RCVBUFFORCE, &size, sizeof size) != 0) {
        setsockopt(u->fd, SOL_SOCKET, SO_RCVBUF, &size, sizeof size);
    }
    {
        /* classic BPF on the datagram from its UDP header: byte 8 on is LCM's header, the channel
         * name starts at 16. Drop LC02 messages of the other channel; keep everything else (the
         * receiver checks magic and channel again) */
        struct sock_filter code[] = {
            BPF_STMT(BPF_LD | BPF_W | BPF_ABS, 8),
            BPF_JUMP(BPF_JMP | BPF_JEQ | BPF_K, UDPM_MAGIC, 0, 3),
            BPF_STMT(BPF_LD | BPF_B | BPF_ABS, (unsigned)(16 + at)),
            BPF_JUMP(BPF_JMP | BPF_JEQ | BPF_K, (unsigned char)drop[at], 0, 1),
            BPF_STMT(BPF_RET | BPF_K, 0),
            BPF_STMT(BPF_RET | BPF_K, 0xffffffffu),
        };
        struct sock_fprog prog;
        prog.len = (unsigned short)(sizeof code / sizeof code[0]);
        prog.filter = code;
        if (keep[at] == drop[at] || setsockopt(u->fd, SOL_SOCKET, SO_ATTACH_FILTER, &prog, sizeof prog) != 0) {
            snprintf(err, n, "socket filter: %s", keep[at] == drop[at] ? "channels not distinct" : strerror(errno));
            return -1;
        }
    }
    if (setsockopt(u->fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one) != 0 ||
        bind(u->fd, (struct sockaddr *)&addr, sizeof addr) != 0 ||
        setsockopt(u->fd, IPPROTO_IP, IP_ADD_MEMBERSHIP, &mreq, sizeof mreq) != 0 ||
        setsockopt(u->fd, IPPROTO_IP, IP_MULTICAST_TTL, &ttl, sizeof ttl) != 0 ||
        setsockopt(u->fd, IPPROTO_IP, IP_MULTICAST_LOOP, &loop, sizeof loop) != 0) {
        snprintf(err, n, "multicast %s:%d: %s", UDPM_GROUP, UDPM_PORT, strerror(errno));
        return -1;
    }
    return 0;
}

/* One message on `channel`; 0, or -1 (too long, or the send failed) */
static int udpm_publish(udpm_t *u, const char *channel, const void *data, int len)
{
    const size_t cl = strlen(channel) + 1;
    uint32_t w;
    if (len < 0 || 8 + cl + (size_t)len > UDPM_MAX) {
        return -1;
    }
    w = htonl(UDPM_MAGIC);
    memcpy(u->send_buf, &w, 4);
    w = htonl(u->seq++);
    memcpy(u->send_buf + 4, &w, 4);
    memcpy(u->send_buf + 8, channel, cl);
    memcpy(u->send_buf + 8 + cl, data, (size_t)len);
    return sendto(u->fd, u->send_buf, 8 + cl + (size_t)len, 0, (const struct sockaddr *)&u->dest,
                  sizeof u->dest) == (ssize_t)(8 + cl + (size_t)len) ? 0 : -1;
}

/* The next datagram without blocking, into buf (cap bytes): the payload's length and *payload;
 * -1 when none is pending; -2 for a datagram that is not an LC02 message of `channel` (ignored) */
static int udpm_next(udpm_t *u, const char *channel, unsigned char *buf, int cap, const unsigned char **payload)
{
    const size_t cl = strlen(channel) + 1;
    uint32_t w = 0;
    const ssize_t got = recv(u->fd, buf, (size_t)cap, MSG_DONTWAIT);
    if (got < 0) {
        return -1;
    }
    if (got >= 4) {
        memcpy(&w, buf, 4);
    }
    if (got < (ssize_t)(8 + cl) || ntohl(w) != UDPM_MAGIC || memcmp(buf + 8, channel, cl) != 0) {
        return -2;
    }
    *payload = buf + 8 + cl;
    return (int)(got - (ssize_t)(8 + cl));
}

#endif
