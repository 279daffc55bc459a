"""The one table of the generated structs: every field of ``<robot>_params``, ``<robot>_options``
and ``<robot>_data`` with its C type, shape (in the robot's size names), unit, what it is, its
default (params), whether the generator folds its structural zeros, which stage of which entry
points fills it (data) and in which configurations it exists. The structs and their comments in
the header, the cffi declarations, ``<robot>_default_params``, the finiteness check of the
parameters and the Python views (``Robot.param``) are all generated from here, so a field is named
once.
"""
from __future__ import annotations

import textwrap
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Field:
    name: str
    shape: tuple = ()          # size names (NJ, NCH, ...), ints, or products as tuples ("NMAX", "NX")
    doc: str = ""
    unit: str = ""
    ctype: str = "scdd_real"
    folded: bool = False       # params: structural zeros of the description are folded into the code
    stage: str = ""            # data: the stage comment it is listed under
    filled_by: str = ""        # data: the entry points / steps that write it
    default: object = None     # params: desc -> array of the field's shape
    when: object = None        # (desc, methods) -> bool: present in this configuration (default always)

    def present(self, desc, methods) -> bool:
        return True if self.when is None else bool(self.when(desc, methods))

    @staticmethod
    def _size(x, sizes: dict) -> int:
        return sum(sizes[t] for t in x.split("+")) if isinstance(x, str) else x

    def factors(self, sizes: dict) -> list:
        """Every dimension as a number, a product's factors each on its own (the numpy view's shape)."""
        return [self._size(x, sizes) for s in self.shape for x in (s if isinstance(s, tuple) else (s,))]

    def dims(self, sizes: dict) -> list:
        """The C array dimensions as numbers (a tuple is a product, "A+B" a sum of sizes)."""
        return [int(np.prod([self._size(x, sizes) for x in s])) if isinstance(s, tuple) else self._size(s, sizes)
                for s in self.shape]

    def cdims(self, sizes: dict, U: str | None) -> str:
        """The array declarator: macros of the header (U given) or numbers (cffi)."""
        if U is None:
            return "".join(f"[{n}]" for n in self.dims(sizes))

        def one(x):
            if isinstance(x, str):
                terms = [f"{U}_{t}" for t in x.split("+")]
                return terms[0] if len(terms) == 1 else f"({' + '.join(terms)})"
            return str(x)

        parts = [" * ".join(one(x) for x in s) if isinstance(s, tuple) else one(s) for s in self.shape]
        return "".join(f"[{p}]" for p in parts)


def _joint(desc, get):
    return np.array([get(j) for j in desc.joints], dtype=float)


def _link(desc, get, width):
    return np.array([get(j.link) if j.link is not None else [0.0] * width for j in desc.joints], dtype=float)


def _gain(desc):
    gain = dict(zip(desc.idx_a, desc.actuator_gain or [1.0] * len(desc.idx_a)))
    return np.array([float(gain.get(g, 1.0)) for g in range(desc.n_j)])


def _platform(desc, methods):
    return desc.platform is not None


def _ripple(desc, methods):
    return desc.has_ripple


def _ripple_of(desc, attr):
    return _joint(desc, lambda j: getattr(j.ripple, attr) if j.ripple is not None else 0.0)


