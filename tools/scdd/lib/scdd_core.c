/* SPDX-License-Identifier: Apache-2.0 (the scdd core; see LICENSE) */
/* scdd core: error table, finiteness check, vector and Baumgarte helpers. */
#include "scdd/scdd.h"

static const char *const scdd_messages[SCDD_ERROR_COUNT] = {
    "ok",
    "a required pointer argument is NULL",
    "non-finite input: NaN or infinity in the state, the torques or the parameters",
    "an inertia matrix is not positive definite (check masses and inertias)",
    "singular configuration: a closure or coupling matrix is singular",
    "the closure cannot be satisfied: Newton did not converge (configuration outside the workspace?)",
    "bad argument: unknown method or integrator, step size <= 0, or a bad count",
    "non-finite result: the dynamics overflowed to NaN or infinity"
};

const char *scdd_error_message(int code)
{
    if (code > 0 || code <= -SCDD_ERROR_COUNT) {
        return "unknown scdd error code";
    }
    return scdd_messages[-code];
}

/* x * 0 is 0 for every finite x and NaN for an infinity or a NaN, so one comparison at the end
 * tests all entries: no branch per entry, four independent sums. (Needs IEEE semantics: under
 * -ffast-math the compiler may fold x * 0 to 0; the build never uses it.) */
int scdd_all_finite(const scdd_real *x, int n)
{
    int i;
    scdd_real s0 = SCDD_C(0.0), s1 = SCDD_C(0.0), s2 = SCDD_C(0.0), s3 = SCDD_C(0.0);
    for (i = 0; i + 3 < n; i += 4) {
        s0 += x[i] * SCDD_C(0.0);
        s1 += x[i + 1] * SCDD_C(0.0);
        s2 += x[i + 2] * SCDD_C(0.0);
        s3 += x[i + 3] * SCDD_C(0.0);
    }
    for (; i < n; ++i) {
        s0 += x[i] * SCDD_C(0.0);
    }
    s0 += s1 + s2 + s3;
    return s0 == s0;
}

void scdd_axpy(scdd_real *y, scdd_real a, const scdd_real *x, int n)
{
    int i;
    for (i = 0; i < n; ++i) {
        y[i] += a * x[i];
    }
}

void scdd_baumgarte_target(scdd_real *gamma, const scdd_real *e, const scdd_real *edot,
                           scdd_real alpha, scdd_real beta, int n)
{
    int i;
    for (i = 0; i < n; ++i) {
        gamma[i] = -SCDD_C(2.0) * alpha * edot[i] - beta * beta * e[i];
    }
}

void scdd_baumgarte_default_gains(scdd_real h, scdd_real length, scdd_real *alpha, scdd_real *beta)
{
    scdd_real w = SCDD_C(0.0);
    if (h > SCDD_C(0.0)) {
        const scdd_real l = (length > SCDD_C(0.0)) ? length : SCDD_C(1.0);
        const scdd_real w_roundoff = SCDD_SQRT(SCDD_BAUMGARTE_ACC_TOL / (SCDD_EPS * l));
        w = SCDD_BAUMGARTE_WH / h;
        w = (w < w_roundoff) ? w : w_roundoff;
    }
    *alpha = w;
    *beta = w;
}

/* the compiler must not reassociate (t - x) - y: the build never uses -ffast-math, and ISO C
 * modes (-std=c99) do not contract it either (there is no product to fuse). SCDD_NO_COMPENSATED_SUM
 * makes it a plain addition: only to measure what the compensation buys. */
void scdd_add_compensated(scdd_real *x, scdd_real *c, const scdd_real *dx, int n)
{
    int k;
#ifdef SCDD_NO_COMPENSATED_SUM
    for (k = 0; k < n; ++k) {
        x[k] += dx[k];
        c[k] = SCDD_C(0.0);
    }
    return;
#endif
    for (k = 0; k < n; ++k) {
        const scdd_real y = dx[k] - c[k];
        const scdd_real t = x[k] + y;
        c[k] = (t - x[k]) - y;
        x[k] = t;
    }
}

#ifdef SCDD_USE_FLOAT
/* pi/2 in three parts (fdlibm's e_rem_pio2f.c): the first two have 17 significant bits, so
 * k * part is exact for |k| <= 128; the minimax polynomials on [-pi/4, pi/4] are musl's
 * __sindf and __cosdf (errors below 2^-37 and 2^-34), evaluated in float. */
void scdd_sincosf(float x, float *s, float *c)
{
    static const float PIO2_1 = 1.5707855225e+00f;  /* 0x3fc90f80 */
    static const float PIO2_2 = 1.0804273188e-05f;  /* 0x37354400 */
    static const float PIO2_2T = 6.0770999344e-11f; /* 0x2e85a308 */
    static const float INV_PIO2 = 6.3661977236e-01f;
    static const float S1 = -1.66666666416265235595e-01f, S2 = 8.3333293858894631756e-03f,
                       S3 = -1.98393348360966317347e-04f, S4 = 2.7183114939898219064e-06f;
    static const float C0 = -4.99999997251031003120e-01f, C1 = 4.16666233237390631894e-02f,
                       C2 = -1.38867637746099294692e-03f, C3 = 2.43904487962774090654e-05f;
    float fk, r, r2, sn, cs;
    int k;
    if (!(fabsf(x) <= 201.0f)) {
        *s = sinf(x);
        *c = cosf(x);
        return;
    }
    k = (int)(x * INV_PIO2 + (x >= 0.0f ? 0.5f : -0.5f));
    fk = (float)k;
    r = (x - fk * PIO2_1) - fk * PIO2_2;
    r -= fk * PIO2_2T;
    r2 = r * r;
    sn = r + r * r2 * (S1 + r2 * (S2 + r2 * (S3 + r2 * S4)));
    cs = 1.0f + r2 * (C0 + r2 * (C1 + r2 * (C2 + r2 * C3)));
    switch (k & 3) {
    case 0:
        *s = sn;
        *c = cs;
        break;
    case 1:
        *s = cs;
        *c = -sn;
        break;
    case 2:
        *s = -sn;
        *c = -cs;
        break;
    default:
        *s = -cs;
        *c = sn;
        break;
    }
}
#endif
