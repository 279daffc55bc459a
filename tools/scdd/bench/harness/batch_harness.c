/* `scdd bench --batch`: ns per state of the FIVE-BAR's forward over N states read from a file
 * (q rows, then qd rows, then tau rows): a loop of single forward calls against one forward_batch
 * call (SCDD: the structure-of-arrays blocks of scdd.soa), by SCDD and by L-D'A (no blocks: the
 * control); prints "name median min max maxdiff" with maxdiff the largest |qdd - qdd of the
 * loop| (0: bit for bit). */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "five_bar.h"
#include "harness_common.h"

#define REPS 15
#define NQ FIVE_BAR_NQ
#define NT FIVE_BAR_NT
#define NAE FIVE_BAR_NAE

int main(int argc, char **argv)
{
    static five_bar_params p;
    static five_bar_options o;
    static five_bar_data d;
    const char *names[] = {"scdd_loop", "scdd_batch", "lda_loop", "lda_batch"};
    const scdd_method method[] = {SCDD_METHOD_SCDD, SCDD_METHOD_SCDD, SCDD_METHOD_LDA, SCDD_METHOD_LDA};
    int n = atoi(argv[2]), m, r, k;
    scdd_real *buf, *q, *qd, *tau, *ref, *out;
    scdd_status *st;
    FILE *f = fopen(argv[1], "rb");
    if (!f) return 1;
    buf = malloc(sizeof(scdd_real) * (size_t)n * (NQ + NT + NAE));
    ref = malloc(sizeof(scdd_real) * (size_t)n * NT);
    out = malloc(sizeof(scdd_real) * (size_t)n * NT);
    st = malloc(sizeof(scdd_status) * (size_t)n);
    if (fread(buf, sizeof(scdd_real), (size_t)n * (NQ + NT + NAE), f) != (size_t)n * (NQ + NT + NAE)) return 1;
    fclose(f);
    q = buf;
    qd = q + (size_t)n * NQ;
    tau = qd + (size_t)n * NT;
    five_bar_default_params(&p);
    five_bar_default_options(&o, 0);
    for (m = 0; m < 4; ++m) {
        double t[REPS], diff = 0;
        for (r = 0; r < REPS; ++r) {
            double t0 = now_ns();
            if (m % 2 == 0) {
                for (k = 0; k < n; ++k) {
                    if (five_bar_forward(&p, &o, method[m], q + k * NQ, qd + k * NT, tau + k * NAE,
                                         ref + k * NT, &d) != SCDD_OK) return 2;
                }
            } else {
                if (five_bar_forward_batch(&p, &o, method[m], n, q, qd, tau, out, st, &d) != SCDD_OK) return 2;
            }
            t[r] = (now_ns() - t0) / n;
        }
        if (m % 2 == 1) {
            for (k = 0; k < n * NT; ++k) {
                double e = fabs((double)out[k] - (double)ref[k]);
                diff = e > diff ? e : diff;
                if (out[k] != out[k]) diff = 1e300;
            }
        }
        qsort(t, REPS, sizeof t[0], cmp_double);
        printf("%s %.2f %.2f %.2f %.3g\n", names[m], t[REPS / 2], t[0], t[REPS - 1], diff);
    }
    return 0;
}