PARAMS = (
    Field("mass", ("NJ",), "link mass moved by each joint (0: massless connector)", "kg",
          default=lambda d: _joint(d, lambda j: j.link.mass if j.link else 0.0)),
    Field("com", ("NJ", 3), "link centre of mass, link frame", "m", folded=True,
          default=lambda d: _link(d, lambda lk: lk.com, 3)),
    Field("inertia", ("NJ", 6), "ixx iyy izz ixy ixz iyz about the com, link frame (products folded)", "kg m^2",
          folded=True, default=lambda d: _link(d, lambda lk: lk.inertia, 6)),
    Field("rotor_inertia", ("NJ",), "rotor inertia on the joint coordinate", "kg m^2 or kg",
          default=lambda d: _joint(d, lambda j: j.rotor_inertia)),
    Field("stiffness", ("NJ",), "spring stiffness of elastic joints", "N/m or N m/rad",
          default=lambda d: _joint(d, lambda j: j.stiffness)),
    Field("damping", ("NJ",), "spring damping of elastic joints", "N s/m or N m s/rad",
          default=lambda d: _joint(d, lambda j: j.damping)),
    Field("coulomb", ("NJ",), "Coulomb friction (smoothed, see friction_eps) of active and passive joints", "N or N m",
          default=lambda d: _joint(d, lambda j: j.coulomb)),
    Field("viscous", ("NJ",), "viscous friction of active and passive joints", "N s/m or N m s/rad",
          default=lambda d: _joint(d, lambda j: j.viscous)),
    Field("coulomb_asymmetry", ("NJ",), "asymmetric Coulomb friction a s^2 (level c + a forward, c - a back) of active and passive joints",
          "N or N m", default=lambda d: _joint(d, lambda j: j.coulomb_asymmetry)),
    Field("joint_xyz", ("NJ", 3), "joint origin in the parent link frame", "m", folded=True,
          default=lambda d: np.array([j.xyz for j in d.joints], dtype=float)),
    Field("tip", ("NCH", 3), "tip point of each chain, last link frame", "m", folded=True,
          default=lambda d: np.array([c.tip for c in d.chains], dtype=float)),
    Field("tip_mass", ("NCH",), "point mass at each chain's tip (tool, payload)", "kg",
          default=lambda d: np.array([c.tip_mass for c in d.chains], dtype=float)),
    Field("gravity", (3,), "gravity vector, world frame", "m/s^2",
          default=lambda d: np.array(d.gravity, dtype=float)),
    Field("friction_eps", (), "Coulomb smoothing: c qd / sqrt(qd^2 + eps^2)", "1/s or m/s",
          default=lambda d: np.array(1e-3)),
    Field("actuator_gain", ("NJ",), "applied input = gain x commanded input (active joints; no other joint has a drive: unused)", "",
          default=_gain),
    Field("ripple_amplitude", ("NJ",), "torque ripple A sin(N q + phi) added to the applied input (active joints)",
          "N m or N", when=_ripple, default=lambda d: _ripple_of(d, "amplitude")),
    Field("ripple_periods", ("NJ",), "ripple frequency N: periods per revolution (revolute); rad/m (prismatic)",
          "", when=_ripple, default=lambda d: _ripple_of(d, "periods")),
    Field("ripple_phase", ("NJ",), "ripple phase phi", "rad", when=_ripple, default=lambda d: _ripple_of(d, "phase")),
    Field("platform_mass", (), "platform mass", "kg", when=_platform,
          default=lambda d: np.array(d.platform.mass)),
    Field("platform_com", (3,), "platform centre of mass, platform frame", "m", folded=True, when=_platform,
          default=lambda d: np.array(d.platform.com, dtype=float)),
    Field("platform_inertia", (6,), "platform inertia about its com, platform frame", "kg m^2", when=_platform,
          default=lambda d: np.array(d.platform.inertia, dtype=float)),
    Field("platform_attach", ("NCH", 3), "attachment point of each closure block, platform frame", "m",
          folded=True, when=_platform, default=lambda d: np.array(d.platform.attach, dtype=float)),
)

# the physical range of the parameters (<robot>_check_params_at; the rest need only be finite):
# nonnegative >= 0, positive > 0, positive_active > 0 on the active joints (no other joint has a
# drive), inertia: a rigid body's inertia about its centre of mass (the second moments
# tr(I)/2 1 - I positive semi-definite: I positive semi-definite and its principal moments obeying
# the triangle inequality, as the description requires)
PHYSICAL = {"mass": "nonnegative", "inertia": "inertia", "rotor_inertia": "nonnegative", "stiffness": "nonnegative",
            "damping": "nonnegative", "coulomb": "nonnegative", "viscous": "nonnegative", "tip_mass": "nonnegative",
            "friction_eps": "positive", "actuator_gain": "positive_active", "platform_mass": "positive",
            "platform_inertia": "inertia"}
PHYSICAL_TEXT = {"nonnegative": "must be >= 0", "positive": "must be > 0", "positive_active": "must be > 0 (a drive's gain)",
                 "inertia": "must be a rigid body's inertia [ixx, iyy, izz, ixy, ixz, iyz] about its centre of mass "
                 "(positive semi-definite, principal moments obeying the triangle inequality)",
                 "finite": "must be finite"}


