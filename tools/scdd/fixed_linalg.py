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
    """The factor's entries are kept in locals and stored at the end (L and A may alias, so a
    store would make the compiler reload every entry read after it); the upper triangle is not
    written (no solve reads it; a data struct zeroed once keeps its zeros there)."""
    out = [f"static inline int scdd_fx_chol{n}(scdd_real *L, const scdd_real *A)", "{",
           "    scdd_real s, tol = SCDD_FABS(A[0]);"]
    for i in range(1, n):
        out.append(f"    if (SCDD_FABS(A[{i * n + i}]) > tol) tol = SCDD_FABS(A[{i * n + i}]);")
    out.append("    tol *= SCDD_SINGULAR_TOL;")
    for i in range(n):
        for j in range(i + 1):
            terms = "".join(f" - l{i}_{k} * l{j}_{k}" for k in range(j))
            out.append(f"    s = A[{i * n + j}]{terms};")
            if i == j:
                out.append("    if (!(s > tol)) return SCDD_ERR_NOT_POSITIVE_DEFINITE;")
                out.append(f"    const scdd_real l{i}_{i} = SCDD_C(1.0) / SCDD_SQRT(s);")
            else:
                out.append(f"    const scdd_real l{i}_{j} = s * l{j}_{j};")
    out += [f"    L[{i * n + j}] = l{i}_{j};" for i in range(n) for j in range(i + 1)]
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


# ---- the per-chain reduction of SCDD -------------------------------------------------------
# With M = L L^T the chain's quantities all follow from one forward substitution of NX + 1
# columns: G = L^-1 J^T and g = L^-1 u (u = tau - bias) give the tip mobility
# J M^-1 J^T = G^T G, J M^-1 u = G^T g, and after the coupling the accelerations
# M^-1 (u - J^T f) = L^-T (g - G f), one backward substitution of one column. No separate
# M^-1 J^T back-solves and J Y products.

def _reduce(n: int, m: int) -> list[str]:
    out = [f"static inline void scdd_fx_reduce{n}x{m}(const scdd_real *L, const scdd_real *J, const scdd_real *t,",
           "                                       const scdd_real *bias, const scdd_real *c, scdd_real *G, scdd_real *g,",
           "                                       scdd_real *Lam, scdd_real *Jg)", "{",
           "    /* G = L^-1 J^T (J: m x n), g = L^-1 (t - bias); Lam = G^T G, Jg = c + G^T g; stores after",
           "     * the arithmetic */"]
    cols = [(f"y{c}_", f"J[{c * n} + {{i}}]") for c in range(m)] + [("u_", "t[{i}] - bias[{i}]")]
    for pre, src in cols:
        for i in range(n):
            terms = "".join(f" - L[{i * n + k}] * {pre}{k}" for k in range(i))
            lhs = src.format(i=i)
            out.append(f"    const scdd_real {pre}{i} = ({lhs}{terms}) * L[{i * n + i}];")
    for i in range(n):
        for c in range(m):
            out.append(f"    G[{i * m + c}] = y{c}_{i};")
        out.append(f"    g[{i}] = u_{i};")
    for x in range(m):
        for y in range(x + 1):
            s = " + ".join(f"y{x}_{k} * y{y}_{k}" for k in range(n))
            out.append(f"    Lam[{x * m + y}] = {s};")
            if x != y:
                out.append(f"    Lam[{y * m + x}] = Lam[{x * m + y}];")
        out.append(f"    Jg[{x}] = c[{x}] + " + " + ".join(f"y{x}_{k} * u_{k}" for k in range(n)) + ";")
    out.append("}")
    return out


def _back(n: int, m: int) -> list[str]:
    out = [f"static inline void scdd_fx_back{n}x{m}(const scdd_real *L, const scdd_real *G, const scdd_real *g,",
           "                                     const scdd_real *f, scdd_real *x)", "{",
           "    /* x = L^-T (g - G f) */"]
    for i in reversed(range(n)):
        terms = "".join(f" - G[{i * m + c}] * f[{c}]" for c in range(m))
        terms += "".join(f" - L[{k * n + i}] * x{k}" for k in range(i + 1, n))
        out.append(f"    const scdd_real x{i} = (g[{i}]{terms}) * L[{i * n + i}];")
    out += [f"    x[{i}] = x{i};" for i in range(n)]
    out.append("}")
    return out


