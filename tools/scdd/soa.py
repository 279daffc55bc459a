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
stub that handles no rows. Measured by `scdd bench --batch`."""
from __future__ import annotations

import re

BLOCK = 4  # states per block: one AVX2 vector of doubles (8 measured no faster on x86-64)


def _kernel(src: str, name: str):
    """(array parameters [(name, size)], body lines) of kernel ``name`` in the kernels source."""
    m = re.search(rf"^void {name}\((.*?)\)\n\{{\n(.*?)\n\}}\n", src, flags=re.M | re.S)
    if not m:
        raise ValueError(f"kernel {name} not found")
    args = [(a.group(1), int(a.group(2))) for a in re.finditer(r"scdd_real (\w+)\[(\d+)\]", m.group(1))]
    return args, m.group(2).split("\n")


def _block_kernel(src: str, name: str, P: str, B: int) -> str:
    args, body = _kernel(src, name)
    names = [a for a, _ in args]
    loads, trig, rest = {}, [], []
    for ln in body:
        if ln.strip() == "(void)p;":
            continue
        lm = re.fullmatch(r"\s*const scdd_real (t\d+) = (q|qd)\[(\d+)\];", ln)
        if lm:
            loads[lm.group(1)] = (lm.group(2), int(lm.group(3)))
        dm = re.fullmatch(r"\s*scdd_real (t\d+), (t\d+);", ln)
        if dm:  # the outputs of a shared sine-cosine pair: read from the first loop's arrays below
            continue
        pm = re.fullmatch(r"\s*SCDD_SINCOS(_SMALL|_TINY)?\((t\d+), &(t\d+), &(t\d+)\);", ln)
        if pm:
            arg = loads.get(pm.group(2))
            if arg is None:
                raise ValueError(f"{name}: a sine or cosine of an expression, not of a coordinate")
            # the small angles' pairs are SCDD_SINCOS's bits, the tiny ones' their own
            trig.append(((pm.group(3), pm.group(4)), "SINCOS_TINY" if pm.group(1) == "_TINY" else "SINCOS", arg))
            rest.append(f"        const scdd_real {pm.group(3)} = trig_{pm.group(3)}[s];")
            rest.append(f"        const scdd_real {pm.group(4)} = trig_{pm.group(4)}[s];")
            continue
        tm = re.fullmatch(r"\s*const scdd_real (t\d+) = SCDD_(SIN|COS)\((t\d+)\);", ln)
        if tm:
            arg = loads.get(tm.group(3))
            if arg is None:
                raise ValueError(f"{name}: a sine or cosine of an expression, not of a coordinate")
            trig.append((tm.group(1), tm.group(2), arg))
            ln = f"    const scdd_real {tm.group(1)} = trig_{tm.group(1)}[s];"
        elif re.search(r"SCDD_[A-Z0-9]+\(", ln.replace("SCDD_C(", "").replace("SCDD_SQRT(", "")):
            raise ValueError(f"{name}: a call this transformation does not hoist: {ln.strip()}")
        # every array parameter X[k] becomes X[k][s] (not p->X[k], a parameter field)
        ln = re.sub(rf"(?<![>.\w])({'|'.join(names)})\[(\d+)\]", r"\1[\2][s]", ln)
        rest.append("    " + ln)
    # a coordinate read only for its sine or cosine is read in the first loop alone
    used = " ".join(rest)
    rest = [ln for ln in rest if not ((lm := re.fullmatch(r"\s*const scdd_real (t\d+) = (q|qd)\[\d+\]\[s\];", ln))
                                      and not re.search(rf"\b{lm.group(1)}\b", used.replace(ln, "")))]
    # not const: ISO C before C23 does not convert scdd_real (*)[B] to const scdd_real (*)[B]
    params = ", ".join(f"scdd_real {a}[{n}][{B}]" for a, n in args)
    out = [f"static void {name}_x{B}(const {P}_params *p, {params})", "{", "    int s;"]
    names_t = [x for t, _, _ in trig for x in (t if isinstance(t, tuple) else (t,))]
    out += [f"    scdd_real trig_{t}[{B}];" for t in names_t]
    out += [f"    (void)p;", f"    for (s = 0; s < {B}; ++s) {{"]
    if any(fn not in ("SINCOS", "SINCOS_TINY") for _, fn, _ in trig):  # a lone sine or cosine: libm's, a call
        raise ValueError(f"{name}: a sine or a cosine alone")
    # the branch-free sine-cosine (the same bits as SCDD_SINCOS, or SCDD_SINCOS_TINY); the block checks
    # its range
    out += [f"        SCDD_{fn}_LANE({v}[{k}][s], &trig_{t[0]}[s], &trig_{t[1]}[s]);" for t, fn, (v, k) in trig]
    out += ["    }", f"    for (s = 0; s < {B}; ++s) {{", *rest, "    }", "}", ""]
    return "\n".join(out), sorted({arg for _, _, arg in trig})


HEAD = """/* forward_batch with SCDD: rows k .. k + {B} - 1 at a time; returns the rows handled */
static int {P}__forward_soa(const {P}_params *p, const {P}_options *o, int n, const scdd_real *q,
                     const scdd_real *qd, const scdd_real *tau, scdd_real *qdd, scdd_status *status,
                     scdd_status *first, {P}_data *d)
{{"""


def stub(P: str) -> str:
    return (HEAD.format(P=P, B=0) + "\n    (void)p; (void)o; (void)n; (void)q; (void)qd; (void)tau; (void)qdd;"
            " (void)status; (void)first; (void)d;\n    return 0;\n}\n").replace(
        "SCDD: rows k .. k + 0 - 1 at a time; returns the rows handled",
        "SCDD in blocks: not for this robot (a platform, a chain in the articulated form, or a kernel the "
        "transformation does not take)")


def _func(c_text: str, head: str) -> tuple[str, str]:
    """(signature line, body) of the function whose definition starts with ``head``."""
    m = re.search(rf"^({re.escape(head)}[^;{{}}]*?)\n\{{\n(.*?)\n\}}\n", c_text, flags=re.M | re.S)
    if not m:
        raise ValueError(f"{head}: not found")
    return m.group(1), m.group(2)


CHOL_EXIT = "if (!(s > tol)) return SCDD_ERR_NOT_POSITIVE_DEFINITE;"


def _lane_chol(c_text: str) -> str:
    """scdd_fx_chol_lane: the unrolled Cholesky factorizations of the generated file without their
    early exits (the same arithmetic to the end; 0, or 1 when a pivot failed where the factorization
    returns SCDD_ERR_NOT_POSITIVE_DEFINITE), and a dispatcher (other sizes: scdd_chol)."""
    out, sizes = [], []
    for m in re.finditer(r"^static inline int scdd_fx_chol(\d+)\(scdd_real \*L, const scdd_real \*A\)\n\{\n(.*?)\n\}\n",
                         c_text, flags=re.M | re.S):
        n, body = int(m.group(1)), m.group(2)
        rest = body.replace(CHOL_EXIT, "").replace("return SCDD_OK;", "")
        rest = re.sub(r"if \(SCDD_FABS\(A\[\d+\]\) > tol\) tol = SCDD_FABS\(A\[\d+\]\);", "", rest)
        if CHOL_EXIT not in body or re.search(r"\b(if|return|for|while|goto)\b", rest):
            raise ValueError(f"scdd_fx_chol{n}: not the straight-line factorization this takes")
        body = body.replace(CHOL_EXIT, "bad |= !(s > tol);").replace("return SCDD_OK;", "return bad;")
        out.append(f"SCDD_LANE scdd_lane_flag scdd_fx_chol{n}_lane(scdd_real *L, const scdd_real *A)\n{{\n"
                   f"    scdd_lane_flag bad = 0;\n{body}\n}}\n")
        sizes.append(n)
    if not sizes:
        raise ValueError("no unrolled Cholesky factorization")
    cases = "".join(f"    case {n}:\n        return scdd_fx_chol{n}_lane(L, A);\n" for n in sizes)
    out.append("SCDD_LANE scdd_lane_flag scdd_fx_chol_lane(scdd_real *L, const scdd_real *A, int n)\n{\n"
               "    switch (n) {\n"
               f"{cases}    default:\n        return scdd_chol(L, A, n) != SCDD_OK;\n    }}\n}}\n")
    return "\n".join(out)


COUPLING_EXIT = """    if (scdd_fx_chol(Lk, d->coupling, NC) != SCDD_OK) {
        return SCDD_ERR_SINGULAR;
    }"""


def _lane_coupling(c_text: str) -> str:
    """scdd_coupling_solve_lane: the coupling solve of chains meeting at a point without its exit
    (0, or 1 where it returns SCDD_ERR_SINGULAR)."""
    sig, body = _func(c_text, "static int scdd_coupling_solve(")
    rest = body.replace(COUPLING_EXIT, "").replace("    return SCDD_OK;", "")
    if body.count(COUPLING_EXIT) != 1 or not body.endswith("    return SCDD_OK;") or \
            re.search(r"\b(if|return|goto)\b", rest):
        raise ValueError("scdd_coupling_solve: not the point coupling this takes")
    body = body.replace(COUPLING_EXIT, "    bad |= scdd_fx_chol_lane(Lk, d->coupling, NC);")
    body = body[:-len("return SCDD_OK;")] + "return bad;"
    sig = sig.replace("static int scdd_coupling_solve(", "SCDD_LANE scdd_lane_flag scdd_coupling_solve_lane(")
    return f"{sig}\n{{\n    scdd_lane_flag bad = 0;\n{body}\n}}\n"


def _lane_copy(c_text: str, head: str, name: str) -> str:
    """A copy of the static function ``head`` ... named ``name``_lane, static inline: called once,
    in the loop over a block's rows, so the compiler inlines it there and the loop can vectorize."""
    sig, body = _func(c_text, head)
    sig = sig.replace(f"static void {name}(", f"SCDD_LANE void {name}_lane(")
    if f"{name}_lane(" not in sig:
        raise ValueError(f"{name}: not a static void function")
    return f"{sig}\n{{\n{body}\n}}\n"


def _lane_free(c_text: str, P: str) -> tuple[str, bool]:
    """scdd_free_accelerations_lane: the free accelerations as scdd_eval computes them after the
    Cholesky factors (every chain dense): the tree torques (with the torque ripple, which takes the
    configuration, when the robot has one) and each chain's reduction; and whether it takes q."""
    _, body = _func(c_text, "static int scdd_eval(")
    m = re.search(rf"^(    {P}__tau_tree\(p, tau, tau_t\);\n.*?)^    {P}__closure_from_tips\(qd, d\);", body,
                  flags=re.M | re.S)
    if not m:
        raise ValueError("scdd_eval: not the dense form this takes")
    part = m.group(1)
    with_q = f"{P}__ripple_add(p, q, tau_t);" in part
    rest = re.sub(r"\s+", " ", part.replace(f"{P}__ripple_add(p, q, tau_t);", "")).strip()
    if not rest.startswith(f"{P}__tau_tree(p, tau, tau_t); for (i = 0; i < NCH; ++i) {{ scdd_fx_reduce(") or \
            re.search(r"\b(if|return|goto)\b", rest):
        raise ValueError("scdd_eval: its free accelerations are not the tree torques and the reductions")
    q_arg = "const scdd_real q[NQ], " if with_q else ""
    return (f"SCDD_LANE void scdd_free_accelerations_lane(const {P}_params *p, {q_arg}const scdd_real tau[NAE], "
            f"{P}_data *d)\n{{\n    int i;\n    scdd_real tau_t[NT];\n{part}}}\n", with_q)


def source(c_text: str, kernels_text: str, P: str, has_platform: bool, B: int = BLOCK) -> str:
    """The static P__forward_soa of the generated P.c (after the SCDD section), or its stub.

    A block of B rows: if every row's inputs are finite and every angle within the range of the
    branch-free sine-cosine (SCDD_SINCOS_LANE_MAX), the chain kernels across the block
    (structure of arrays), then for each row the rest of forward_scdd (Cholesky factors, closure,
    free accelerations, coupling solve, back-substitution) on a data structure local to the row,
    without a branch (the factorizations flag a failed pivot instead of returning), so that the
    compiler vectorizes this loop over the rows too; a flagged row, or one with a non-finite
    result, goes again through forward (its own status, its zeroed result); a block with a bad
    input or an angle out of range goes row by row through forward."""
    try:
        if has_platform:
            raise ValueError("a platform or an articulated chain")
        ev = re.search(rf"static int {P}__eval_tree\([^;{{]*\)\n\{{\n(.*?)\n\}}\n", c_text, flags=re.S).group(1)
        calls = re.findall(rf"^\s*({P}_chain\d+_dynamics)\(p, q \+ (\d+), qd \+ (\d+), (.*?)\);$", ev, flags=re.M)
        rest = re.sub(rf"^\s*{P}_chain\d+_dynamics\(.*?\);\n", "", ev, flags=re.M)
        if not calls or re.sub(r"\s+", " ", rest).strip() not in tuple(
                f"int i, rc; for (i = 0; i < NCH; ++i) {{ rc = scdd_fx_chol(d->L[i], d->M[i], {chn}); "
                f"if (rc != SCDD_OK) {{ return rc; }} }} {P}__closure_from_tips(qd, d); return SCDD_OK;"
                for chn in ("CH_N[i]", "CHN(i)")):
            raise ValueError("eval_tree is not kernels, Cholesky factors and the closure")
        kernels = {fn: _block_kernel(kernels_text, fn, P, B) for fn in dict.fromkeys(f for f, *_ in calls)}
        free, with_q = _lane_free(c_text, P)
        lanes = "\n".join([_lane_chol(c_text), _lane_coupling(c_text), free] + [
            _lane_copy(c_text, f"static void {fn}(", fn)
            for fn in (f"{P}__closure_from_tips", "scdd_back_substitute")])
    except (ValueError, AttributeError):
        return stub(P)
    free_call = "scdd_free_accelerations_lane(p, ql, tl, &dl)" if with_q else "scdd_free_accelerations_lane(p, tl, &dl)"
    decl, run, to_row, ranges, qd_rows, q_rows = [], [], [], [], [], []
    for i, (fn, qo, vo, outs) in enumerate(calls):
        args, _ = _kernel(kernels_text, fn)
        outs = [x.strip() for x in outs.split(",")]
        nqi = dict(args)["q"]
        decl.append(f"    scdd_real c{i}_q[{nqi}][{B}], c{i}_qd[{nqi}][{B}];")
        decl += [f"    scdd_real c{i}_{a}[{m}][{B}];" for a, m in args if a not in ("q", "qd")]
        run.append(f"        for (s = 0; s < {B}; ++s) {{\n            for (j = 0; j < {nqi}; ++j) {{\n"
                   f"                c{i}_q[j][s] = q[(k + s) * NQ + {qo} + j];\n"
                   f"                c{i}_qd[j][s] = qd[(k + s) * NT + {vo} + j];\n            }}\n        }}")
        run.append(f"        {fn}_x{B}(p, c{i}_q, c{i}_qd, " +
                   ", ".join(f"c{i}_{a}" for a, _ in args if a not in ("q", "qd")) + ");")
        for (a, m), dst in zip([x for x in args if x[0] not in ("q", "qd")], outs):
            if not dst.startswith("d->"):  # not an output into the data structure: not this form
                return stub(P)
            dst = "dl." + dst[3:]
            to_row += [f"            ({dst})[{j}] = c{i}_{a}[{j}][s];" for j in range(m)]
        ranges += [f"SCDD_FABS(q[(k + s) * NQ + {int(qo) + kk}]) <= SCDD_SINCOS_LANE_MAX" if v == "q" else
                   f"SCDD_FABS(qd[(k + s) * NT + {int(vo) + kk}]) <= SCDD_SINCOS_LANE_MAX"
                   for v, kk in kernels[fn][1]]
        qd_rows += [(int(vo) + j, f"c{i}_qd[{j}][s]") for j in range(nqi)]
        q_rows += [(int(qo) + j, f"c{i}_q[{j}][s]") for j in range(nqi)]
    qd_rows.sort()
    q_rows.sort()
    if [a for a, _ in qd_rows] != list(range(len(qd_rows))) or [a for a, _ in q_rows] != list(range(len(q_rows))):
        return stub(P)
    # the chains' coordinates are the whole state (no platform): checked by the compiler
    check = ("/* the functions of a block's row loop: inline there whatever the size of the caller */\n"
             "#if defined(__GNUC__)\n#define SCDD_LANE static inline __attribute__((always_inline))\n#else\n"
             "#define SCDD_LANE static inline\n#endif\n"
             "/* a row's failure flag, as wide as scdd_real: the loop over rows vectorizes at one width */\n"
             "#ifdef SCDD_USE_FLOAT\ntypedef int32_t scdd_lane_flag;\n#else\ntypedef int64_t scdd_lane_flag;\n#endif\n")
    check += (f"typedef char {P}__soa_state_is_the_chains[(NT == {len(qd_rows)} && NQ == {len(q_rows)}) ? 1 : -1];\n")
    nl = "\n"
    qd_set = "\n".join(f"            qdl[{a}] = {b};" for a, b in qd_rows)
    q_set = "\n".join(f"            ql[{a}] = {b};" for a, b in q_rows) if with_q else ""
    ranges_c = "".join(f" &&\n                 {r}" for r in ranges)
    body = f"""{HEAD.format(P=P, B=B)}
    int k, s, j, ok;
    scdd_lane_flag bad_row[{B}];
    scdd_real b_tau[NAE][{B}], b_qdd[NT][{B}];
{nl.join(decl)}
    for (k = 0; k + {B} <= n; k += {B}) {{
        /* the block only if every input is finite and every angle within the lane sine-cosine's
         * range; else its rows one by one */
        ok = 1;
        for (s = 0; s < {B}; ++s) {{
            ok = ok && {P}__check(({P}_params const *)0, q + (k + s) * NQ, qd + (k + s) * NT,
                                   tau + (k + s) * NAE) == SCDD_OK{ranges_c};
        }}
        if (!ok) {{
            for (s = 0; s < {B}; ++s) {{
                bad_row[s] = 1;
            }}
        }} else {{
{nl.join(nl.join("    " + x for x in r.split(nl)) for r in run)}
            for (s = 0; s < {B}; ++s) {{
                for (j = 0; j < NAE; ++j) {{
                    b_tau[j][s] = tau[(k + s) * NAE + j];
                }}
            }}
            /* forward_scdd of each row on a structure of its own, from its kernels' outputs, with
             * the exits turned into a flag */
            for (s = 0; s < {B}; ++s) {{
                {P}_data dl;
                scdd_real qdl[NT], {"ql[NQ], " if with_q else ""}tl[NAE], gl[NC], out[NT];
                int i;
                scdd_lane_flag bad = 0;
{qd_set}
{q_set}
                for (j = 0; j < NAE; ++j) {{
                    tl[j] = b_tau[j][s];
                }}
{nl.join("    " + ln for ln in to_row)}
                for (i = 0; i < NCH; ++i) {{
                    bad |= scdd_fx_chol_lane(dl.L[i], dl.M[i], CHN(i));
                }}
                {P}__closure_from_tips_lane(qdl, &dl);
                {free_call};
                {P}__gamma(o, &dl, gl);
                bad |= scdd_coupling_solve_lane(gl, out, &dl);
                scdd_back_substitute_lane(out, &dl);
                bad |= !scdd_finite_fp_n(out, NT);
                for (j = 0; j < NT; ++j) {{
                    b_qdd[j][s] = out[j];
                }}
                bad_row[s] = bad;
            }}
        }}
        for (s = 0; s < {B}; ++s) {{
            scdd_status rc = SCDD_OK;
            if (bad_row[s]) {{  /* forward gives the row its status (and zeroes a failed one) */
                rc = {P}_forward(p, o, SCDD_METHOD_SCDD, q + (k + s) * NQ, qd + (k + s) * NT, tau + (k + s) * NAE,
                                 qdd + (k + s) * NT, d);
            }} else {{
                for (j = 0; j < NT; ++j) {{
                    qdd[(k + s) * NT + j] = b_qdd[j][s];
                }}
            }}
            status[k + s] = rc;
            if (rc != SCDD_OK && *first == SCDD_OK) {{
                *first = rc;
            }}
        }}
    }}
    if (k > 0 && k == n && !bad_row[{B} - 1]) {{
        /* the side outputs in d (multipliers, tip forces, ...) are the last row's, as after a loop
         * of forward: its forward once more (the same result) */
        scdd_real last[NT];
        (void){P}_forward(p, o, SCDD_METHOD_SCDD, q + (k - 1) * NQ, qd + (k - 1) * NT, tau + (k - 1) * NAE, last, d);
    }}
    return k;
}}
"""
    return check + "\n" + "\n".join(t for t, _ in kernels.values()) + "\n" + lanes + "\n" + body