OPTIONS = (
    Field("baumgarte_alpha", (), "closure target -2 alpha e' - beta^2 e (0, 0: off)", "1/s"),
    Field("baumgarte_beta", (), "", "1/s"),
    Field("paper_sweeps", (), "chapter loop: extra sweeps k (0: lagged, previous accelerations)", "", ctype="int"),
    Field("newton_max_iter", (), "closure Newton solve: iteration limit", "", ctype="int"),
    Field("newton_tol", (), "closure Newton solve: max abs closure error (default SCDD_NEWTON_TOL_ULPS * "
          "SCDD_EPS * LENGTH_SCALE; at the round-off floor up to SCDD_NEWTON_ACCEPT_ULPS / SCDD_NEWTON_TOL_ULPS "
          "times it)", "m"),
)


def _has(*ms):
    return lambda desc, methods: any(m in methods for m in ms)


def _scdd_platform(desc, methods):
    return desc.platform is not None and "scdd" in methods


_PV = "POSITION and VELOCITY dependent; chain i uses the leading n_i x n_i block"
_PF = "PLATFORM: twist nu = (v, w) of its frame origin, world frame"
_AC = "ACCELERATION level"
_DN = "DENSE references and the dependent coordinates"
_IN = "INTEGRATOR: compensated summation of the state (scdd_add_compensated)"
_PL = "CHAPTER LOOP"
_ST = "STATUS"
_EVAL = "every evaluation (eval_tree)"
DATA = (
    Field("M", ("NCH", ("NMAX", "NMAX")), "chain inertia matrices M_i (n_i x n_i)", stage=_PV,
          filled_by=_EVAL + "; forward (SCDD) not for a chain in the articulated form"),
    Field("L", ("NCH", ("NMAX", "NMAX")), "their Cholesky factors", stage=_PV,
          filled_by=_EVAL + "; forward (SCDD) not for a chain in the articulated form"),
    Field("bias", ("NT",), "C qd + eta + K q + D qd + friction (joints)", stage=_PV, filled_by=_EVAL),
    Field("tip", ("NCH", 3), "tip positions, world frame", stage=_PV, filled_by=_EVAL),
    Field("pivot", ("NCH", 3), "origin of each chain's last passive joint, world frame", stage=_PV, filled_by=_EVAL),
    Field("J", ("NCH", ("NMAX", "NX")), "tip Jacobians in the closure directions (NX x n_i)", stage=_PV,
          filled_by=_EVAL),
    Field("jdqd", ("NCH", "NX"), "Jdot_i qd_i", stage=_PV, filled_by=_EVAL),
    Field("closure_err", ("NC",), "h(q)", stage=_PV, filled_by=_EVAL + ", closure"),
    Field("closure_rate", ("NC",), "dh/dt = A qd", stage=_PV, filled_by=_EVAL + ", closure"),
    Field("Mx", (("DX", "DX"),), "platform inertia M_x", stage=_PF, filled_by=_EVAL, when=_platform),
    Field("bx", ("DX",), "platform bias: M_x nudot + b_x = sum A_b^T (chain forces)", stage=_PF, filled_by=_EVAL,
          when=_platform),
    Field("att", (("NB", 3),), "attachment points, world frame (NB x 3)", stage=_PF, filled_by=_EVAL, when=_platform),
    Field("Ax", (("NB", 3, "DX"),), "attachment velocity = A_b nu (NB blocks of 3 x DX)", stage=_PF,
          filled_by=_EVAL, when=_platform),
    Field("axd", (("NB", 3),), "Adot_b nu (NB x 3)", stage=_PF, filled_by=_EVAL, when=_platform),
    Field("lam_A", ("NB", (3, "DX")), "L_b^-1 A_b, Lambda_b^-1 = L_b L_b^T the tip mobility (SCDD platform solve)",
          stage=_PF, filled_by="forward (SCDD)",
          when=_scdd_platform),
    Field("lam_r", ("NB", 3), "L_b^-1 r_b", stage=_PF, filled_by="forward (SCDD)", when=_scdd_platform),
    Field("a_free", ("NT",), "L_i^-1 (tau_i - bias_i), M_i = L_i L_i^T (the free accelerations are L_i^-T of it); "
          "a chain in the articulated form: F_i^-1 (tau_i - bias_i), M_i = F_i D_i F_i^T (chain<i>_articulated)",
          stage=_AC, filled_by="forward (SCDD)", when=_has("scdd")),
    Field("Y", ("NCH", ("NMAX", "NX")), "L_i^-1 J_i^T (n_i x NX); articulated form: F_i^-1 J_i^T", stage=_AC,
          filled_by="forward (SCDD)", when=_has("scdd")),
    Field("tip_mob", ("NCH", ("NX", "NX")), "tip mobility J_i M_i^-1 J_i^T = Y_i^T Y_i", stage=_AC,
          filled_by="forward (SCDD)", when=_has("scdd")),
    Field("tip_acc", ("NCH", "NX"), "free tip acceleration J_i M_i^-1 (tau_i - bias_i) + Jdot_i qd_i", stage=_AC,
          filled_by="forward (SCDD)", when=_has("scdd")),
    Field("coupling", (("NC", "NC"),), "A M^-1 A^T from the chains' tip mobilities", stage=_AC,
          filled_by="forward (SCDD)", when=_has("scdd")),
    Field("lambda", ("NC",), "closure multipliers: M qdd + bias = tau + A^T lambda", "N", stage=_AC,
          filled_by="forward (SCDD, KKT)"),
    Field("f_tip", ("NCH", "NX"), "force that each chain's tip exerts on the closure", "N", stage=_AC,
          filled_by="forward (SCDD, KKT)"),
    Field("A", (("NC", "NT"),), "closure Jacobian dh/dq_t (NC x NT)", stage=_DN,
          filled_by="assemble, inverse, jacobian, forward (dense, chapter loop)"),
    Field("Ap", (("ND", "ND"),), "its dependent columns (passive joints, platform), LU", stage=_DN,
          filled_by="as A"),
    Field("Ap_piv", ("ND",), "", ctype="int", stage=_DN, filled_by="as A"),
    Field("W", (("NT", "NAE"),), "dq_t/dq_ae (18)", stage=_DN, filled_by="as A"),
    Field("w0", ("NT",), "Wdot qd_ae: qdd_t when qdd_ae = 0", stage=_DN, filled_by="as A"),
    Field("Mc", (("NAE", "NAE"),), "W^T M_t W (21)", stage=_DN, filled_by="forward (L-D'A)", when=_has("lda")),
    Field("Lc", (("NAE", "NAE"),), "its Cholesky factor", stage=_DN, filled_by="forward (L-D'A)", when=_has("lda")),
    Field("kkt", (("NT+NC", "NT+NC"),), "KKT matrix, LU factors", stage=_DN, filled_by="forward (KKT)",
          when=_has("kkt")),
    Field("kkt_piv", ("NT+NC",), "", ctype="int", stage=_DN, filled_by="forward (KKT)", when=_has("kkt")),
    Field("q_assembled", ("NQ",), "configuration with the dependent coordinates solved", stage=_DN,
          filled_by="assemble, the L-D'A integrator"),
    Field("qd_assembled", ("NT",), "its velocity, qd = W qd_ae", stage=_DN, filled_by="as q_assembled"),
    Field("q_comp", ("NQ",), "low-order parts lost by the last q update", stage=_IN, filled_by="step, simulate"),
    Field("qd_comp", ("NT",), "and by the last qd update", stage=_IN, filled_by="step, simulate"),
    Field("q_last", ("NQ",), "the state the last step returned: the compensation applies", stage=_IN,
          filled_by="step, simulate"),
    Field("qd_last", ("NT",), "only when the next step starts from it unchanged", stage=_IN,
          filled_by="step, simulate"),
    Field("qdd_guess", ("NAE",), "accelerations of the previous evaluation (k = 0 input)", stage=_PL,
          filled_by="forward (chapter loop)", when=_has("scdd_paper")),
    Field("tau_p", ("NP",), "virtual passive torques (35) of the last sweep", stage=_PL,
          filled_by="forward (chapter loop)", when=_has("scdd_paper")),
    Field("paper_change", (), "max abs change of qdd_ae in the last sweep", stage=_PL,
          filled_by="forward (chapter loop)", when=_has("scdd_paper")),
    Field("warnings", (), "SCDD_WARN_* bits, sticky until cleared by the caller", ctype="unsigned", stage=_ST,
          filled_by="forward, assemble"),
    Field("newton_iterations", (), "iterations of the last closure solve", ctype="int", stage=_ST,
          filled_by="assemble, the Newton solve"),
)


