/* Check of the instruction count against an instruction trace: SysTick counts around a mix of
 * integer loops, single-precision FPU code and soft-float double calls of libm; the host counts
 * the traced instructions between the two calls of tgt_ticks and compares. */
#include <math.h>
#include <stdint.h>

#include "scdd_target.h"

volatile double vd = 0.5;
volatile float vf = 0.25f;

int main(void)
{
    uint64_t t0, t1;
    double acc = 0.0;
    float af = 0.0f;
    int k;
    t0 = tgt_ticks();
    for (k = 0; k < 40; k++) {
        acc += sin(vd * k) + sqrt(vd + k);
        af += cosf(vf * (float)k) * sqrtf(vf + (float)k);
    }
    tgt_known_loop(20000u);
    t1 = tgt_ticks();
    tgt_puts("X ");
    tgt_put_u64(t0);
    tgt_putc(' ');
    tgt_put_u64(t1);
    tgt_putc(' ');
    tgt_put_double_bits(acc + (double)af);
    tgt_puts("\nDONE\n");
    return 0;
}
