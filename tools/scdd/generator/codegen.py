"""The generator: a robot description in, a folder of fixed-size, allocation-free C out.

Files (``P`` = the robot's prefix):
  P.h          the API: sizes as macros, joint and input slots, params/options/data structs, prototypes
  P_kernels.h  the per-chain (and platform) kernels' prototypes
  P_kernels.c  per-chain kernels, straight-line code from the expression tape
  P.c          one translation unit (robot.c.j2 and its sections): closure and Newton solve, SCDD
               (exact per-chain form and the chapter's loop), L-D'A and KKT, inverse dynamics,
               Jacobian, integrators; every internal function static
  CMakeLists.txt, Makefile, example/P_example.c, test/P_consistency.c: the folder as a product
  P_cdef.h     the API without preprocessor lines (for cffi; not in a --standalone folder)

Every file is rendered from a Jinja2 template in generator/templates/ (scdd.generator.templating), all of a folder
from one context (``context`` and ``header_context``): the robot's names, sizes, switches and
structure tables, and the generated bodies (the tape's straight-line code and the per-robot sums
and calls, one statement a line). Which structure tables P.c carries is decided before it is
rendered (``used_tables``); nothing edits a rendered file.
"""
from __future__ import annotations

import errno
import hashlib
import json
import math
import re
from pathlib import Path

import numpy as np

from . import fixed_linalg, schema, soa, templating
from .. import outputs
from ..model import sym
from ..model.description import Description
from ..model.description import rpy_matrix
from ..model.kinematics import ChainModel, ChainParams, SymParams, chain_classes, cross
from .. import vocabulary
from ..resources import INCLUDE, LIB_SOURCES, PACKAGE, TEMPLATES

# the Coriolis matrix kernel (for the skew-symmetry check only) grows as n^4: longer chains
# get the passivity check qd^T (M' - 2C) qd = 0 instead, from the bias alone
CORIOLIS_MAX_JOINTS = 8
_TEMPLATE_DIR = TEMPLATES
# the direct-dynamics methods a build can carry (scdd_method order); a configuration picks some
ALL_METHODS = vocabulary.METHOD_NAMES
# a joint's role as the generated tables number it (<ROBOT>_ROLE_INIT)
ROLE_NUMBER = vocabulary.values(vocabulary.JOINT_ROLES)
TEMPLATE_DIR = _TEMPLATE_DIR