def _tri(n: int) -> list[str]:
    """Forward (L^-1 B) and backward (L^-T B) substitution alone, m columns."""
    out = [f"static inline void scdd_fx_fwd{n}(const scdd_real *L, scdd_real *B, int m)", "{", "    int c;",
           "    for (c = 0; c < m; ++c) {"]
    for i in range(n):
        terms = "".join(f" - L[{i * n + k}] * b{k}" for k in range(i))
        out.append(f"        const scdd_real b{i} = (B[{i} * m + c]{terms}) * L[{i * n + i}];")
    out += [f"        B[{i} * m + c] = b{i};" for i in range(n)]
    out += ["    }", "}", "",
            f"static inline void scdd_fx_bwd{n}(const scdd_real *L, scdd_real *B, int m)", "{", "    int c;",
            "    for (c = 0; c < m; ++c) {"]
    for i in reversed(range(n)):
        terms = "".join(f" - L[{k * n + i}] * b{k}" for k in range(i + 1, n))
        out.append(f"        const scdd_real b{i} = (B[{i} * m + c]{terms}) * L[{i * n + i}];")
    out += [f"        B[{i} * m + c] = b{i};" for i in range(n)]
    out += ["    }", "}"]
    return out


GENERIC = r"""/* the same for sizes above the unrolled ones, on the generic factor (scdd_chol: the pivot itself
 * on the diagonal, so these divide) */
static inline void scdd_gen_fwd(const scdd_real *L, int n, scdd_real *B, int m)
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
    }
}

static inline void scdd_gen_bwd(const scdd_real *L, int n, scdd_real *B, int m)
{
    int i, k, c;
    for (c = 0; c < m; ++c) {
        for (i = n - 1; i >= 0; --i) {
            scdd_real s = B[i * m + c];
            for (k = i + 1; k < n; ++k) {
                s -= L[k * n + i] * B[k * m + c];
            }
            B[i * m + c] = s / L[i * n + i];
        }
    }
}

static inline void scdd_gen_reduce(const scdd_real *L, int n, int m, const scdd_real *J, const scdd_real *t,
                                   const scdd_real *bias, const scdd_real *c, scdd_real *G, scdd_real *g,
                                   scdd_real *Lam, scdd_real *Jg)
{
    int i, x, y;
    for (i = 0; i < n; ++i) {
        for (x = 0; x < m; ++x) {
            G[i * m + x] = J[x * n + i];
        }
        g[i] = t[i] - bias[i];
    }
    scdd_gen_fwd(L, n, G, m);
    scdd_gen_fwd(L, n, g, 1);
    for (x = 0; x < m; ++x) {
        scdd_real w = c[x];
        for (y = 0; y <= x; ++y) {
            scdd_real v = SCDD_C(0.0);
            for (i = 0; i < n; ++i) {
                v += G[i * m + x] * G[i * m + y];
            }
            Lam[x * m + y] = v;
            Lam[y * m + x] = v;
        }
        for (i = 0; i < n; ++i) {
            w += G[i * m + x] * g[i];
        }
        Jg[x] = w;
    }
}

static inline void scdd_gen_back(const scdd_real *L, int n, int m, const scdd_real *G, const scdd_real *g,
                                 const scdd_real *f, scdd_real *x)
{
    int i, c;
    for (i = 0; i < n; ++i) {
        scdd_real v = g[i];
        for (c = 0; c < m; ++c) {
            v -= G[i * m + c] * f[c];
        }
        x[i] = v;
    }
    scdd_gen_bwd(L, n, x, 1);
}
"""


