"""Floating-point operation counts of one direct-dynamics call, per method and operation type.

The straight-line kernels are counted exactly by the generator's tape (what is emitted after
constant folding and common subexpressions); the loops of the C core and of the templates are
counted by mirroring them here, loop for loop, with the robot's sizes. The counts cover the
arithmetic of one call of `<robot>_forward`; comparisons, index arithmetic and the finiteness
checks of the inputs are not floating-point arithmetic and are not counted.
"""
from __future__ import annotations

from collections import Counter as _Counter

OPS = ("+", "-", "*", "/", "sqrt")
# arithmetic of one double scdd_sincos (include/scdd/scdd.h): the reduction 17, the sine's
# polynomial with the tail 17, the cosine's 21
SINCOS_FLOPS = 55


class Ops(_Counter):
    """Operation counts that add and scale."""

    def __add__(self, o):
        r = Ops(self)
        r.update(o)
        return r

    def __mul__(self, k):
        return Ops({key: v * k for key, v in self.items()})

    __rmul__ = __mul__


Counter = Ops  # every count below is an Ops


def C(**kw):
    c = Counter()
    for k, v in kw.items():
        c[{"add": "+", "sub": "-", "mul": "*", "div": "/", "sqrt": "sqrt"}[k]] += v
    return c


def dot(n, acc="add"):
    """sum of n products accumulated into a value that starts from another value"""
    return C(mul=n, **{acc: n})


def chol(n):
    """The generated code's Cholesky: unrolled up to fixed_linalg.UNROLL_MAX (one square root and
    one reciprocal per pivot, off-diagonal entries multiplied), the core's above (a division each)."""
    from .fixed_linalg import UNROLL_MAX

    c = Counter()
    for i in range(n):
        for j in range(i + 1):
            c += C(mul=j, sub=j)
            if i == j:
                c += C(sqrt=1, div=1) if n <= UNROLL_MAX else C(sqrt=1)
            else:
                c += C(mul=1) if n <= UNROLL_MAX else C(div=1)
    return c


def chol_solve(n, m=1):
    """Forward and back substitution of m columns: the unrolled form multiplies by the stored
    reciprocal pivots, the core's divides."""
    from .fixed_linalg import UNROLL_MAX

    piv = C(mul=1) if n <= UNROLL_MAX else C(div=1)
    c = Counter()
    for _ in range(m):
        for i in range(n):
            c += C(mul=i, sub=i) + piv
        for i in range(n):
            c += C(mul=n - 1 - i, sub=n - 1 - i) + piv
    return c


def lu(n):
    c = Counter()
    for k in range(n):
        for _ in range(k + 1, n):
            c += C(div=1) + C(mul=n - k - 1, sub=n - k - 1)
    return c


def lu_solve(n, m=1):
    c = Counter()
    for _ in range(m):
        for i in range(n):
            c += C(mul=i, sub=i)
        for i in range(n):
            c += C(mul=n - 1 - i, sub=n - 1 - i, div=1)
    return c