def _sizes(desc: Description):
    n = [len(c.joints) for c in desc.chains]
    vals = vocabulary.sizes(desc)
    named = {s.macro: vals[s.name] for s in vocabulary.SIZES}
    extra = dict(DX=desc.dx, NX=desc.n_x, NE=desc.n_ee, NMAX=max(n), NB=desc.n_c // desc.n_x)
    # the header's and the manifest's order
    order = ("NT", "NQ", "NJ", "DX", "NA", "NEL", "NP", "ND", "NAE", "NC", "NX", "NE", "NCH", "NMAX", "NB")
    return {k: {**named, **extra}[k] for k in order}


# --------------------------------------------------------------------------------------------
# per-chain kernels


# chains of the same structure share one kernel (placement as data) when a class has at least
# this many members: the per-call cost of the shared form is the base transform of the outputs,
# about 5% of a FIVE-BAR forward, paid back in code only when there are several copies to save
SHARE_MIN_CHAINS = 3


def _kernel_bodies(desc: Description, i: int, n: int, coriolis: bool = True):
    """The per-chain kernels as (name, outputs from a ChainModel) builders and their uses; the
    Coriolis matrix only with ``coriolis`` (and up to CORIOLIS_MAX_JOINTS)."""
    dims = desc.closure.dims
    passive = [k for k, j in enumerate(desc.chains[i].joints) if j.role == "passive"]
    kp = passive[-1] if passive else n - 1

    def rows(cm):
        # base-frame kernels give all three rows of J and Jdot qd (the base rotation mixes them)
        return [0, 1, 2] if cm.base_frame else list(dims)

    def dyn(cm, q, qd, _):
        fk = cm.fk(q)
        M = cm.mass_matrix(q, fk)
        bias, jdqd = cm.bias(q, qd, fk)
        Jv, _ = cm.jac_point(fk, fk["tip"], n - 1)
        rs = rows(cm)
        out = [(f"pivot[{c}]", fk["o"][kp][c]) for c in range(3)]
        for r in range(n):
            for c in range(n):
                out.append((f"M[{r * n + c}]", M[r][c]))
        out += [(f"bias[{k}]", bias[k]) for k in range(n)]
        out += [(f"tip[{c}]", fk["tip"][c]) for c in range(3)]
        out += [(f"J[{x * n + k}]", Jv[rs[x]][k]) for x in range(len(rs)) for k in range(n)]
        out += [(f"jdqd[{x}]", jdqd[rs[x]]) for x in range(len(rs))]
        return out

    def kin(cm, q, _, __):
        fk = cm.fk(q)
        Jv, _ = cm.jac_point(fk, fk["tip"], n - 1)
        rs = rows(cm)
        out = [(f"tip[{c}]", fk["tip"][c]) for c in range(3)]
        out += [(f"J[{x * n + k}]", Jv[rs[x]][k]) for x in range(len(rs)) for k in range(n)]
        out += [(f"pivot[{c}]", fk["o"][kp][c]) for c in range(3)]
        return out

    def rnea(cm, q, qd, qdd):
        tau, _ = cm.rnea(q, qd, qdd)
        return [(f"tau[{k}]", tau[k]) for k in range(n)]

    def cor(cm, q, qd, _):
        C = cm.coriolis(q, qd)
        return [(f"C[{r * n + c}]", C[r][c]) for r in range(n) for c in range(n)]

    def energy(cm, q, qd, _):
        T, V = cm.energy(q, qd)
        return [("e[0]", T), ("e[1]", V)]

    nx = len(dims)
    sig = {"dynamics": (f"(p,q[{n}],qd[{n}])->(M[{n * n}],bias[{n}],tip[3],J[{nx * n}],jdqd[{nx}],pivot[3])",
                        f"const scdd_real qd[{n}], scdd_real M[{n * n}], scdd_real bias[{n}], scdd_real tip[3], "
                        f"scdd_real J[{{J}}], scdd_real jdqd[{{R}}], scdd_real pivot[3]", dyn, ("qd",)),
           "kinematics": (f"(p,q[{n}])->(tip[3],J[{nx * n}],pivot[3])",
                          "scdd_real tip[3], scdd_real J[{J}], scdd_real pivot[3]", kin, ()),
           "rnea": (f"(p,q[{n}],qd[{n}],qdd[{n}])->(tau[{n}])",
                    f"const scdd_real qd[{n}], const scdd_real qdd[{n}], scdd_real tau[{n}]", rnea, ("qd", "qdd")),
           "coriolis": (f"(p,q[{n}],qd[{n}])->(C[{n * n}])", f"const scdd_real qd[{n}], scdd_real C[{n * n}]", cor,
                        ("qd",)),
           "energy": (f"(p,q[{n}],qd[{n}])->(e[2]: kinetic, potential)", f"const scdd_real qd[{n}], scdd_real e[2]",
                      energy, ("qd",))}
    if n > CORIOLIS_MAX_JOINTS or not coriolis:
        del sig["coriolis"]
    return sig


def _small_angles(desc: Description, i: int):
    """The revolute joints of chain i whose angle is expected below pi/4: those whose home angle is
    below pi/4 (elastic ones excepted: _tiny_angles). Their sine and cosine skip the argument
    reduction there (SCDD_SINCOS_SMALL: the same bits as SCDD_SINCOS for every angle; a wrong guess
    costs a compare). Measured, x86-64 -O3: about 14 instructions fewer per angle below pi/4, 3
    more per angle above."""
    g0 = desc.chain_slices()[i].start
    return [k for k, j in enumerate(desc.chains[i].joints) if j.type == "revolute" and j.role != "elastic"
            and abs(desc.home[g0 + k]) < math.pi / 4]


def _tiny_angles(desc: Description, i: int):
    """The elastic revolute joints of chain i: a link's deflection, far below a degree by design.
    Their sine and cosine take the short series below 2^-7 rad (SCDD_SINCOS_TINY, within 0.5 ulp
    there; SCDD_SINCOS_SMALL's polynomials beyond). Measured, x86-64 -O3, instructions per forward
    call against SCDD_SINCOS_SMALL for these joints: FIVE-BAR n_ek = 4 (6 bending joints) 4369 ->
    4207, n_ek = 8 (14) 7573 -> 7143, n_ek = 16 (30) 13789 -> 12952."""
    return [k for k, j in enumerate(desc.chains[i].joints) if j.type == "revolute" and j.role == "elastic"]


def _record(desc, i, n, body_fn, uses, shared):
    tape = sym.Tape()
    par = ChainParams(desc, tape, i) if shared else SymParams(desc, tape)
    q = [tape.input(f"q[{k}]") for k in range(n)]
    tape.small.update(q[k].id for k in _small_angles(desc, i))
    tape.tiny.update(q[k].id for k in _tiny_angles(desc, i))
    qd = [tape.input(f"qd[{k}]") for k in range(n)] if "qd" in uses else None
    qdd = [tape.input(f"qdd[{k}]") for k in range(n)] if "qdd" in uses else None
    cm = ChainModel(desc, i, par, base_frame=shared)
    return sym.emit(body_fn(cm, q, qd, qdd), order="pressure")


def _to_world(desc: Description, i: int, n: int, name: str):
    """The public wrapper's work around a shared kernel: gravity into chain i's base frame before,
    tip, pivot, J and Jdot qd into the world frame after (the base rotation and offset folded in),
    the potential energy's offset -(g . base) (sum of the chain's masses). Returns (before lines,
    after lines, op counts)."""
    ch = desc.chains[i]
    R = rpy_matrix(ch.base_rpy)
    b = [float(x) for x in ch.base_xyz]
    dims = desc.closure.dims
    tape = sym.Tape()
    g = [tape.input(f"p->gravity[{c}]") for c in range(3)]
    before = [(f"gb[{c}]", sum(R[r][c] * g[r] for r in range(3))) for c in range(3)]
    after = []
    if name in ("dynamics", "kinematics"):
        tb = [tape.input(f"tb[{c}]") for c in range(3)]
        pb = [tape.input(f"pb[{c}]") for c in range(3)]
        Jb = [[tape.input(f"Jb[{r * n + k}]") for k in range(n)] for r in range(3)]
        after += [(f"tip[{c}]", b[c] + sum(R[c][r] * tb[r] for r in range(3))) for c in range(3)]
        after += [(f"pivot[{c}]", b[c] + sum(R[c][r] * pb[r] for r in range(3))) for c in range(3)]
        after += [(f"J[{x * n + k}]", sum(R[dims[x]][r] * Jb[r][k] for r in range(3)))
                  for x in range(len(dims)) for k in range(n)]
        if name == "dynamics":
            jb = [tape.input(f"jb[{r}]") for r in range(3)]
            after += [(f"jdqd[{x}]", sum(R[dims[x]][r] * jb[r] for r in range(3))) for x in range(len(dims))]
    if name == "energy":
        g0 = desc.chain_slices()[i].start
        masses = [tape.input(f"p->mass[{g0 + k}]") for k, j in enumerate(ch.joints) if j.link is not None]
        m = tape.input(f"p->tip_mass[{i}]")
        for x in masses:
            m = m + x
        after.append(("e[1]", tape.input("eb[1]") - m * sum(g[c] * b[c] for c in range(3))))
        after.append(("e[0]", tape.input("eb[0]")))
    lines_b, cb = sym.emit(before, prefix="g") if name in ("dynamics", "rnea", "energy") else ([], {})
    lines_a, ca = sym.emit(after, prefix="w") if after else ([], {})
    counts = {k: cb.get(k, 0) + ca.get(k, 0) for k in sorted(set(cb) | set(ca))}
    return lines_b, lines_a, counts


def _chain_kernels(desc: Description, P: str, i: int, share_min: int = SHARE_MIN_CHAINS, coriolis: bool = True):
    """Chain i's kernels (functions for kernels.c.j2: doc, head, voids, body), their prototypes and
    operation counts, and its dynamics
    kernel as data for the batch blocks (scdd.generator.soa; None for a chain of a shared class). A chain in
    a class of at least SHARE_MIN_CHAINS chains of the same structure gets thin public wrappers
    around the class's static base-frame kernel (emitted with the class's first chain)."""
    n = len(desc.chains[i].joints)
    nx = len(desc.closure.dims)
    cls = next(c for c in chain_classes(desc) if i in c)
    shared = len(cls) >= share_min
    funcs, counts, dyn = [], {}, None
    pp = f"const {P}_params *p, const scdd_real q[{n}]"
    g0 = desc.chain_slices()[i].start
    for name, (sig_doc, tail, body_fn, uses) in _kernel_bodies(desc, i, n, coriolis).items():
        fname = f"{P}_chain{i}_{name}"
        public_tail = tail.replace("{J}", str(nx * n)).replace("{R}", str(nx))
        if not shared:
            lines, cnt = _record(desc, i, n, body_fn, uses, shared=False)
            counts[name] = cnt
            if name == "dynamics":
                dyn = dict(fn=fname, off=g0, n=n, lines=lines, dsts=_dynamics_outputs(i, g0),
                           args=[("q", n), ("qd", n), ("M", n * n), ("bias", n), ("tip", 3), ("J", nx * n),
                                 ("jdqd", nx), ("pivot", 3)])
            funcs.append(dict(doc=f"{name}:{sig_doc}", head=f"void {fname}({pp}, {public_tail})", voids=["p"],
                              body=lines))
            continue
        kname = f"{P}_class{cls[0]}_{name}"
        lines, cnt = _record(desc, cls[0], n, body_fn, uses, shared=True)
        if i == cls[0]:
            ktail = tail.replace("{J}", str(3 * n)).replace("{R}", "3")
            grav = ", const scdd_real gb[3]" if name in ("dynamics", "rnea", "energy") else ""
            funcs.append(dict(
                doc=f"{name} of the chains {', '.join(map(str, cls))} (one structure), in the chain's base frame: "
                    f"joint parameters at offset o, chain entries at ic{', gravity gb in the base frame' if grav else ''}",
                head=f"static void {kname}(const {P}_params *p, int o, int ic{grav}, const scdd_real q[{n}], {ktail})",
                voids=["p", "o", "ic"], body=lines))
        before, after, wcnt = _to_world(desc, i, n, name)
        counts[name] = {k: cnt.get(k, 0) + wcnt.get(k, 0) for k in sorted(set(cnt) | set(wcnt))}
        args = {"dynamics": "qd, M, bias, tb, Jb, jb, pb", "kinematics": "tb, Jb, pb", "rnea": "qd, qdd, tau",
                "coriolis": "qd, C", "energy": "qd, eb"}[name]
        decl = {"dynamics": [f"scdd_real tb[3], Jb[{3 * n}], jb[3], pb[3];"], "kinematics": [f"scdd_real tb[3], Jb[{3 * n}], pb[3];"],
                "energy": ["scdd_real eb[2];"], "rnea": [], "coriolis": []}[name]
        if name in ("dynamics", "rnea", "energy"):
            decl = ["scdd_real gb[3];", *decl]
        grav = ", gb" if name in ("dynamics", "rnea", "energy") else ""
        funcs.append(dict(doc=f"{name}:{sig_doc} (chain {i}: the shared kernel of its class, then its base placement)",
                          head=f"void {fname}({pp}, {public_tail})", voids=[],
                          body=[*(f"    {d_}" for d_ in decl), *before, f"    {kname}(p, {g0}, {i}{grav}, q, {args});",
                                *after]))
    protos = [f["head"] + ";" for f in funcs if f["head"].startswith("void ")]
    return funcs, protos, counts, dyn


# SCDD's per-chain quantities come in two forms: dense (M by the CRBA, its Cholesky factor, one
# forward substitution of NX + 1 columns: O(n^3)) or articulated-body (ChainModel.articulated:
# M = F D F^T never formed, O(n)). A chain of at least ARTICULATED_MIN_JOINTS joints takes the
# articulated form when its two kernels count fewer than ARTICULATED_FLOP_RATIO times the
# floating-point operations of the dense form (the tape's exact counts: the dynamics kernel by
# the tape, the rest by opcount.dense_chain). Measured with callgrind, instructions per SCDD
# forward call (x86-64, build.HOST_OPT: -O3), articulated / dense, and the ratio of the chain's
# flops:
#   FIVE-BAR (planar), n_ek + 2 joints per chain:
#     joints        3     4     5     6     7     8    10    18
#     instr art  2115  2806  3510  4223  4864  5658  7069 12874
#     instr den  1951  2542  3318  4160  5101  6203  8603 24431
#     flops      1.13  1.12  1.07  1.02  0.96  0.90  0.79  0.48
#   HEXA (3-D), 7 joints: flops 1.31; TRIGLIDE (3-D), 7 joints: flops 1.13 (earlier rounds, in
#   instructions: HEXA 7 joints 1.23, 19 joints 0.93; TRIGLIDE 4 / 7 joints 1.14 / 1.07)
# The planar chains cross over between 6 and 7 joints, where the flops cross too: both forms now
# spend about the same instructions per flop, hence the ratio 1 (a previous round's articulated
# kernels spent more, and crossed between 7 and 8 joints at 0.95). A 3-D articulated inertia has
# 21 entries, a planar one 6: the 3-D chains need many more joints. Below 5 joints no chain of
# these robots comes near: not even recorded.
ARTICULATED_MIN_JOINTS = 5
ARTICULATED_FLOP_RATIO = 1.0


def _choose_forms(desc: Description, P: str, methods, articulated_min, dense_counts):
    """(forms, {chain: articulated kernels}) per chain; ``articulated_min`` None: the choice above
    (``dense_counts[i]``: the ops of chain i's dynamics kernel), else every chain of at least that
    many joints takes the articulated form (1: all, a large number: none)."""
    from . import opcount

    forms, kernels = [], {}
    for i, c in enumerate(desc.chains):
        n = len(c.joints)
        k = ARTICULATED_MIN_JOINTS if articulated_min is None else int(articulated_min)
        if "scdd" not in methods or n < k:
            forms.append("dense")
            continue
        art = _articulated_kernels(desc, P, i)
        if articulated_min is None:
            a = sum(opcount.total(opcount.Ops(art[2][name])) for name in ("articulated", "articulated_back"))
            dn = opcount.total(opcount.Ops(dense_counts[i]) + opcount.dense_chain(n, len(desc.closure.dims)))
            if not a < ARTICULATED_FLOP_RATIO * dn:
                forms.append("dense")
                continue
        forms.append("articulated")
        kernels[i] = art
    return forms, kernels


def chain_forms(desc: Description, methods=ALL_METHODS, articulated_min: int | None = None,
                share_min: int = SHARE_MIN_CHAINS) -> list:
    """Per chain "articulated" or "dense": the form of SCDD's per-chain quantities that generate
    chooses (only SCDD has the choice; the other methods read M and its factor)."""
    methods = check_methods(methods)
    dense = [_chain_kernels(desc, desc.name, i, share_min)[2]["dynamics"] if "scdd" in methods else {}
             for i in range(len(desc.chains))]
    return _choose_forms(desc, desc.name, methods, articulated_min, dense)[0]


def _articulated_back(n: int, nx: int, S6, U, iD, ph: dict):
    """The back-substitution of an articulated chain on its own tape, every non-constant entry of
    U_k, S_k and 1/D_k an input named by a placeholder (recorded in ``ph``); the entries its code
    reads (after folding) are the ones ab carries. Returns (lines, counts, the placeholders used,
    {placeholder: slot in ab})."""
    bt = sym.Tape()

    def inp(key, v):
        if not isinstance(v, sym.Sym):
            return v
        ph[key] = v
        return bt.input(f"ab[@{len(ph) - 1}@]")

    Ub = [[inp(("U", k, r), U[k][r]) for r in range(6)] for k in range(n)]
    Sb = [[inp(("S", k, r), S6[k][r]) for r in range(6)] for k in range(n)]
    iDb = [inp(("D", k, 0), iD[k]) for k in range(n)]
    f = [bt.input(f"f[{x}]") for x in range(nx)]
    ut = [bt.input(f"u0[{k}]") - sum((bt.input(f"ux[{k * nx + x}]") * f[x] for x in range(nx)), 0.0)
          for k in range(n)]
    qdd = ChainModel.articulated_forward(Sb, Ub, iDb, ut)
    blines, bcnt = sym.emit([(f"qdd[{k}]", qdd[k]) for k in range(n)], order="pressure_depth")
    used = sorted({int(m) for ln in blines for m in re.findall(r"ab\[@(\d+)@\]", ln)})
    slot = {u_: s_ for s_, u_ in enumerate(used)}
    blines = [re.sub(r"ab\[@(\d+)@\]", lambda m: f"ab[{slot[int(m.group(1))]}]", ln) for ln in blines]
    return blines, bcnt, used, slot


def _articulated_kernels(desc: Description, P: str, i: int):
    """Chain i's SCDD quantities in the articulated-body form, two straight-line kernels in the
    world frame (never shared by a class of chains):

    P_chain<i>_articulated(p, q, qd, tau) -> bias, tip, J, jdqd, pivot (as the dynamics kernel),
      the sweeps u0 = F^-1 (tau - bias), ux = F^-1 J^T (M = F D F^T, ChainModel.articulated), the
      tip mobility J M^-1 J^T = ux^T D^-1 ux, the free tip acceleration ux^T D^-1 u0 + Jdot qd, and
      in ab what the back-substitution reads (1/D_k and the entries of U_k, S_k that are not
      structural constants); SCDD_ERR_NOT_POSITIVE_DEFINITE when a pivot D_k is not positive (the
      outputs are scratch: written all the same).
    P_chain<i>_articulated_back(ab, u0, ux, f) -> qdd = M^-1 (tau - bias - J^T f), the sweep of
      u0 - ux f from the base to the tip.

    Returns (functions for kernels.c.j2, prototypes, {"articulated": counts, "articulated_back": counts},
    len(ab))."""
    n = len(desc.chains[i].joints)
    dims = desc.closure.dims
    nx = len(dims)
    passive = [k for k, j in enumerate(desc.chains[i].joints) if j.role == "passive"]
    kp = passive[-1] if passive else n - 1
    tape = sym.Tape()
    par = SymParams(desc, tape)
    q = [tape.input(f"q[{k}]") for k in range(n)]
    tape.small.update(q[k].id for k in _small_angles(desc, i))
    tape.tiny.update(q[k].id for k in _tiny_angles(desc, i))
    qd = [tape.input(f"qd[{k}]") for k in range(n)]
    tau = [tape.input(f"tau[{k}]") for k in range(n)]
    cm = ChainModel(desc, i, par)
    fk = cm.fk(q)
    bias, jdqd = cm.bias(q, qd, fk)
    Jv, _ = cm.jac_point(fk, fk["tip"], n - 1)
    Jr = [[Jv[dims[x]][k] for k in range(n)] for x in range(nx)]
    # the columns of J^T as the wrenches of unit tip forces (moment t x e about the origin, then e)
    units = [[1.0 if c == dims[x] else 0.0 for c in range(3)] for x in range(nx)]
    S6, U, iD, us = cm.articulated(fk, [[tau[k] - bias[k] for k in range(n)]],
                                   wrenches=[cross(fk["tip"], e) + e for e in units])
    ph = {}
    blines, bcnt, used, slot = _articulated_back(n, nx, S6, U, iD, ph)
    keys = list(ph)
    K = len(used)
    out = [(f"bias[{k}]", bias[k]) for k in range(n)]
    out += [(f"tip[{c}]", fk["tip"][c]) for c in range(3)]
    out += [(f"J[{x * n + k}]", Jr[x][k]) for x in range(nx) for k in range(n)]
    out += [(f"jdqd[{x}]", jdqd[dims[x]]) for x in range(nx)]
    out += [(f"pivot[{c}]", fk["o"][kp][c]) for c in range(3)]
    out += [(f"ab[{slot[u_]}]", ph[keys[u_]]) for u_ in used]
    out += [(f"u0[{k}]", us[0][k]) for k in range(n)]
    out += [(f"ux[{k * nx + x}]", us[1 + x][k]) for k in range(n) for x in range(nx)]
    w = [[us[1 + x][k] * iD[k] for k in range(n)] for x in range(nx)]
    mob = {}
    for x in range(nx):
        for y in range(x + 1):
            mob[x, y] = mob[y, x] = sum((w[x][k] * us[1 + y][k] for k in range(1, n)), w[x][0] * us[1 + y][0])
    out += [(f"mob[{x * nx + y}]", mob[x, y]) for x in range(nx) for y in range(nx)]
    out += [(f"acc[{x}]", sum((w[x][k] * us[0][k] for k in range(n)), jdqd[dims[x]])) for x in range(nx)]
    lines, cnt = sym.emit(out, order="pressure_depth")
    # the pivots: D_k = 1 / (1 / D_k) is not recomputed, the tape holds D_k itself
    dnames = []
    for k in range(n):
        op, args = tape.nodes[iD[k].id]
        dnames.append(f"t{args[1]}")
    conds = [f"{d_} > SCDD_C(0.0)" for d_ in dnames]
    check = "    if (!(" + " &&\n          ".join(" && ".join(conds[k:k + 4]) for k in range(0, n, 4)) + ")) {"
    lines += [check, "        return SCDD_ERR_NOT_POSITIVE_DEFINITE;", "    }"]
    head = (f"int {P}_chain{i}_articulated(const {P}_params *p, const scdd_real q[{n}], const scdd_real qd[{n}], "
            f"const scdd_real tau[{n}], scdd_real bias[{n}], scdd_real tip[3], scdd_real J[{nx * n}], "
            f"scdd_real jdqd[{nx}], scdd_real pivot[3], scdd_real ab[{K}], scdd_real u0[{n}], "
            f"scdd_real ux[{n * nx}], scdd_real mob[{nx * nx}], scdd_real acc[{nx}])")
    bhead = (f"void {P}_chain{i}_articulated_back(const scdd_real ab[{K}], const scdd_real u0[{n}], "
             f"const scdd_real ux[{n * nx}], const scdd_real f[{nx}], scdd_real qdd[{n}])")
    src = [dict(doc=f"articulated:(p,q[{n}],qd[{n}],tau[{n}])->(bias[{n}],tip[3],J[{nx * n}],jdqd[{nx}],pivot[3],"
                    f"ab[{K}],u0[{n}],ux[{n * nx}],mob[{nx * nx}],acc[{nx}]): SCDD's chain quantities in the "
                    "articulated-body form, M = F D F^T never formed: u0 = F^-1 (tau - bias), ux = F^-1 J^T, "
                    "mob = J M^-1 J^T = ux^T D^-1 ux, acc = ux^T D^-1 u0 + Jdot qd, ab = 1/D_k and the non-constant "
                    "entries of U_k, S_k; SCDD_ERR_NOT_POSITIVE_DEFINITE if a pivot D_k is not positive",
                head=head, voids=["p"], body=[*lines, "    return SCDD_OK;"]),
           dict(doc=f"articulated_back:(ab[{K}],u0[{n}],ux[{n * nx}],f[{nx}])->(qdd[{n}]): qdd = M^-1 (tau - bias - "
                    "J^T f), the base-to-tip sweep of u0 - ux f",
                head=bhead, voids=[], body=blines)]
    return src, [head + ";", bhead + ";"], {"articulated": cnt, "articulated_back": bcnt}, K


def _platform_kernels(desc: Description, P: str):
    """The platform's kernels (functions for kernels.c.j2), prototypes and op counts (no platform:
    nothing)."""
    if desc.platform is None:
        return [], [], {}
    from ..model.kinematics import PlatformModel

    pf = desc.platform
    nq, dx, nb = pf.nq, pf.dx, len(pf.attach)
    funcs, protos, counts = [], [], {}

    def kernel(name, doc, params, body):
        tape = sym.Tape()
        par = SymParams(desc, tape)
        x = [tape.input(f"x[{k}]") for k in range(nq)]
        nu = [tape.input(f"nu[{k}]") for k in range(dx)]
        outputs = body(PlatformModel(desc, par), x, nu)
        lines, cnt = sym.emit(outputs, order="pressure")
        counts[name] = cnt
        used = {str(v) for v in lines}
        head = f"void {P}_platform_{name}({params})"
        del used
        funcs.append(dict(doc=f"platform_{name}:{doc}", head=head, voids=["p", "x"] + (["nu"] if "nu" in params else []),
                          body=lines))
        protos.append(head + ";")

    def kin(pm, x, nu):
        out = []
        for b, (att, r) in enumerate(pm.attachments(x)):
            out += [(f"att[{b * 3 + c}]", att[c]) for c in range(3)]
            A = pm.A(r)
            out += [(f"Ax[{b * 3 * dx + rr * dx + c}]", A[rr][c]) for rr in range(3) for c in range(dx)]
        return out

    def dyn(pm, x, nu):
        M, bx = pm.dynamics(x, nu)
        out = [(f"Mx[{r * dx + c}]", M[r][c]) for r in range(dx) for c in range(dx)]
        out += [(f"bx[{r}]", bx[r]) for r in range(dx)]
        for b, (att, r) in enumerate(pm.attachments(x)):
            out += [(f"axd[{b * 3 + c}]", v) for c, v in enumerate(pm.adot_nu(r, nu))]
        return out + kin(pm, x, nu)

    def energy(pm, x, nu):
        T, V = pm.energy(x, nu)
        return [("e[0]", T), ("e[1]", V)]

    pp = f"const {P}_params *p, const scdd_real x[{nq}]"
    kernel("kinematics", f"(p,x[{nq}])->(att[{3 * nb}],Ax[{3 * dx * nb}])",
           f"{pp}, scdd_real att[{3 * nb}], scdd_real Ax[{3 * dx * nb}]", kin)
    kernel("dynamics", f"(p,x[{nq}],nu[{dx}])->(Mx[{dx * dx}],bx[{dx}],axd[{3 * nb}],att[{3 * nb}],Ax[{3 * dx * nb}])",
           f"{pp}, const scdd_real nu[{dx}], scdd_real Mx[{dx * dx}], scdd_real bx[{dx}], "
           f"scdd_real axd[{3 * nb}], scdd_real att[{3 * nb}], scdd_real Ax[{3 * dx * nb}]", dyn)
    kernel("energy", f"(p,x[{nq}],nu[{dx}])->(e[2])", f"{pp}, const scdd_real nu[{dx}], scdd_real e[2]", energy)
    return funcs, protos, counts


# --------------------------------------------------------------------------------------------
# header


def _struct_rows(desc: Description, U: str, numeric: bool, methods=ALL_METHODS, ab_k: int = 0) -> dict:
    """The rows of the params, options and data structs (structs.h.j2) from the one table of
    scdd.generator.schema; ``numeric``: sizes as numbers (the cffi declarations) instead of the header's macros."""
    sizes = _sizes(desc)
    u = None if numeric else U
    return dict(params=schema.struct_rows(schema.PARAMS, sizes, u, desc, methods),
                options=schema.struct_rows(schema.OPTIONS, sizes, u, desc, methods),
                data=schema.struct_rows(schema.data_fields(ab_k), sizes, u, desc, methods, staged=True))


SIZE_DOCS = {"NT": "tree velocity coordinates (joints, then the platform twist)",
             "NQ": "tree configuration coordinates (joints, platform position, quaternion w x y z)",
             "NJ": "joint coordinates", "DX": "platform velocity coordinates (0: no platform)",
             "NA": "actuated joints", "NEL": "elastic coordinates", "NP": "passive joints",
             "ND": "dependent velocity coordinates (passive joints, platform)",
             "NAE": "independent coordinates (actuated + elastic)", "NC": "closure constraint equations",
             "NX": "closure directions per block", "NE": "end-effector coordinates (rows of G)",
             "NCH": "chains", "NMAX": "largest chain", "NB": "closure blocks"}


def _init(values, fmt=str) -> str:
    """A C initializer list of one line: {a, b, ...}."""
    return "{" + ", ".join(fmt(v) for v in values) + "}"


def _method_doc(methods) -> str:
    """The forward's doc of its method argument: exactly the methods this build carries."""
    terms = [m for m in vocabulary.METHODS if m.name in methods]
    names = [f"{m.c_name}{' (default)' if m.name == 'scdd' else ''}" for m in terms]
    listed = names[0] if len(names) == 1 else ", ".join(names[:-1]) + " or " + names[-1]
    left = [m.c_name for m in vocabulary.METHODS if m.name not in methods]
    return listed + (f" (this build carries no other: {', '.join(left)} return SCDD_ERR_BAD_ARGUMENT)" if left else "")


def header_context(desc: Description, P: str, U: str, kernel_protos, methods=ALL_METHODS, ab_k: int = 0) -> dict:
    """What header.h.j2, kernels.h.j2 and cdef.h.j2 read beyond the robot's context: the sizes (with
    their docs, as macros and as numbers), joints and input slots, the initializers, the methods
    carried, the structs (scdd.generator.schema) and the kernels' prototypes."""
    s = _sizes(desc)
    real = lambda v: f"SCDD_C({v!r})"  # noqa: E731
    return {"size_macros": [dict(name=k, value=v, doc=SIZE_DOCS[k]) for k, v in s.items()],
            "dim_macro": {k: f"{U}_{k}" for k in s}, "dim_number": {k: str(v) for k, v in s.items()},
            "joints": desc.joints, "inputs": [desc.joints[g] for g in desc.idx_ae],
            "init": {"IDX_AE": _init(desc.idx_ae), "ROLE": _init(ROLE_NUMBER[j.role] for j in desc.joints),
                     "HOME_Q": _init(desc.home, real), "TORQUE_DELAY": repr(float(desc.torque_delay)),
                     "ENCODER_OFFSET": _init(encoder_offsets(desc), real), "LENGTH_SCALE": repr(length_scale(desc))},
            "has_method": {m: int(m in methods) for m in ALL_METHODS},
            "method_doc": _method_doc(methods),
            **param_checks(desc, U, methods),
            "struct_rows_macro": _struct_rows(desc, U, numeric=False, methods=methods, ab_k=ab_k),
            "struct_rows_number": _struct_rows(desc, U, numeric=True, methods=methods, ab_k=ab_k),
            "kernel_protos": list(kernel_protos)}


def encoder_offsets(desc: Description) -> list:
    """Per actuated joint (tree order): joint coordinate = encoder reading + this."""
    return [float(x) for x in desc.encoder_offset] if desc.encoder_offset else [0.0] * len(desc.idx_a)


def length_scale(desc: Description) -> float:
    """Upper bound of the distance of any chain point from the world origin, m: base offset, joint
    offsets, prismatic travel at home, tip offset, summed per chain; the largest chain's."""
    best, k0 = 0.0, 0
    for c in desc.chains:
        r = float(np.linalg.norm(c.base_xyz)) + float(np.linalg.norm(c.tip))
        for k, j in enumerate(c.joints):
            r += float(np.linalg.norm(j.xyz))
            if j.type == "prismatic":
                r += abs(float(desc.home[k0 + k]))
        best = max(best, r)
        k0 += len(c.joints)
    return round(best, 6)


# --------------------------------------------------------------------------------------------
# orchestration sources from templates


def _tables(desc: Description, U: str) -> dict:
    """The robot's integer structure tables for internal.h.j2, {name: {dims, init}}: emitted only
    when the code reads them (used_tables)."""
    s = _sizes(desc)
    sl = desc.chain_slices()
    role = ROLE_NUMBER
    cl = desc.closure.chains
    sign = _closure_signs(desc)
    block_chain = list(cl) if desc.platform is not None else [cl[0]] * s["NB"]  # unused without a platform
    chain_block = [block_chain.index(i) if i in block_chain else 0 for i in range(s["NCH"])]
    ap_local = [[k for k, j in enumerate(c.joints) if j.role in ("active", "passive")] for c in desc.chains]

    def arr(name, vals, *dims):
        init = ", ".join("{" + ", ".join(map(str, v)) + "}" if isinstance(v, list) else str(v) for v in vals)
        return {name: dict(dims=[f"{U}_{d}" for d in dims], init="{" + init + "}")}

    return dict(arr("CH_OFF", [x.start for x in sl], "NCH"), **arr("CH_N", [x.stop - x.start for x in sl], "NCH"),
                **arr("JOINT_ROLE", [role[j.role] for j in desc.joints], "NJ"), **arr("IDX_AE", desc.idx_ae, "NAE"),
                **arr("IDX_D", desc.idx_d, "ND"), **arr("CL_CHAIN", block_chain, "NB"),
                **arr("CH_BLOCK", chain_block, "NCH"), **arr("CL_DIM", list(desc.closure.dims), "NX"),
                **arr("CL_SIGN", sign, "NCH", "NB"), **arr("CH_AP", ap_local, "NCH", "NX"))


def _ch_n_all(desc: Description) -> int:
    """The joints of every chain when all chains have as many, else 0 (internal.h.j2's CH_N_ALL)."""
    n = {x.stop - x.start for x in desc.chain_slices()}
    return n.pop() if len(n) == 1 else 0


def used_tables(tables, text: str, P: str) -> set:
    """The names of the tables that ``text`` (the translation unit rendered without any table) reads,
    by their short or their prefixed name: only these are emitted (an unused static table is a
    warning in one translation unit). Decided before the file is rendered; nothing edits it after."""
    return {name for name in tables if re.search(rf"\b({name}|{P}_{name})\b", text)}


def _closure_signs(desc: Description):
    """CL_SIGN (chain x block: +1, -1 or 0) and the chain of each block (platform robots)."""
    s = _sizes(desc)
    cl = desc.closure.chains
    sign = [[0] * s["NB"] for _ in range(s["NCH"])]
    if desc.platform is not None:
        for b in range(s["NB"]):
            sign[cl[b]][b] = 1
    else:
        for b in range(s["NB"]):
            sign[cl[0]][b] += 1
            sign[cl[b + 1]][b] -= 1
    return sign


def _wrap_c(line: str, indent: int, width: int = 110) -> str:
    """A long generated assignment broken before its + and - operators."""
    parts = re.split(r"(?= [+-] )", line)
    out, cur = [], parts[0]
    for p in parts[1:]:
        if len(cur) + len(p) > width:
            out.append(cur)
            cur = " " * indent + p[1:]
        else:
            cur += p
    return "\n".join(out + [cur])


def _closure_code(desc: Description, ax_patterns=None):
    """The lines of P__closure_from_tips (its error and rate rows; closure.c.j2 holds the frame) and
    the body of P__tip_forces written out for this robot's closure
    (which chain enters which block with which sign): the same sums as the generic loops over
    CL_SIGN, in the same order, without the loops and the zero entries."""
    s = _sizes(desc)
    sign, sl = _closure_signs(desc), desc.chain_slices()
    NB, NX, DX, NJ = s["NB"], s["NX"], s["DX"], s["NJ"]
    err, rate = [], []
    for b in range(NB):
        for x in range(NX):
            e, r = "", ""
            for i in range(s["NCH"]):
                if sign[i][b] == 0:
                    continue
                op = " + " if sign[i][b] > 0 else " - "
                e += op + f"d->tip[{i}][{desc.closure.dims[x]}]"
                n, off = sl[i].stop - sl[i].start, sl[i].start
                r += "".join(op + f"d->J[{i}][{x * n + k}] * qd[{off + k}]" for k in range(n))
            if DX:
                e += f" - d->att[{b * 3 + x}]"
                pat = (ax_patterns or [{}] * NB)[b]
                for k in range(DX):
                    c = pat.get(x * DX + k)
                    if c is None:
                        r += f" - d->Ax[{(b * 3 + x) * DX + k}] * qd[{NJ + k}]"
                    elif c != 0.0:
                        r += f" - qd[{NJ + k}]" if c == 1.0 else f" - SCDD_C({c!r}) * qd[{NJ + k}]"
            e, r = (v[3:] if v.startswith(" + ") else "-" + v[3:] for v in (e, r))
            err.append(_wrap_c(f"    d->closure_err[{b * NX + x}] = {e};", 8))
            rate.append(_wrap_c(f"        d->closure_rate[{b * NX + x}] = {r};", 12))
    closure = {"CLOSURE_ERR": "\n".join(err), "CLOSURE_RATE": "\n".join(rate), "closure_rows": NB * NX}
    forces = []
    for i in range(s["NCH"]):
        for x in range(NX):
            g = "".join((" - " if sign[i][b] > 0 else " + ") + f"d->lambda[{b * NX + x}]"
                        for b in range(NB) if sign[i][b] != 0)
            g = (g[3:] if g.startswith(" + ") else "-" + g[3:]) if g else "SCDD_C(0.0)"
            forces.append(f"    d->f_tip[{i}][{x}] = {g};")
    return closure, "\n".join(forces)


def _tau_tree_code(desc: Description) -> str:
    """The body of P__tau_tree: each active joint's entry its actuator's gain times its input, an
    elastic joint's its input (an external force on the spring: no drive, no gain), others 0."""
    s = _sizes(desc)
    src = {t: k for k, t in enumerate(desc.idx_ae)}
    act = set(desc.idx_a)
    return "\n".join(f"    tau_t[{t}] = p->actuator_gain[{t}] * tau[{src[t]}];" if t in act else
                     f"    tau_t[{t}] = tau[{src[t]}];" if t in src else
                     f"    tau_t[{t}] = SCDD_C(0.0);" for t in range(s["NT"]))


def _coupling_code(desc: Description) -> str:
    """Chains meeting at a point: A M^-1 A^T from the tip mobilities and gamma - (A a + Adot qd)
    from the free tip accelerations, entry by entry over the chains that enter the blocks."""
    s = _sizes(desc)
    if desc.platform is not None:
        return ""
    sign, NB, NX, NC = _closure_signs(desc), s["NB"], s["NX"], s["NC"]
    out = []
    for b1 in range(NB):
        for x in range(NX):
            for b2 in range(NB):
                for y in range(NX):
                    t = "".join((" + " if sign[i][b1] * sign[i][b2] > 0 else " - ") + f"d->tip_mob[{i}][{x * NX + y}]"
                                for i in range(s["NCH"]) if sign[i][b1] * sign[i][b2] != 0)
                    t = (t[3:] if t.startswith(" + ") else "-" + t[3:]) if t else "SCDD_C(0.0)"
                    out.append(f"    d->coupling[{(b1 * NX + x) * NC + b2 * NX + y}] = {t};")
    for b in range(NB):
        for x in range(NX):
            t = "".join((" - " if sign[i][b] > 0 else " + ") + f"d->tip_acc[{i}][{x}]"
                        for i in range(s["NCH"]) if sign[i][b] != 0)
            out.append(f"    d->lambda[{b * NX + x}] = gamma[{b * NX + x}]{t};")
    return "\n".join(out)


def _dynamics_outputs(i: int, off: int) -> list:
    """Where P__eval_tree puts the outputs of chain i's dynamics kernel (M, bias, tip, J, jdqd,
    pivot; the chain's first tree index off)."""
    return [f"d->M[{i}]", f"d->bias + {off}", f"d->tip[{i}]", f"d->J[{i}]", f"d->jdqd[{i}]", f"d->pivot[{i}]"]


def _chain_calls(desc: Description, P: str, kind: str):
    out = []
    for i, c in enumerate(desc.chains):
        off = desc.chain_slices()[i].start
        if kind == "dynamics":
            out.append(f"    {P}_chain{i}_dynamics(p, q + {off}, qd + {off}, {', '.join(_dynamics_outputs(i, off))});")
        elif kind == "kinematics":
            out.append(f"    {P}_chain{i}_kinematics(p, q + {off}, d->tip[{i}], d->J[{i}], d->pivot[{i}]);")
        elif kind == "rnea":
            out.append(f"    {P}_chain{i}_rnea(p, q + {off}, qd + {off}, qdd + {off}, tau_t + {off});")
        elif kind == "energy":
            out += [f"    {P}_chain{i}_energy(p, q + {off}, qd + {off}, ec);", "    e[0] += ec[0];", "    e[1] += ec[1];"]
    if desc.platform is not None:
        nj = desc.n_j
        if kind == "dynamics":
            out.append(f"    {P}_platform_dynamics(p, q + {nj}, qd + {nj}, d->Mx, d->bx, d->axd, d->att, d->Ax);")
        elif kind == "kinematics":
            out.append(f"    {P}_platform_kinematics(p, q + {nj}, d->att, d->Ax);")
        elif kind == "energy":
            out += [f"    {P}_platform_energy(p, q + {nj}, qd + {nj}, ec);", "    e[0] += ec[0];", "    e[1] += ec[1];"]
    return "\n".join(out)


def _scdd_chains(desc: Description, forms) -> dict:
    """What scdd.c.j2 writes SCDD's per-chain stages from: every chain dense (all_dense: the loops
    over the chains), else chain by chain in its form (scdd_chains: i, off, n, form)."""
    chains = [dict(i=i, off=x.start, n=x.stop - x.start, form=f) for i, (x, f) in enumerate(zip(desc.chain_slices(), forms))]
    return {"all_dense": all(f == "dense" for f in forms), "scdd_chains": chains, "n_j": desc.n_j}


def _defaults(desc: Description, P: str, methods=ALL_METHODS):
    schema.check_all_real([f for f in schema.PARAMS if f.present(desc, methods)])
    return schema.default_params_lines(desc, _sizes(desc), methods)


def param_checks(desc: Description, U: str, methods=ALL_METHODS) -> dict:
    """What <P>_check_params_at reads: the parameter fields of this build in struct order
    (param_fields: name, header macro, offset into the struct as scdd_real, entries, the number of
    its physical range in scdd.generator.schema.PHYSICAL: 0 any finite value, 1 >= 0, 2 > 0, 3 > 0 on the
    active joints, 4 an inertia) and the struct's size in scdd_real (param_total)."""
    sizes = _sizes(desc)
    rules = {None: 0, "nonnegative": 1, "positive": 2, "positive_active": 3, "inertia": 4}
    fields, off = [], 0
    for f in schema.PARAMS:
        if not f.present(desc, methods):
            continue
        dims = f.dims(sizes)
        n = int(np.prod(dims)) if dims else 1
        rule = schema.PHYSICAL.get(f.name)
        if rule == "positive_active" and dims != [desc.n_j]:
            raise ValueError(f"{f.name}: a rule on the active joints needs one entry per joint")
        fields.append(dict(name=f.name, macro=f"{U}_PARAM_{f.name.upper()}", offset=off, n=n, rule=rules[rule]))
        off += n
    if off >= 2**16:
        raise ValueError(f"the parameters are {off} numbers: their offsets must fit an unsigned short")
    return {"param_fields": fields, "param_total": off}


def _linalg_sizes(desc: Description, methods=ALL_METHODS):
    """Every size this configuration factorizes: chains; with SCDD the closure blocks and the
    platform (a platform robot) or the coupling (chains meeting at a point); with L-D'A its NAE.
    Only these get unrolled routines and a case in the dispatchers."""
    s = _sizes(desc)
    sizes = [x.stop - x.start for x in desc.chain_slices()]
    if "scdd" in methods:
        sizes += [s["NX"], s["DX"]] if desc.platform is not None else [s["NC"]]
    if "lda" in methods:
        sizes.append(s["NAE"])
    return sizes


def _ax_patterns(desc: Description, pf_funcs, P: str):
    """Per closure block b, the entries of its attachment map A_b (rows b * 3 .. b * 3 + NX - 1 of
    Ax) that the platform's dynamics kernel sets to constants: {row * DX + col: value}, read from
    the kernel's statements (the tape's lines ``Ax[k] = SCDD_C(v);``)."""
    s = _sizes(desc)
    body = next((f["body"] for f in pf_funcs if f["head"].startswith(f"void {P}_platform_dynamics(")), None)
    if body is None:
        return [{} for _ in range(s["NB"])]
    const = {int(m.group(1)): float(m.group(2)) for ln in body
             if (m := re.fullmatch(r"\s*Ax\[(\d+)\] = SCDD_C\(([-+0-9.eE]+)\);", ln))}
    DX, NX = s["DX"], s["NX"]
    return [{x * DX + c: const[(b * 3 + x) * DX + c] + 0.0 for x in range(NX) for c in range(DX)
             if (b * 3 + x) * DX + c in const} for b in range(s["NB"])]


def _reduce_linalg(desc: Description, methods=ALL_METHODS, patterns=None) -> str:
    """SCDD's unrolled per-chain reduction (n_i joints, NX closure directions) and, with a platform,
    the lone substitutions with the NX x NX mobility factors."""
    if "scdd" not in methods:
        return ""
    s = _sizes(desc)
    pairs = [(x.stop - x.start, s["NX"]) for x in desc.chain_slices()]
    out = "\n" + fixed_linalg.reduce_source(pairs)
    if desc.platform is not None:
        out += "\n" + fixed_linalg.platform_source(s["NX"], s["DX"], patterns)
    return out


def check_methods(methods) -> tuple:
    """The methods of a configuration in scdd_method order ("paper" is scdd_paper); ValueError
    naming the allowed ones."""
    ms = tuple(ALL_METHODS) if methods is None else tuple(vocabulary.METHOD_ALIASES.get(m, m) for m in methods)
    bad = [m for m in ms if m not in ALL_METHODS]
    if bad or not ms:
        raise ValueError(f"methods: {', '.join(map(str, bad)) or 'none given'}: allowed are {', '.join(ALL_METHODS)} "
                         f"(or {', '.join(vocabulary.METHOD_ALIASES)})")
    if set(ms) == {"scdd_paper"}:
        raise ValueError("methods: scdd_paper alone: the chapter's lagged loop is a reproduction that diverges on "
                         "the platform robots; build it beside scdd, lda or kkt")
    return tuple(m for m in ALL_METHODS if m in ms)


def template_flags(desc: Description, methods=ALL_METHODS) -> dict:
    """The switches of the templates' {% if NAME %} blocks: the robot's structure, its model
    extensions (ripple: some drive has a torque ripple) and the configuration's methods
    (method_scdd, method_scdd_paper, method_lda, method_kkt)."""
    pf = desc.platform
    return {"platform": pf is not None, "free_platform": pf is not None and pf.type == "free",
            "ripple": desc.has_ripple,
            **{f"method_{m}": m in methods for m in ALL_METHODS}}


def _bodies(desc: Description, P: str, methods, forms, pf_funcs) -> dict:
    """The generated bodies the templates place: per-robot sums and calls (one statement a line) and
    the fixed-size linear algebra."""
    ax_patterns = _ax_patterns(desc, pf_funcs, P)
    closure_body, tip_forces_body = _closure_code(desc, ax_patterns)
    s = _sizes(desc)
    return {**closure_body, "TIP_FORCES": tip_forces_body,
            "TAU_TREE": _tau_tree_code(desc), "COUPLING_SUM": _coupling_code(desc),
            "GAMMA": "\n".join(f"    gamma[{k}] = ka * d->closure_rate[{k}] - kb * d->closure_err[{k}];"
                               for k in range(s["NC"])),
            "CALL_DYNAMICS": _chain_calls(desc, P, "dynamics"), "CALL_KINEMATICS": _chain_calls(desc, P, "kinematics"),
            "CALL_RNEA": _chain_calls(desc, P, "rnea"), "CALL_ENERGY": _chain_calls(desc, P, "energy"),
            "default_params": _defaults(desc, P, methods),
            **_scdd_chains(desc, forms),
            "FIXED_LINALG": fixed_linalg.source(_linalg_sizes(desc, methods)) +
            _reduce_linalg(desc, methods, ax_patterns) + "\n" +
            fixed_linalg.finite_source([s[k] for k in ("NQ", "NT", "NAE")])}


def context(desc: Description, P: str, methods, forms=None, pf_funcs=()) -> dict:
    """The one context every template of a robot's folder renders from: its names (P, U, robot,
    source), its switches (template_flags), its structure tables, the generated bodies and what the
    product files name (SOURCES, FIRST_IN, METHOD, METHOD_NAME)."""
    U = P.upper()
    label = {**vocabulary.LABELS, "scdd_paper": "the chapter's SCDD loop"}
    forms = forms or ["dense"] * len(desc.chains)
    return {"P": P, "U": U, "robot": desc.name, "source": outputs.comment_safe(Path(desc.source).name),
            **template_flags(desc, methods), "tables": _tables(desc, U), "CH_N_ALL": _ch_n_all(desc),
            **_bodies(desc, P, methods, forms, pf_funcs),
            "SOURCES": " ".join(sorted([f"{P}.c", f"{P}_kernels.c"])),
            "FIRST_IN": desc.joints[desc.idx_ae[0]].name.upper(),
            "METHOD": f"SCDD_METHOD_{methods[0].upper()}", "METHOD_NAME": label[methods[0]]}


# the largest-stable-step macros (scdd.verify.stepping computes the robot's omega_max):
# |h omega| on the imaginary axis at the edge of each integrator's stability region
STABILITY_BOUND = {"rk4": 2.0 * math.sqrt(2.0), "semi_implicit_euler": 2.0}
MARGIN = 0.8      # the macro is 80 % of the bound at the stiffest sampled pose
POSES = 32        # random poses besides home


# the lumped-spring model's range: a spring deflection beyond it (or a closure error beyond
# VALID_CLOSURE of the length scale) is a result outside the model (SCDD_ERR_OUTSIDE_MODEL of a step)
VALID_DEFLECTION_LENGTH = 0.1  # a linear spring: 10 % of the robot's length scale
VALID_DEFLECTION_ANGLE = 0.1   # a rotary spring: 0.1 rad (sin q = q within 0.2 %)
VALID_CLOSURE = 1e-3           # closure error: 0.1 % of the length scale (Baumgarte keeps it ~1e-15 m)


def _unused(params, body) -> list:
    """The parameters of a kernel that its body never names (a (void) cast each keeps the compiler
    quiet about them; a parameter the body uses gets none)."""
    text = "\n".join(map(str, body))
    return [v for v in params if not re.search(rf"\b{re.escape(v)}\b", text)]


def _step_context(desc: Description, limits: dict | None) -> dict:
    """What the header's stepping macros and sim.c.j2's validity check read."""
    L = length_scale(desc)
    bound = [0.0 if desc.joints[g].role != "elastic" else
             VALID_DEFLECTION_LENGTH * L if desc.joints[g].type == "prismatic" else VALID_DEFLECTION_ANGLE
             for g in desc.idx_ae]
    lim = limits or {}
    return {"computed": limits is not None, "omega_max": repr(float(lim.get("omega_max", 0.0))),
            "h_max": {k: repr(float(lim.get(k, 0.0))) for k in STABILITY_BOUND},
            "bound": {k: repr(v) for k, v in STABILITY_BOUND.items()},
            "margin": repr(MARGIN), "poses": POSES,
            "valid_closure": repr(VALID_CLOSURE * L), "deflection": _init(bound, lambda v: f"SCDD_C({v!r})")}


def _robot_source(ctx: dict, blocks: str) -> str:
    """P.c: one translation unit (every internal function static, only the API exported), with the
    batch blocks ``blocks``. Which structure tables it carries is decided first, from the unit
    rendered without any (used_tables); nothing edits the rendered text."""
    bare = templating.render("robot.c.j2", ctx, used_tables=set(), SOA_BLOCKS=blocks)
    return templating.render("robot.c.j2", ctx, used_tables=used_tables(ctx["tables"], bare, ctx["P"]),
                             SOA_BLOCKS=blocks)


def _product_files(ctx: dict) -> dict:
    """What makes the folder a product: its CMakeLists.txt and Makefile, an example and the
    consistency test (forward by every method against each other, inverse against forward)."""
    P = ctx["P"]
    return {"CMakeLists.txt": templating.render("CMakeLists.txt.j2", ctx),
            "Makefile": templating.render("Makefile.j2", ctx),
            f"example/{P}_example.c": templating.render("example.c.j2", ctx),
            f"test/{P}_consistency.c": templating.render("consistency_test.c.j2", ctx)}


def _kernels(desc: Description, P: str, methods, share_min: int, articulated_min, coriolis: bool = False):
    """Every kernel of the robot: (chain and platform sources, their prototypes, op counts, the
    chains' forms, the articulated scratch size ab_k, the platform's source, the chains' dynamics
    kernels as data for scdd.generator.soa)."""
    chain_src, chain_protos, counts, dyn = [], [], {}, []
    for i in range(len(desc.chains)):
        src, protos, cnt, d = _chain_kernels(desc, P, i, share_min, coriolis)
        dyn.append(d)
        chain_src += src
        chain_protos += protos
        counts[f"chain{i}"] = cnt
    forms, art = _choose_forms(desc, P, methods, articulated_min,
                               [counts[f"chain{i}"]["dynamics"] for i in range(len(desc.chains))])
    ab_k = 0
    for i, form in enumerate(forms):
        if form == "articulated":
            src, protos, cnt, k = art[i]
            chain_src += src
            chain_protos += protos
            counts[f"chain{i}"].update(cnt)
            ab_k = max(ab_k, k)
    pf_funcs, pf_protos, pf_counts = _platform_kernels(desc, P)
    if pf_counts:
        counts["platform"] = pf_counts
    chain_protos += pf_protos
    return chain_src + pf_funcs, chain_protos, counts, forms, ab_k, pf_funcs, dyn


def generate(desc: Description, outdir, prefix: str | None = None, standalone: bool = False,
             methods=None, share_min: int = SHARE_MIN_CHAINS, batch_blocks: bool = False,
             articulated_min: int | None = None, force: bool = True, step_limits: dict | None = None,
             coriolis: bool = False) -> dict:
    """Write the robot's C folder: sources, header, build files, example and consistency test;
    with ``standalone`` also the core in scdd/ (the same files in every robot's folder, built once).
    ``methods``: the direct-dynamics methods to carry (default all of ALL_METHODS); the data struct
    holds only their scratch. ``share_min``: chains of one structure share a kernel when there are at
    least this many of them. ``batch_blocks``: forward_batch runs SCDD on blocks of states in
    straight-line code a vectorizing compiler spreads across them (x86 -O3 -march=native: about
    3.8 times the single-call rate on the FIVE-BAR, `scdd bench --batch`; on a Cortex-M4F about
    14.5 kB more code, double at -O2, for nothing, hence off by default).
    ``articulated_min``: None, SCDD takes each chain's quantities in the form of fewer operations
    (ARTICULATED_MIN_JOINTS); a number: in the articulated-body form from that many joints on, the
    dense form below (1 forces the articulated form on every chain, a large number the dense form).
    ``force``: replace files that exist (the library's callers write into folders of their own; the
    command line passes its ``--force``, default off). Every file goes through scdd.outputs: no
    write through a symbolic link, each file whole or not at all; a folder that holds another
    robot's (another prefix's) output is refused, force or not: its shared build files and
    manifest would drop that robot from the build.
    ``step_limits``: scdd.verify.stepping.step_limits of the robot, for the header's largest-stable-step
    macros (<U>_H_MAX_*, used by <P>_advance); None (scdd.load's builds): the macros are 0, not
    computed, and advance checks no step size.
    ``coriolis``: also the per-chain Coriolis matrices (<P>_chain<i>_coriolis), for analysis
    (scdd.load's builds: Robot.chain(i, "coriolis"), the skew-symmetry checks); nothing in the
    generated dynamics calls them, so a firmware's folder (scdd gen) goes without.
    Returns the manifest (files, sizes, methods, chain forms, operation counts)."""
    methods = check_methods(methods)
    if prefix is not None:
        from ..model.description import c_name_problem

        problem = c_name_problem(prefix)
        if problem:
            raise ValueError(f"prefix {problem}")
    P = prefix or desc.name
    U = P.upper()
    out = Path(outdir)
    if out.exists() or out.is_symlink():
        _check_folder_owner(out, desc.name, P)  # before the work; again just before writing
    kernel_src, chain_protos, counts, forms, ab_k, pf_funcs, dyn = _kernels(desc, P, methods, share_min, articulated_min,
                                                                            coriolis)
    ctx = {**context(desc, P, methods, forms, pf_funcs), **header_context(desc, P, U, chain_protos, methods, ab_k),
           "kernels": [dict(f, voids=_unused(f["voids"], f["body"])) for f in kernel_src],
           "step": _step_context(desc, step_limits),
           "made": {"generator_version": generator_version(), "generator_hash": generator_fingerprint(),
                    "description_hash": description_hash(desc)},
           "pose": pose_context(desc)}
    files = {f"{P}.h": templating.render("header.h.j2", ctx), f"{P}_kernels.h": templating.render("kernels.h.j2", ctx),
             f"{P}_kernels.c": templating.render("kernels.c.j2", ctx)}
    blocks = ("" if "scdd" not in methods else
              soa.source(ctx, dyn, _linalg_sizes(desc, methods)) if batch_blocks else soa.stub(ctx))
    files[f"{P}.c"] = _robot_source(ctx, blocks)
    if not standalone:
        files[f"{P}_cdef.h"] = templating.render("cdef.h.j2", ctx)
    sources = sorted(f for f in files if f.endswith(".c"))
    files.update(_product_files(ctx))
    if standalone:
        for src in [INCLUDE / "scdd" / "scdd.h", *LIB_SOURCES]:
            files[f"scdd/{src.name}"] = src.read_bytes()
    manifest = {"robot": desc.name, "prefix": P, **{k: ctx["made"][k] for k in ctx["made"]},
                "sizes": _sizes(desc), "sources": sources, "methods": list(methods), "batch_blocks": bool(batch_blocks),
                "chain_forms": forms,
                "op_counts": counts}
    files["manifest.json"] = json.dumps(manifest, indent=1)
    out.mkdir(parents=True, exist_ok=True)
    _check_folder_owner(out, desc.name, P)
    outputs.write_files(out, files, force=force, what=f"the generated files of {P}")
    return manifest


def _check_folder_owner(out: Path, robot: str, prefix: str):
    """Refuse a folder whose manifest.json names another robot or prefix (OutputError naming it)."""
    if not out.is_dir():
        return
    raw = outputs.read_file(out, "manifest.json")
    if raw is None:
        return
    try:
        old = json.loads(raw)
        old_prefix, old_robot = old.get("prefix"), old.get("robot")
    except (ValueError, AttributeError):
        return  # not a manifest of ours: an existing file like any other (--force replaces it)
    if isinstance(old_prefix, str) and old_prefix != prefix:
        raise outputs.OutputError(
            errno.EEXIST, f"the folder holds the generated code of robot {old_robot!r} (prefix {old_prefix!r}): one "
            f"robot per folder (its CMakeLists.txt, Makefile and manifest.json would drop {old_prefix} from the "
            f"build); generate {prefix} into another folder, or remove this one first", str(out / "manifest.json"))


def pose_context(desc: Description) -> dict:
    """What <P>_tip returns: the platform's pose (its position, and a free platform's quaternion w x y
    z: n = its configuration's size) or the world position of the closure's first chain's tip (n = 3)."""
    if desc.platform is not None:
        return {"n": desc.n_q - desc.n_j, "chain": None,
                "what": "the platform's position" + (" and quaternion w x y z" if desc.platform.type == "free" else "")
                + ", world frame, m"}
    return {"n": 3, "chain": desc.closure.chains[0],
            "what": f"the tip of chain {desc.chains[desc.closure.chains[0]].name} (where the chains meet), world frame, m"}


def generator_version() -> str:
    """scdd's version (scdd.__version__: what scdd --version prints and the wheel carries)."""
    import importlib

    return importlib.import_module(__package__.split(".")[0]).__version__


def description_hash(desc: Description) -> str:
    """SHA-256 (first 16 hex digits) of the description as the generator reads it: every value
    (after with_elastic_dof and rigid), not the name of the file it came from."""
    from dataclasses import replace

    return hashlib.sha256(repr(replace(desc, source="")).encode()).hexdigest()[:16]


def generator_fingerprint() -> str:
    """Hash of the generator's own sources and templates (part of every build cache key): the
    modules that decide what C is written, not the analysis tools around them."""
    h = hashlib.sha256()
    gen_modules = [PACKAGE / f"{m}.py" for m in ("generator/codegen", "model/description", "generator/fixed_linalg",
                                                "model/kinematics", "generator/schema", "model/sym", "runtime/build",
                                                "generator/soa", "generator/templating")]
    for f in sorted(gen_modules + list(_TEMPLATE_DIR.glob("*.j2")) + list(_TEMPLATE_DIR.glob("*.c"))):
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]
