/* Fuzz driver of the loop's message decoding as the plant and controller use it (built by
 * scdd.reliability per robot with HIL_HEADER, under AddressSanitizer + UBSan).
 *
 * usage: fuzz_messages ITERATIONS SEED
 * Inputs: random bytes of random length, valid encodings of random commands and states, and
 * those mutated (bytes flipped, truncated, extended, special doubles planted). Checked: the
 * plant's check_command (command_check.h) returns a defined verdict, takes every valid fresh
 * command built here (an oracle), and whatever it takes has finite, in-limit torques and a fresh
 * timestamp; a state that decodes encodes back to the same bytes. */
#include HIL_HEADER
#include MSG_STATE_HEADER
#include MSG_COMMAND_HEADER

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define CAT_(a, b) a##b
#define CAT(a, b) CAT_(a, b)
#define MSG(x) CAT(MSG_PREFIX, CAT(_, x))

#include "command_check.h"

static uint64_t rs;
static uint64_t nx(void)
{
    rs ^= rs << 13;
    rs ^= rs >> 7;
    rs ^= rs << 17;
    return rs;
}
static double un(void) { return (double)(nx() >> 11) * (1.0 / 9007199254740992.0); }
static double special(void)
{
    static const double v[] = {NAN, INFINITY, -INFINITY, 1e308, 4.9e-324, -0.0, 51.0, -50.0000001};
    return v[nx() % (sizeof v / sizeof v[0])];
}

static void fail(long it, const char *what)
{
    printf("VIOLATION at iteration %ld: %s\n", it, what);
    exit(1);
}

int main(int argc, char **argv)
{
    static unsigned char buf[4096], buf2[4096];
    static long verdicts[5];
    long n = argc > 1 ? atol(argv[1]) : 100000, it, state_ok = 0, state_bad = 0;
    const double limit = 50.0;
    const int64_t stale_us = 20000;
    rs = 0x2545F4914F6CDD1DULL ^ (uint64_t)(argc > 2 ? atoll(argv[2]) : 1);
    for (it = 0; it < n; ++it) {
        MSG(command) c, got;
        MSG(state) s, s2;
        int len, k, rc, mutated = 0;
        const int64_t newest = 1000 + (int64_t)(nx() % 1000000);
        const int64_t last_seq = (int64_t)(nx() % 1000) - 1;
        const int safe = (int)(nx() % 2);
        memset(&c, 0, sizeof c);
        c.utime = newest - (int64_t)(nx() % 30000);
        c.seq = last_seq + 1 + (int64_t)(nx() % 3);
        for (k = 0; k < (int)(sizeof c.tau / sizeof c.tau[0]); ++k) c.tau[k] = (2 * un() - 1) * limit * 0.99;
        len = MSG(command_encode)(buf, 0, (int)sizeof buf, &c);
        if (len <= 0) fail(it, "encode failed");
        switch (nx() % 6) {
        case 0: /* random bytes */
            len = (int)(nx() % 200);
            for (k = 0; k < len; ++k) buf[k] = (unsigned char)nx();
            mutated = 1;
            break;
        case 1: /* flipped bytes */
            for (k = 0; k < 1 + (int)(nx() % 4); ++k) buf[nx() % (uint64_t)len] ^= (unsigned char)(1u << (nx() % 8));
            mutated = 1;
            break;
        case 2: /* truncated */
            len = (int)(nx() % (uint64_t)len);
            mutated = 1;
            break;
        case 3: /* extended with garbage: decoders read their own length */
            for (k = 0; k < 16; ++k) buf[len + k] = (unsigned char)nx();
            len += 1 + (int)(nx() % 16);
            break;
        case 4: /* special torques, re-encoded */
            c.tau[nx() % (sizeof c.tau / sizeof c.tau[0])] = special();
            len = MSG(command_encode)(buf, 0, (int)sizeof buf, &c);
            mutated = 1;
            break;
        default: /* as built: must be taken (utime within the window, seq newer) */
            if (c.utime < newest - stale_us) c.utime = newest;
            len = MSG(command_encode)(buf, 0, (int)sizeof buf, &c);
            break;
        }
        rc = check_command(buf, len, (int)sizeof buf, &got, last_seq, safe, newest, stale_us, limit);
        if (rc < 0 || rc > 4) fail(it, "verdict outside the defined set");
        ++verdicts[rc];
        if (!mutated && c.utime >= newest - stale_us && rc != CMD_ACCEPTED) fail(it, "a valid fresh command refused");
        if (rc == CMD_ACCEPTED) {
            for (k = 0; k < (int)(sizeof got.tau / sizeof got.tau[0]); ++k)
                if (!isfinite(got.tau[k]) || fabs(got.tau[k]) > limit) fail(it, "accepted a bad torque");
            if (got.utime > newest || got.utime < newest - stale_us) fail(it, "accepted a stale command");
            if (got.seq <= last_seq && !safe) fail(it, "accepted an old sequence number");
        }
        /* the state decoder (the controller's side) on the same kinds of bytes */
        memset(&s, 0, sizeof s);
        s.utime = newest;
        s.seq = it;
        len = MSG(state_encode)(buf2, 0, (int)sizeof buf2, &s);
        if (nx() % 2) {
            for (k = 0; k < 1 + (int)(nx() % 4); ++k) buf2[nx() % (uint64_t)len] ^= (unsigned char)nx();
        }
        if (nx() % 3 == 0) len = (int)(nx() % (uint64_t)(len + 1));
        k = MSG(state_decode)(buf2, 0, len, &s2);
        if (k >= 0) {
            unsigned char back[4096];
            const int l2 = MSG(state_encode)(back, 0, (int)sizeof back, &s2);
            if (l2 != k || memcmp(back, buf2, (size_t)k) != 0) {
                /* NaN payloads re-encode to the same bits; anything else must round-trip */
                fail(it, "a decoded state does not encode back to its bytes");
            }
            ++state_ok;
        } else {
            ++state_bad;
        }
    }
    printf("%ld inputs: commands accepted %ld, undecodable %ld, bad value %ld, old sequence %ld, stale %ld; "
           "states decoded %ld, refused %ld\n",
           n, verdicts[0], verdicts[1], verdicts[2], verdicts[3], verdicts[4], state_ok, state_bad);
    return 0;
}
