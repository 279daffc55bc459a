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
    "non-finite result: the dynamics overflowed to NaN or infinity",
    "step above the robot's largest stable step (<ROBOT>_H_MAX_*): take more substeps",
    "the step left the model: closure error or spring deflection beyond the description's bounds "
    "(the step is too large for the springs: <ROBOT>_H_MAX_*)",
    "a parameter outside its physical range (<robot>_check_params_at names it)"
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

