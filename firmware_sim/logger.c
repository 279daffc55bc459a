/* scdd logger: every LC02 message on the loop's multicast port into an LCM log file (the format of
 * lcm-logger: sync word, event number, receive time, channel and data lengths, channel, data).
 *
 * It replaces lcm-logger in the loop because of how it wakes. lcm-logger hands every message from
 * LCM's receive thread to its main thread (a pipe) and on to a writer thread (a queue): at 10 kHz,
 * 20000 messages a second took 120% of a CPU on this machine's two, and each send woke it across
 * CPUs. This one sleeps on a timer (every LOG_PERIOD_US) and drains its socket in batches
 * (recvmmsg); nobody waits on the socket, so a sender wakes no one; the kernel's count of datagrams
 * the socket dropped (SO_RXQ_OVFL) goes into its statistics, so a loss is counted, never silent.
 *
 * No allocation: static batch and file buffers; the file is written every 10 ms (a killed logger
 * loses at most that; an 8 MiB socket buffer holds the traffic of a write that waits for the disk).
 * SIGINT or SIGTERM: a last drain, the file flushed, statistics written, exit 0. */
#define _GNU_SOURCE /* recvmmsg, sched_setaffinity */
#include <arpa/inet.h>
#include <errno.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <sched.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include "hil_rt.h"

#define LOG_GROUP "239.255.76.67" /* LCM's default group and port, as hil_udpm.h */
#define LOG_PORT 7667
#define LOG_MAGIC 0x4c433032u
#define LOG_SYNC 0xEDA1DA01u
#define LOG_PERIOD_US 1000
#define BATCH 256
#define DGRAM 1500
#define FILE_BUF (4 * 1024 * 1024)
#define FLUSH_AT (1024 * 1024)
#define FLUSH_EVERY 10 /* drains: what a killed logger loses is at most its last 10 ms */

static volatile sig_atomic_t stop_flag = 0;
static void on_signal(int s)
{
    (void)s;
    stop_flag = 1;
}

static unsigned char dgrams[BATCH][DGRAM];
static char ctrl[BATCH][CMSG_SPACE(sizeof(uint32_t))];
static struct mmsghdr msgs[BATCH];
static struct iovec iovs[BATCH];
static unsigned char fbuf[FILE_BUF];
static size_t fused = 0;
static int64_t event_num = 0;
static long n_events = 0, n_ignored = 0, n_write_err = 0;
static uint32_t dropped = 0; /* the socket's drop counter (SO_RXQ_OVFL), cumulative */

static void put_be32(unsigned char *p, uint32_t v)
{
    p[0] = (unsigned char)(v >> 24);
    p[1] = (unsigned char)(v >> 16);
    p[2] = (unsigned char)(v >> 8);
    p[3] = (unsigned char)v;
}

static void put_be64(unsigned char *p, uint64_t v)
{
    put_be32(p, (uint32_t)(v >> 32));
    put_be32(p + 4, (uint32_t)v);
}

static void flush_file(int fd)
{
    size_t done = 0;
    while (done < fused) {
        const ssize_t w = write(fd, fbuf + done, fused - done);
        if (w < 0) {
            if (errno == EINTR) continue;
            ++n_write_err;
            break;
        }
        done += (size_t)w;
    }
    fused = 0;
}

/* one datagram as a log event; -1 when it is not an LC02 message */
static int log_event(int fd, const unsigned char *d, size_t n, int64_t utime)
{
    size_t cl;
    const unsigned char *end;
    uint32_t magic;
    if (n < 9) return -1;
    magic = ((uint32_t)d[0] << 24) | ((uint32_t)d[1] << 16) | ((uint32_t)d[2] << 8) | d[3];
    if (magic != LOG_MAGIC) return -1;
    end = memchr(d + 8, 0, n - 8);
    if (!end) return -1;
    cl = (size_t)(end - (d + 8));
    if (fused + 28 + n > FILE_BUF) flush_file(fd);
    put_be32(fbuf + fused, LOG_SYNC);
    put_be64(fbuf + fused + 4, (uint64_t)event_num++);
    put_be64(fbuf + fused + 12, (uint64_t)utime);
    put_be32(fbuf + fused + 20, (uint32_t)cl);
    put_be32(fbuf + fused + 24, (uint32_t)(n - 8 - cl - 1));
    memcpy(fbuf + fused + 28, d + 8, cl);
    memcpy(fbuf + fused + 28 + cl, end + 1, n - 8 - cl - 1);
    fused += 28 + n - 9;
    ++n_events;
    return 0;
}

