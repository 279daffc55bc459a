"""The generator's unrolled fixed-size Cholesky routines against the core library's generic ones
and numpy, and the branchless finiteness check against math.isfinite.

The unrolled factor stores reciprocal pivots (a different layout), so what must agree is what
callers see: the solutions of A X = B, and the verdict on matrices that are not positive
definite. Bound: both solves are backward stable, so they agree with numpy's solve to
cond(A) * n * eps, taken as 1e3 * cond(A) * eps for n <= 24 (a factor of 40 margin over n)."""
import ctypes
import math
import subprocess

import numpy as np
import pytest

from scdd.generator import fixed_linalg
from scdd.runtime.build import INCLUDE, LIB_SOURCES, WARN_FLAGS

SIZES = list(range(1, fixed_linalg.UNROLL_MAX + 1)) + [fixed_linalg.UNROLL_MAX + 3]

DRIVER = r"""
#include "scdd/scdd.h"
@FIXED@
int fx_factor_solve(int n, const double *A, double *B, int m)
{
    double L[32 * 32];
    int rc = scdd_fx_chol(L, A, n);
    if (rc != SCDD_OK) return rc;
    scdd_fx_chol_solve(L, n, B, m);
    return SCDD_OK;
}
int gen_factor_solve(int n, const double *A, double *B, int m)
{
    double L[32 * 32];
    int rc = scdd_chol(L, A, n);
    if (rc != SCDD_OK) return rc;
    scdd_chol_solve(L, n, B, m);
    return SCDD_OK;
}
int all_finite(const double *x, int n) { return scdd_all_finite(x, n); }
"""


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    d = tmp_path_factory.mktemp("fx")
    (d / "drv.c").write_text(DRIVER.replace("@FIXED@", fixed_linalg.source(SIZES)))
    so = d / "libfx.so"
    subprocess.run(["cc", *WARN_FLAGS, "-O2", "-fPIC", "-shared", f"-I{INCLUDE}", str(d / "drv.c"),
                    *map(str, LIB_SOURCES), "-o", str(so), "-lm"], check=True)
    L = ctypes.CDLL(str(so))
    P = ctypes.POINTER(ctypes.c_double)
    for f in (L.fx_factor_solve, L.gen_factor_solve):
        f.argtypes = [ctypes.c_int, P, P, ctypes.c_int]
    L.all_finite.argtypes = [P, ctypes.c_int]
    return L


def _ptr(a):
    return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


def _solve(f, A, B):
    A = np.ascontiguousarray(A, float)
    X = np.ascontiguousarray(B, float).copy()
    rc = f(A.shape[0], _ptr(A), _ptr(X), X.shape[1])
    return rc, X


@pytest.mark.parametrize("n", SIZES)
def test_unrolled_solve_agrees(lib, n):
    rng = np.random.default_rng(n)
    for trial in range(5):
        Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
        A = Q @ np.diag(np.logspace(0, trial, n)) @ Q.T  # cond 1 .. 1e4
        A = 0.5 * (A + A.T)
        B = rng.standard_normal((n, 3))
        ref = np.linalg.solve(A, B)
        bound = 1e3 * np.linalg.cond(A) * np.finfo(float).eps
        for f in (lib.fx_factor_solve, lib.gen_factor_solve):
            rc, X = _solve(f, A, B)
            assert rc == 0
            assert np.linalg.norm(X - ref) <= bound * np.linalg.norm(ref)


@pytest.mark.parametrize("n", [2, 3, 6, 18])
def test_unrolled_rejects_what_generic_rejects(lib, n):
    rng = np.random.default_rng(100 + n)
    B = rng.standard_normal((n, 1))
    G = rng.standard_normal((n, n))
    cases = [G @ G.T - 2 * np.linalg.eigvalsh(G @ G.T).max() * np.eye(n)]  # negative definite
    v = rng.standard_normal((n, 1))
    cases.append(v @ v.T)  # rank one (semi-definite, n >= 2)
    cases.append(np.full((n, n), np.nan))
    for A in cases:
        rc_fx, _ = _solve(lib.fx_factor_solve, A, B)
        rc_gen, _ = _solve(lib.gen_factor_solve, A, B)
        assert rc_fx == rc_gen != 0


