"""Structure-of-arrays blocks for forward_batch with SCDD: B states at a time, in two loops over
the rows of a block that a vectorizing compiler spreads across them (x86-64 AVX2: 4 doubles).

1. The chain kernels' straight-line code on arrays [k][B]: the sines and cosines of the joint
   angles first (SCDD_SINCOS_LANE, scdd_sincos's arithmetic with the quadrant chosen by
   selections), then the arithmetic.
2. The rest of forward_scdd for each row (Cholesky factors, closure, free accelerations, coupling
   solve, back-substitution), the generated functions copied inline into the loop on a data
   structure local to the row, their exits turned into a flag (the factorizations run to the end
   and report a failed pivot), and the result's finiteness.

A block runs so only if every input of its rows is finite and every angle within the range of the
branch-free sine-cosine (|x| <= SCDD_SINCOS_LANE_MAX; beyond, forward takes libm's); otherwise its
rows go one by one through forward, and so does a flagged row: every row gets forward's status and
zeroed result exactly. The same operations in the same order as forward: the results are equal bit
for bit (without floating-point contraction; with it, to round-off).

Generated for robots without a platform whose kernels take sines and cosines of coordinates only
(the FIVE-BAR); for the others, or when the generated functions do not have the form this takes, a
stub that handles no rows. Measured by `scdd bench --batch`.

Built from the generator's data, not from the C it wrote: the chain kernels' statement lists (the
tape's straight-line code, sym.emit), the Cholesky bodies of fixed_linalg, the bodies of the
closure (codegen's context); the C around them is generator/templates/soa.c.j2, the parts it shares with
forward_scdd (coupling solve, free accelerations, back-substitution) macros of scdd_parts.c.j2."""
from __future__ import annotations

import re

from . import fixed_linalg, templating

BLOCK = 4  # states per block: one AVX2 vector of doubles (8 measured no faster on x86-64)
CHOL_EXIT = "if (!(s > tol)) return SCDD_ERR_NOT_POSITIVE_DEFINITE;"


def _trig_line(name: str, ln: str, loads: dict, trig: list, rest: list) -> bool:
    """A sine-cosine pair of a coordinate: recorded in trig (hoisted into the block's first loop),
    its outputs read back in rest; False if ``ln`` is not one. ValueError for a sine or cosine of
    an expression."""
    pm = re.fullmatch(r"\s*SCDD_SINCOS(_SMALL|_TINY)?\((t\d+), &(t\d+), &(t\d+)\);", ln)
    if not pm:
        return False
    arg = loads.get(pm.group(2))
    if arg is None:
        raise ValueError(f"{name}: a sine or cosine of an expression, not of a coordinate")
    # the small angles' pairs are SCDD_SINCOS's bits, the tiny ones' their own
    trig.append((pm.group(3), pm.group(4), "SINCOS_TINY" if pm.group(1) == "_TINY" else "SINCOS", *arg))
    rest.append(f"        const scdd_real {pm.group(3)} = trig_{pm.group(3)}[s];")
    rest.append(f"        const scdd_real {pm.group(4)} = trig_{pm.group(4)}[s];")
    return True


def block_kernel(name: str, args, lines) -> dict:
    """Kernel ``name`` (array parameters ``args`` [(name, size)], body ``lines``: the tape's
    statements) across a block: its sine-cosine pairs hoisted into a first loop over the rows, the
    rest with every array parameter X[k] read as X[k][s]. ValueError when the body has a form this
    does not take (a sine or cosine of an expression or alone, a call it does not hoist)."""
    names = [a for a, _ in args]
    loads, trig, rest = {}, [], []
    for ln in lines:
        lm = re.fullmatch(r"\s*const scdd_real (t\d+) = (q|qd)\[(\d+)\];", ln)
        if lm:
            loads[lm.group(1)] = (lm.group(2), int(lm.group(3)))
        if re.fullmatch(r"\s*scdd_real (t\d+), (t\d+);", ln):
            continue  # the outputs of a shared sine-cosine pair: read from the first loop's arrays
        if _trig_line(name, ln, loads, trig, rest):
            continue
        if re.search(r"SCDD_(SIN|COS)\(", ln):
            raise ValueError(f"{name}: a sine or a cosine alone")
        if re.search(r"SCDD_[A-Z0-9]+\(", ln.replace("SCDD_C(", "").replace("SCDD_SQRT(", "")):
            raise ValueError(f"{name}: a call this transformation does not hoist: {ln.strip()}")
        # every array parameter X[k] becomes X[k][s] (not p->X[k], a parameter field)
        rest.append("    " + re.sub(rf"(?<![>.\w])({'|'.join(names)})\[(\d+)\]", r"\1[\2][s]", ln))
    # a coordinate read only for its sine or cosine is read in the first loop alone
    used = " ".join(rest)
    rest = [ln for ln in rest if not ((lm := re.fullmatch(r"\s*const scdd_real (t\d+) = (q|qd)\[\d+\]\[s\];", ln))
                                      and not re.search(rf"\b{lm.group(1)}\b", used.replace(ln, "")))]
    # not const: ISO C before C23 does not convert scdd_real (*)[B] to const scdd_real (*)[B]
    return dict(fn=name, args=list(args), trig=trig, trig_names=[x for t in trig for x in t[:2]], rest=rest,
                ranges=sorted({(v, k) for *_, v, k in trig}))