def dense_chain(k, nx):
    """SCDD's dense form of one chain of k joints and nx closure directions beyond its dynamics
    kernel: the Cholesky factor, one forward substitution of nx + 1 columns (Y = L^-1 J^T,
    a = L^-1 u), the mobility Y^T Y, Y^T a + Jdot qd, and after the coupling one backward
    substitution of a - Y f."""
    def fwd(m=1):
        return m * sum((C(mul=i + 1, sub=i) for i in range(k)), Counter())

    c = chol(k) + C(sub=k) + fwd(nx + 1) + (nx * (nx + 1) // 2) * C(mul=k, add=k - 1) + nx * dot(k)
    return c + nx * C(mul=k, sub=k) + fwd()


def kernel_counts(manifest, name):
    """Sum of one kernel over all chains (and the platform's, if named)."""
    c = Counter()
    for part, kernels in manifest["op_counts"].items():
        if part.startswith("chain") and name in kernels:
            c += Counter({k: v for k, v in kernels[name].items() if k in OPS or k in ("sin", "cos")})
    return c


def _platform(manifest, name):
    pf = manifest["op_counts"].get("platform", {})
    return Counter({k: v for k, v in pf.get(name, {}).items()})


def method_counts(desc, manifest, paper_sweeps=0):
    """{method: Counter} for one forward call at a consistent state (Newton: one residual check)."""
    s = manifest["sizes"]
    n = [len(c.joints) for c in desc.chains]
    NX, NC, NT, NAE, ND, DX, NB = s["NX"], s["NC"], s["NT"], s["NAE"], s["ND"], s["DX"], s["NB"]
    dyn = kernel_counts(manifest, "dynamics") + _platform(manifest, "dynamics")
    kin = kernel_counts(manifest, "kinematics") + _platform(manifest, "kinematics")
    chols = sum((chol(k) for k in n), Counter())
    # h and A qd: per closure row, each involved chain's tip term and J_i qd_i
    closure = C(add=NC * 2 * (2 if DX == 0 else 1), mul=0) + C(mul=NC * max(n), add=NC * max(n))
    # the inputs scattered into the tree times the actuator gains (tau_tree)
    tree = dyn + chols + closure + C(mul=NAE)
    out = {}
    # SCDD exact: per chain one forward substitution of NX + 1 columns (Y = L^-1 J^T, a = L^-1 u),
    # the mobility Y^T Y (NX (NX + 1) / 2 dots), Y^T a + Jdot qd, and after the coupling one backward
    # substitution of a - Y f (upper bounds: the platform blocks skip the structural zeros of A_b)
    def fwd(k, m=1):
        return m * sum((C(mul=i + 1, sub=i) for i in range(k)), Counter())

    # a chain in the articulated-body form (manifest chain_forms, codegen.chain_forms): its two
    # straight-line kernels, counted by the tape, instead of the dynamics kernel, the Cholesky
    # factor, the reduction and the back-substitution
    forms = manifest.get("chain_forms") or ["dense"] * len(n)
    c = tree + Counter()
    for i, k in enumerate(n):
        if forms[i] == "articulated":
            ops = manifest["op_counts"][f"chain{i}"]
            own = Counter({key: v for key, v in ops["dynamics"].items() if key in OPS or key in ("sin", "cos")})
            c = c + Counter({key: -v for key, v in (own + chol(k)).items()})
            for name in ("articulated", "articulated_back"):
                c += Counter({key: v for key, v in ops[name].items() if key in OPS or key in ("sin", "cos")})
            continue
        c += dense_chain(k, NX) + Counter({key: -v for key, v in chol(k).items()})  # chol: in tree
    if DX:
        for i in range(NB):
            c += C(sub=2 * NX) + chol(NX) + fwd(NX, DX + 1)  # r_b, the mobility's factor, H_b, h_b
            c += (DX * (DX + 1) // 2) * dot(NX) + DX * dot(NX)  # H^T H (lower), H^T h
        c += chol(DX) + chol_solve(DX, 1)
        c += NB * (NX * dot(DX) + fwd(NX))  # lambda_b = L_b^-T (H nudot - h)
    else:
        c += C(add=NC * NC * len(n), sub=NC * len(n))
        c += chol(NC) + chol_solve(NC, 1)
    c += C(sub=NC * len(n))  # tip forces
    out["scdd"] = c
    # L-D'A: Newton check at the consistent state (kinematics), A, LU of A_d, W, qd, tree, w0, M_c
    c = kin + closure + lu(ND) + NAE * lu_solve(ND) + C(mul=NT * NAE, add=NT * NAE) + tree
    c += lu_solve(ND) + closure
    for k in n:
        c += C(sub=k) + k * C(mul=k, sub=k) + k * NAE * dot(k) + NAE * NAE * dot(k)
    if DX:
        c += DX * (C(sub=1) + C(mul=DX, sub=DX)) + DX * NAE * dot(DX) + NAE * NAE * dot(DX)
    c += NAE * dot(NT) + chol(NAE) + chol_solve(NAE, 1) + NT * dot(NAE)
    out["lda"] = c
    # KKT: tree, A, one LU of NT + NC, one solve
    N = NT + NC
    c = tree + C(sub=NT + NC) + lu(N) + lu_solve(N, 1) + C(mul=NC * len(n), add=NC * len(n))
    out["kkt"] = c
    # chapter loop: tree, A, LU(A_d), W, w0, then per sweep (k + 1): passive trajectory, (35),
    # (38), (39) per chain, (40), (34)
    c = tree + closure + lu(ND) + NAE * lu_solve(ND) + lu_solve(ND)
    sweep = NT * dot(NAE) + sum((k * dot(k) for k in n), Counter()) + NAE * dot(ND)
    for k in n:
        sweep += lu(NX) + lu_solve(NX) + C(sub=k) + k * C(mul=NX, sub=NX) + chol_solve(k, 1)
    if DX:
        sweep += DX * dot(DX) + lu_solve(DX) + len(n) * NX * dot(1)
        c += lu(DX)
    sweep += C(sub=NAE)
    c += (paper_sweeps + 1) * sweep
    out["scdd_paper"] = c
    return out


def total(c):
    return sum(v for k, v in c.items() if k in OPS)


def floor(c):
    """The operation-count floor of one call: {flops (+ - * /), sqrt, sincos (pairs), instructions}
    where ``instructions`` counts each arithmetic operation as one scalar instruction and each
    sin/cos pair as the SINCOS_FLOPS operations of scdd_sincos; loads, stores, moves, compares
    and branches come on top of it."""
    flops = sum(c.get(k, 0) for k in ("+", "-", "*", "/"))
    pairs = c.get("sin", 0)
    return dict(flops=int(flops), sqrt=int(c.get("sqrt", 0)), sincos=int(pairs),
                instructions=int(flops + c.get("sqrt", 0) + SINCOS_FLOPS * pairs))
