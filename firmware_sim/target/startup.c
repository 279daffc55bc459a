/* Startup of the emulated Cortex-M4F (QEMU mps2-an386): vector table, reset (copy .data, zero
 * .bss, enable the FPU, MPU stack guard, SysTick), main on the process stack (PSP) so that the
 * fault handlers keep a stack of their own (MSP), and fault handlers that report over
 * semihosting and exit with a nonzero status. */
#include <stdint.h>

#include "scdd_target.h"

/* symbols of the linker script */
extern uint32_t __data_start[], __data_end[], __data_load[], __bss_start[], __bss_end[];
extern uint32_t __stack_guard[], __stack_bottom[], __stack_top[], __handler_stack_top[];

int main(void);

/* system control registers */
#define REG(a) (*(volatile uint32_t *)(a))
#define ICSR REG(0xE000ED04u)
#define CCR REG(0xE000ED14u)
#define SHPR3 REG(0xE000ED20u)
#define SHCSR REG(0xE000ED24u)
#define CFSR REG(0xE000ED28u)
#define HFSR REG(0xE000ED2Cu)
#define MMFAR REG(0xE000ED34u)
#define BFAR REG(0xE000ED38u)
#define CPACR REG(0xE000ED88u)
#define MPU_CTRL REG(0xE000ED94u)
#define MPU_RNR REG(0xE000ED98u)
#define MPU_RBAR REG(0xE000ED9Cu)
#define MPU_RASR REG(0xE000EDA0u)
#define SYST_CSR REG(0xE000E010u)
#define SYST_RVR REG(0xE000E014u)
#define SYST_CVR REG(0xE000E018u)

#define STACK_PATTERN 0x5CDD5CDDu
#define GUARD_WORDS 16u

/* SysTick wraps (every 2^24 processor clock ticks) */
static volatile uint32_t systick_wraps;
/* lowest main-stack address written, as far as the scans saw */
uint32_t tgt_deepest;

void Reset_Handler(void);
void tgt_fault_report(const uint32_t *frame, uint32_t exc_return, uint32_t which);
void tgt_start(void);
void tgt_run_main(void);

static void systick_handler(void)
{
    systick_wraps++;
}

/* fault entry: pass the stacked frame (MSP or PSP by EXC_RETURN bit 2), EXC_RETURN, the kind */
#define FAULT_ENTRY(fn, which)                                               \
    __attribute__((naked)) static void fn(void)                              \
    {                                                                        \
        __asm__ volatile("tst lr, #4\n\t"                                    \
                         "ite eq\n\t"                                        \
                         "mrseq r0, msp\n\t"                                 \
                         "mrsne r0, psp\n\t"                                 \
                         "mov r1, lr\n\t"                                    \
                         "movs r2, #" #which "\n\t"                          \
                         "b tgt_fault_report\n\t");                          \
    }
FAULT_ENTRY(nmi_handler, 0)
FAULT_ENTRY(hardfault_handler, 1)
FAULT_ENTRY(memmanage_handler, 2)
FAULT_ENTRY(busfault_handler, 3)
FAULT_ENTRY(usagefault_handler, 4)
FAULT_ENTRY(other_handler, 5)

typedef void (*tgt_handler)(void);
struct tgt_vectors {
    uint32_t *sp;
    tgt_handler fn[15 + 32];
};

/* system exceptions 1..15, then the board's 32 interrupts (none is used) */
__attribute__((section(".vectors"), used)) static const struct tgt_vectors vectors = {
    __handler_stack_top,
    {Reset_Handler, nmi_handler, hardfault_handler, memmanage_handler, busfault_handler,
     usagefault_handler, other_handler, other_handler, other_handler, other_handler,
     other_handler, other_handler, other_handler, other_handler, systick_handler,
     other_handler, other_handler, other_handler, other_handler, other_handler, other_handler,
     other_handler, other_handler, other_handler, other_handler, other_handler, other_handler,
     other_handler, other_handler, other_handler, other_handler, other_handler, other_handler,
     other_handler, other_handler, other_handler, other_handler, other_handler, other_handler,
     other_handler, other_handler, other_handler, other_handler, other_handler, other_handler,
     other_handler, other_handler}};

/* reset on the handler stack (MSP): set up, then main on the process stack (PSP) */
__attribute__((naked)) void Reset_Handler(void)
{
    __asm__ volatile("bl tgt_start\n\t"
                     "ldr r0, =__stack_top\n\t"
                     "msr psp, r0\n\t"
                     "movs r0, #2\n\t"
                     "msr control, r0\n\t"
                     "isb\n\t"
                     "bl tgt_run_main\n\t"
                     "b .\n\t"
                     ".ltorg\n\t");
}

