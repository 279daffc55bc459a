"""`scdd diagnose ROBOT DATA --out DIR`: what the nominal model gets wrong on measured data, which
effect causes it, the extended model, its identified parameters and the gain on held-out data.

Method (documented in the README, "Analysing measured data"):

1. States from the data. Actuated positions from the encoders and, per chain, the elastic
   coordinate from the arm force (gauge force / nominal stiffness = the true elongation);
   velocities and accelerations by a Savitzky-Golay filter (order 4, WINDOW_S long); the passive
   joints (and platform) by the closure (assemble). Commands are held for one sample by the
   controller, so the torque acting at sample k is the command smoothed by the same filter and
   taken half a sample earlier.
2. Residual of the inverse model: the inputs that the nominal model needs for the measured motion
   minus those applied (actuated rows: the commands; elastic rows: zero, a spring has no input).
3. Candidate effects, each a model extension with parameters. The residual is affine in the
   parameters of friction (Coulomb, viscous), payload mass, stiffness (the elongation is
   measured), gravity and 1 / actuator gain: their regressors are exact differences of the model
   itself (the generated inverse dynamics with one parameter changed). The delay is not linear:
   a 1-D search.
4. Selection by the Bayesian information criterion on the first part of the data (FIT_FRACTION),
   with the residual's noise level per row and its correlation time estimated from the richest
   model (all effects at once): score = chi^2 / tau_c + p ln(n_eff). `none` competes like any
   other candidate; the confidence is the chosen candidate's BIC weight.
5. The gain on the last part, not used for fitting: the RMS of the inverse model's residual in
   units of each row's noise level, before (nominal) and after (the extended description, loaded
   from the written extended.toml).
"""
from __future__ import annotations

import json
import math
import time
import tomllib
from pathlib import Path

import numpy as np

from . import description as _description
from . import measured as _measured
from . import synth as _synth
from .robot import Robot

WINDOW_S = 0.1  # s, the main Savitzky-Golay window (order 4) for the commands and the inverse model
ORDER = 4
WINDOW_FINE = 0.011  # s, the light filter of the states at which the inverse model is evaluated
ORDER_FINE = 4
FIT_FRACTION = 0.7
STRIDE_S = 0.005  # s between the samples used (the filtered signals are smooth over the window)
DELAY_MAX = 0.05  # s, the delay search range
REL_MIN = 0.05  # an extension must remove 5% of the cross-validated misfit to count (all effects alike)
METRIC = ("RMS over the held-out samples and all rows of the inverse-dynamics residual (inputs the "
          "model needs for the measured motion minus the applied ones), each row in units of its noise "
          "level estimated on the fitting part (1 = explained down to the noise)")


class DiagnoseError(ValueError):
    """The data or the robot does not allow a diagnosis; the message says why."""


# ---- states and residuals -----------------------------------------------------------------------