def data_fields(ab_k: int = 0) -> tuple:
    """DATA, with the articulated-body chains' field ab (ab_k entries per chain, the largest chain's
    count) after tip_acc when some chain takes SCDD's articulated form (codegen.chain_forms)."""
    if not ab_k:
        return DATA
    k = [f.name for f in DATA].index("tip_acc") + 1
    ab = Field("ab", ("NCH", int(ab_k)), "articulated form: 1/D_k and the non-constant entries of U_k, S_k "
               "(chain<i>_articulated, read by its back-substitution)", stage=_AC, filled_by="forward (SCDD)")
    return DATA[:k] + (ab,) + DATA[k:]


def struct_rows(fields, sizes: dict, U: str | None, desc, methods, staged: bool = False) -> list:
    """The rows of one struct (structs.h.j2) from its fields present in this configuration: a stage
    heading {stage}, or a field {decl, what, above}: its declaration, its comment beside it (padded
    to 40 columns) or, when that line would pass 100 columns, wrapped above it (above: the lines).
    U None: numbers instead of the size macros (the cffi declarations)."""
    out, stage = [], None
    for f in fields:
        if not f.present(desc, methods):
            continue
        if staged and f.stage != stage:
            out.append(dict(stage=f.stage))
            stage = f.stage
        decl = f"    {f.ctype} {f.name}{f.cdims(sizes, U)};"
        what = "; ".join(x for x in (f.doc, f.unit and f.unit) if x)
        if staged and f.filled_by:
            what = f"{what} [{f.filled_by}]" if what else f"[{f.filled_by}]"
        above = len(f"{decl:<40s} /* {what} */") > 100
        out.append(dict(stage=None, decl=decl, what=what, above=textwrap.wrap(what, 92) if what and above else None))
    return out


