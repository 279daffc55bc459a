"""The generated C of one robot, through cffi, with numpy arrays in and out."""
from __future__ import annotations

import json
import math
import re
import warnings

import numpy as np
from cffi import FFI

from ..errors import ClosureWarning, ParameterError, StatusError  # noqa: F401 (raised here)
from . import build as _build
from ..model import description as _description
from ..generator import schema as _schema
from .. import vocabulary
from .cenums import INTEGRATORS, INVERSE_FORMS, METHODS, STATUS, WARNINGS

WARN_PASSIVE_SINGULAR = WARNINGS["passive_singular"]
WARN_CLOSURE_ERROR = WARNINGS["closure_error"]


def _real(a, what, one=False):
    """``a`` as a float64 array, or a TypeError naming ``what``: complex values (numpy would drop the
    imaginary part with only a warning), objects, strings, anything that is not real numbers."""
    try:
        x = np.asarray(a)
    except (ValueError, TypeError) as e:  # ragged nesting and the like
        raise TypeError(f"{what} must be an array of real numbers: {e}") from None
    if x.dtype.kind not in "biuf":
        kind = {"c": "complex numbers", "O": "Python objects", "U": "text", "S": "bytes"}.get(x.dtype.kind, "values")
        raise TypeError(f"{what} must be {'a real number' if one else 'real numbers'} (int or float), got {kind} "
                        f"(dtype {x.dtype})")
    return x.astype(float, copy=False)


def _real_scalar(x, what):
    """A real number as a Python float, or a TypeError naming ``what``."""
    a = _real(x, what, one=True)
    if a.ndim != 0:
        raise TypeError(f"{what} must be one real number, got an array of shape {a.shape}")
    return float(a)



# parsed C declarations by their text: builds with the same header (descriptions that differ only
# in parameter values, the same robot loaded again) share one FFI, whose parse (pycparser) costs a
# quarter of a second; each Robot still opens its own library with it
_FFIS: dict = {}


def _ffi_for(cdef: str) -> FFI:
    ffi = _FFIS.get(cdef)
    if ffi is None:
        if len(_FFIS) >= 32:
            _FFIS.pop(next(iter(_FFIS)))
        ffi = FFI()
        ffi.cdef(cdef)
        _FFIS[cdef] = ffi
    return ffi


# the C entry points take their counts as int
_C_INT_MAX = 2**31 - 1


# status codes of include/scdd/scdd.h
ERR_NULL, ERR_NONFINITE_INPUT, ERR_NOT_PD, ERR_SINGULAR, ERR_CLOSURE, ERR_BAD_ARGUMENT, ERR_NONFINITE_RESULT = (
    STATUS[k] for k in ("null", "nonfinite_input", "not_positive_definite", "singular", "closure", "bad_argument",
                        "nonfinite_result"))
ERR_STEP_UNSTABLE, ERR_OUTSIDE_MODEL = STATUS["step_unstable"], STATUS["outside_model"]
ERR_BAD_PARAMETER = STATUS["bad_parameter"]


class JointInfo(dict):
    """One joint of the tree (``Robot.joint``): a dict with ``name``, ``index`` (tree index into
    q, qd, qdd), ``role`` (active, elastic or passive), ``type`` (revolute or prismatic), ``chain``
    (its chain), ``input`` (its slot in tau, q_ae, qd_ae, qdd_ae, or None for a passive joint),
    ``parent`` (the previous joint of the chain, or None) and ``params`` ({field: value} of every
    per-joint parameter at the call: mass, com (3,), inertia (6,), stiffness, ...); the keys are
    also attributes (``robot.joint("e1").stiffness``, from ``params``)."""

    def __getattr__(self, key):
        if key in self:
            return self[key]
        if key in self["params"]:
            return self["params"][key]
        raise AttributeError(key)

    def __repr__(self):
        return (f"<joint {self['name']}: index {self['index']}, {self['role']} {self['type']}, "
                f"chain {self['chain']}, input {self['input']}>")


class ParamsView:
    """Attribute access to the parameters struct (``robot.p``): an array field is a numpy view shared
    with the C struct (``robot.p.tip_mass[0] = 0.5``, shape as in scdd.generator.schema.PARAMS), a scalar field
    a float; assigning (``robot.p.gravity = [0, 0, -9.81]``) writes into the struct. ``robot.params``
    stays the cffi struct."""

    def __init__(self, robot):
        object.__setattr__(self, "_robot", robot)
        object.__setattr__(self, "_views", {})

    def _field(self, name):
        f = next((x for x in _schema.PARAMS if x.name == name), None)
        if f is None or not hasattr(self._robot.params, name):
            have = ", ".join(self.fields())
            raise AttributeError(f"no parameter {name!r} in this build (have: {have})")
        return f

    def fields(self):
        """The parameter names of this build, schema order."""
        return [x.name for x in _schema.PARAMS if hasattr(self._robot.params, x.name)]

    def __dir__(self):
        return [*self.fields(), "fields"]

    def __getattr__(self, name):
        f = self._field(name)
        if not f.shape:
            return float(getattr(self._robot.params, name))
        if name not in self._views:
            self._views[name] = self._robot.param(name)
        return self._views[name]

    def __setattr__(self, name, value):
        f = self._field(name)
        if not f.shape:
            old = getattr(self._robot.params, name)
            setattr(self._robot.params, name, _real_scalar(value, f"parameter {name}"))
        else:
            view = self.__getattr__(name)
            old = view.copy()
            view[...] = np.broadcast_to(_real(value, f"parameter {name}"), view.shape)
        try:  # a value outside the field's range is refused and the old one kept
            self._robot._check_params(f"robot.p.{name} = ...", only=name)
        except ParameterError:
            if not f.shape:
                setattr(self._robot.params, name, old)
            else:
                view[...] = old
            raise

    def __repr__(self):
        return "<params " + ", ".join(f"{k}={getattr(self, k)!r}" if not self._field(k).shape else
                                      f"{k}{list(getattr(self, k).shape)}" for k in self.fields()) + ">"