@pytest.mark.parametrize("n", [1, 3, 4, 5, 130])
def test_all_finite(lib, n):
    rng = np.random.default_rng(n)
    specials = [math.nan, math.inf, -math.inf]
    finite = [0.0, -0.0, 1e308, -1e308, 5e-324, 1e-310]  # huge and denormal values are finite
    x = rng.standard_normal(n)
    x[: min(n, len(finite))] = finite[: min(n, len(finite))]
    assert lib.all_finite(_ptr(x), n) == 1
    for pos in {0, n // 2, n - 1}:
        for s in specials:
            y = x.copy()
            y[pos] = s
            assert lib.all_finite(_ptr(y), n) == 0, (pos, s)


RED_SIZES = [1, 3, 4, 18, fixed_linalg.UNROLL_MAX + 3]  # the last: the generic loops

RED_DRIVER = r"""
#include "scdd/scdd.h"
@FIXED@
int red(int n, int m, const double *A, const double *J, const double *t, const double *b, const double *c,
        const double *f, double *G, double *g, double *Lam, double *Jg, double *x)
{
    double L[32 * 32];
    int rc = scdd_fx_chol(L, A, n);
    if (rc != SCDD_OK) return rc;
    scdd_fx_reduce(L, n, m, J, t, b, c, G, g, Lam, Jg);
    scdd_fx_back(L, n, m, G, g, f, x);
    return SCDD_OK;
}
int fin(const double *x, int n) { return scdd_fx_finite(x, n); }
"""


@pytest.fixture(scope="module")
def redlib(tmp_path_factory):
    d = tmp_path_factory.mktemp("red")
    pairs = [(n, m) for n in RED_SIZES for m in (2, 3)]
    (d / "drv.c").write_text(RED_DRIVER.replace("@FIXED@", fixed_linalg.source(RED_SIZES) +
                                                fixed_linalg.reduce_source(pairs) +
                                                fixed_linalg.finite_source([1, 6, 30])))
    so = d / "libred.so"
    subprocess.run(["cc", *WARN_FLAGS, "-O2", "-fPIC", "-shared", f"-I{INCLUDE}", str(d / "drv.c"),
                    *map(str, LIB_SOURCES), "-o", str(so), "-lm"], check=True)
    L = ctypes.CDLL(str(so))
    P = ctypes.POINTER(ctypes.c_double)
    L.red.argtypes = [ctypes.c_int, ctypes.c_int] + [P] * 11
    L.fin.argtypes = [P, ctypes.c_int]
    return L


@pytest.mark.parametrize("n", RED_SIZES)
@pytest.mark.parametrize("m", [2, 3])
def test_reduction_agrees(redlib, n, m):
    """SCDD's chain reduction: J M^-1 J^T, c + J M^-1 (t - b) and M^-1 (t - b - J^T f), unrolled
    and generic, against numpy."""
    rng = np.random.default_rng(10 * n + m)
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    A = Q @ np.diag(np.logspace(0, 3, n)) @ Q.T
    A = 0.5 * (A + A.T)
    J, t, b = rng.standard_normal((m, n)), rng.standard_normal(n), rng.standard_normal(n)
    c, f = rng.standard_normal(m), rng.standard_normal(m)
    G, g, Lam, Jg, x = np.zeros(n * m), np.zeros(n), np.zeros(m * m), np.zeros(m), np.zeros(n)
    args = [np.ascontiguousarray(v, float) for v in (A, J, t, b, c, f)]
    assert redlib.red(n, m, *map(_ptr, args), *map(_ptr, (G, g, Lam, Jg, x))) == 0
    Mi = np.linalg.inv(A)
    bound = 1e3 * np.linalg.cond(A) * np.finfo(float).eps
    for got, ref in ((Lam.reshape(m, m), J @ Mi @ J.T), (Jg, c + J @ Mi @ (t - b)),
                     (x, Mi @ (t - b - J.T @ f))):
        assert np.linalg.norm(got - ref) <= bound * np.linalg.norm(ref)


@pytest.mark.parametrize("n", [1, 6, 30, 7])
def test_unrolled_finite(redlib, n):
    x = np.random.default_rng(n).standard_normal(n)
    x[0] = 1e308
    assert redlib.fin(_ptr(x), n) == 1
    for s in (math.nan, math.inf, -math.inf):
        y = x.copy()
        y[-1] = s
        assert redlib.fin(_ptr(y), n) == 0
