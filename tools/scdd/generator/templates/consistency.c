/* C consistency test of one generated robot (RobCoGen style): on states assembled around the
 * home pose, SCDD, the chapter loop, L-D'A and KKT give the same accelerations, and inverse
 * dynamics (17) and (20) return the inputs. Built by CMake for every reference robot with
 * ROBOT_HEADER and ROBOT(name) naming its header and prefix. */
#include ROBOT_HEADER

#include <stdio.h>

#define CAT_(a, b) a##b
#define CAT(a, b) CAT_(a, b)
#define ROBOT(x) CAT(ROBOT_PREFIX, CAT(_, x))
#define RU(x) CAT(ROBOT_UPPER, CAT(_, x))
#define NT_ RU(NT)
#define NQ_ RU(NQ)
#define NJ_ RU(NJ)
#define NAE_ RU(NAE)

/* norm-wise relative difference max|a - b| / max(max|b|, 1) */
static scdd_real maxdiff(const scdd_real *a, const scdd_real *b, int n)
{
    scdd_real m = 0, nb = 1;
    int i;
    for (i = 0; i < n; ++i) {
        scdd_real v = SCDD_FABS(a[i] - b[i]);
        m = v > m ? v : m;
        nb = SCDD_FABS(b[i]) > nb ? SCDD_FABS(b[i]) : nb;
    }
    return m / nb;
}

/* the methods agree to their round-off: the float build's errors against double are 1e-6
 * (forward) to 1e-4 (inverse, whose sum of spring forces cancels) relative, so 1e4 eps is
 * 1.2e-3 in float and 2.2e-12 in double */
#define TOL (SCDD_C(1e4) * SCDD_EPS)

static const scdd_real home[NQ_] = RU(HOME_Q);
static const int idx_ae[NAE_] = RU(IDX_AE_INIT);
static const int role[NJ_] = RU(ROLE_INIT);

int main(void)
{
    static ROBOT(params) p;
    static ROBOT(options) o;
    static ROBOT(data) d;
    scdd_real q[NQ_], qd[NT_], y[NAE_], v[NAE_], tau[NAE_], ref[NT_], qdd[NT_], tau2[NAE_];
    int s, k, m, fails = 0, runs = 0;
    /* the methods this build carries; the reference is the densest of them */
    static const int has[SCDD_METHOD_COUNT] = {RU(HAS_SCDD), RU(HAS_SCDD_PAPER), RU(HAS_LDA), RU(HAS_KKT)};
    const scdd_method refm = RU(HAS_LDA) ? SCDD_METHOD_LDA : RU(HAS_KKT) ? SCDD_METHOD_KKT : SCDD_METHOD_SCDD;
    ROBOT(default_params)(&p);
    ROBOT(default_options)(&o, 0);
    for (s = 0; s < 20; ++s) {
        for (k = 0; k < NAE_; ++k) {
            /* deterministic pseudo-random offsets */
            scdd_real r = (scdd_real)(((s * 7919 + k * 104729) % 2001) - 1000) / 1000;
            /* joints within 0.05 rad (0.01 m) of home, springs deflected by up to 20 um */
            const scdd_real scale = role[idx_ae[k]] == 1 ? SCDD_C(2e-5) : SCDD_C(0.05);
            y[k] = home[idx_ae[k]] + scale * r;
            v[k] = SCDD_C(10.0) * scale * r;
            tau[k] = SCDD_C(0.5) * r;
        }
        for (k = 0; k < NQ_; ++k) q[k] = home[k];
        if (ROBOT(assemble)(&p, &o, y, v, q, qd, &d) != SCDD_OK) continue;
        ++runs;
        if (ROBOT(forward)(&p, &o, refm, q, qd, tau, ref, &d) != SCDD_OK) { ++fails; continue; }
        for (m = 0; m < SCDD_METHOD_COUNT; ++m) {
            if (!has[m]) continue;
#if RU(HAS_SCDD_PAPER)
            /* the chapter loop from the exact accelerations: its fixed point */
            for (k = 0; k < NAE_; ++k) d.qdd_guess[k] = ref[idx_ae[k]];
#endif
            o.paper_sweeps = 0;
            if (ROBOT(forward)(&p, &o, m, q, qd, tau, qdd, &d) != SCDD_OK ||
                maxdiff(qdd, ref, NT_) > TOL) {
                printf("FAIL: method %d at state %d\n", m, s);
                ++fails;
            }
        }
        for (k = 0; k < NAE_; ++k) y[k] = ref[idx_ae[k]];
        if (ROBOT(inverse)(&p, &o, 17, q, qd, y, tau2, &d) != SCDD_OK || maxdiff(tau2, tau, NAE_) > TOL ||
            ROBOT(inverse)(&p, &o, 20, q, qd, y, tau2, &d) != SCDD_OK || maxdiff(tau2, tau, NAE_) > TOL) {
            printf("FAIL: inverse dynamics at state %d\n", s);
            ++fails;
        }
    }
    if (runs < 10) {
        printf("FAIL: only %d states assembled\n", runs);
        ++fails;
    }
    printf("%d passed, %d failed (%s precision)\n", runs - (fails > runs ? runs : fails), fails,
           sizeof(scdd_real) == sizeof(float) ? "float" : "double");
    return fails != 0;
}
