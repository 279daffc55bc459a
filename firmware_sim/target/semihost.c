/* Semihosting (bkpt 0xab): line-buffered text output by SYS_WRITE0 and the exit status by
 * SYS_EXIT_EXTENDED, with number formatting of its own (no stdio, no heap). */
#include <stdint.h>
#include <string.h>

#include "scdd_target.h"

#define SYS_WRITE0 0x04u
#define SYS_EXIT 0x18u
#define SYS_EXIT_EXTENDED 0x20u
#define ADP_STOPPED_APPLICATION_EXIT 0x20026u
#define ADP_STOPPED_RUNTIME_ERROR 0x20023u

static char line[256];
static unsigned line_len;

static uint32_t semihost(uint32_t op, const void *arg)
{
    register uint32_t r0 __asm__("r0") = op;
    register const void *r1 __asm__("r1") = arg;
    __asm__ volatile("bkpt 0xab" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

void tgt_flush(void)
{
    if (line_len == 0)
        return;
    line[line_len] = '\0';
    semihost(SYS_WRITE0, line);
    line_len = 0;
}

void tgt_putc(char c)
{
    line[line_len++] = c;
    if (c == '\n' || line_len == sizeof line - 1)
        tgt_flush();
}

void tgt_puts(const char *s)
{
    while (*s)
        tgt_putc(*s++);
}

void tgt_put_u64(uint64_t x)
{
    char buf[21];
    int n = 0;
    do {
        buf[n++] = (char)('0' + (int)(x % 10u));
        x /= 10u;
    } while (x);
    while (n)
        tgt_putc(buf[--n]);
}

void tgt_put_i32(int32_t x)
{
    if (x < 0) {
        tgt_putc('-');
        tgt_put_u64((uint64_t)(-(int64_t)x));
    } else {
        tgt_put_u64((uint64_t)x);
    }
}

static void put_hex(uint64_t x, int digits)
{
    static const char hex[] = "0123456789abcdef";
    int k;
    for (k = digits - 1; k >= 0; k--)
        tgt_putc(hex[(x >> (4 * k)) & 0xFu]);
}

void tgt_put_hex32(uint32_t x)
{
    tgt_puts("0x");
    put_hex(x, 8);
}

void tgt_put_hex64(uint64_t x)
{
    put_hex(x, 16);
}

void tgt_put_double_bits(double x)
{
    uint64_t b;
    memcpy(&b, &x, sizeof b);
    put_hex(b, 16);
}

void tgt_exit(int code)
{
    /* reason and status: the status reaches the host as the emulator's exit status */
    uint32_t block[2];
    tgt_flush();
    block[0] = ADP_STOPPED_APPLICATION_EXIT;
    block[1] = (uint32_t)code;
    semihost(SYS_EXIT_EXTENDED, block);
    /* an emulator without SYS_EXIT_EXTENDED: plain SYS_EXIT (status 0 or 1 only) */
    semihost(SYS_EXIT, (const void *)(uintptr_t)(code == 0 ? ADP_STOPPED_APPLICATION_EXIT
                                                          : ADP_STOPPED_RUNTIME_ERROR));
    for (;;) {
    }
}
