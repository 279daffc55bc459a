"""Fixed-size, unrolled Cholesky factorization and solves for the matrix sizes one robot uses.

The generic `scdd_chol` / `scdd_chol_solve` of the core library spend most of their instructions
on loop control and index arithmetic at the sizes of a chain (3 to 8 joints). The generator knows
every size at generation time, so it writes straight-line versions with the same arithmetic, in
the same order, and the same pivot test (a pivot must exceed SCDD_SINGULAR_TOL times the largest
diagonal entry). One difference in layout: the unrolled factor keeps the reciprocal 1 / L_jj on
its diagonal, so a factorization costs one square root and one division per pivot and the solves
only multiply (the generic routines divide for every entry). Only the matching solve reads a
factor; both dispatch on the same size. Sizes above UNROLL_MAX fall back to the generic routines
(code size grows as n^3).

The functions' frames, dispatchers and the generic loops are templates (templates/linalg_*.c.j2);
this module writes their straight-line bodies, one statement a line."""
from __future__ import annotations

from . import templating

UNROLL_MAX = 24


def _chol(n: int) -> list[str]:
    """The factor's entries are kept in locals and stored at the end (L and A may alias, so a
    store would make the compiler reload every entry read after it); the upper triangle is not
    written (no solve reads it; a data struct zeroed once keeps its zeros there)."""
    out = [f"if (SCDD_FABS(A[{i * n + i}]) > tol) tol = SCDD_FABS(A[{i * n + i}]);" for i in range(1, n)]
    out.append("tol *= SCDD_SINGULAR_TOL;")
    for i in range(n):
        for j in range(i + 1):
            terms = "".join(f" - l{i}_{k} * l{j}_{k}" for k in range(j))
            out.append(f"s = A[{i * n + j}]{terms};")
            if i == j:
                out.append("if (!(s > tol)) return SCDD_ERR_NOT_POSITIVE_DEFINITE;")
                out.append(f"const scdd_real l{i}_{i} = SCDD_C(1.0) / SCDD_SQRT(s);")
            else:
                out.append(f"const scdd_real l{i}_{j} = s * l{j}_{j};")
    out += [f"L[{i * n + j}] = l{i}_{j};" for i in range(n) for j in range(i + 1)]
    return out


def _solve(n: int) -> dict:
    """The solve of size n: reciprocal pivots r, column loads b, substitutions and stores."""
    out = []
    for i in range(n):
        terms = "".join(f" - L[{i * n + k}] * b{k}" for k in range(i))
        out.append(f"b{i} = (b{i}{terms}) * r{i};")
    for i in reversed(range(n)):
        terms = "".join(f" - L[{k * n + i}] * b{k}" for k in range(i + 1, n))
        out.append(f"b{i} = (b{i}{terms}) * r{i};")
    out += [f"B[{i} * m + c] = b{i};" for i in range(n)]
    return dict(r=[f"r{i} = L[{i * n + i}]" for i in range(n)], b=[f"b{i} = B[{i} * m + c]" for i in range(n)],
                solve=out)


def source(sizes) -> str:
    """Static inline fixed-size routines for the given sizes and the two dispatchers
    scdd_fx_chol(L, A, n) and scdd_fx_chol_solve(L, n, B, m) (generic above UNROLL_MAX)."""
    ns = sorted({int(n) for n in sizes if 0 < int(n) <= UNROLL_MAX})
    return templating.render("linalg_chol.c.j2", dict(sizes=[dict(n=n, chol=_chol(n), **_solve(n)) for n in ns]))


# ---- the per-chain reduction of SCDD -------------------------------------------------------
# With M = L L^T the chain's quantities all follow from one forward substitution of NX + 1
# columns: G = L^-1 J^T and g = L^-1 u (u = tau - bias) give the tip mobility
# J M^-1 J^T = G^T G, J M^-1 u = G^T g, and after the coupling the accelerations
# M^-1 (u - J^T f) = L^-T (g - G f), one backward substitution of one column. No separate
# M^-1 J^T back-solves and J Y products.

def _reduce(n: int, m: int) -> list[str]:
    out = []
    cols = [(f"y{c}_", f"J[{c * n} + {{i}}]") for c in range(m)] + [("u_", "t[{i}] - bias[{i}]")]
    for pre, src in cols:
        for i in range(n):
            terms = "".join(f" - L[{i * n + k}] * {pre}{k}" for k in range(i))
            lhs = src.format(i=i)
            out.append(f"const scdd_real {pre}{i} = ({lhs}{terms}) * L[{i * n + i}];")
    for i in range(n):
        for c in range(m):
            out.append(f"G[{i * m + c}] = y{c}_{i};")
        out.append(f"g[{i}] = u_{i};")
    for x in range(m):
        for y in range(x + 1):
            s = " + ".join(f"y{x}_{k} * y{y}_{k}" for k in range(n))
            out.append(f"Lam[{x * m + y}] = {s};")
            if x != y:
                out.append(f"Lam[{y * m + x}] = Lam[{x * m + y}];")
        out.append(f"Jg[{x}] = c[{x}] + " + " + ".join(f"y{x}_{k} * u_{k}" for k in range(n)) + ";")
    return out


def _back(n: int, m: int) -> list[str]:
    out = []
    for i in reversed(range(n)):
        terms = "".join(f" - G[{i * m + c}] * f[{c}]" for c in range(m))
        terms += "".join(f" - L[{k * n + i}] * x{k}" for k in range(i + 1, n))
        out.append(f"const scdd_real x{i} = (g[{i}]{terms}) * L[{i * n + i}];")
    return out + [f"x[{i}] = x{i};" for i in range(n)]


