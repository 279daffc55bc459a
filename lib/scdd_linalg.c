/* SPDX-License-Identifier: Apache-2.0 (the scdd core; see LICENSE) */
/* scdd core: small dense linear algebra on caller-owned, row-major storage. */
#include "scdd/scdd.h"

static scdd_real max_abs_diag(const scdd_real *A, int n)
{
    int i;
    scdd_real m = SCDD_C(0.0);
    for (i = 0; i < n; ++i) {
        scdd_real v = SCDD_FABS(A[i * n + i]);
        if (v > m) {
            m = v;
        }
    }
    return m;
}

int scdd_chol(scdd_real *L, const scdd_real *A, int n)
{
    int i, j, k;
    scdd_real tol = SCDD_SINGULAR_TOL * max_abs_diag(A, n);
    for (i = 0; i < n; ++i) {
        for (j = 0; j <= i; ++j) {
            scdd_real s = A[i * n + j];
            for (k = 0; k < j; ++k) {
                s -= L[i * n + k] * L[j * n + k];
            }
            if (i == j) {
                if (!(s > tol)) {
                    return SCDD_ERR_NOT_POSITIVE_DEFINITE;
                }
                L[i * n + i] = SCDD_SQRT(s);
            } else {
                L[i * n + j] = s / L[j * n + j];
            }
        }
        for (j = i + 1; j < n; ++j) {
            L[i * n + j] = SCDD_C(0.0);
        }
    }
    return SCDD_OK;
}

void scdd_chol_solve(const scdd_real *L, int n, scdd_real *B, int m)
{
    int i, k, c;
    for (c = 0; c < m; ++c) {
        for (i = 0; i < n; ++i) {
            scdd_real s = B[i * m + c];
            for (k = 0; k < i; ++k) {
                s -= L[i * n + k] * B[k * m + c];
            }
            B[i * m + c] = s / L[i * n + i];
        }
        for (i = n - 1; i >= 0; --i) {
            scdd_real s = B[i * m + c];
            for (k = i + 1; k < n; ++k) {
                s -= L[k * n + i] * B[k * m + c];
            }
            B[i * m + c] = s / L[i * n + i];
        }
    }
}

int scdd_ldlt(scdd_real *L, scdd_real *d, const scdd_real *A, int n)
{
    int i, j, k;
    scdd_real tol = SCDD_SINGULAR_TOL * max_abs_diag(A, n);
    for (j = 0; j < n; ++j) {
        scdd_real s = A[j * n + j];
        for (k = 0; k < j; ++k) {
            s -= L[j * n + k] * L[j * n + k] * d[k];
        }
        if (!(s > tol)) {
            return SCDD_ERR_NOT_POSITIVE_DEFINITE;
        }
        d[j] = s;
        L[j * n + j] = SCDD_C(1.0);
        for (i = j + 1; i < n; ++i) {
            scdd_real t = A[i * n + j];
            for (k = 0; k < j; ++k) {
                t -= L[i * n + k] * L[j * n + k] * d[k];
            }
            L[i * n + j] = t / s;
        }
        for (i = 0; i < j; ++i) {
            L[i * n + j] = SCDD_C(0.0);
        }
    }
    return SCDD_OK;
}

void scdd_ldlt_solve(const scdd_real *L, const scdd_real *d, int n, scdd_real *B, int m)
{
    int i, k, c;
    for (c = 0; c < m; ++c) {
        for (i = 0; i < n; ++i) {
            scdd_real s = B[i * m + c];
            for (k = 0; k < i; ++k) {
                s -= L[i * n + k] * B[k * m + c];
            }
            B[i * m + c] = s;
        }
        for (i = 0; i < n; ++i) {
            B[i * m + c] /= d[i];
        }
        for (i = n - 1; i >= 0; --i) {
            scdd_real s = B[i * m + c];
            for (k = i + 1; k < n; ++k) {
                s -= L[k * n + i] * B[k * m + c];
            }
            B[i * m + c] = s;
        }
    }
}

int scdd_lu(scdd_real *A, int *piv, int n)
{
    int i, j, k;
    scdd_real amax = SCDD_C(0.0), tol;
    for (i = 0; i < n * n; ++i) {
        scdd_real v = SCDD_FABS(A[i]);
        if (v > amax) {
            amax = v;
        }
    }
    tol = SCDD_SINGULAR_TOL * amax;
    for (k = 0; k < n; ++k) {
        int p = k;
        scdd_real best = SCDD_FABS(A[k * n + k]);
        for (i = k + 1; i < n; ++i) {
            scdd_real v = SCDD_FABS(A[i * n + k]);
            if (v > best) {
                best = v;
                p = i;
            }
        }
        piv[k] = p; /* step k swapped rows k and p (LAPACK convention) */
        if (!(best > tol)) {
            return SCDD_ERR_SINGULAR;
        }
        if (p != k) {
            for (j = 0; j < n; ++j) {
                scdd_real s = A[k * n + j];
                A[k * n + j] = A[p * n + j];
                A[p * n + j] = s;
            }
        }
        for (i = k + 1; i < n; ++i) {
            scdd_real f = A[i * n + k] / A[k * n + k];
            A[i * n + k] = f;
            for (j = k + 1; j < n; ++j) {
                A[i * n + j] -= f * A[k * n + j];
            }
        }
    }
    return SCDD_OK;
}

void scdd_lu_solve(const scdd_real *LU, const int *piv, int n, scdd_real *B, int m)
{
    int i, k, c;
    for (k = 0; k < n; ++k) {
        if (piv[k] != k) {
            for (c = 0; c < m; ++c) {
                scdd_real s = B[k * m + c];
                B[k * m + c] = B[piv[k] * m + c];
                B[piv[k] * m + c] = s;
            }
        }
    }
    for (c = 0; c < m; ++c) {
        for (i = 0; i < n; ++i) {
            scdd_real s = B[i * m + c];
            for (k = 0; k < i; ++k) {
                s -= LU[i * n + k] * B[k * m + c];
            }
            B[i * m + c] = s;
        }
        for (i = n - 1; i >= 0; --i) {
            scdd_real s = B[i * m + c];
            for (k = i + 1; k < n; ++k) {
                s -= LU[i * n + k] * B[k * m + c];
            }
            B[i * m + c] = s / LU[i * n + i];
        }
    }
}

void scdd_lu_solve_transposed(const scdd_real *LU, const int *piv, int n, scdd_real *b)
{
    int i, k;
    /* A = P^T L U, so A^T x = b is U^T L^T P x = b */
    for (i = 0; i < n; ++i) {
        scdd_real s = b[i];
        for (k = 0; k < i; ++k) {
            s -= LU[k * n + i] * b[k];
        }
        b[i] = s / LU[i * n + i];
    }
    for (i = n - 1; i >= 0; --i) {
        scdd_real s = b[i];
        for (k = i + 1; k < n; ++k) {
            s -= LU[k * n + i] * b[k];
        }
        b[i] = s;
    }
    for (k = n - 1; k >= 0; --k) {
        if (piv[k] != k) {
            scdd_real s = b[k];
            b[k] = b[piv[k]];
            b[piv[k]] = s;
        }
    }
}