class Prepared:
    """States of the data and what the residual needs.

    The inverse model is nonlinear (Coulomb friction switches with the sign of the velocity), so
    it is evaluated at every sample on lightly filtered states (WINDOW_FINE) and its result is
    then smoothed by the same filter as the commands (WINDOW_S): smoothing after the nonlinearity,
    as the commands were. The used samples are every STRIDE_S of the smoothed series."""

    def __init__(self, robot: Robot, m: _measured.Measured):
        desc = robot.desc
        rate = m.rate
        T = 1.0 / rate
        w = int(round(WINDOW_S * rate)) | 1
        wf = max(int(round(WINDOW_FINE * rate)) | 1, ORDER_FINE + 2 | 1)
        if len(m) < 4 * (w + wf):
            raise DiagnoseError(f"{m.source}: {len(m)} samples; at least {4 * (w + wf)} are needed at {rate:.0f} Hz "
                                f"(four filter windows of {WINDOW_S + WINDOW_FINE:.3g} s)")
        hf, hw = wf // 2, w // 2
        self.robot, self.T, self.window = robot, T, w
        stride = max(1, int(round(STRIDE_S * rate)))
        idx_f = np.arange(hf, len(m) - hf)  # samples of the fine states
        ae = list(robot.idx_ae)
        self.pos_a = [ae.index(g) for g in desc.idx_a]
        self.pos_e = [ae.index(g) for g in desc.idx_e]
        n = idx_f.size
        Y = np.zeros((n, robot.n_ae))
        V, A = np.zeros_like(Y), np.zeros_like(Y)
        k_nom = np.array([desc.joints[g].stiffness for g in desc.idx_e])
        for d, out in ((0, Y), (1, V), (2, A)):
            out[:, self.pos_a] = _measured.savgol(m.q, wf, ORDER_FINE, d, T)
            if self.pos_e:
                out[:, self.pos_e] = _measured.savgol(m.F / k_nom, wf, ORDER_FINE, d, T)
        self._Y, self._V, self._A = Y, V, A
        self._Q = np.zeros((n, robot.n_q))
        self._QD = np.zeros((n, robot.n_v))
        guess = np.array(robot.home)
        for k in range(n):
            try:
                q, qd = robot.assemble(Y[k], V[k], guess=guess)
            except Exception as e:  # noqa: BLE001 - reported with the sample
                raise DiagnoseError(f"{m.source}: at t = {m.t[idx_f[k]]:.4f} s the measured positions do not close "
                                    f"the loops of {desc.name!r} ({e}); is this the right robot?") from None
            self._Q[k], self._QD[k] = q, qd
            guess = q
        # used samples: the smoothed series (valid on idx_f[hw:-hw]) every stride
        self._sel = np.arange(hw, n - hw, stride)  # into the fine arrays
        self._w = _measured.savgol_coeffs(w, ORDER, 0, T)
        raw = self._sel + hf  # into the raw samples
        self.t = m.t[raw]
        self.y, self.v, self.a = Y[self._sel], V[self._sel], A[self._sel]
        self.n = self._sel.size
        self._tau_s = _measured.savgol(m.tau, w, ORDER, 0, T)  # on raw samples hw .. N - 1 - hw
        self._tau_idx = raw - hw
        self.tau_dot = _measured.savgol(m.tau, w, ORDER, 1, T)[self._tau_idx]

    def smooth(self, X):
        """The main filter applied along the fine samples, at the used samples."""
        hw = self._w.size // 2
        out = np.zeros((self.n,) + X.shape[1:])
        for j, k in enumerate(self._sel):
            out[j] = np.tensordot(self._w, X[k - hw:k + hw + 1], axes=(0, 0))
        return out

    def tau_applied(self, delay=0.0, gain=1.0):
        """Actuated inputs acting at the used samples: the smoothed command half a sample (zero-
        order hold) plus ``delay`` earlier, times ``gain``."""
        src = self._tau_idx - (0.5 + delay / self.T)
        x = np.arange(self._tau_s.shape[0], dtype=float)
        return gain * np.column_stack([np.interp(src, x, c) for c in self._tau_s.T])

    def needed(self, robot: Robot | None = None):
        """Inputs (n_ae per used sample) the model needs for the measured motion, smoothed."""
        r = robot or self.robot
        raw = np.array([r.inverse(self._Q[k], self._QD[k], self._A[k]) for k in range(self._Q.shape[0])])
        return self.smooth(raw)

    def residual(self, needed, delay=0.0):
        target = np.zeros_like(needed)
        target[:, self.pos_a] = self.tau_applied(delay)
        return needed - target


