/* Bare-metal support for running scdd code on an emulated Cortex-M4F (QEMU mps2-an386):
 * semihosting output and exit, a 64-bit count of processor clock ticks (SysTick), stack
 * painting for the measured stack high-water mark, and a loop of known instruction count.
 * No heap and no stdio: numbers are formatted here. */
#ifndef SCDD_TARGET_H
#define SCDD_TARGET_H

#include <stdint.h>

/* exit codes of the target program (the host names them) */
#define TGT_EXIT_OK 0
#define TGT_EXIT_ERROR 1          /* a function returned an error code */
#define TGT_EXIT_FAULT 3          /* a fault handler ran */
#define TGT_EXIT_STACK_OVERFLOW 4 /* the painted guard words at the bottom of the stack changed */

/* text output over semihosting, buffered by line (flushed at '\n' and by tgt_flush) */
void tgt_puts(const char *s);
void tgt_putc(char c);
void tgt_put_u64(uint64_t x);
void tgt_put_i32(int32_t x);
void tgt_put_hex32(uint32_t x);
void tgt_put_hex64(uint64_t x);
/* the 16 hex digits of the bits of x (exact transport of a double to the host) */
void tgt_put_double_bits(double x);
void tgt_flush(void);

/* leave the emulator with this exit status (flushes the output first) */
void tgt_exit(int code);

/* processor clock ticks since reset (SysTick, 24 bits extended by its wrap interrupt) */
uint64_t tgt_ticks(void);

/* stack measurement: tgt_stack_paint fills the free main stack below the caller's stack
 * pointer with a pattern and returns that stack pointer; tgt_stack_used(sp) returns how many
 * bytes below sp were written since. tgt_stack_check exits with "FAULT stack overflow" when
 * the lowest words of the main stack were written. */
uint32_t tgt_stack_paint(void);
uint32_t tgt_stack_used(uint32_t sp);
void tgt_stack_check(void);
/* size of the main stack and its high-water mark since reset, bytes */
uint32_t tgt_stack_size(void);
uint32_t tgt_stack_high_water(void);

/* exactly 2 n + 1 instructions from its first to its last (n >= 1): the calibration loop */
void tgt_known_loop(uint32_t n);

#endif