static void drain(int sock, int fd)
{
    for (;;) {
        int k, got;
        struct timespec now;
        int64_t utime;
        for (k = 0; k < BATCH; ++k) {
            iovs[k].iov_base = dgrams[k];
            iovs[k].iov_len = DGRAM;
            memset(&msgs[k].msg_hdr, 0, sizeof msgs[k].msg_hdr);
            msgs[k].msg_hdr.msg_iov = &iovs[k];
            msgs[k].msg_hdr.msg_iovlen = 1;
            msgs[k].msg_hdr.msg_control = ctrl[k];
            msgs[k].msg_hdr.msg_controllen = sizeof ctrl[k];
        }
        got = recvmmsg(sock, msgs, BATCH, MSG_DONTWAIT, NULL);
        if (got <= 0) return;
        clock_gettime(CLOCK_REALTIME, &now);
        utime = (int64_t)now.tv_sec * 1000000 + now.tv_nsec / 1000;
        for (k = 0; k < got; ++k) {
            struct cmsghdr *c;
            for (c = CMSG_FIRSTHDR(&msgs[k].msg_hdr); c; c = CMSG_NXTHDR(&msgs[k].msg_hdr, c)) {
                if (c->cmsg_level == SOL_SOCKET && c->cmsg_type == SO_RXQ_OVFL) {
                    memcpy(&dropped, CMSG_DATA(c), sizeof dropped);
                }
            }
            if (log_event(fd, dgrams[k], msgs[k].msg_len, utime) != 0) ++n_ignored;
        }
        if (fused >= FLUSH_AT) flush_file(fd);
        if (got < BATCH) return;
    }
}

int main(int argc, char **argv)
{
    const char *path = NULL, *stats = NULL;
    int i, prio = 0, cpu = -1, sock, fd, one = 1, size = 8 * 1024 * 1024;
    char note[512];
    struct sockaddr_in addr;
    struct ip_mreq mreq;
    int64_t next;
    long n_drains = 0;
    struct timespec t;
    for (i = 1; i + 1 < argc; i += 2) {
        if (!strcmp(argv[i], "-f")) path = argv[i + 1];
        else if (!strcmp(argv[i], "--stats")) stats = argv[i + 1];
        else if (!strcmp(argv[i], "--rt-priority")) prio = atoi(argv[i + 1]);
        else if (!strcmp(argv[i], "--cpu")) cpu = atoi(argv[i + 1]);
        else {
            fprintf(stderr, "logger: unknown option %s\n", argv[i]);
            return 2;
        }
    }
    if (!path || prio < 0 || prio > 99) {
        fprintf(stderr, "logger: -f FILE is required, --rt-priority in 0..99\n");
        return 2;
    }
    rt_setup(prio, cpu, note, sizeof note);
    printf("logger: %s\n", note);
    fflush(stdout);
    sock = socket(AF_INET, SOCK_DGRAM, 0);
    memset(&addr, 0, sizeof addr);
    addr.sin_family = AF_INET;
    addr.sin_port = htons(LOG_PORT);
    addr.sin_addr.s_addr = htonl(INADDR_ANY);
    inet_pton(AF_INET, LOG_GROUP, &mreq.imr_multiaddr);
    mreq.imr_interface.s_addr = htonl(INADDR_ANY);
    if (setsockopt(sock, SOL_SOCKET, SO_RCVBUFFORCE, &size, sizeof size) != 0) {
        setsockopt(sock, SOL_SOCKET, SO_RCVBUF, &size, sizeof size);
    }
    if (sock < 0 || setsockopt(sock, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one) != 0 ||
        setsockopt(sock, SOL_SOCKET, SO_RXQ_OVFL, &one, sizeof one) != 0 ||
        bind(sock, (struct sockaddr *)&addr, sizeof addr) != 0 ||
        setsockopt(sock, IPPROTO_IP, IP_ADD_MEMBERSHIP, &mreq, sizeof mreq) != 0) {
        fprintf(stderr, "logger: multicast %s:%d: %s\n", LOG_GROUP, LOG_PORT, strerror(errno));
        return 1;
    }
    fd = open(path, O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC | O_NOFOLLOW, 0644);
    if (fd < 0) {
        fprintf(stderr, "logger: %s: %s\n", path, strerror(errno));
        return 1;
    }
    signal(SIGTERM, on_signal);
    signal(SIGINT, on_signal);
    clock_gettime(CLOCK_MONOTONIC, &t);
    next = (int64_t)t.tv_sec * 1000000000LL + t.tv_nsec;
    while (!stop_flag) {
        next += LOG_PERIOD_US * 1000LL;
        t.tv_sec = (time_t)(next / 1000000000LL);
        t.tv_nsec = (long)(next % 1000000000LL);
        clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &t, NULL);
        {
            struct timespec now;
            int64_t n;
            clock_gettime(CLOCK_MONOTONIC, &now);
            n = (int64_t)now.tv_sec * 1000000000LL + now.tv_nsec;
            if (n > next) next = n; /* held up: no burst of catch-up wake-ups */
        }
        drain(sock, fd);
        if (++n_drains % FLUSH_EVERY == 0) flush_file(fd);
    }
    drain(sock, fd);
    flush_file(fd);
    close(fd);
    if (stats) {
        FILE *f = fopen(stats, "w");
        if (!f) return 1;
        fprintf(f, "{\"events\": %ld, \"ignored_datagrams\": %ld, \"dropped_datagrams\": %lu, \"write_errors\": %ld, "
                   "\"rt\": \"%s\"}\n", n_events, n_ignored, (unsigned long)dropped, n_write_err, note);
        fclose(f);
    }
    return n_write_err ? 1 : 0;
}
