"""Fixed-size, unrolled Cholesky factorization and solves for the matrix sizes one robot uses.

The generic `scdd_chol` / `scdd_chol_solve` of the core library spend most of their instructions
on loop control and index arithmetic at the sizes of a chain (3 to 8 joints). The generator knows
every size at generation time, so it writes straight-line versions with the same arithmetic, in
the same order, and the same pivot test (a pivot must exceed SCDD_SINGULAR_TOL times the largest
diagonal entry). One difference in layout: the unrolled factor keeps the reciprocal 1 / L_jj on
its diagonal, so a factorization costs one square root and one division per pivot and the solves
only multiply (the generic routines divide for every entry). Only the matching solve reads a
factor; both dispatch on the same size. Sizes above UNROLL_MAX fall back to the generic routines
(code size grows as n^3)."""
from __future__ import annotations

UNROLL_MAX = 24


def _chol(n: int) -> list[str]:
    out = [f"static inline int scdd_fx_chol{n}(scdd_real *L, const scdd_real *A)", "{",
           "    scdd_real s, tol = SCDD_FABS(A[0]);"]
    for i in range(1, n):
        out.append(f"    if (SCDD_FABS(A[{i * n + i}]) > tol) tol = SCDD_FABS(A[{i * n + i}]);")
    out.append("    tol *= SCDD_SINGULAR_TOL;")
    for i in range(n):
        for j in range(i + 1):
            terms = "".join(f" - L[{i * n + k}] * L[{j * n + k}]" for k in range(j))
            out.append(f"    s = A[{i * n + j}]{terms};")
            if i == j:
                out.append("    if (!(s > tol)) return SCDD_ERR_NOT_POSITIVE_DEFINITE;")
                out.append(f"    L[{i * n + i}] = SCDD_C(1.0) / SCDD_SQRT(s);")
            else:
                out.append(f"    L[{i * n + j}] = s * L[{j * n + j}];")
        for j in range(i + 1, n):
            out.append(f"    L[{i * n + j}] = SCDD_C(0.0);")
    out += ["    return SCDD_OK;", "}"]
    return out


def _solve(n: int) -> list[str]:
    out = [f"static inline void scdd_fx_chol_solve{n}(const scdd_real *L, scdd_real *B, int m)", "{",
           "    int c;"]
    out.append("    const scdd_real " + ", ".join(f"r{i} = L[{i * n + i}]" for i in range(n)) + ";")
    out.append("    for (c = 0; c < m; ++c) {")
    out.append("        scdd_real " + ", ".join(f"b{i} = B[{i} * m + c]" for i in range(n)) + ";")
    for i in range(n):
        terms = "".join(f" - L[{i * n + k}] * b{k}" for k in range(i))
        out.append(f"        b{i} = (b{i}{terms}) * r{i};")
    for i in reversed(range(n)):
        terms = "".join(f" - L[{k * n + i}] * b{k}" for k in range(i + 1, n))
        out.append(f"        b{i} = (b{i}{terms}) * r{i};")
    for i in range(n):
        out.append(f"        B[{i} * m + c] = b{i};")
    out += ["    }", "}"]
    return out


def source(sizes) -> str:
    """Static inline fixed-size routines for the given sizes and the two dispatchers
    scdd_fx_chol(L, A, n) and scdd_fx_chol_solve(L, n, B, m) (generic above UNROLL_MAX)."""
    ns = sorted({int(n) for n in sizes if 0 < int(n) <= UNROLL_MAX})
    out = ["/* fixed-size Cholesky factorization and solves, unrolled for this robot's sizes */"]
    for n in ns:
        out += _chol(n) + [""] + _solve(n) + [""]
    out += ["static inline int scdd_fx_chol(scdd_real *L, const scdd_real *A, int n)", "{",
            "    switch (n) {"]
    out += [f"    case {n}:\n        return scdd_fx_chol{n}(L, A);" for n in ns]
    out += ["    default:", "        return scdd_chol(L, A, n);", "    }", "}", "",
            "static inline void scdd_fx_chol_solve(const scdd_real *L, int n, scdd_real *B, int m)", "{",
            "    switch (n) {"]
    out += [f"    case {n}:\n        scdd_fx_chol_solve{n}(L, B, m);\n        return;" for n in ns]
    out += ["    default:", "        scdd_chol_solve(L, n, B, m);", "        return;", "    }", "}"]
    return "\n".join(out) + "\n"