def reduce_source(pairs, tri_sizes=()) -> str:
    """The chain reduction and back-substitution for the (n, m) pairs a robot uses (n joints, m
    closure directions), the lone substitutions for tri_sizes, and their dispatchers
    scdd_fx_reduce(L, n, m, J, t, bias, c, G, g, Lam, Jg) (u = t - bias, Jg = c + G^T g), scdd_fx_back(L, n, m, G, g, f, x),
    scdd_fx_fwd(L, n, B, m), scdd_fx_bwd(L, n, B, m) (generic loops above UNROLL_MAX)."""
    pairs = sorted({(int(n), int(m)) for n, m in pairs if 0 < int(n) <= UNROLL_MAX})
    ts = sorted({int(n) for n in tri_sizes if 0 < int(n) <= UNROLL_MAX})
    out = ["/* SCDD's per-chain reduction, unrolled: one forward substitution of J^T and u, one backward",
           " * substitution of the result (factors of scdd_fx_chol: reciprocal pivots) */"]
    for n, m in pairs:
        out += _reduce(n, m) + [""] + _back(n, m) + [""]
    for n in ts:
        out += _tri(n) + [""]
    out.append(GENERIC)
    out += ["static inline void scdd_fx_reduce(const scdd_real *L, int n, int m, const scdd_real *J, const scdd_real *t,",
            "                                  const scdd_real *bias, const scdd_real *c, scdd_real *G, scdd_real *g,",
            "                                  scdd_real *Lam, scdd_real *Jg)", "{"]
    for n, m in pairs:
        out.append(f"    if (n == {n} && m == {m}) {{\n        scdd_fx_reduce{n}x{m}(L, J, t, bias, c, G, g, Lam, Jg);\n"
                   "        return;\n    }")
    out += ["    scdd_gen_reduce(L, n, m, J, t, bias, c, G, g, Lam, Jg);", "}", "",
            "static inline void scdd_fx_back(const scdd_real *L, int n, int m, const scdd_real *G, const scdd_real *g,",
            "                                const scdd_real *f, scdd_real *x)", "{"]
    for n, m in pairs:
        out.append(f"    if (n == {n} && m == {m}) {{\n        scdd_fx_back{n}x{m}(L, G, g, f, x);\n"
                   "        return;\n    }")
    out += ["    scdd_gen_back(L, n, m, G, g, f, x);", "}", ""]
    for kind in ("fwd", "bwd"):
        out += [f"static inline void scdd_fx_{kind}(const scdd_real *L, int n, scdd_real *B, int m)", "{",
                "    switch (n) {"]
        out += [f"    case {n}:\n        scdd_fx_{kind}{n}(L, B, m);\n        return;" for n in ts]
        out += ["    default:", f"        scdd_gen_{kind}(L, n, B, m);", "        return;", "    }", "}", ""]
    return "\n".join(out)


def finite_source(sizes) -> str:
    """scdd_fx_finite(x, n): the branchless finiteness test of scdd_finite_n (scdd.h) at the sizes a
    robot checks on every call (its state, inputs and result), the core's loop for any other n."""
    ns = sorted({int(n) for n in sizes if 0 < int(n) <= 64})
    out = ["/* finiteness of the fixed-size vectors checked on every call: scdd_finite_n with the size",
           " * known, so the compiler unrolls it (and in double vectorizes it) */"]
    for n in ns:
        out += [f"static inline int scdd_fx_finite{n}(const scdd_real *x)", "{",
                f"    return scdd_finite_n(x, {n});", "}", ""]
    out += ["static inline int scdd_fx_finite(const scdd_real *x, int n)", "{", "    switch (n) {"]
    out += [f"    case {n}:\n        return scdd_fx_finite{n}(x);" for n in ns]
    out += ["    default:", "        return scdd_all_finite(x, n);", "    }", "}", ""]
    return "\n".join(out)