class Robot:
    """One robot's generated dynamics, loaded through cffi (``scdd.load``).

    ``params``, ``options`` and ``data`` are the C structs; ``p`` the parameters as numpy views
    (``robot.p.tip_mass``). Sizes: ``n_q`` configuration (joints, then the platform position and a
    free platform's quaternion w x y z), ``n_v`` velocity and acceleration (joints, then
    the platform twist), ``n_j`` joints, ``n_ae`` independent coordinates (actuated + elastic, the
    slots of tau, in ``input_names`` order), ``n_c`` closure equations, ``n_ee`` end-effector
    coordinates. ``joint_names`` is the tree order of q, qd, qdd; ``joint(name)`` one joint's
    index, role, type and parameters. Arrays come back in the build's scalar type (float64, or
    float32 for ``real="float"``)."""

    def __init__(self, desc: _description.Description, real: str = "double", defines=(), methods=None,
                 share_min=None, articulated_min=None):
        self.desc = desc
        self.real = real
        extra = {} if share_min is None else {"share_min": share_min}
        if articulated_min is not None:  # SCDD's chain form (codegen.generate): tests and measurements
            extra["articulated_min"] = articulated_min
        so, gen = _build.build(desc, real=real, defines=defines, methods=methods, **extra)
        self.gen_dir = gen
        manifest = json.loads((gen / "manifest.json").read_text())
        self.methods = manifest["methods"]
        self._sizes = manifest["sizes"]
        # arrays cross into C, and results come back, in the build's scalar type
        self._ct = f"{real}[]"
        self._dt = np.float32 if real == "float" else np.float64
        cdef = (gen / f"{desc.name}_cdef.h").read_text()
        if real == "float":
            cdef = cdef.replace("typedef double scdd_real;", "typedef float scdd_real;", 1)
            cdef = cdef.replace("scdd_error_message_f64(", "scdd_error_message_f32(", 1)
        self.ffi = _ffi_for(cdef)
        self.lib = self.ffi.dlopen(str(so))
        # the core's symbols carry the precision (scdd.h: SCDD_CORE_NAME)
        self._error_message = getattr(self.lib, "scdd_error_message_" + ("f32" if real == "float" else "f64"))
        P = desc.name
        self._p = P
        self.params = self.ffi.new(f"{P}_params *")
        self.options = self.ffi.new(f"{P}_options *")
        self.data = self.ffi.new(f"{P}_data *")
        self._fn = lambda name: getattr(self.lib, f"{P}_{name}")
        self._default_params()
        self._fn("default_options")(self.options, 0.0)
        self.n_q = desc.n_q  # configuration: joints, platform position (and quaternion w x y z)
        self.n_v = desc.n_v  # velocity and acceleration: joints, platform twist
        self.n_j = desc.n_j  # joints of all chains
        # every size of scdd.vocabulary.SIZES by its name (n_a, n_e, n_p, n_d, n_chains too)
        for k, v in vocabulary.sizes(desc).items():
            setattr(self, k, v)
        self.n_ae = len(desc.idx_ae)
        self.n_c = desc.n_c
        self.n_x = desc.n_x
        self.n_ee = desc.n_ee
        self.idx_ae = np.array(desc.idx_ae)
        self.idx_a = np.array(desc.idx_a)
        self.idx_e = np.array(desc.idx_e)
        self.idx_p = np.array(desc.idx_p)
        self.idx_d = np.array(desc.idx_d)
        self.slices = desc.chain_slices()
        self.home = np.array(desc.home, dtype=float)
        self.joint_names = [j.name for j in desc.joints]  # tree order: q[k], qd[k], qdd[k]
        self.input_names = [desc.joints[k].name for k in desc.idx_ae]  # tau, q_ae, qdd_ae slots
        self.p = ParamsView(self)

    def __repr__(self):
        d = self.desc
        return (f"<scdd.Robot {d.name}: n_q={self.n_q} n_v={self.n_v} n_j={self.n_j} n_ae={self.n_ae} "
                f"(actuated {len(self.idx_a)}, elastic {len(self.idx_e)}) n_c={self.n_c} chains={len(d.chains)} "
                f"platform={d.platform.type if d.platform is not None else None} methods={','.join(self.methods)} "
                f"real={self.real}>")

    def joint(self, name):
        """One joint by name (``joint_names``) or tree index: a JointInfo dict with index, role, type,
        chain, input slot, parent and the values of its per-joint parameters now."""
        if isinstance(name, (int, np.integer)) and not isinstance(name, bool):
            if not 0 <= name < self.n_j:
                raise IndexError(f"joint index must be in 0..{self.n_j - 1}, got {name}")
            k = int(name)
        elif name in self.joint_names:
            k = self.joint_names.index(name)
        else:
            raise KeyError(f"no joint {name!r} (have: {', '.join(self.joint_names)})")
        j = self.desc.joints[k]
        chain = next(i for i, sl in enumerate(self.slices) if sl.start <= k < sl.stop)
        params = {}
        for f in _schema.PARAMS:
            if f.shape and f.shape[0] == "NJ" and hasattr(self.params, f.name):
                v = self.param(f.name)[k]
                params[f.name] = float(v) if np.ndim(v) == 0 else np.array(v)
        return JointInfo(name=j.name, index=k, role=j.role, type=j.type, chain=chain,
                         input=(list(self.idx_ae).index(k) if k in self.idx_ae else None),
                         parent=(self.joint_names[k - 1] if k > self.slices[chain].start else None), params=params)

    # ---- helpers ----
    def _buf(self, a, n=None, what="array"):
        src = _real(a, what)
        if n is not None and src.size != n:
            raise ValueError(f"{what} must have {n} entries, got shape {src.shape}")
        with np.errstate(over="ignore"):  # an overflow to float is reported below, by name
            a = np.ascontiguousarray(src, dtype=self._dt)
        if self.real == "float":
            # a finite value beyond float's range would arrive as infinity, a tiny one as 0
            big = np.isfinite(src) & ~np.isfinite(a)
            if big.any():
                raise ValueError(f"{what}: {float(src.ravel()[big.ravel()][0])!r} is outside the float build's range "
                                 f"(|x| < {float(np.finfo(np.float32).max):.3g})")
        return a, self.ffi.from_buffer(self._ct, a)


    def _check(self, rc, where):
        if rc != 0:
            raise StatusError(rc, self.ffi.string(self._error_message(rc)).decode(), where)

    def _check_params(self, where, only=None):
        """<robot>_check_params_at: ParameterError naming the field, the entry (and its joint or
        chain), the value and what is allowed. ``only``: report only a problem of that field (a
        setter must not refuse a value because another field is bad)."""
        field, entry = self.ffi.new("int *"), self.ffi.new("int *")
        rc = self._fn("check_params_at")(self.params, field, entry)
        if rc == 0:
            return
        if field[0] < 0:
            self._check(rc, where)
        name = self.ffi.string(self._fn("param_name")(field[0])).decode()
        if only is not None and name != only:
            return
        f = next(x for x in _schema.PARAMS if x.name == name)
        dims, k = f.factors(self._sizes), int(entry[0])
        rule = _schema.PHYSICAL.get(name, "finite") if rc == ERR_BAD_PARAMETER else "finite"
        if not dims:
            val, at = getattr(self.params, name), name
        else:
            idx = [int(i) for i in np.unravel_index(k, dims)]
            if rule == "inertia":  # the whole inertia (a row of six) is what is wrong
                idx = idx[:-1]
            val = self.param(name)[tuple(idx)]
            at = f"{name}[{', '.join(map(str, idx))}]" if idx else name
            if idx and f.shape[0] == "NJ":
                at += f" (joint {self.joint_names[idx[0]]})"
            elif idx and f.shape[0] == "NCH":
                at += f" (chain {self.desc.chains[idx[0]].name})"
        shown = ", ".join(f"{float(v):.6g}" for v in np.ravel(val))
        msg = f"parameter {at} = {'[' + shown + ']' if np.size(val) > 1 else shown}: {_schema.PHYSICAL_TEXT[rule]}"
        if rc != ERR_BAD_PARAMETER:
            msg = f"{self.ffi.string(self._error_message(rc)).decode().split(':')[0]}: {msg}"
        raise ParameterError(rc, msg, where, field=name, entry=k, value=np.array(val, dtype=float))

    def _closure_begin(self):
        """Clear SCDD_WARN_CLOSURE_ERROR: the C bit is sticky, the Python warning is per call."""
        self.data.warnings &= ~WARN_CLOSURE_ERROR

    def _closure_end(self, where, q):
        """ClosureWarning when the call set SCDD_WARN_CLOSURE_ERROR, with the closure error of
        ``q`` (one configuration, or rows: the worst row) and the tolerance."""
        if not self.data.warnings & WARN_CLOSURE_ERROR:
            return
        rows = np.atleast_2d(np.asarray(q, dtype=float))
        errs = [float(np.max(np.abs(self.closure_error(r)[0]))) for r in rows]
        k = int(np.argmax(errs))
        tol = self.valid_closure
        row = f" (row {k} of {len(rows)})" if np.ndim(q) == 2 else ""
        warnings.warn(ClosureWarning(
            f"{where}: the configuration q{row} does not close: its closure error {errs[k]:.3g} m passes "
            f"{self._p.upper()}_VALID_CLOSURE = {tol:.3g} m (0.1 % of the robot's length scale); the results "
            "are those of that state, not of a consistent one: assemble q from q_ae (Robot.assemble)"), stacklevel=3)

    @property
    def valid_closure(self):
        """<ROBOT>_VALID_CLOSURE of the generated header, m: the closure error beyond which forward,
        inverse and jacobian flag the configuration (and a step's result leaves the model)."""
        if not hasattr(self, "_valid_closure"):
            text = (self.gen_dir / f"{self._p}.h").read_text()
            m = re.search(rf"#define {self._p.upper()}_VALID_CLOSURE SCDD_C\(([^)]+)\)", text)
            self._valid_closure = float(m.group(1))
        return self._valid_closure

    def _tau(self, tau):
        tau = _real(tau, "tau (actuated + elastic inputs)").ravel()
        if tau.size == len(self.idx_a) and tau.size != self.n_ae:
            full = np.zeros(self.n_ae)
            pos = [list(self.idx_ae).index(k) for k in self.idx_a]
            full[pos] = tau
            tau = full
        return self._buf(tau, self.n_ae, "tau (actuated + elastic inputs)")

    def _method(self, method):
        method = vocabulary.canonical_method(method)  # ValueError naming the allowed ones
        m = METHODS[method]
        if method not in self.methods:
            raise ValueError(f"method {method!r} is not generated into this build (it has {', '.join(self.methods)}; "
                             f"scdd.load(..., methods=...))")
        return m

    def set_baumgarte(self, gains):
        """Closure stabilization gains: None off; ``("default", h)`` from the step size h (s), as
        ``<robot>_default_options``; (alpha, beta) explicit gains (1/s)."""
        if gains is None:
            a = b = 0.0
        elif isinstance(gains, tuple) and len(gains) == 2 and gains[0] == "default":
            tmp = self.ffi.new(f"{self._p}_options *")
            self._fn("default_options")(tmp, _real_scalar(gains[1], "Baumgarte step h"))
            a, b = tmp.baumgarte_alpha, tmp.baumgarte_beta
        else:
            g = [_real_scalar(x, "Baumgarte gains (alpha, beta)") for x in gains]
            if len(g) != 2:
                raise ValueError(f"Baumgarte gains must be two numbers (alpha, beta), got {len(g)}")
            a, b = g
        if not (math.isfinite(a) and math.isfinite(b) and a >= 0 and b >= 0):
            raise ValueError(f"Baumgarte gains (alpha, beta) must be finite and >= 0, got ({a!r}, {b!r})")
        self.options.baumgarte_alpha = a
        self.options.baumgarte_beta = b

    def _default_params(self):
        """The description's parameters into the params struct: the build's <robot>_default_params,
        then (double builds) every value from the description itself, since a double build's library
        may be shared with descriptions that differ only in parameter values (build._code_key)."""
        self._fn("default_params")(self.params)
        if self.real == "double":
            for f in _schema.PARAMS:
                if not f.present(self.desc, self.methods):
                    continue
                v = np.asarray(f.default(self.desc), dtype=float)
                if f.factors(self._sizes):
                    _schema.view(self, self.params, _schema.PARAMS, f.name)[...] = v.reshape(f.factors(self._sizes))
                else:
                    setattr(self.params, f.name, float(v))

    def reset(self):
        """Default parameters and options (Baumgarte off), warnings and the loop's guess cleared;
        returns the robot. Views from ``param`` and ``p`` stay valid (the same struct)."""
        self._default_params()
        self._fn("default_options")(self.options, 0.0)
        self.data.warnings = 0
        if "scdd_paper" in self.methods:
            for k in range(self.n_ae):
                self.data.qdd_guess[k] = 0.0
        # the integrators' compensated summation starts clean
        for field, n in (("q_comp", self.n_q), ("qd_comp", self.n_v), ("q_last", self.n_q), ("qd_last", self.n_v)):
            arr = getattr(self.data, field)
            for k in range(n):
                arr[k] = 0.0
        return self

    def q_add(self, q, dv, s=1.0):
        """q (+) s dv, as the C integrators do it: joints and platform position add, a free
        platform's quaternion turns by the world-frame rotation vector s dv[rot]. ``q`` (n_q,),
        ``dv`` (n_v,); returns a new (n_q,) array."""
        q = np.array(q, dtype=float)
        dv = np.asarray(dv, dtype=float) * s
        nj = self.n_j
        npos = nj + (3 if self.desc.platform else 0)
        q[:npos] += dv[:npos]
        if self.desc.platform is not None and self.desc.platform.type == "free":
            w = dv[nj + 3:nj + 6]
            th = np.linalg.norm(w)
            dq = np.concatenate([[np.cos(th / 2)], (np.sin(th / 2) / th if th > 1e-12 else 0.5) * w])
            a, b = dq, q[nj + 3:nj + 7]
            q[nj + 3:nj + 7] = [a[0] * b[0] - a[1:] @ b[1:],
                                *(a[0] * b[1:] + b[0] * a[1:] + np.cross(a[1:], b[1:]))]
        return q

    def platform_pose_difference(self, qa, qb):
        """Twist-like difference of the platform between two configurations ``qa``, ``qb`` (n_q,),
        a - b: (3,) dp for a translating platform, (6,) [dp, dtheta] for a free one."""
        nj = self.n_j
        dp = qa[nj:nj + 3] - qb[nj:nj + 3]
        if self.desc.platform.type != "free":
            return dp
        def R(qq):
            w, x, y, z = qq[nj + 3:nj + 7]
            return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                             [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                             [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
        D = R(qa) @ R(qb).T
        th = np.arccos(np.clip((np.trace(D) - 1) / 2, -1, 1))
        v = np.array([D[2, 1] - D[1, 2], D[0, 2] - D[2, 0], D[1, 0] - D[0, 1]]) / 2
        return np.concatenate([dp, v * (th / np.sin(th) if th > 1e-12 else 1.0)])

    def param(self, name):
        """A numpy view (shared with the C struct) of the parameter array ``name`` (scdd.generator.schema.PARAMS),
        e.g. ``robot.param("tip_mass")[0] = 0.5``; scalars are attributes of ``robot.params``."""
        return _schema.view(self, self.params, _schema.PARAMS, name)

    def data_view(self, name):
        """A numpy view of a data-struct array (scdd.generator.schema.DATA), e.g. ``robot.data_view("W")``."""
        return _schema.view(self, self.data, _schema.DATA, name)

    @property
    def warnings(self):
        """The warning bits of the last calls (scdd.runtime.cenums.WARNINGS, e.g. WARN_PASSIVE_SINGULAR)."""
        return int(self.data.warnings)

    # ---- API ----
    def forward(self, q, qd, tau, method="scdd", sweeps=None, guess=None):
        """Direct dynamics: tree accelerations from a consistent tree state and the inputs.

        One state: ``q`` (n_q,), ``qd`` (n_v,), ``tau`` (n_a,) actuated inputs or (n_ae,) actuated +
        elastic (``input_names`` order); returns ``qdd`` (n_v,) in ``joint_names`` order, then the
        platform. A batch: ``q`` (N, n_q), ``qd`` (N, n_v), ``tau`` (N, n_a) or (N, n_ae); returns
        (N, n_v), all rows in one C call (``<robot>_forward_batch``), the first failing row named in
        the StatusError. ``method``: one of ``methods``; ``sweeps``, ``guess``: the chapter loop's
        extra sweeps and previous accelerations (scdd_paper; in a batch the guess carries from row
        to row as in a loop of single calls)."""
        if np.ndim(q) == 2:
            return self._forward_batch(q, qd, tau, method, sweeps, guess)
        m = self._method(method)
        q, qb = self._buf(q, self.n_q, "q")
        qd, qdb = self._buf(qd, self.n_v, "qd")
        tau, tb = self._tau(tau)
        self._loop_settings(sweeps, guess)
        out = np.zeros(self.n_v, dtype=self._dt)
        # strict from Python: every parameter finite and in its range, also those this robot's
        # structure leaves unused
        self._check_params("forward: parameters")
        self._closure_begin()
        rc = self._fn("forward")(self.params, self.options, m, qb, qdb, tb,
                                 self.ffi.from_buffer(self._ct, out), self.data)
        self._check(rc, f"forward({method})")
        self._closure_end(f"forward({method})", q)
        return out

    def _loop_settings(self, sweeps, guess):
        """The chapter loop's extra sweeps (options) and previous accelerations (data), checked."""
        if sweeps is not None:
            sweeps = _real_scalar(sweeps, "sweeps (extra sweeps of the chapter loop)")
            if not (math.isfinite(sweeps) and int(sweeps) == sweeps and 0 <= sweeps <= 10_000):
                raise ValueError(f"sweeps (extra sweeps of the chapter loop) must be an integer in 0..10000, got {sweeps!r}")
            self.options.paper_sweeps = int(sweeps)
        if guess is not None:
            if "scdd_paper" not in self.methods:
                raise ValueError("guess is the chapter loop's previous accelerations: this build has no scdd_paper")
            g = _real(guess, "guess (previous qdd_ae of the chapter loop)").ravel()
            if g.size != self.n_ae:
                raise ValueError(f"guess (previous qdd_ae of the chapter loop) must have {self.n_ae} entries, "
                                 f"got shape {np.shape(guess)}")
            for k in range(self.n_ae):
                self.data.qdd_guess[k] = g[k]

    def _forward_batch(self, q, qd, tau, method, sweeps, guess):
        q = _real(q, "q")
        qd = _real(qd, "qd")
        tau = _real(tau, "tau (actuated + elastic inputs)")
        n = q.shape[0]
        for name, a, w in (("q", q, (self.n_q,)), ("qd", qd, (self.n_v,)),
                           ("tau", tau, (self.n_ae,) + ((len(self.idx_a),) if len(self.idx_a) != self.n_ae else ()))):
            if a.ndim != 2 or a.shape[0] != n or a.shape[1] not in w:
                want = " or ".join(f"({n}, {k})" for k in w)
                raise ValueError(f"forward (batch): {name} must have shape {want}, got {a.shape}")
        if tau.shape[1] != self.n_ae:
            full = np.zeros((n, self.n_ae))
            full[:, [list(self.idx_ae).index(k) for k in self.idx_a]] = tau
            tau = full
        m = self._method(method)
        self._loop_settings(sweeps, guess)
        qa, qb = self._buf(q, q.size, "q")
        qda, qdb = self._buf(qd, qd.size, "qd")
        ta, tb = self._buf(tau, tau.size, "tau (actuated + elastic inputs)")
        out = np.zeros((n, self.n_v), dtype=self._dt)
        status = np.zeros(n, dtype=np.intc)
        self._check_params("forward: parameters")
        self._closure_begin()
        rc = self._fn("forward_batch")(self.params, self.options, m, n, qb, qdb, tb,
                                       self.ffi.from_buffer(self._ct, out),
                                       self.ffi.cast("scdd_status *", self.ffi.from_buffer("int[]", status)), self.data)
        self._check_batch(rc, status, f"forward({method})")
        self._closure_end(f"forward({method})", q)
        return out

    def _check_batch(self, rc, status, where):
        """A batch call's error as StatusError naming the first failing row (``row``) and carrying
        every row's ``status``."""
        if rc != 0:
            bad = np.flatnonzero(status)
            row = int(bad[0]) if bad.size else 0
            try:
                self._check(rc, f"{where}, row {row} of {len(status)}")
            except StatusError as e:
                e.row, e.status = row, status
                raise

    def multipliers(self):
        """Closure multipliers (n_c,) of the last forward call by SCDD (exact) or KKT."""
        lam = getattr(self.data, "lambda")  # a Python keyword, so not self.data.lambda
        return np.array([lam[k] for k in range(self.n_c)])

    def tip_forces(self):
        """Force each chain's tip exerted on the closure in the last forward call, (n_chains, n_x)."""
        f = self.data.f_tip
        return np.array([[f[i][x] for x in range(self.n_x)] for i in range(len(self.desc.chains))])

    def inverse(self, q, qd, qdd_ae, form=17):
        """Inverse dynamics: the inputs tau (n_ae,), ``input_names`` order, that produce the
        independent accelerations ``qdd_ae`` (n_ae,) at a consistent state ``q`` (n_q,), ``qd``
        (n_v,); ``form`` 17 (tree torques through W^T) or 20 (compact form). With (N, ...) arrays:
        ``inverse_batch``, (N, n_ae)."""
        if form not in INVERSE_FORMS:
            raise ValueError(f"form must be one of {', '.join(map(str, INVERSE_FORMS))}, "
                             f"got {_description.plain(form)!r}")
        if np.ndim(q) == 2:
            return self.inverse_batch(q, qd, qdd_ae, form)
        q, qb = self._buf(q, self.n_q, "q")
        qd, qdb = self._buf(qd, self.n_v, "qd")
        a, ab = self._buf(qdd_ae, self.n_ae, "qdd_ae")
        out = np.zeros(self.n_ae, dtype=self._dt)
        self._closure_begin()
        rc = self._fn("inverse")(self.params, self.options, int(form), qb, qdb, ab,
                                 self.ffi.from_buffer(self._ct, out), self.data)
        self._check(rc, f"inverse({form})")
        self._closure_end(f"inverse({form})", q)
        return out

    def inverse_batch(self, q, qd, qdd_ae, form=17, with_w=False):
        """Inverse dynamics of N states in one C call (``<robot>_inverse_batch``): ``q`` (N, n_q),
        ``qd`` (N, n_v), ``qdd_ae`` (N, n_ae); returns tau (N, n_ae), and with ``with_w`` also every
        row's W = dq_t/dq_ae (N, n_v, n_ae). A failing row raises StatusError naming the first one
        (``row``, and every row's ``status``)."""
        if form not in INVERSE_FORMS:
            raise ValueError(f"form must be one of {', '.join(map(str, INVERSE_FORMS))}, "
                             f"got {_description.plain(form)!r}")
        q, qd, a = (_real(x, w) for x, w in ((q, "q"), (qd, "qd"), (qdd_ae, "qdd_ae")))
        n = q.shape[0] if q.ndim == 2 else None
        for name, x, w in (("q", q, self.n_q), ("qd", qd, self.n_v), ("qdd_ae", a, self.n_ae)):
            if x.ndim != 2 or x.shape != (n, w):
                raise ValueError(f"inverse (batch): {name} must have shape (N, {w}) with the N rows of q, "
                                 f"got {x.shape}")
        qa, qb = self._buf(q, q.size, "q")
        qda, qdb = self._buf(qd, qd.size, "qd")
        aa, ab = self._buf(a, a.size, "qdd_ae")
        out = np.zeros((n, self.n_ae), dtype=self._dt)
        W = np.zeros((n, self.n_v, self.n_ae), dtype=self._dt) if with_w else None
        status = np.zeros(n, dtype=np.intc)
        self._closure_begin()
        rc = self._fn("inverse_batch")(self.params, self.options, int(form), n, qb, qdb, ab,
                                       self.ffi.from_buffer(self._ct, out),
                                       self.ffi.from_buffer(self._ct, W) if with_w else self.ffi.NULL,
                                       self.ffi.cast("scdd_status *", self.ffi.from_buffer("int[]", status)), self.data)
        self._check_batch(rc, status, f"inverse({form})")
        self._closure_end(f"inverse({form})", q)
        return (out, W) if with_w else out

    def assemble(self, q_ae, qd_ae=None, guess=None):
        """Consistent tree state from the independent coordinates ``q_ae`` (n_ae,) and velocities
        ``qd_ae`` (n_ae,, default 0), ``input_names`` order: returns (q (n_q,), qd (n_v,)); Newton on
        the dependent coordinates from ``guess`` (n_q,; default the description's home pose).
        StatusError (SCDD_ERR_CLOSURE) when no solution is near the guess."""
        y, yb = self._buf(q_ae, self.n_ae, "q_ae")
        v, vb = self._buf(np.zeros(self.n_ae, dtype=self._dt) if qd_ae is None else qd_ae, self.n_ae, "qd_ae")
        q = self._buf(self.home if guess is None else guess, self.n_q, "guess (tree configuration)")[0].copy()
        qd = np.zeros(self.n_v, dtype=self._dt)
        rc = self._fn("assemble")(self.params, self.options, yb, vb, self.ffi.from_buffer(self._ct, q),
                                  self.ffi.from_buffer(self._ct, qd), self.data)
        self._check(rc, "assemble")
        return q, qd

    def assemble_path(self, Y, V=None, guess=None):
        """``assemble`` along a path: rows ``Y`` (N, n_ae) of independent coordinates and ``V`` (N, n_ae)
        of their velocities (default 0), each row's Newton solve from the previous row's result (the
        first from ``guess``, default the home pose), bit for bit a loop of ``assemble`` calls with
        ``guess`` the previous ``q``, without its per-call checks. Returns (Q (N, n_q), QD (N, n_v));
        StatusError for the first row that does not close, with ``.row``."""
        Y = np.ascontiguousarray(_real(Y, "Y (independent coordinates, one row per sample)"), dtype=self._dt)
        if Y.ndim != 2 or Y.shape[1] != self.n_ae:
            raise ValueError(f"Y must be rows of n_ae = {self.n_ae} independent coordinates, got shape {Y.shape}")
        V = np.zeros_like(Y) if V is None else np.ascontiguousarray(_real(V, "V (their velocities)"), dtype=self._dt)
        if V.shape != Y.shape:
            raise ValueError(f"V must be shaped as Y {Y.shape}, got {V.shape}")
        n = Y.shape[0]
        Q, QD = np.zeros((n, self.n_q), dtype=self._dt), np.zeros((n, self.n_v), dtype=self._dt)
        q = self._buf(self.home if guess is None else guess, self.n_q, "guess (tree configuration)")[0].copy()
        qd = np.zeros(self.n_v, dtype=self._dt)
        fb = lambda a: self.ffi.from_buffer(self._ct, a)  # noqa: E731
        fn, qb, qdb = self._fn("assemble"), fb(q), fb(qd)
        for k in range(n):
            qd[:] = 0.0
            rc = fn(self.params, self.options, fb(Y[k]), fb(V[k]), qb, qdb, self.data)
            if rc != 0:
                e = StatusError(rc, self.ffi.string(self._error_message(rc)).decode(), f"assemble_path, row {k}")
                e.row = k
                raise e
            Q[k], QD[k] = q, qd
        return Q, QD

    def jacobian(self, q):
        """(G, GpT) at ``q`` (n_q,): xdot = G qd_ae, G (n_ee, n_ae), and the force map of (31),
        tau_ae = GpT f, GpT (n_ae, n_ee)."""
        q, qb = self._buf(q, self.n_q, "q")
        G = np.zeros((self.n_ee, self.n_ae), dtype=self._dt)
        GpT = np.zeros((self.n_ae, self.n_ee), dtype=self._dt)
        self._closure_begin()
        rc = self._fn("jacobian")(self.params, self.options, qb, self.ffi.from_buffer(self._ct, G),
                                  self.ffi.from_buffer(self._ct, GpT), self.data)
        self._check(rc, "jacobian")
        self._closure_end("jacobian", q)
        return G, GpT

    def tip(self, q):
        """Forward kinematics (``<robot>_tip``): the end effector's pose of the configuration that
        closes at ``q``'s independent coordinates, Newton on the others from ``q``. ``q``: a tree
        configuration (n_q,), or the independent coordinates (n_ae,, ``input_names`` order) with
        the home pose as the guess. Returns (n_pose,): the platform's position (and a free
        platform's quaternion w x y z), or the world position of the tip where the chains meet, m."""
        x = _real(q, "q (tree configuration, or independent coordinates)").ravel()
        if x.size == self.n_ae and x.size != self.n_q:
            full = self.home.copy()
            full[self.idx_ae] = x
            x = full
        q, qb = self._buf(x, self.n_q, "q (tree configuration)")
        n = 3 if self.desc.platform is None else self.n_q - self.n_j
        out = np.zeros(n, dtype=self._dt)
        rc = self._fn("tip")(self.params, self.options, qb, self.ffi.from_buffer(self._ct, out), self.data)
        self._check(rc, "tip")
        return out

    def jacobian_G(self, q):
        """G (n_ee, n_ae) of ``jacobian(q)``."""
        return self.jacobian(q)[0]

    def closure_error(self, q, qd=None):
        """(h(q), A qd) of the closure, each (n_c,), m and m/s; ``q`` (n_q,), ``qd`` (n_v,, default 0)."""
        q, qb = self._buf(q, self.n_q, "q")
        qd, qdb = self._buf(np.zeros(self.n_v, dtype=self._dt) if qd is None else qd, self.n_v, "qd")
        e = np.zeros(self.n_c, dtype=self._dt)
        ed = np.zeros(self.n_c, dtype=self._dt)
        rc = self._fn("closure")(self.params, qb, qdb, self.ffi.from_buffer(self._ct, e),
                                 self.ffi.from_buffer(self._ct, ed), self.data)
        self._check(rc, "closure")
        return e, ed

    def energy(self, q, qd):
        """(kinetic, potential) energy of ``q`` (n_q,), ``qd`` (n_v,), floats, J (potential:
        gravity and springs)."""
        q, qb = self._buf(q, self.n_q, "q")
        qd, qdb = self._buf(qd, self.n_v, "qd")
        e = np.zeros(2, dtype=self._dt)
        self._check(self._fn("energy")(self.params, qb, qdb, self.ffi.from_buffer(self._ct, e)), "energy")
        return float(e[0]), float(e[1])

    def simulate(self, q0, qd0, tau, h, n_steps, method="scdd", integrator="rk4", stride=1):
        """Run the C stepping loop from ``q0`` (n_q,), ``qd0`` (n_v,) with step ``h`` (s). ``tau``:
        (n_ae,) or (n_a,) constant, or (n_steps + 1, n_ae or n_a) samples at the step boundaries
        (linear in between). Returns (t (R,), q (R, n_q), qd (R, n_v)) sampled every ``stride``
        steps, R = n_steps // stride + 1, plus the final state as a last row when ``n_steps`` is
        not a multiple of ``stride``. ``method`` one of ``methods``, ``integrator`` "rk4" or
        "semi_implicit_euler"."""
        n_steps, stride = _real_scalar(n_steps, "n_steps"), _real_scalar(stride, "stride")
        h = _real_scalar(h, "h (step, s)")
        if int(n_steps) != n_steps or n_steps < 0 or int(stride) != stride or stride < 1:
            raise ValueError(f"n_steps must be an integer >= 0 and stride >= 1, got {n_steps!r} and {stride!r}")
        n_steps, stride = int(n_steps), int(stride)
        if n_steps > _C_INT_MAX or stride > _C_INT_MAX:
            raise ValueError(f"n_steps and stride are C ints: at most {_C_INT_MAX} each, got {n_steps} and {stride} "
                             "(split the run into several calls from the last state)")
        if not (np.isfinite(h) and h > 0) or (self.real == "float" and not h >= np.finfo(np.float32).tiny):
            raise ValueError(f"h must be a positive step (s) that the {self.real} build represents, got {h!r}")
        m = self._method(method)
        it = INTEGRATORS.get(integrator)
        if it is None:
            raise ValueError(f"integrator must be one of {', '.join(INTEGRATORS)}, got {integrator!r}")
        tau = np.atleast_2d(_real(tau, "tau (actuated + elastic inputs)"))
        if tau.shape[1] == len(self.idx_a) and tau.shape[1] != self.n_ae:
            full = np.zeros((tau.shape[0], self.n_ae))
            pos = [list(self.idx_ae).index(k) for k in self.idx_a]
            full[:, pos] = tau
            tau = full
        if tau.shape[1] != self.n_ae or tau.shape[0] not in (1, n_steps + 1):
            raise ValueError(f"tau must be ({self.n_ae},) or ({n_steps + 1}, {self.n_ae}), got {tau.shape}")
        tau = np.ascontiguousarray(tau, dtype=self._dt)
        q = self._buf(q0, self.n_q, "q0")[0].copy()
        qd = self._buf(qd0, self.n_v, "qd0")[0].copy()
        rows = n_steps // stride + 1
        # strict from Python, as forward: every parameter finite and in its range, also those the
        # structure leaves unused
        self._check_params("simulate: parameters")
        try:
            oq = np.zeros((rows, self.n_q), dtype=self._dt)
            oqd = np.zeros((rows, self.n_v), dtype=self._dt)
        except MemoryError:
            gb = rows * (self.n_q + self.n_v) * np.dtype(self._dt).itemsize / 1e9
            raise ValueError(f"simulate: {rows} output rows (n_steps // stride + 1) of n_q + n_v = "
                             f"{self.n_q + self.n_v} values need {gb:.3g} GB, more than this machine gives: "
                             "raise stride or split the run") from None
        done = self.ffi.new("int *")
        fb = lambda a: self.ffi.from_buffer(self._ct, a)  # noqa: E731
        rc = self._fn("simulate")(self.params, self.options, m, it, float(h), int(n_steps), int(stride),
                                  fb(tau), tau.shape[0], fb(q), fb(qd), fb(oq), fb(oqd), self.data, done)
        self._check(rc, f"simulate({method}, {integrator}) at step {done[0]}")
        t = np.arange(rows) * h * stride
        if n_steps % stride:
            t, oq, oqd = np.append(t, n_steps * h), np.vstack([oq, q]), np.vstack([oqd, qd])
        return t, oq, oqd

    # ---- encoder calibration ([calibration] encoder_offset) ----
    def _calibration(self, fn, x, what):
        n = len(self.idx_a)
        x, xb = self._buf(x, n, what)
        out = np.zeros(n, dtype=self._dt)
        self._check(self._fn(fn)(xb, self.ffi.from_buffer(self._ct, out)), fn)
        return out

    def joints_from_encoders(self, enc):
        """Joint coordinates of the actuated joints (tree order, n_a) from their encoder readings:
        q_a = enc + encoder_offset."""
        return self._calibration("joints_from_encoders", enc, "enc (encoder readings of the actuated joints)")

    def encoders_from_joints(self, q_a):
        """Encoder readings of the actuated joints (n_a) at their joint coordinates: enc = q_a - encoder_offset."""
        return self._calibration("encoders_from_joints", q_a, "q_a (actuated joint coordinates)")

    # ---- per-chain kernels (chain-local coordinates) ----
    def chain(self, i, kernel, q, qd=None, qdd=None):
        """Chain i's kernel in its own coordinates: ``q``, ``qd``, ``qdd`` each (n_i,), the chain's
        joints (``slices[i]`` of the tree). "dynamics": dict M (n_i, n_i), bias (n_i,), tip (3,),
        J (n_x, n_i), jdqd (n_x,), pivot (3,); "kinematics": tip, J, pivot; "rnea": tau (n_i,);
        "coriolis": C (n_i, n_i); "energy": (2,) kinetic, potential."""
        if not (isinstance(i, (int, np.integer)) and 0 <= i < len(self.desc.chains)):
            raise ValueError(f"chain index must be in 0..{len(self.desc.chains) - 1}, got {_description.plain(i)!r}")
        kernels = ("dynamics", "kinematics", "rnea", "coriolis", "energy")
        if kernel not in kernels:
            raise ValueError(f"kernel must be one of {', '.join(kernels)}, got {_description.plain(kernel)!r}")
        n = len(self.desc.chains[i].joints)
        f = self._fn(f"chain{i}_{kernel}")
        qb = self._buf(q, n, "q")[1]
        fb = lambda a: self.ffi.from_buffer(self._ct, a)  # noqa: E731
        if kernel == "dynamics":
            M, b, tip = np.zeros((n, n), dtype=self._dt), np.zeros(n, dtype=self._dt), np.zeros(3, dtype=self._dt)
            J, jd, pv = np.zeros((self.n_x, n), dtype=self._dt), np.zeros(self.n_x, dtype=self._dt), np.zeros(3, dtype=self._dt)
            f(self.params, qb, self._buf(qd, n)[1], fb(M), fb(b), fb(tip), fb(J), fb(jd), fb(pv))
            return dict(M=M, bias=b, tip=tip, J=J, jdqd=jd, pivot=pv)
        if kernel == "kinematics":
            tip, J, pv = np.zeros(3, dtype=self._dt), np.zeros((self.n_x, n), dtype=self._dt), np.zeros(3, dtype=self._dt)
            f(self.params, qb, fb(tip), fb(J), fb(pv))
            return dict(tip=tip, J=J, pivot=pv)
        if kernel == "rnea":
            tau = np.zeros(n, dtype=self._dt)
            f(self.params, qb, self._buf(qd, n)[1], self._buf(qdd, n)[1], fb(tau))
            return tau
        if kernel == "coriolis":
            C = np.zeros((n, n), dtype=self._dt)
            f(self.params, qb, self._buf(qd, n)[1], fb(C))
            return C
        if kernel == "energy":
            e = np.zeros(2, dtype=self._dt)
            f(self.params, qb, self._buf(qd, n)[1], fb(e))
            return e


    def platform(self, kernel, x, nu=None):
        """Platform kernels at the pose ``x`` (3,) or (7,) and twist ``nu`` (dx,): "kinematics":
        dict att (n_b, 3) attachments, A (n_b, 3, dx); "dynamics": also M (dx, dx), bias (dx,),
        adot_nu (n_b, 3)."""
        pf = self.desc.platform
        if pf is None:
            raise ValueError(f"robot {self.desc.name!r} has no platform")
        nb, dx = len(pf.attach), pf.dx
        f = self._fn(f"platform_{kernel}")
        fb = lambda a: self.ffi.from_buffer(self._ct, a)  # noqa: E731
        xb = self._buf(x, pf.nq, "platform pose")[1]
        att, Ax = np.zeros((nb, 3), dtype=self._dt), np.zeros((nb, 3, dx), dtype=self._dt)
        if kernel == "kinematics":
            f(self.params, xb, fb(att), fb(Ax))
            return dict(att=att, A=Ax)
        Mx, bx, axd = np.zeros((dx, dx), dtype=self._dt), np.zeros(dx, dtype=self._dt), np.zeros((nb, 3), dtype=self._dt)
        f(self.params, xb, self._buf(nu, dx)[1], fb(Mx), fb(bx), fb(axd), fb(att), fb(Ax))
        return dict(M=Mx, bias=bx, adot_nu=axd, att=att, A=Ax)


def load(robot="five_bar", rigid=False, n_ek=1, real="double", methods=None) -> Robot:
    """Load a robot by name (``robots/NAME.toml``) or path. ``n_ek``: elastic coordinates per chain
    (the arm split into segments with bending springs); ``rigid=True`` locks every elastic joint;
    ``real="float"`` builds the single-precision code (what a Cortex-M4F runs) instead of double;
    ``methods``: the direct-dynamics methods to generate (default all: scdd, scdd_paper, lda, kkt)."""
    desc = _description.load(robot)
    if n_ek != 1:
        desc = desc.with_elastic_dof(n_ek)
    if rigid:
        desc = desc.rigid()
    return Robot(desc, real=real, methods=methods)
