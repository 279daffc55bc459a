"""Structure-of-arrays blocks for forward_batch with SCDD: B states at a time, the chain kernels'
straight-line code run across the B states of a block (one loop without branches that the compiler
can vectorize: the sines and cosines of the joint angles first, scalar, then the arithmetic), the
rest of SCDD (Cholesky factors, coupling solve, back-substitution) per state. The same operations
in the same order as forward: the results are equal bit for bit (without floating-point
contraction; with it, to round-off).

Generated for robots without a platform, every chain in SCDD's dense form (codegen.chain_forms),
whose kernels take sines and cosines of coordinates only (the FIVE-BAR with short chains); for the
others a stub that handles no rows. Measured by `scdd bench --batch`."""
from __future__ import annotations

import re

BLOCK = 4  # states per block (8 measured no faster on x86-64 AVX2; see README)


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
        pm = re.fullmatch(r"\s*SCDD_SINCOS\((t\d+), &(t\d+), &(t\d+)\);", ln)
        if pm:
            arg = loads.get(pm.group(1))
            if arg is None:
                raise ValueError(f"{name}: a sine or cosine of an expression, not of a coordinate")
            trig.append(((pm.group(2), pm.group(3)), "SINCOS", arg))
            rest.append(f"        const scdd_real {pm.group(2)} = trig_{pm.group(2)}[s];")
            rest.append(f"        const scdd_real {pm.group(3)} = trig_{pm.group(3)}[s];")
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
    out += [f"        SCDD_SINCOS({v}[{k}][s], &trig_{t[0]}[s], &trig_{t[1]}[s]);" if fn == "SINCOS" else
            f"        trig_{t}[s] = SCDD_{fn}({v}[{k}][s]);" for t, fn, (v, k) in trig]
    out += ["    }", f"    for (s = 0; s < {B}; ++s) {{", *rest, "    }", "}", ""]
    return "\n".join(out)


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


def source(c_text: str, kernels_text: str, P: str, has_platform: bool, B: int = BLOCK) -> str:
    """The static P__forward_soa of the generated P.c (after the SCDD section), or its stub.
    ``has_platform``: a robot these blocks do not take (a platform, or a chain in SCDD's
    articulated form, codegen.chain_forms)."""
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
        kernels = [_block_kernel(kernels_text, fn, P, B) for fn in dict.fromkeys(f for f, *_ in calls)]
    except ValueError:
        return stub(P)
    # the free accelerations as scdd_eval has them (every chain in the dense form here): the tree
    # torques, with the torque ripple when the robot has one, and the chains' reductions
    ripple = f"\n                    {P}__ripple_add(p, qk, tau_t);" if re.search(
        rf"static void {P}__ripple_add\(", c_text) else ""
    free_call = (f"{P}__tau_tree(p, tk, tau_t);{ripple}\n"
                 "                    for (i = 0; i < NCH; ++i) {\n"
                 "                        scdd_fx_reduce(d->L[i], CH_N[i], NX, d->J[i], tau_t + CH_OFF[i], d->bias + CH_OFF[i],\n"
                 "                                       d->jdqd[i], d->Y[i], d->a_free + CH_OFF[i], d->tip_mob[i], d->tip_acc[i]);\n"
                 "                    }")
    decl, run, scatter = [], [], []
    for i, (fn, qo, vo, outs) in enumerate(calls):
        args, _ = _kernel(kernels_text, fn)
        outs = [x.strip() for x in outs.split(",")]
        nq = dict(args)["q"]
        decl.append(f"    scdd_real c{i}_q[{nq}][{B}], c{i}_qd[{nq}][{B}];")
        decl += [f"    scdd_real c{i}_{a}[{m}][{B}];" for a, m in args if a not in ("q", "qd")]
        run.append(f"        for (s = 0; s < {B}; ++s) {{\n            for (j = 0; j < {nq}; ++j) {{\n"
                   f"                c{i}_q[j][s] = q[(k + s) * NQ + {qo} + j];\n"
                   f"                c{i}_qd[j][s] = qd[(k + s) * NT + {vo} + j];\n            }}\n        }}")
        run.append(f"        {fn}_x{B}(p, c{i}_q, c{i}_qd, " +
                   ", ".join(f"c{i}_{a}" for a, _ in args if a not in ("q", "qd")) + ");")
        for (a, m), dst in zip([x for x in args if x[0] not in ("q", "qd")], outs):
            scatter.append(f"                for (j = 0; j < {m}; ++j) {{\n"
                           f"                    ({dst})[j] = c{i}_{a}[j][s];\n                }}")
    nl = "\n"
    body = f"""{HEAD.format(P=P, B=B)}
    int k, s, j, i, rc;
    scdd_real gamma[NC], tau_t[NT];
{nl.join(decl)}
    for (k = 0; k + {B} <= n; k += {B}) {{
{nl.join(run)}
        for (s = 0; s < {B}; ++s) {{
            const scdd_real *qk = q + (k + s) * NQ, *qdk = qd + (k + s) * NT, *tk = tau + (k + s) * NAE;
            scdd_real *out = qdd + (k + s) * NT;
            /* forward_scdd of this row, its kernels' outputs already computed */
            rc = {P}__check((const {P}_params *)0, qk, qdk, tk);
            if (rc == SCDD_OK) {{
{nl.join(scatter)}
                for (i = 0; i < NCH && rc == SCDD_OK; ++i) {{
                    rc = scdd_fx_chol(d->L[i], d->M[i], CH_N[i]);
                }}
                if (rc == SCDD_OK) {{
                    {P}__closure_from_tips(qdk, d);
                    {free_call}
                    {P}__gamma(o, d, gamma);
                    rc = scdd_coupling_solve(gamma, out, d);
                }}
                if (rc == SCDD_OK) {{
                    scdd_back_substitute(out, d);
                    if (!scdd_all_finite(out, NT)) {{
                        rc = SCDD_ERR_NONFINITE_RESULT;
                    }}
                }}
                if (rc != SCDD_OK && {P}__check(p, (const scdd_real *)0, (const scdd_real *)0,
                                                 (const scdd_real *)0) != SCDD_OK) {{
                    rc = SCDD_ERR_NONFINITE_INPUT;
                }}
            }}
            if (rc != SCDD_OK) {{
                for (j = 0; j < NT; ++j) {{
                    out[j] = SCDD_C(0.0);
                }}
            }}
            status[k + s] = (scdd_status)rc;
            if (rc != SCDD_OK && *first == SCDD_OK) {{
                *first = (scdd_status)rc;
            }}
        }}
    }}
    return k;
}}
"""
    return "\n".join(kernels) + "\n" + body