def _tri(n: int) -> dict:
    """Forward (L^-1 B) and backward (L^-T B) substitution alone, m columns."""
    fwd, bwd = [], []
    for i in range(n):
        terms = "".join(f" - L[{i * n + k}] * b{k}" for k in range(i))
        fwd.append(f"const scdd_real b{i} = (B[{i} * m + c]{terms}) * L[{i * n + i}];")
    for i in reversed(range(n)):
        terms = "".join(f" - L[{k * n + i}] * b{k}" for k in range(i + 1, n))
        bwd.append(f"const scdd_real b{i} = (B[{i} * m + c]{terms}) * L[{i * n + i}];")
    stores = [f"B[{i} * m + c] = b{i};" for i in range(n)]
    return dict(n=n, fwd=fwd + stores, bwd=bwd + stores)


def reduce_source(pairs, tri_sizes=()) -> str:
    """The chain reduction and back-substitution for the (n, m) pairs a robot uses (n joints, m
    closure directions), the lone substitutions for tri_sizes, and their dispatchers
    scdd_fx_reduce(L, n, m, J, t, bias, c, G, g, Lam, Jg) (u = t - bias, Jg = c + G^T g), scdd_fx_back(L, n, m, G, g, f, x),
    scdd_fx_fwd(L, n, B, m), scdd_fx_bwd(L, n, B, m) (generic loops above UNROLL_MAX)."""
    pairs = sorted({(int(n), int(m)) for n, m in pairs if 0 < int(n) <= UNROLL_MAX})
    ts = sorted({int(n) for n in tri_sizes if 0 < int(n) <= UNROLL_MAX})
    return templating.render("linalg_reduce.c.j2", dict(
        pairs=[dict(n=n, m=m, reduce=_reduce(n, m), back=_back(n, m)) for n, m in pairs], tri=[_tri(n) for n in ts]))


def finite_source(sizes) -> str:
    """scdd_fx_finite(x, n): the branchless finiteness test of scdd_finite_n (scdd.h) at the sizes a
    robot checks on every call (its state, inputs and result), the core's loop for any other n."""
    return templating.render("linalg_finite.c.j2", dict(sizes=sorted({int(n) for n in sizes if 0 < int(n) <= 64})))


def _block_add(n: int, m: int, const: dict) -> tuple[list, dict]:
    """The body of scdd_fx_block_add for one pattern of constant entries of A_b, and the names of
    the entries of H it computes ({(col, row): local or None for a structural zero})."""
    out = ["(void)A;"] if len(const) == n * m else []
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
            out.append(f"const scdd_real a{c}_{i} = {expr};")
            val[c, i] = f"a{c}_{i}"
    for i in range(n):
        terms = "".join(f" - L[{i * n + j}] * r{j}" for j in range(i))
        out.append(f"const scdd_real r{i} = (r[{i}]{terms}) * L[{i * n + i}];")
    for i in range(n):
        out += [f"H[{i * m + c}] = {val[c, i] or 'SCDD_C(0.0)'};" for c in range(m)]
        out.append(f"h[{i}] = r{i};")
    for y in range(m):
        for c in range(y + 1):
            t = [f"{val[y, i]} * {val[c, i]}" for i in range(n) if val[y, i] and val[c, i]]
            if t:
                out.append(f"K[{y * m + c}] += " + " + ".join(t) + ";")
        t = [f"{val[y, i]} * r{i}" for i in range(n) if val[y, i]]
        if t:
            out.append(f"k[{y}] += " + " + ".join(t) + ";")
    return out, val


def _block_lambda(n: int, m: int, val: dict) -> list:
    out = []
    for i in reversed(range(n)):
        dot = "".join(f" + H[{i * m + c}] * nu[{c}]" for c in range(m) if val[c, i])
        terms = "".join(f" - L[{j * n + i}] * l{j}" for j in range(i + 1, n))
        out.append(f"const scdd_real l{i} = (-h[{i}]{dot}{terms}) * L[{i * n + i}];")
    return out + [f"lam[{i}] = l{i};" for i in range(n)]


def platform_source(nx: int, dx: int, patterns=None) -> str:
    """SCDD's platform coupling of one closure block, unrolled for NX closure directions and a
    DX-dimensional platform: with the block's mobility factor L_b (scdd_fx_chol layout),
    scdd_fx_block_add(b, ...): H = L_b^-1 A_b (A: NX x DX), h = L_b^-1 r, K += H^T H (lower
    triangle only), k += H^T h; scdd_fx_block_lambda(b, ...): lambda = L_b^-T (H nu - h).

    ``patterns``: per block, the entries of A_b that the platform kernel sets to a constant
    ({row * DX + col: value}; the identity and zeros of the attachment map): they are folded in,
    so the structural zeros of A_b, and those they leave in H, cost nothing."""
    patterns = [dict(p) for p in (patterns or [{}])]
    distinct = list(dict.fromkeys(tuple(sorted(p.items())) for p in patterns))
    which = [distinct.index(tuple(sorted(p.items()))) for p in patterns]
    variants = []
    for v, pat in enumerate(distinct):
        add, val = _block_add(nx, dx, dict(pat))
        variants.append(dict(add=add, lam=_block_lambda(nx, dx, val), blocks=[b for b, w in enumerate(which) if w == v]))
    return templating.render("linalg_platform.c.j2", dict(variants=variants))