def platform_source(nx: int, dx: int, patterns=None) -> str:
    """SCDD's platform coupling of one closure block, unrolled for NX closure directions and a
    DX-dimensional platform: with the block's mobility factor L_b (scdd_fx_chol layout),
    scdd_fx_block_add(b, ...): H = L_b^-1 A_b (A: NX x DX), h = L_b^-1 r, K += H^T H (lower
    triangle only), k += H^T h; scdd_fx_block_lambda(b, ...): lambda = L_b^-T (H nu - h).

    ``patterns``: per block, the entries of A_b that the platform kernel sets to a constant
    ({row * DX + col: value}; the identity and zeros of the attachment map): they are folded in,
    so the structural zeros of A_b, and those they leave in H, cost nothing."""
    n, m = nx, dx
    patterns = [dict(p) for p in (patterns or [{}])]
    distinct = list(dict.fromkeys(tuple(sorted(p.items())) for p in patterns))
    out = []
    for v, pat in enumerate(distinct):
        const = dict(pat)
        out += [f"static inline void scdd_fx_block_add_{v}(const scdd_real *L, const scdd_real *A, const scdd_real *r,",
                "                                       scdd_real *H, scdd_real *h, scdd_real *K, scdd_real *k)", "{"]
        if len(const) == n * m:
            out.append("    (void)A;")
        val = {}
        for c in range(m):
            for i in range(n):
                terms = []
                a0 = const.get(i * m + c)
                if a0 is None:
                    terms.append(f"A[{i * m + c}]")
                elif a0 != 0.0:
                    terms.append(f"SCDD_C({a0!r})")
                terms += [f" - L[{i * n + j}] * {val[c, j]}" for j in range(i) if val[c, j] is not None]
                if not terms:
                    val[c, i] = None
                    continue
                if terms[0].startswith(" - "):
                    terms[0] = "-" + terms[0][3:]
                expr = "".join(terms)
                expr = f"L[{i * n + i}]" if expr == "SCDD_C(1.0)" else f"({expr}) * L[{i * n + i}]"
                out.append(f"    const scdd_real a{c}_{i} = {expr};")
                val[c, i] = f"a{c}_{i}"
        for i in range(n):
            terms = "".join(f" - L[{i * n + j}] * r{j}" for j in range(i))
            out.append(f"    const scdd_real r{i} = (r[{i}]{terms}) * L[{i * n + i}];")
        for i in range(n):
            out += [f"    H[{i * m + c}] = {val[c, i] or 'SCDD_C(0.0)'};" for c in range(m)]
            out.append(f"    h[{i}] = r{i};")
        for y in range(m):
            for c in range(y + 1):
                t = [f"{val[y, i]} * {val[c, i]}" for i in range(n) if val[y, i] and val[c, i]]
                if t:
                    out.append(f"    K[{y * m + c}] += " + " + ".join(t) + ";")
            t = [f"{val[y, i]} * r{i}" for i in range(n) if val[y, i]]
            if t:
                out.append(f"    k[{y}] += " + " + ".join(t) + ";")
        out += ["}", "",
                f"static inline void scdd_fx_block_lambda_{v}(const scdd_real *L, const scdd_real *H, const scdd_real *h,",
                "                                          const scdd_real *nu, scdd_real *lam)", "{"]
        for i in reversed(range(n)):
            dot = "".join(f" + H[{i * m + c}] * nu[{c}]" for c in range(m) if val[c, i])
            terms = "".join(f" - L[{j * n + i}] * l{j}" for j in range(i + 1, n))
            out.append(f"    const scdd_real l{i} = (-h[{i}]{dot}{terms}) * L[{i * n + i}];")
        out += [f"    lam[{i}] = l{i};" for i in range(n)]
        out += ["}", ""]
    which = [distinct.index(tuple(sorted(p.items()))) for p in patterns]
    for kind, args, call in (("add", "const scdd_real *L, const scdd_real *A, const scdd_real *r,\n"
                                     "                                     scdd_real *H, scdd_real *h, scdd_real *K, scdd_real *k",
                              "L, A, r, H, h, K, k"),
                             ("lambda", "const scdd_real *L, const scdd_real *H, const scdd_real *h,\n"
                                        "                                        const scdd_real *nu, scdd_real *lam",
                              "L, H, h, nu, lam")):
        out += [f"static inline void scdd_fx_block_{kind}(int b, {args})", "{"]
        if len(distinct) == 1:
            out += ["    (void)b;", f"    scdd_fx_block_{kind}_0({call});"]
        else:
            out.append("    switch (b) {")
            for v in range(len(distinct)):
                for b in (b for b, w in enumerate(which) if w == v):
                    out.append(f"    case {b}:")
                out.append(f"        scdd_fx_block_{kind}_{v}({call});\n        return;")
            out += ["    default:", "        return;", "    }"]
        out += ["}", ""]
    return "\n".join(out)
