/* Fuzz driver of a robot's generated entry points (built by scdd.reliability with ROBOT_HEADER,
 * ROBOT_PREFIX and ROBOT_UPPER, under AddressSanitizer and UndefinedBehaviorSanitizer).
 *
 * usage: fuzz_dynamics ITERATIONS SEED
 * Every iteration draws a state and inputs: the home pose perturbed at a random scale (1e-6 to
 * 1e3), often with special values planted (NaN, +-inf, +-1e308, denormals, -0), an arbitrary
 * method, form, integrator and step size (also invalid ones), and calls forward, inverse,
 * assemble, jacobian, closure, energy and step. The contract checked on every call: the return
 * code is one of scdd_status; on success every output is finite; on error forward's and
 * inverse's outputs are all zero and step leaves the state exactly as it was. A violation prints
 * the iteration and exits 1; a sanitizer report aborts. At the end: the codes seen, per entry. */
#include ROBOT_HEADER

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define CAT_(a, b) a##b
#define CAT(a, b) CAT_(a, b)
#define ROBOT(x) CAT(ROBOT_PREFIX, CAT(_, x))
#define RU(x) CAT(ROBOT_UPPER, CAT(_, x))

static uint64_t rng_state;
static uint64_t next_u64(void)
{
    uint64_t x = rng_state;
    x ^= x << 13;
    x ^= x >> 7;
    x ^= x << 17;
    return rng_state = x;
}
static double uniform(void) { return (double)(next_u64() >> 11) * (1.0 / 9007199254740992.0); }

static double special(void)
{
    static const double v[] = {NAN, INFINITY, -INFINITY, 1e308, -1e308, 4.9e-324, -4.9e-324, 2.2e-308, -0.0, 0.0};
    return v[next_u64() % (sizeof v / sizeof v[0])];
}

/* the home value plus noise of a random scale; with probability p_special a special value */
static void draw(double *x, const double *base, int n, double p_special)
{
    const double scale = pow(10.0, -6.0 + 9.0 * uniform());
    int k;
    for (k = 0; k < n; ++k) {
        x[k] = (base ? base[k] : 0.0) + scale * (2.0 * uniform() - 1.0);
        if (uniform() < p_special) x[k] = special();
    }
}

static int all_finite(const double *x, int n)
{
    int k;
    for (k = 0; k < n; ++k)
        if (!isfinite(x[k])) return 0;
    return 1;
}

static int all_zero(const double *x, int n)
{
    int k;
    for (k = 0; k < n; ++k)
        if (x[k] != 0.0) return 0;
    return 1;
}

#define NCODES SCDD_ERROR_COUNT
static long seen[7][NCODES]; /* per entry: codes 0 .. -(SCDD_ERROR_COUNT - 1) of scdd_status */
static const char *entries[7] = {"forward", "inverse", "assemble", "jacobian", "closure", "energy", "step"};

static void fail(long it, const char *what, int rc)
{
    printf("VIOLATION at iteration %ld: %s (rc %d)\n", it, what, rc);
    exit(1);
}

static void count(int e, int rc, long it)
{
    if (rc > 0 || rc <= -NCODES) fail(it, "return code outside scdd_status", rc);
    ++seen[e][-rc];
}