def _columns(prep: Prepared, effect, base):
    """Regressor columns (n, n_ae, p) of a linear effect and their parameter names: residual =
    base + X theta for the extended model. Exact differences: the inverse model is affine in them."""
    r, d = prep.robot, prep.robot.desc
    cols, names = [], []

    def diff(setter, step, name):
        setter(step)
        cols.append((prep.needed() - base) / step)
        setter(-step)
        names.append(name)

    def add(arr, i):
        return lambda s: arr.__setitem__(i, arr[i] + s)

    if effect in ("friction_active", "friction_passive"):
        joints = d.idx_a if effect == "friction_active" else d.idx_p
        for g in joints:
            diff(add(r.params.coulomb, g), 1.0, f"coulomb[{d.joints[g].name}]")
        for g in joints:
            diff(add(r.params.viscous, g), 1.0, f"viscous[{d.joints[g].name}]")
    elif effect == "payload":
        kind, i = _synth.payload_target(d)
        if kind == "platform":
            def set_m(s):
                r.params.platform_mass += s
        else:
            set_m = add(r.params.tip_mass, i)
        diff(set_m, 1.0, "mass")
    elif effect == "stiffness":
        for g in d.idx_e:
            diff(add(r.params.stiffness, g), 0.1 * d.joints[g].stiffness, f"stiffness[{d.joints[g].name}]")
        # the column is the measured elongation in the spring's row, which carries the gauge noise
        # that is also in the residual (errors in variables: a plain fit pulls the stiffness down by
        # var(noise) / var(elongation)); instrument: the elongation the motion needs, -(needed
        # input without the spring term) / k, free of the gauge noise
        Z = np.stack(cols, axis=-1).copy()
        res = prep.residual(base)
        for j, g in enumerate(d.idx_e):
            row = list(r.idx_ae).index(g)
            k = d.joints[g].stiffness
            Z[:, row, j] = Z[:, row, j] - res[:, row] / k
        return np.stack(cols, axis=-1), names, Z
    elif effect == "gravity_tilt":
        g0 = np.array(d.gravity)
        e1, e2 = _synth._perp_basis(g0)
        for k, e in enumerate((e1, e2)):
            def set_g(s, e=e):
                for c in range(3):
                    r.params.gravity[c] += s * e[c]
            diff(set_g, 1.0, f"dg{k + 1}")
    elif effect == "actuator_gain":
        # command = needed / k: residual = needed (1/k) - tau = base + (1/k - 1) needed (actuated rows)
        X = np.zeros_like(base)
        X[:, prep.pos_a] = base[:, prep.pos_a]
        cols.append(X)
        names.append("1/gain - 1")
    if not cols:
        return np.zeros(base.shape + (0,)), [], None
    return np.stack(cols, axis=-1), names, None


# ---- fitting and selection ----------------------------------------------------------------------

def _wls(res, X, w, rows, Z=None):
    """theta minimizing sum over the used samples of ((res + X theta) / sigma)^2; chi^2 and the
    normal matrix. With instruments Z (same shape as X): the instrumental-variable estimate
    (Z^T X) theta = -Z^T res, for regressors that carry the same noise as the residual."""
    r = (res[rows] / w).reshape(-1)
    if X.shape[-1] == 0:
        return np.zeros(0), float(r @ r), np.zeros((0, 0))
    A = (X[rows] / w[:, None]).reshape(-1, X.shape[-1])
    if Z is None:
        theta, *_ = np.linalg.lstsq(A, -r, rcond=None)
        NM = A.T @ A
    else:
        B = (Z[rows] / w[:, None]).reshape(-1, Z.shape[-1])
        theta = np.linalg.solve(B.T @ A, -B.T @ r)
        NM = B.T @ A
    e = r + A @ theta
    return theta, float(e @ e), NM