def default_params_lines(desc, sizes: dict, methods) -> list:
    """The designated initializers of the constant <P>_defaults (in flash), from the PARAMS
    defaults: one ``.field = {...},`` line per field that has an entry other than +0.0 (the fields
    left out are zero, as C fills them); nested braces follow the field's dimensions."""
    def literal(x):
        return "0" if x == 0.0 and not np.signbit(x) else f"SCDD_C({x!r})"

    def braces(v):
        return literal(float(v)) if v.ndim == 0 else "{" + ", ".join(braces(r) for r in v) + "}"

    lines = []
    for f in PARAMS:
        if not f.present(desc, methods):
            continue
        v = np.asarray(f.default(desc), dtype=float)
        dims = f.dims(sizes)
        v = v.reshape(dims) if dims else v.reshape(())
        if any(x != 0.0 or np.signbit(x) for x in v.ravel()):
            lines.append(_wrap_list(f".{f.name} = {braces(v)},"))
    return lines


def _wrap_list(line: str, width: int = 106, indent: int = 8) -> str:
    """A long initializer broken after its commas (continuation lines indented ``indent``, the
    template indents the first by 4)."""
    out, cur = [], ""
    for piece in line.split(", "):
        item = piece if not cur else ", " + piece
        if cur and len(cur) + len(item) > width:
            out.append(cur + ",")
            cur = " " * indent + piece
        else:
            cur += item
    return "\n".join(out + [cur])


def check_all_real(fields) -> None:
    """The generated parameter check scans the params struct as one array of scdd_real: every
    field must be scdd_real."""
    bad = [f.name for f in fields if f.ctype != "scdd_real"]
    if bad:
        raise ValueError(f"params fields that are not scdd_real break the finiteness check: {bad}")


def view(robot, struct, fields, name: str):
    """A numpy view (shared memory) of one struct field, shaped as the schema says."""
    f = next((x for x in fields if x.name == name), None)
    if f is None or not hasattr(struct, name):
        have = [x.name for x in fields if hasattr(struct, x.name)]
        raise KeyError(f"no field {name!r} in this build (have: {', '.join(have)})")
    # a flat C product (NT * NAE) is viewed with its factors: W as (NT, NAE), M as (NCH, NMAX, NMAX)
    dims = f.factors(robot._sizes)
    dtype = {"scdd_real": robot._dt, "int": np.int32, "unsigned": np.uint32}[f.ctype]
    if not dims:
        raise KeyError(f"{name!r} is a scalar: read or set it as an attribute")
    buf = robot.ffi.buffer(getattr(struct, name))
    return np.frombuffer(buf, dtype=dtype).reshape(dims)


__all__ = ["Field", "PARAMS", "PHYSICAL", "PHYSICAL_TEXT", "OPTIONS", "DATA", "struct_rows", "default_params_lines", "check_all_real", "view"]