def _chol_lanes(sizes) -> list:
    """(n, body) of scdd_fx_chol<n>_lane: fixed_linalg's factorization with its early exit a flag
    (the same arithmetic to the end)."""
    out = []
    for n in sorted({int(n) for n in sizes if 0 < int(n) <= fixed_linalg.UNROLL_MAX}):
        body = fixed_linalg._chol(n)
        assert CHOL_EXIT in body
        out.append((n, ["bad |= !(s > tol);" if ln == CHOL_EXIT else ln for ln in body]))
    return out


def source(ctx: dict, chains, chol_sizes, B: int = BLOCK) -> str:
    """The static P__forward_soa of the generated P.c (after the SCDD section), or its stub.

    ``ctx``: the robot's context (codegen.context; all_dense: every chain in the dense form);
    ``chains``: per chain its dynamics kernel (fn, off, n, args, lines, dsts: where
    P__eval_tree puts its outputs), or None when it is not a kernel of its own (a shared class);
    ``chol_sizes``: the sizes fixed_linalg unrolls.

    A block of B rows: if every row's inputs are finite and every angle within the range of the
    branch-free sine-cosine (SCDD_SINCOS_LANE_MAX), the chain kernels across the block
    (structure of arrays), then for each row the rest of forward_scdd (Cholesky factors, closure,
    free accelerations, coupling solve, back-substitution) on a data structure local to the row,
    without a branch (the factorizations flag a failed pivot instead of returning), so that the
    compiler vectorizes this loop over the rows too; a flagged row, or one with a non-finite
    result, goes again through forward (its own status, its zeroed result); a block with a bad
    input or an angle out of range goes row by row through forward."""
    chol = _chol_lanes(chol_sizes)
    if ctx["platform"] or not ctx["all_dense"] or not chol or not chains or None in chains:
        return stub(ctx)
    try:
        kernels = {c["fn"]: block_kernel(c["fn"], c["args"], c["lines"]) for c in chains}
    except ValueError:
        return stub(ctx)
    rows, ranges, qd_rows, q_rows = [], [], [], []
    for i, c in enumerate(chains):
        outs = [(a, m, "dl." + dst[3:]) for (a, m), dst in zip(c["args"][2:], c["dsts"])]
        rows.append(dict(fn=c["fn"], n=c["n"], off=c["off"], outs=outs))
        ranges += [f"SCDD_FABS(q[(k + s) * NQ + {c['off'] + k}]) <= SCDD_SINCOS_LANE_MAX" if v == "q" else
                   f"SCDD_FABS(qd[(k + s) * NT + {c['off'] + k}]) <= SCDD_SINCOS_LANE_MAX"
                   for v, k in kernels[c["fn"]]["ranges"]]
        qd_rows += [(c["off"] + j, f"c{i}_qd[{j}][s]") for j in range(c["n"])]
        q_rows += [(c["off"] + j, f"c{i}_q[{j}][s]") for j in range(c["n"])]
    # the chains' coordinates are the whole state (no platform): checked by the compiler
    return templating.render("soa.c.j2", ctx, B=B, chains=rows, kernels=list(kernels.values()), chol=chol,
                             ranges=ranges, qd_rows=sorted(qd_rows), q_rows=sorted(q_rows), with_q=ctx["ripple"])


def stub(ctx: dict) -> str:
    """P__forward_soa that handles no rows (forward_batch takes every row through forward)."""
    return templating.render("soa.c.j2", ctx, chains=[])