/* no floating point in here: the FPU is off until CPACR is written */
void tgt_start(void)
{
    uint32_t *s = __data_load, *d = __data_start;
    while (d < __data_end)
        *d++ = *s++;
    for (d = __bss_start; d < __bss_end; d++)
        *d = 0;
    /* full access to CP10 and CP11 (the FPU) */
    CPACR |= 0xFu << 20;
    __asm__ volatile("dsb\n\tisb" ::: "memory");
    /* MemManage, BusFault and UsageFault get their own handlers; divide by zero traps */
    SHCSR |= (1u << 16) | (1u << 17) | (1u << 18);
    CCR |= 1u << 4;
    /* paint the whole main stack */
    for (d = __stack_bottom; d < __stack_top; d++)
        *d = STACK_PATTERN;
    tgt_deepest = (uint32_t)__stack_top;
    /* MPU region 0: the guard below the main stack, no access; default map elsewhere */
    MPU_RNR = 0;
    MPU_RBAR = (uint32_t)__stack_guard;
    MPU_RASR = (1u << 28) | ((uint32_t)(31 - __builtin_clz((uint32_t)__stack_bottom -
                                                          (uint32_t)__stack_guard) - 1) << 1) | 1u;
    MPU_CTRL = (1u << 2) | 1u;
    __asm__ volatile("dsb\n\tisb" ::: "memory");
    /* SysTick on the processor clock, full 24-bit period, wrap interrupt at lowest priority */
    SHPR3 = (SHPR3 & 0x00FFFFFFu) | 0xF0000000u;
    SYST_RVR = 0xFFFFFFu;
    SYST_CVR = 0;
    SYST_CSR = 7u;
    /* the first reload (a count of 0 at enable is not a wrap) */
    while (SYST_CVR == 0) {
    }
}

void tgt_run_main(void)
{
    int rc = main();
    tgt_stack_check();
    tgt_exit(rc);
}

uint64_t tgt_ticks(void)
{
    uint32_t w1, w2, v, pend;
    do {
        w1 = systick_wraps;
        v = SYST_CVR;
        pend = ICSR & (1u << 26);
        w2 = systick_wraps;
    } while (w1 != w2);
    /* reloaded, but the wrap interrupt not yet taken */
    if (pend && v > 0x800000u)
        w1++;
    return ((uint64_t)w1 << 24) + (0xFFFFFFu - v);
}

/* lowest written main-stack word (scan up from the bottom, at most to the caller's sp), and
 * painting below the caller's sp: leaf code that itself touches no stack */
__attribute__((naked)) uint32_t tgt_stack_paint(void)
{
    __asm__ volatile("ldr r0, =__stack_bottom\n\t"
                     "ldr r2, =0x5CDD5CDD\n\t"
                     "mov r1, sp\n\t"
                     "1: cmp r0, r1\n\t"
                     "bhs 2f\n\t"
                     "ldr r3, [r0]\n\t"
                     "cmp r3, r2\n\t"
                     "bne 2f\n\t"
                     "adds r0, r0, #4\n\t"
                     "b 1b\n\t"
                     "2: ldr r3, =tgt_deepest\n\t"
                     "ldr r12, [r3]\n\t"
                     "cmp r0, r12\n\t"
                     "it lo\n\t"
                     "strlo r0, [r3]\n\t"
                     "ldr r0, =__stack_bottom\n\t"
                     "3: cmp r0, r1\n\t"
                     "bhs 4f\n\t"
                     "str r2, [r0], #4\n\t"
                     "b 3b\n\t"
                     "4: mov r0, r1\n\t"
                     "bx lr\n\t"
                     ".ltorg\n\t");
}

/* r0 = sp of the paint: bytes written below it since, and the deepest point updated */
__attribute__((naked)) uint32_t tgt_stack_used(__attribute__((unused)) uint32_t sp)
{
    __asm__ volatile("mov r1, r0\n\t"
                     "ldr r0, =__stack_bottom\n\t"
                     "ldr r2, =0x5CDD5CDD\n\t"
                     "1: cmp r0, r1\n\t"
                     "bhs 2f\n\t"
                     "ldr r3, [r0]\n\t"
                     "cmp r3, r2\n\t"
                     "bne 2f\n\t"
                     "adds r0, r0, #4\n\t"
                     "b 1b\n\t"
                     "2: ldr r3, =tgt_deepest\n\t"
                     "ldr r2, [r3]\n\t"
                     "cmp r0, r2\n\t"
                     "it lo\n\t"
                     "strlo r0, [r3]\n\t"
                     "subs r0, r1, r0\n\t"
                     "bx lr\n\t"
                     ".ltorg\n\t");
}