int main(int argc, char **argv)
{
    static ROBOT(params) p;
    static ROBOT(options) o;
    static ROBOT(data) d;
    static const double home[RU(NQ)] = RU(HOME_Q);
    double q[RU(NQ)], qd[RU(NT)], tau[RU(NAE)], out[RU(NT) + RU(NAE)], y[RU(NAE)], v[RU(NAE)];
    double G[RU(NE) * RU(NAE)], GpT[RU(NAE) * RU(NE)], e[RU(NC)], ed[RU(NC)], en[2];
    double q2[RU(NQ)], qd2[RU(NT)];
    long n = argc > 1 ? atol(argv[1]) : 10000, it;
    int k, rc;
    rng_state = 0x9E3779B97F4A7C15ULL ^ (uint64_t)(argc > 2 ? atoll(argv[2]) : 1);
    ROBOT(default_params)(&p);
    for (it = 0; it < n; ++it) {
        const double ps = (next_u64() % 4 == 0) ? 0.05 : 0.0; /* a quarter of the draws plant specials */
        ROBOT(default_options)(&o, (next_u64() % 2) ? 1e-5 : 0.0);
        memset(&d, 0, sizeof d);
        draw(q, home, RU(NQ), ps);
        draw(qd, NULL, RU(NT), ps);
        draw(tau, NULL, RU(NAE), ps);
        /* forward: any method number, also invalid */
        {
            const int method = (int)(next_u64() % 6) - 1;
            rc = ROBOT(forward)(&p, &o, method, q, qd, tau, out, &d);
            count(0, rc, it);
            if (rc == 0 && !all_finite(out, RU(NT))) fail(it, "forward: non-finite result with rc 0", rc);
            if (rc != 0 && !all_zero(out, RU(NT))) fail(it, "forward: outputs not zeroed on error", rc);
        }
        {
            const int form = (next_u64() % 3 == 0) ? 18 : ((next_u64() % 2) ? 17 : 20);
            rc = ROBOT(inverse)(&p, &o, form, q, qd, tau, out, &d);
            count(1, rc, it);
            if (rc == 0 && !all_finite(out, RU(NAE))) fail(it, "inverse: non-finite result with rc 0", rc);
            if (rc != 0 && !all_zero(out, RU(NAE))) fail(it, "inverse: outputs not zeroed on error", rc);
        }
        {
            static const int idx_ae[RU(NAE)] = RU(IDX_AE_INIT);
            for (k = 0; k < RU(NAE); ++k) { /* independent coordinates near home, or far, or special */
                y[k] = home[idx_ae[k]] + 1e-3 * tau[k];
                v[k] = qd[k % RU(NT)];
            }
            memcpy(q2, q, sizeof q);
            rc = ROBOT(assemble)(&p, &o, y, v, q2, qd2, &d);
            count(2, rc, it);
            if (rc == 0 && (!all_finite(q2, RU(NQ)) || !all_finite(qd2, RU(NT))))
                fail(it, "assemble: non-finite result with rc 0", rc);
        }
        rc = ROBOT(jacobian)(&p, &o, q, G, GpT, &d);
        count(3, rc, it);
        if (rc == 0 && (!all_finite(G, RU(NE) * RU(NAE)) || !all_finite(GpT, RU(NAE) * RU(NE))))
            fail(it, "jacobian: non-finite result with rc 0", rc);
        rc = ROBOT(closure)(&p, q, qd, e, ed, &d);
        count(4, rc, it);
        if (rc == 0 && (!all_finite(e, RU(NC)) || !all_finite(ed, RU(NC)))) fail(it, "closure: non-finite", rc);
        rc = ROBOT(energy)(&p, q, qd, en);
        count(5, rc, it);
        if (rc == 0 && !all_finite(en, 2)) fail(it, "energy: non-finite", rc);
        {
            const double hs[] = {1e-5, 1e-3, 0.0, -1e-4, NAN, 1e300};
            const double h = hs[next_u64() % 6];
            const int method = (int)(next_u64() % 5), integ = (int)(next_u64() % 3);
            memcpy(q2, q, sizeof q);
            memcpy(qd2, qd, sizeof qd);
            rc = ROBOT(step)(&p, &o, method, integ, h, tau, tau, q2, qd2, &d);
            count(6, rc, it);
            if (rc == 0 && (!all_finite(q2, RU(NQ)) || !all_finite(qd2, RU(NT))))
                fail(it, "step: non-finite state with rc 0", rc);
            if (rc != 0 && (memcmp(q2, q, sizeof q) != 0 || memcmp(qd2, qd, sizeof qd) != 0))
                fail(it, "step: state changed on error", rc);
        }
    }
    printf("%ld inputs\n", n);
    for (k = 0; k < 7; ++k) {
        int c;
        printf("%-9s", entries[k]);
        for (c = 0; c < NCODES; ++c) printf(" %d:%ld", -c, seen[k][c]);
        printf("\n");
    }
    return 0;
}
