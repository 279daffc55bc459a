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

void scdd_baumgarte_default_gains(scdd_real h, scdd_real *alpha, scdd_real *beta)
{
    scdd_real w = (h > SCDD_C(0.0)) ? SCDD_BAUMGARTE_WH / h : SCDD_C(0.0);
    *alpha = w;
    *beta = w;
}