uint32_t tgt_stack_size(void)
{
    return (uint32_t)__stack_top - (uint32_t)__stack_bottom;
}

uint32_t tgt_stack_high_water(void)
{
    uint32_t *w = __stack_bottom;
    while (w < __stack_top && *w == STACK_PATTERN)
        w++;
    if ((uint32_t)w < tgt_deepest)
        tgt_deepest = (uint32_t)w;
    return (uint32_t)__stack_top - tgt_deepest;
}

void tgt_stack_check(void)
{
    uint32_t k;
    for (k = 0; k < GUARD_WORDS; k++)
        if (__stack_bottom[k] != STACK_PATTERN) {
            tgt_puts("FAULT stack overflow: the lowest words of the main stack were written (stack ");
            tgt_put_u64(tgt_stack_size());
            tgt_puts(" bytes)\n");
            tgt_exit(TGT_EXIT_STACK_OVERFLOW);
        }
}

__attribute__((naked)) void tgt_known_loop(__attribute__((unused)) uint32_t n)
{
    __asm__ volatile("1: subs r0, r0, #1\n\t"
                     "bne 1b\n\t"
                     "bx lr\n\t");
}

static void put_field(const char *name, uint32_t v)
{
    tgt_puts(name);
    tgt_put_hex32(v);
}

static int in_main_stack(uint32_t a)
{
    return a >= (uint32_t)__stack_bottom && a + 32u <= (uint32_t)__stack_top;
}

static int in_handler_stack(uint32_t a)
{
    return a >= (uint32_t)__stack_top && a + 32u <= (uint32_t)__handler_stack_top;
}

void tgt_fault_report(const uint32_t *frame, uint32_t exc_return, uint32_t which)
{
    static const char *const names[] = {"NMI", "HardFault", "MemManage", "BusFault", "UsageFault",
                                        "unexpected exception"};
    uint32_t cfsr = CFSR, hfsr = HFSR, mmfar = MMFAR, bfar = BFAR, ipsr, f = (uint32_t)frame;
    uint32_t guard = (uint32_t)__stack_guard, bottom = (uint32_t)__stack_bottom;
    /* MSTKERR/STKERR: the exception frame did not fit; DACCVIOL in the guard: a push or a store */
    int overflow = (cfsr & ((1u << 4) | (1u << 12))) != 0 ||
                   ((cfsr & (1u << 7)) && (cfsr & (1u << 1)) && mmfar >= guard && mmfar < bottom);
    __asm__ volatile("mrs %0, ipsr" : "=r"(ipsr));
    tgt_puts("FAULT ");
    tgt_puts(overflow ? "stack overflow" : names[which < 5 ? which : 5]);
    if (overflow)
        tgt_puts(which == 2 ? " (MPU guard, MemManage)" : " (HardFault)");
    if (in_main_stack(f) || in_handler_stack(f)) {
        put_field(" pc=", frame[6]);
        put_field(" lr=", frame[5]);
    }
    put_field(" sp=", f);
    put_field(" exc_return=", exc_return);
    put_field(" ipsr=", ipsr);
    put_field(" cfsr=", cfsr);
    put_field(" hfsr=", hfsr);
    if (cfsr & (1u << 7))
        put_field(" mmfar=", mmfar);
    if (cfsr & (1u << 15))
        put_field(" bfar=", bfar);
    /* the cause, decoded */
    if (cfsr & (1u << 0))
        tgt_puts(" (instruction access violation)");
    if (cfsr & (1u << 1))
        tgt_puts(" (data access violation)");
    if (cfsr & (1u << 8))
        tgt_puts(" (instruction bus error)");
    if (cfsr & (1u << 9))
        tgt_puts(" (precise data bus error)");
    if (cfsr & (1u << 10))
        tgt_puts(" (imprecise data bus error)");
    if (cfsr & (1u << 16))
        tgt_puts(" (undefined instruction)");
    if (cfsr & (1u << 17))
        tgt_puts(" (invalid state)");
    if (cfsr & (1u << 18))
        tgt_puts(" (invalid exception return)");
    if (cfsr & (1u << 19))
        tgt_puts(" (no coprocessor)");
    if (cfsr & (1u << 24))
        tgt_puts(" (unaligned access)");
    if (cfsr & (1u << 25))
        tgt_puts(" (divide by zero)");
    if (hfsr & (1u << 30))
        tgt_puts(" (escalated to HardFault)");
    tgt_puts("\n");
    tgt_exit(overflow ? TGT_EXIT_STACK_OVERFLOW : TGT_EXIT_FAULT);
}
