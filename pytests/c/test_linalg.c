/* C unit test of the core linear algebra: factor, solve, and compare with the right-hand side. */
#include "scdd/scdd.h"

#include <stdio.h>

#ifdef SCDD_USE_FLOAT
#define TOL 1e-4
#else
#define TOL 1e-12
#endif

static int fails = 0;

static void check(int ok, const char *what)
{
    if (!ok) {
        printf("FAIL: %s\n", what);
        ++fails;
    }
}

static scdd_real residual(const scdd_real *A, const scdd_real *x, const scdd_real *b, int n)
{
    scdd_real worst = 0;
    int i, k;
    for (i = 0; i < n; ++i) {
        scdd_real r = -b[i];
        for (k = 0; k < n; ++k) {
            r += A[i * n + k] * x[k];
        }
        if (SCDD_FABS(r) > worst) {
            worst = SCDD_FABS(r);
        }
    }
    return worst;
}

int main(void)
{
    /* SPD: B^T B + I with a fixed B */
    enum { N = 5 };
    scdd_real B[N * N], A[N * N], L[N * N], d[N], x[N], b[N], LU[N * N], K[N * N];
    int piv[N], i, j, k;
    for (i = 0; i < N * N; ++i) {
        B[i] = (scdd_real)((i * 37 % 11) - 5) / 7;
    }
    for (i = 0; i < N; ++i) {
        b[i] = (scdd_real)(i + 1);
        for (j = 0; j < N; ++j) {
            scdd_real s = (i == j) ? 1 : 0;
            for (k = 0; k < N; ++k) {
                s += B[k * N + i] * B[k * N + j];
            }
            A[i * N + j] = s;
        }
    }
    check(scdd_chol(L, A, N) == SCDD_OK, "chol ok");
    for (i = 0; i < N; ++i) x[i] = b[i];
    scdd_chol_solve(L, N, x, 1);
    check(residual(A, x, b, N) < TOL, "chol solve residual");
    check(scdd_ldlt(L, d, A, N) == SCDD_OK, "ldlt ok");
    for (i = 0; i < N; ++i) x[i] = b[i];
    scdd_ldlt_solve(L, d, N, x, 1);
    check(residual(A, x, b, N) < TOL, "ldlt solve residual");
    /* indefinite, needs pivoting: a KKT-like matrix with a zero block */
    for (i = 0; i < N * N; ++i) K[i] = 0;
    for (i = 0; i < 3; ++i) for (j = 0; j < 3; ++j) K[i * N + j] = A[i * N + j];
    for (i = 0; i < 3; ++i) { K[i * N + 3] = K[3 * N + i] = (scdd_real)(i + 1); K[i * N + 4] = K[4 * N + i] = (scdd_real)(1 - i); }
    for (i = 0; i < N * N; ++i) LU[i] = K[i];
    check(scdd_lu(LU, piv, N) == SCDD_OK, "lu ok");
    for (i = 0; i < N; ++i) x[i] = b[i];
    scdd_lu_solve(LU, piv, N, x, 1);
    check(residual(K, x, b, N) < TOL, "lu solve residual");
    {
        scdd_real Kt[N * N];
        for (i = 0; i < N; ++i) for (j = 0; j < N; ++j) Kt[i * N + j] = K[j * N + i];
        for (i = 0; i < N; ++i) x[i] = b[i];
        scdd_lu_solve_transposed(LU, piv, N, x);
        check(residual(Kt, x, b, N) < TOL, "lu transposed solve residual");
    }
    /* singular and indefinite inputs are reported, not divided by */
    for (i = 0; i < N * N; ++i) LU[i] = 0;
    check(scdd_lu(LU, piv, N) == SCDD_ERR_SINGULAR, "lu singular");
    A[0] = -1;
    check(scdd_chol(L, A, N) == SCDD_ERR_NOT_POSITIVE_DEFINITE, "chol indefinite");
    printf("%d passed, %d failed\n", 9 - fails, fails);
    return fails != 0;
}