def _corr_time(e):
    """Integrated autocorrelation time (in used samples) of the residual rows (n, rows)."""
    e = e - e.mean(0)
    num = np.zeros(min(200, e.shape[0] // 4))
    for lag in range(num.size):
        num[lag] = np.sum(e[lag:] * e[:e.shape[0] - lag])
    rho = num / num[0]
    tc = 1.0
    for lag in range(1, rho.size):
        if rho[lag] < 0.05:
            break
        tc += 2 * rho[lag]
    return tc


def _delay_fit(prep, base, w, rows):
    def chi(d):
        return _wls(prep.residual(base, d), np.zeros(base.shape + (0,)), w, rows)[1]

    grid = np.arange(0.0, DELAY_MAX + 1e-12, 0.5e-3)
    vals = [chi(d) for d in grid]
    k = int(np.argmin(vals))
    lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
    g = (math.sqrt(5) - 1) / 2
    a, b = lo, hi
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = chi(c), chi(d)
    for _ in range(30):
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = chi(c)
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = chi(d)
    dh = 0.5 * (a + b)
    # curvature of chi^2 for the uncertainty
    s = 1e-4
    f0, fp, fm = chi(dh), chi(dh + s), chi(max(dh - s, 0.0))
    curv = max((fp - 2 * f0 + fm) / s**2, 1e-30)
    return dh, f0, curv


def diagnose(robot_name, data, out=None, quiet=False, plots=True):
    """Run the diagnosis; returns the diagnosis dict (also written to out/diagnosis.json)."""
    t0 = time.perf_counter()
    desc = _description.load(robot_name)
    if len(desc.idx_e) not in (0, len(desc.chains)) or any(
            sum(j.role == "elastic" for j in c.joints) > 1 for c in desc.chains):
        raise DiagnoseError(f"{desc.source}: diagnose needs at most one elastic coordinate per chain, the one "
                            "its arm-force gauge measures (load the description as written, n_ek = 1)")
    m = data if isinstance(data, _measured.Measured) else _measured.read(data, desc)
    robot = Robot(desc)
    prep = Prepared(robot, m)
    n_fit = int(FIT_FRACTION * prep.n)
    fit, test = np.arange(n_fit), np.arange(n_fit, prep.n)
    base = prep.needed()
    res0 = prep.residual(base)
    cols = {e: _columns(prep, e, base) for e in _synth.EFFECTS if e not in ("none", "torque_delay")}
    # the richest model: every linear column and the delay's linearization (tau rate)
    Xd = np.zeros_like(base)
    Xd[:, prep.pos_a] = prep.tau_dot
    allX = np.concatenate([c[0] for c in cols.values()] + [Xd[..., None]], axis=-1)
    w_rows = np.ones(robot.n_ae)
    for _ in range(2):  # noise level per row from the richest model's residual (reweighted once)
        th, _, _ = _wls(res0, allX, w_rows, fit)
        e_all = res0[fit] + allX[fit] @ th
        w_rows = np.sqrt(np.mean(e_all**2, axis=0)) + 1e-300
    tc = _corr_time(e_all / w_rows)
    n_eff = fit.size * robot.n_ae / tc
    halves = (fit[: fit.size // 2], fit[fit.size // 2:])

    def fit_effect(effect, rows):
        """(theta, names, chi^2 on rows, cov, residual function of all samples)."""
        if effect == "torque_delay":
            d, chi2, curv = _delay_fit(prep, base, w_rows, rows)
            return np.array([d]), ["delay"], chi2, np.array([[2.0 * tc / curv]]), lambda: prep.residual(base, d)
        X, names, Z = cols.get(effect, (np.zeros(base.shape + (0,)), [], None))
        keep = [k for k in range(X.shape[-1]) if np.linalg.norm(X[fit][..., k]) > 1e-9 * (np.abs(X[fit]).max() + 1e-300)]
        X, names = X[..., keep], [names[k] for k in keep]
        Z = Z[..., keep] if Z is not None else None
        theta, chi2, NM = _wls(res0, X, w_rows, rows, Z)
        cov = np.linalg.pinv(NM) * tc if NM.size else np.zeros((0, 0))
        return theta, names, chi2, cov, lambda: res0 + (X @ theta if X.shape[-1] else 0.0)

    def err(res, rows):
        return float(np.mean((res[rows] / w_rows) ** 2))

    cands = []
    for effect in _synth.EFFECTS:
        theta, names, chi2, cov, _ = fit_effect(effect, fit)
        # two-fold cross-validation inside the fitting part: fit on one half, error on the other
        cv = math.sqrt(0.5 * sum(err(fit_effect(effect, a)[4](), b) for a, b in (halves, halves[::-1])))
        p = len(names)
        cands.append(dict(effect=effect, chi2=chi2, p=p, score=chi2 / tc + p * math.log(n_eff), theta=theta,
                          names=names, cov=cov, cv=cv))
    for c in cands:
        c["physical"] = _physical(desc, c)
    cv_none = next(c["cv"] for c in cands if c["effect"] == "none")
    for c in cands:
        c["cv_gain"] = 1.0 - c["cv"] / cv_none
        # relevant: an extension must remove at least REL_MIN of the cross-validated misfit
        c["relevant"] = c["effect"] == "none" or (c["cv_gain"] >= REL_MIN and c["physical"])
    scores = np.array([c["score"] for c in cands])
    wts = np.exp(-(scores - scores.min()) / 2)
    wts /= wts.sum()
    for c, wt in zip(cands, wts):
        c["weight"] = float(wt)
    best = min((c for c in cands if c["relevant"]), key=lambda c: c["score"])
    w_best = best["weight"] + (sum(c["weight"] for c in cands if not c["relevant"]) if best["effect"] == "none" else 0.0)
    explained = best["cv_gain"] if best["effect"] != "none" else 1.0 - max(0.0, max(c["cv_gain"] for c in cands))
    confidence = float(np.clip(w_best * explained, 0.0, 1.0))
    params, extra = _parameters(desc, best)
    # the extended description, and the gain with it on the held-out part
    ext_text = extended_toml(desc, best["effect"], params)
    out = Path(out) if out else None
    if out:
        out.mkdir(parents=True, exist_ok=True)
        (out / "extended.toml").write_text(ext_text)
        ext_desc = _description.load(str(out / "extended.toml"))
    else:
        ext_desc = _description.parse(tomllib.loads(ext_text), "<extended>")
    ext = Robot(ext_desc)
    res_after = prep.residual(prep.needed(ext), ext_desc.torque_delay)
    res_before = res0

    def metric(res):
        return float(np.sqrt(np.mean((res[test] / w_rows) ** 2)))

    before, after = metric(res_before), metric(res_after)
    gain = 1.0 - after / before if best["effect"] != "none" else 0.0
    ranked = sorted(cands, key=lambda c: c["score"])
    nxt = next(c for c in ranked if c is not best)
    none = next(c for c in cands if c["effect"] == "none")
    if best["effect"] == "none":
        top = ranked[0]
        evidence = ("the nominal model explains the data: "
                    + (f"the best-scoring extension, {top['effect']}, removes only {top['cv_gain']:.1%} of the "
                       f"cross-validated misfit (at least {REL_MIN:.0%} needed)" if top is not best else
                       f"no extension scores better (next: {nxt['effect']}, {nxt['score'] - best['score']:.1f} "
                       "higher)")
                    + f"; nominal misfit {math.sqrt(none['chi2'] / fit.size / robot.n_ae):.2f} noise levels")
    else:
        evidence = (f"{best['effect']} ({best['p']} parameter{'s' if best['p'] != 1 else ''}) has the lowest BIC "
                    f"score, {nxt['score'] - best['score']:.1f} below {nxt['effect']}, and removes "
                    f"{best['cv_gain']:.1%} of the cross-validated misfit; chi^2 per correlation time on the fitting "
                    f"part {best['chi2'] / tc:.1f} against {none['chi2'] / tc:.1f} nominal, {n_eff:.0f} effective "
                    "samples")
    result = dict(effect=best["effect"], parameters=params, uncertainty=extra, confidence=confidence,
                  evidence=evidence,
                  candidates=[dict(effect=c["effect"], score=float(c["score"]), parameters_fitted=c["p"],
                                   weight=c["weight"], cv_gain=float(c["cv_gain"]), physical=bool(c["physical"]),
                                   relevant=bool(c["relevant"]))
                              for c in ranked],
                  metric=METRIC, error_before=before, error_after=after, gain=gain,
                  data=dict(source=m.source, samples=len(m), rate_hz=m.rate, used=prep.n, fit=int(fit.size),
                            held_out=int(test.size), window_samples=prep.window, correlation_time=tc),
                  noise_level=dict(zip([desc.joints[g].name for g in robot.idx_ae], map(float, w_rows))),
                  seconds=time.perf_counter() - t0)
    if out:
        (out / "diagnosis.json").write_text(json.dumps(result, indent=1))
        (out / "report.txt").write_text(summary(result, desc))
        if plots:
            _plots(out, prep, res_before, res_after, n_fit, desc, best["effect"])
        result["seconds"] = time.perf_counter() - t0
        (out / "diagnosis.json").write_text(json.dumps(result, indent=1))
    if not quiet:
        print(summary(result, desc))
    return result


def _physical(desc, c):
    """Whether the extended model is a physical one: friction coefficients, masses and stiffnesses
    of the result not negative, a positive gain, a delay inside the searched range."""
    p, _ = _parameters(desc, c)
    e = c["effect"]
    if e in ("friction_active", "friction_passive"):
        joints = desc.idx_a if e == "friction_active" else desc.idx_p
        return all(desc.joints[g].coulomb + cc >= 0 and desc.joints[g].viscous + v >= 0
                   for g, cc, v in zip(joints, p["coulomb"], p["viscous"]))
    if e == "payload":
        kind, i = _synth.payload_target(desc)
        m0 = desc.platform.mass if kind == "platform" else desc.chains[i].tip_mass
        return m0 + p["mass"] >= 0
    if e == "stiffness":
        return all(k > 0 for k in p["stiffness"])
    if e == "actuator_gain":
        return p["gain"] > 0
    if e == "torque_delay":
        return 0 <= p["delay"] < DELAY_MAX
    return True


def _parameters(desc, c):
    """The named parameters of the chosen effect (physical units) and their standard errors."""
    th, cov, names = c["theta"], c["cov"], c["names"]
    sd = np.sqrt(np.maximum(np.diag(cov), 0)) if cov.size else np.zeros(0)
    e = c["effect"]
    if e == "none":
        return {}, {}
    if e in ("friction_active", "friction_passive"):
        joints = desc.idx_a if e == "friction_active" else desc.idx_p
        by = dict(zip(names, th))
        sdb = dict(zip(names, sd))
        nm = [desc.joints[g].name for g in joints]
        return (dict(joints=nm, coulomb=[float(by.get(f"coulomb[{n}]", 0.0)) for n in nm],
                     viscous=[float(by.get(f"viscous[{n}]", 0.0)) for n in nm]),
                dict(coulomb=[float(sdb.get(f"coulomb[{n}]", 0.0)) for n in nm],
                     viscous=[float(sdb.get(f"viscous[{n}]", 0.0)) for n in nm]))
    if e == "payload":
        return dict(mass=float(th[0])), dict(mass=float(sd[0]))
    if e == "stiffness":
        k0 = np.array([desc.joints[g].stiffness for g in desc.idx_e])
        k = k0 + th
        return (dict(joints=[desc.joints[g].name for g in desc.idx_e], stiffness=[float(x) for x in k],
                     factor=[float(x) for x in k / k0]),
                dict(stiffness=[float(x) for x in sd], factor=[float(x) for x in sd / k0]))
    if e == "actuator_gain":
        c1 = float(th[0])
        return dict(gain=1.0 / (1.0 + c1)), dict(gain=float(sd[0]) / (1.0 + c1) ** 2)
    if e == "torque_delay":
        return dict(delay=float(th[0])), dict(delay=float(sd[0]))
    if e == "gravity_tilt":
        g0 = np.array(desc.gravity)
        e1, e2 = _synth._perp_basis(g0)
        by = dict(zip(names, th))
        dg = by.get("dg1", 0.0) * e1 + by.get("dg2", 0.0) * e2
        g = g0 + dg
        g = g / np.linalg.norm(g) * np.linalg.norm(g0)
        ang = math.atan2(np.linalg.norm(dg), np.linalg.norm(g0))
        ax = np.cross(g0, dg)  # the tilt's rotation axis: dg = angle (ax x g0) for a small tilt
        return (dict(angle=ang, azimuth=math.atan2(ax @ e2, ax @ e1) % (2 * math.pi),
                     gravity=[float(x) for x in g]),
                dict(angle=float(np.sqrt(np.mean(sd**2))) / np.linalg.norm(g0) if sd.size else 0.0))
    raise ValueError(e)


def extended_toml(desc, effect, params) -> str:
    """The description's TOML with the effect and its identified parameters."""
    import tomli_w

    data = tomllib.loads(Path(desc.source).read_text())
    where = {j["name"]: (ci, ji) for ci, c in enumerate(data["chain"]) for ji, j in enumerate(c["joint"])}

    def joint(name):
        ci, ji = where[name]
        return data["chain"][ci]["joint"][ji]

    if effect in ("friction_active", "friction_passive"):
        for n, c, v in zip(params["joints"], params["coulomb"], params["viscous"]):
            j = joint(n)
            j["coulomb"] = max(0.0, j.get("coulomb", 0.0) + c)
            j["viscous"] = max(0.0, j.get("viscous", 0.0) + v)
    elif effect == "payload":
        kind, i = _synth.payload_target(desc)
        if kind == "platform":
            data["platform"]["mass"] = data["platform"]["mass"] + params["mass"]
        else:
            name = desc.chains[i].name
            ch = next(c for c in data["chain"] if c["name"] == name)
            ch["tip_mass"] = max(0.0, ch.get("tip_mass", 0.0) + params["mass"])
    elif effect == "stiffness":
        for n, k in zip(params["joints"], params["stiffness"]):
            joint(n)["stiffness"] = k
    elif effect == "actuator_gain":
        data.setdefault("actuation", {})["gain"] = params["gain"]
    elif effect == "torque_delay":
        data.setdefault("actuation", {})["delay"] = max(0.0, params["delay"])
    elif effect == "gravity_tilt":
        data["robot"]["gravity"] = params["gravity"]
    head = (f"# {desc.name} extended by scdd diagnose: effect {effect}"
            + (f", {json.dumps(params)}" if params else " (the nominal model explains the data)") +
            f"\n# from {desc.source}\n")
    return head + tomli_w.dumps(data)


def summary(r, desc) -> str:
    lines = [f"scdd diagnose {desc.name}: {r['data']['source']}",
             f"  {r['data']['samples']} samples at {r['data']['rate_hz']:.0f} Hz; {r['data']['used']} used "
             f"({r['data']['fit']} fitting, {r['data']['held_out']} held out)",
             f"  effect: {r['effect']}   confidence {r['confidence']:.2f}"]
    for k, v in r["parameters"].items():
        u = r["uncertainty"].get(k)
        if isinstance(v, list) and v and isinstance(v[0], float):
            us = f" +- {[round(x, 6) for x in u]}" if u else ""
            lines.append(f"    {k} = {[round(x, 6) for x in v]}{us}")
        elif isinstance(v, float):
            lines.append(f"    {k} = {v:.6g}" + (f" +- {u:.2g}" if u else ""))
        else:
            lines.append(f"    {k} = {v}")
    lines.append(f"  evidence: {r['evidence']}")
    lines.append("  candidates (BIC score, lower is better; weight):")
    for c in r["candidates"]:
        lines.append(f"    {c['effect']:17s} {c['score']:12.1f}  {c['weight']:.3f}")
    lines.append(f"  held-out error before {r['error_before']:.3f}, after {r['error_after']:.3f}, gain {r['gain']:.1%}")
    lines.append(f"  metric: {r['metric']}")
    lines.append(f"  {r['seconds']:.2f} s")
    return "\n".join(lines) + "\n"


def _plots(out, prep, before, after, n_fit, desc, effect):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [desc.joints[g].name for g in prep.robot.idx_ae]
    unit = ["N m" if desc.joints[g].type == "revolute" else "N" for g in prep.robot.idx_ae]
    nr = len(names)
    fig, axs = plt.subplots(nr, 1, figsize=(10, 2.0 * nr), sharex=True, squeeze=False)
    for k in range(nr):
        ax = axs[k, 0]
        ax.plot(prep.t, before[:, k], lw=0.7, label="nominal")
        ax.plot(prep.t, after[:, k], lw=0.7, label=f"extended ({effect})")
        ax.axvline(prep.t[n_fit], color="k", ls="--", lw=0.8)
        ax.set_ylabel(f"{names[k]} [{unit[k]}]")
    axs[0, 0].legend(loc="upper right", fontsize=8)
    axs[0, 0].set_title("inverse-model residual: needed minus applied input (dashed: fit | held out)")
    axs[-1, 0].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(out / "residual_time.png", dpi=90)
    plt.close(fig)
    # against candidate explanatory signals, per actuated row
    na = len(prep.pos_a)
    sig = [("velocity", prep.v[:, prep.pos_a]), ("acceleration", prep.a[:, prep.pos_a]),
           ("position", prep.y[:, prep.pos_a]), ("command", prep.tau_applied()), ("command rate", prep.tau_dot)]
    fig, axs = plt.subplots(na, len(sig), figsize=(3 * len(sig), 2.4 * na), squeeze=False)
    for i, pa in enumerate(prep.pos_a):
        for j, (lab, s) in enumerate(sig):
            ax = axs[i, j]
            ax.plot(s[:, i], before[:, pa], ".", ms=1.5, alpha=0.5)
            ax.set_xlabel(f"{lab} {i + 1}", fontsize=8)
            if j == 0:
                ax.set_ylabel(f"residual {names[pa]}", fontsize=8)
            ax.tick_params(labelsize=7)
    fig.suptitle("nominal residual against candidate explanatory signals")
    fig.tight_layout()
    fig.savefig(out / "residual_vs_signals.png", dpi=90)
    plt.close(fig)
    # spectra
    dt = prep.t[1] - prep.t[0]
    f = np.fft.rfftfreq(prep.n, dt)
    fig, axs = plt.subplots(nr, 1, figsize=(8, 1.8 * nr), sharex=True, squeeze=False)
    for k in range(nr):
        for res, lab in ((before, "nominal"), (after, "extended")):
            a = np.abs(np.fft.rfft((res[:, k] - res[:, k].mean()) * np.hanning(prep.n))) * 2 / prep.n
            axs[k, 0].semilogy(f[1:], a[1:] + 1e-300, lw=0.7, label=lab)
        axs[k, 0].set_ylabel(names[k], fontsize=8)
    axs[0, 0].legend(fontsize=8)
    axs[0, 0].set_title("amplitude spectrum of the residual")
    axs[-1, 0].set_xlabel("frequency [Hz]")
    fig.tight_layout()
    fig.savefig(out / "residual_spectra.png", dpi=90)
    plt.close(fig)
