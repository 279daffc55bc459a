"""`scdd diagnose ROBOT DATA --out DIR`: what the nominal model gets wrong on measured data, which
effects cause it (several at once), the extended model, its identified parameters and the gain on
held-out data; and, when no effect of the menu explains a misfit, where the misfit lives.

Method (documented in the README, "Analysing measured data"):

1. Sensor noise, from what the sensors can do: each measured channel's noise level is the RMS of
   its high band (the signal minus its local order-4 polynomial fit over NOISE_WINDOW_S, divided by
   the share of white noise such a fit leaves), i.e. quantization and sensor noise, never the
   model's misfit. The noise of the inverse-dynamics residual is that sensor noise carried through
   the whole pipeline (states, filters, inverse model): the diagnosis runs once more on the data
   with a second draw of noise of the same levels added, and the difference of the two residuals is
   a sample of the residual's noise (its level per row and its correlation time).
2. The kinematic channel (when the tip or platform centre is measured): measured position against
   the forward kinematics of the measured joints through the closure. Geometric candidates:
   encoder offsets, base positions, link lengths (scdd.model.geometry); fitted by Gauss-Newton,
   selected like the dynamic effects (step 4). Named ones correct the description (and, for
   encoder offsets, the joint readings) before step 3.
3. The dynamic channel. States from the data: actuated positions from the encoders and, per
   chain, the elastic coordinate from the arm force (gauge force / nominal stiffness); velocities
   and accelerations by a Savitzky-Golay filter; the passive joints (and platform) by the closure.
   Residual: the inputs the model needs for the measured motion minus those applied, smoothed like
   the commands (the command acts half a sample late, zero-order hold). Every dynamic effect is a
   block of regressors: exact differences of the generated inverse dynamics for friction
   (Coulomb, its asymmetry, viscous), payload, stiffness (instrumental variables: the gauge noise
   is in the regressor too), gravity; the applied input for the actuator gain; sin/cos of periods
   x position for torque ripple (periods found by a search); the delay by a 1-D search.
4. Selection, several effects at once: forward selection adds the effect that lowers the
   Bayesian information criterion most (chi^2 in noise units per correlation time + p ln n_eff)
   and refits all selected effects jointly, while an effect (a) lowers the criterion, (b) removes at
   least REL_MIN of the cross-validated misfit of the model without it (two halves of the fitting
   part), (c) is physical (no negative mass or friction) and (d) differs from nominal by more than
   three standard errors (a Wald test on its parameters). Standard errors: heteroskedasticity- and
   autocorrelation-consistent (Newey-West, Bartlett weights over 3 correlation times of the final
   residual), so correlated residuals and leftover misfit widen them honestly. Effects that fail
   (c) or (d) are reported as candidates, not findings.
5. Unexplained: if the final model leaves a residual row (or the tip channel) significantly above
   its noise level, the verdict includes ``unexplained`` with the channel and rows, the frequency
   band of its spectral peak and the measured signal it correlates with best.
6. The gain on the last part (not used for fitting): the RMS of the residual in units of each
   row's noise level, before (nominal) and after (the extended description, loaded from the
   written extended.toml).
"""
from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from ..errors import DiagnoseError  # noqa: F401 (raised here)
from ..model import description as _description
from . import effects as _effects
from ..model import geometry as _geometry
from .. import outputs
from . import measured as _measured
from ..runtime.robot import Robot, StatusError

WINDOW_S = 0.1  # s, the main Savitzky-Golay window (order 4) for the commands and the inverse model
ORDER = 4
WINDOW_FINE = 0.011  # s, the light filter of the states at which the inverse model is evaluated
ORDER_FINE = 4
NOISE_WINDOW_S = 0.021  # s, the local fit whose remainder is a channel's high band (sensor noise)
FIT_FRACTION = 0.7
STRIDE_S = 0.005  # s between the samples used (the filtered signals are smooth over the window)
DELAY_MAX = 0.05  # s, the delay search range
# periods per revolution searched (revolute motors): from 4 (a cogging or commutation ripple has
# at least that many; below, one or two periods per revolution are a gravity-like load)
RIPPLE_PERIODS_MIN, RIPPLE_PERIODS_MAX = 4, 60
RIPPLE_PITCH = (0.005, 0.05)  # m, pole pitches searched (linear motors; longer ones look like a load)
REL_MIN = 0.05  # an added effect must remove 5% of the cross-validated misfit of the model without it
WALD_Z = 3.0  # named only if the parameters differ from nominal by more than 3 standard errors
UNEXPLAINED_RATIO = 1.5  # a residual row's mean square above 1.5 noise levels^2 (and significant)
# ... and above 5% of the nominal model's excess mean square: the pipeline's own floor (the TRUE
# model's residual on synthetic data with a known effect) reaches 3% of it (HEXA, stiffness)
UNEXPLAINED_SHARE = 0.05
SPECTRAL_RATIO = 200.0  # a spectral line's power over the noise's (averaged over SPECTRAL_BINS bins)
SPECTRAL_BINS = 41
SPECTRAL_FMAX = 0.1  # of the sample rate: above it the light state filter itself distorts the residual
KIN_STRIDE_S = 0.004
REFINE_TOP = 4  # geometric candidates refitted by Gauss-Newton at each forward step (the best by the linear fit)  # s between the tip samples of the kinematic fit
METRIC = ("RMS over the held-out samples and all rows of the inverse-dynamics residual (inputs the "
          "model needs for the measured motion minus the applied ones), each row in units of its noise "
          "level (the sensors' noise carried through the pipeline; 1 = explained down to the noise); "
          "gain: the share of the error above that noise floor the extended model removes, "
          "1 - sqrt(after^2 - 1) / sqrt(before^2 - 1) (gain_rms: 1 - after / before)")


def _progress(quiet, msg):
    if not quiet:
        print(f"scdd diagnose: {msg}", file=sys.stderr, flush=True)


def _fft_smooth(X, w, sel, hw):
    """sum_i w_i X[k - hw + i] at k in sel, along axis 0, by FFT convolution (X: (n, ...))."""
    n = X.shape[0]
    flat = X.reshape(n, -1)
    L = 1 << int(math.ceil(math.log2(n + w.size)))
    F = np.fft.rfft(flat, L, axis=0) * np.fft.rfft(w[::-1], L)[:, None]
    full = np.fft.irfft(F, L, axis=0)  # full[m] = sum_i w_rev[i] flat[m - i]
    out = full[sel + hw]  # = sum_i w[i] flat[k - hw + i]
    return out.reshape((sel.size,) + X.shape[1:])


RANK_RCOND = 1e-10  # singular values below this share of the largest span nothing (rank-safe solves)


def _span(X):
    """An orthonormal basis of the column space of X (m, p): its left singular vectors whose
    singular values are above RANK_RCOND of the largest (a zero or repeated column, a motor that
    does not move, a constant channel: the basis is smaller, never a singular solve)."""
    if X.shape[1] == 0:
        return np.zeros((X.shape[0], 0))
    nrm = np.linalg.norm(X, axis=0)
    keep = nrm > 1e-300
    if not keep.any():
        return np.zeros((X.shape[0], 0))
    U, s, _ = np.linalg.svd(X[:, keep] / nrm[keep], full_matrices=False)
    return U[:, s > RANK_RCOND * s[0]]


def _reductions(G, b):
    """b_k^T G_k^+ b_k for stacks of small symmetric Gram matrices G (k, c, c) and vectors b (k, c):
    the chi^2 reduction of each grid value's columns, by the pseudo-inverse with a relative cutoff
    (RANK_RCOND of the largest eigenvalue over the whole stack: a grid value whose columns are
    collinear, or vanish, reduces by what they span, never by a division by zero)."""
    lam, V = np.linalg.eigh(G)
    top = float(np.max(lam)) if lam.size else 0.0
    if not top > 0:
        return np.zeros(G.shape[0])
    proj = np.einsum("kcd,kc->kd", V, b)  # components of b along the eigenvectors
    ok = lam > RANK_RCOND * top
    return np.sum(np.where(ok, proj ** 2 / np.where(ok, lam, 1.0), 0.0), axis=1)


# ---- sensors --------------------------------------------------------------------------------------

def channel_noise(x, rate):
    """Noise level of each column of x from its high band (see the module's step 1)."""
    w = max(int(round(NOISE_WINDOW_S * rate)) | 1, ORDER + 3 | 1)
    c = _measured.savgol_coeffs(w, ORDER, 0, 1.0)
    hp = np.asarray(x, float)[w // 2: len(x) - w // 2] - _measured.savgol(x, w, ORDER, 0, 1.0)
    return np.sqrt(np.mean(hp**2, axis=0) / (1.0 - c[w // 2]))


def sensor_noise(m: _measured.Measured):
    """Noise levels of the encoder, gauge and tip channels."""
    return dict(q=channel_noise(m.q, m.rate), F=channel_noise(m.F, m.rate) if m.F is not None else None,
                ee=channel_noise(m.ee, m.rate) if m.ee is not None else None)


# ---- states and residuals -----------------------------------------------------------------------

class Prepared:
    """States of the data and what the residual needs.

    The inverse model is nonlinear (Coulomb friction switches with the sign of the velocity), so
    it is evaluated at every sample on lightly filtered states (WINDOW_FINE) and its result is
    then smoothed by the same filter as the commands (WINDOW_S): smoothing after the nonlinearity,
    as the commands were. The used samples are every STRIDE_S of the smoothed series."""

    def __init__(self, robot: Robot, m: _measured.Measured, k_gauge=None):
        desc = robot.desc
        rate = m.rate
        T = 1.0 / rate
        w = int(round(WINDOW_S * rate)) | 1
        wf = max(int(round(WINDOW_FINE * rate)) | 1, ORDER_FINE + 2 | 1)
        if len(m) < 4 * (w + wf):
            raise DiagnoseError(f"{m.source}: {len(m)} samples; at least {4 * (w + wf)} are needed at {rate:.0f} Hz "
                                f"(four filter windows of {WINDOW_S + WINDOW_FINE:.3g} s)")
        hf, hw = wf // 2, w // 2
        self.robot, self.T, self.window, self.m = robot, T, w, m
        stride = max(1, int(round(STRIDE_S * rate)))
        idx_f = np.arange(hf, len(m) - hf)  # samples of the fine states
        ae = list(robot.idx_ae)
        self.pos_a = [ae.index(g) for g in desc.idx_a]
        self.pos_e = [ae.index(g) for g in desc.idx_e]
        n = idx_f.size
        Y = np.zeros((n, robot.n_ae))
        V, A = np.zeros_like(Y), np.zeros_like(Y)
        # the gauges were calibrated with the nominal stiffness: elongation = F / k_gauge
        k_nom = np.array([desc.joints[g].stiffness for g in desc.idx_e]) if k_gauge is None else np.asarray(k_gauge)
        for d, out in ((0, Y), (1, V), (2, A)):
            out[:, self.pos_a] = _measured.savgol(m.q, wf, ORDER_FINE, d, T)
            if self.pos_e:
                out[:, self.pos_e] = _measured.savgol(m.F / k_nom, wf, ORDER_FINE, d, T)
        self._Y, self._V, self._A = Y, V, A
        self._Q = np.zeros((n, robot.n_q))
        self._QD = np.zeros((n, robot.n_v))
        try:
            self._Q[:], self._QD[:] = robot.assemble_path(Y, V)  # each sample's solve from the previous one's
        except StatusError as e:  # reported with the sample
            raise DiagnoseError(f"{m.source}: at t = {m.t[idx_f[e.row]]:.4f} s the measured positions do not close "
                                f"the loops of {desc.name!r} ({e}); is this the right robot?") from None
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
        self._applied = {}

    def smooth(self, X):
        """The main filter applied along the fine samples, at the used samples."""
        return _fft_smooth(X, self._w, self._sel, self._w.size // 2)

    def tau_applied(self, delay=0.0):
        """Commanded inputs acting at the used samples: the smoothed command half a sample (zero-
        order hold) plus ``delay`` earlier."""
        key = round(float(delay), 12)
        if key not in self._applied:
            src = self._tau_idx - (0.5 + delay / self.T)
            x = np.arange(self._tau_s.shape[0], dtype=float)
            self._applied[key] = np.column_stack([np.interp(src, x, c) for c in self._tau_s.T])
        return self._applied[key]

    def needed_raw(self, robot: Robot | None = None, with_w=False):
        """Inputs (n_ae per fine sample) the model needs for the measured motion; with ``with_w``
        also the map W^T from tree forces to them at every sample (n, n_v, n_ae), divided by the
        actuator gains: a force f at tree coordinate g adds W[g] f to the needed inputs."""
        r = robot or self.robot
        if not with_w:
            return r.inverse_batch(self._Q, self._QD, self._A)  # every sample in one C call
        out, Ws = r.inverse_batch(self._Q, self._QD, self._A, with_w=True)
        act = set(r.idx_a)
        return out, Ws / np.array([r.params.actuator_gain[g] if g in act else 1.0 for g in r.idx_ae])

    def needed(self, robot: Robot | None = None):
        return self.smooth(self.needed_raw(robot))

    def target(self, delay=0.0):
        """The applied inputs at the used samples as full n_ae rows (elastic rows: zero)."""
        t = np.zeros((self.n, self.robot.n_ae))
        t[:, self.pos_a] = self.tau_applied(delay)
        return t

    def residual(self, needed, delay=0.0):
        return needed - self.target(delay)


# ---- the dynamic effects' regressors ---------------------------------------------------------------

class Block:
    """One effect's regressor columns X (n, n_ae, p) with parameter names; ``Z`` instruments
    (same shape) where the regressor carries the residual's noise; ``nonlinear``: torque_delay
    (a search) or torque_ripple (periods found by a search)."""

    def __init__(self, effect, X, names, Z=None):
        self.effect, self.X, self.names, self.Z = effect, X, names, Z

    @property
    def p(self):
        return self.X.shape[-1]


def _blocks(prep: Prepared, base_raw, W, progress):
    """Regressor blocks of the linear dynamic effects (residual = base + X theta, torque units)."""
    r, d = prep.robot, prep.robot.desc
    base = prep.smooth(base_raw)
    eps = float(r.params.friction_eps)
    out = {}

    def diff_raw(setter, step):
        setter(step)
        col = (prep.needed_raw() - base_raw) / step
        setter(-step)
        return col

    def add(arr, i):
        return lambda s: arr.__setitem__(i, arr[i] + s)

    for effect, joints in (("friction_active", d.idx_a), ("friction_passive", d.idx_p)):
        if not joints:
            continue
        # a friction force f at joint g adds W[g] f to the needed inputs (the inverse model is
        # affine in the friction coefficients): Coulomb f = s, asymmetry s^2, viscous qd, with
        # s = qd / sqrt(qd^2 + eps^2)
        cols, names = [], []
        for kind in ("coulomb", "viscous", "asymmetry"):
            for g in joints:
                qd = prep._QD[:, g]
                s = qd / np.sqrt(qd * qd + eps * eps)
                f = dict(coulomb=s, viscous=qd, asymmetry=s * s)[kind]
                cols.append(prep.smooth(W[:, g, :] * f[:, None]))
                names.append(f"{kind}[{d.joints[g].name}]")
        out[effect] = Block(effect, np.stack(cols, -1), names)
    progress("regressors: friction")
    kind, i = _effects.payload_target(d)
    if kind == "platform":
        def set_m(s):
            r.params.platform_mass += s
    else:
        set_m = add(r.params.tip_mass, i)
    out["payload"] = Block("payload", prep.smooth(diff_raw(set_m, 1.0))[..., None], ["mass"])
    if d.idx_e:
        cols = [prep.smooth(diff_raw(add(r.params.stiffness, g), 0.1 * d.joints[g].stiffness)) for g in d.idx_e]
        X = np.stack(cols, -1)
        # the column is the measured elongation in the spring's row, which carries the gauge noise
        # that is also in the residual (errors in variables: a plain fit pulls the stiffness down by
        # var(noise) / var(elongation)); instrument: the elongation the motion needs, -(needed
        # input without the spring term) / k, free of the gauge noise
        Z = X.copy()
        res = prep.residual(base)
        for j, g in enumerate(d.idx_e):
            row = list(r.idx_ae).index(g)
            Z[:, row, j] = Z[:, row, j] - res[:, row] / d.joints[g].stiffness
        out["stiffness"] = Block("stiffness", X, [f"stiffness[{d.joints[g].name}]" for g in d.idx_e], Z)
    g0 = np.array(d.gravity)
    e1, e2 = _effects.perp_basis(g0)
    cols = []
    for e in (e1, e2):
        def set_g(s, e=e):
            for c in range(3):
                r.params.gravity[c] += s * e[c]
        cols.append(prep.smooth(diff_raw(set_g, 1.0)))
    out["gravity_tilt"] = Block("gravity_tilt", np.stack(cols, -1), ["dg1", "dg2"])
    progress("regressors: payload, stiffness, gravity")
    return base, out


class Ripple:
    """Torque-ripple regressors of each motor for every searched number of periods:
    -sin(N q), -cos(N q) in the motor's row, smoothed (n, n_N, 2)."""

    def __init__(self, prep: Prepared):
        d = prep.robot.desc
        self.grids, self.cols = [], []
        for a, g in enumerate(d.idx_a):
            if d.joints[g].type == "revolute":
                grid = np.arange(float(RIPPLE_PERIODS_MIN), RIPPLE_PERIODS_MAX + 1.0)
            else:
                grid = np.linspace(2 * math.pi / RIPPLE_PITCH[1], 2 * math.pi / RIPPLE_PITCH[0], 300)
            q = prep._Y[:, prep.pos_a[a]]
            raw = np.concatenate([-np.sin(np.outer(q, grid))[..., None], -np.cos(np.outer(q, grid))[..., None]], -1)
            self.grids.append(grid)
            self.cols.append(prep.smooth(raw))
        self.pos_a, self.n_ae = prep.pos_a, prep.robot.n_ae
        self.integer = [d.joints[g].type == "revolute" for g in d.idx_a]
        self.nbase = [g.size for g in self.grids]  # refined values are appended after the grid
        self._prep = prep

    def refine(self, a, k, r, rows, w):
        """Golden-section search of motor a's periods between the grid neighbours of index k for
        the largest chi^2 reduction on the residual r (fitting rows, noise units); the refined
        value is appended to the grid and its index returned."""
        grid = self.grids[a]
        q = self._prep._Y[:, self.pos_a[a]]

        def cols(N):
            raw = np.stack([-np.sin(N * q), -np.cos(N * q)], -1)
            return self._prep.smooth(raw)

        def red(N):
            C = cols(N)[rows] / w
            return float(_reductions((C.T @ C)[None], (C.T @ r)[None])[0])

        lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
        g = (math.sqrt(5) - 1) / 2
        c, d = hi - g * (hi - lo), lo + g * (hi - lo)
        fc, fd = red(c), red(d)
        for _ in range(20):
            if fc > fd:
                hi, d, fd = d, c, fc
                c = hi - g * (hi - lo)
                fc = red(c)
            else:
                lo, c, fc = c, d, fd
                d = lo + g * (hi - lo)
                fd = red(d)
        N = 0.5 * (lo + hi)
        self.grids[a] = np.append(grid, N)
        self.cols[a] = np.concatenate([self.cols[a], cols(N)[:, None, :]], 1)
        return self.grids[a].size - 1

    def block(self, which, only=None):
        """The block for grid indices ``which`` (one per motor; ``only``: those motors)."""
        n = self.cols[0].shape[0]
        motors = range(len(which)) if only is None else only
        X = np.zeros((n, self.n_ae, 2 * len(motors)))
        names = []
        for j, a in enumerate(motors):
            X[:, self.pos_a[a], 2 * j:2 * j + 2] = self.cols[a][:, which[a], :]
            names += [f"ripple_sin[{a}]", f"ripple_cos[{a}]"]
        return Block("torque_ripple", X, names)


# ---- fitting ------------------------------------------------------------------------------------

def _newey_west(A, e, rows_per, lag):
    """Sum of the per-sample scores' autocovariances with Bartlett weights (p x p)."""
    p = A.shape[1]
    S = (A * e[:, None]).reshape(-1, rows_per, p).sum(1)  # scores per sample
    O = S.T @ S
    for l in range(1, lag + 1):
        G = S[l:].T @ S[:-l]
        O += (1.0 - l / (lag + 1)) * (G + G.T)
    return O


def _corr_time(e):
    """Integrated autocorrelation time (in used samples) of residual rows e (n, rows)."""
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


class Fit:
    """A joint fit of a set of effects: parameters per block, chi^2, covariance, residual."""

    def __init__(self, blocks, theta, chi2, cov, res, delay, ripple_idx):
        self.blocks, self.theta, self.chi2, self.cov, self.res = blocks, theta, chi2, cov, res
        self.delay, self.ripple_idx = delay, ripple_idx

    @property
    def p(self):
        return sum(b.p for b in self.blocks) + (1 if self.delay is not None else 0)

    def block_slice(self, effect):
        k = 0
        for b in self.blocks:
            if b.effect == effect:
                return slice(k, k + b.p)
            k += b.p
        raise KeyError(effect)


class Engine:
    """Joint least-squares fits of sets of dynamic effects on the fitting rows."""

    def __init__(self, prep, base, blocks, ripple, sigma, tau):
        self.prep, self.base, self.blocks, self.ripple = prep, base, blocks, ripple
        self.sigma, self.tau = sigma, tau
        self.n_ae = prep.robot.n_ae
        self.gain_cache = {}
        self._fits, self._searches = {}, {}  # fits and searches by (effects, rows[, cov]): see fit

    def res0(self, delay):
        return self.base - self.prep.target(delay)

    def gain_block(self, delay):
        key = round(float(delay), 12)
        if key not in self.gain_cache:
            self.gain_cache[key] = Block("actuator_gain", -self.prep.target(delay)[..., None], ["gain - 1"])
        return self.gain_cache[key]

    def _solve(self, blocks, res, rows, cov=False):
        w = self.sigma
        r = (res[rows] / w).reshape(-1)
        if not blocks:
            return np.zeros(0), float(r @ r), np.zeros((0, 0)), res
        X = np.concatenate([b.X for b in blocks], -1)
        Z = np.concatenate([b.Z if b.Z is not None else b.X for b in blocks], -1)
        A = (X[rows] / w[:, None]).reshape(-1, X.shape[-1])
        B = (Z[rows] / w[:, None]).reshape(-1, X.shape[-1])
        D = np.linalg.norm(A, axis=0) + 1e-300  # columns scaled to unit norm (stiffness vs gain: 1e6 apart)
        A, B = A / D, B / D
        BA = B.T @ A
        try:
            theta = np.linalg.solve(BA, -B.T @ r)
        except np.linalg.LinAlgError:
            theta = np.linalg.lstsq(BA, -B.T @ r, rcond=None)[0]
        e = r + A @ theta
        C = None
        if cov:
            full = res + X @ (theta / D)
            tc = max(self.tau, _corr_time(full[rows] / w))
            O = _newey_west(B, e, self.n_ae, int(math.ceil(3 * tc)))
            Bi = np.linalg.pinv(BA)
            C = (Bi @ O @ Bi.T) / np.outer(D, D)
        return theta / D, float(e @ e), C, None

    def fit(self, effects, rows, cov=False):
        """Fit the set ``effects`` jointly on ``rows``; delay and ripple periods by search. The
        selection asks for the same fit more than once (a set's fit with and without its
        covariance, the nominal fit at every step): each is computed once per engine (its blocks
        and noise levels are fixed), the search shared by the fits with and without covariance.
        A fit is not changed by its users."""
        key = (tuple(effects), np.asarray(rows).tobytes())
        if key + (bool(cov),) not in self._fits:
            if key in self._searches:  # the delay and periods found; the factors are recomputed
                search, (delay, rip) = self._new_search(effects, rows), self._searches[key]
            else:
                search, delay, rip = self._search(effects, rows)
                self._searches[key] = (delay, rip)
            self._fits[key + (bool(cov),)] = self._fit(effects, rows, cov, search, delay, rip)
        return self._fits[key + (bool(cov),)]

    def _new_search(self, effects, rows):
        return _Search(self, [e for e in effects if e in self.blocks], "actuator_gain" in effects, rows)

    def _search(self, effects, rows):
        """(search, delay, ripple periods) of the set ``effects`` on ``rows``."""
        has_delay, has_rip = "torque_delay" in effects, "torque_ripple" in effects
        search = self._new_search(effects, rows)
        rip = None
        delay = 0.0
        if has_rip:
            rip = search.best_ripple(0.0, [0] * len(self.ripple.grids))
        if has_delay:
            delay = search.best_delay(rip)
            if has_rip:
                rip = search.best_ripple(delay, rip)
                delay = search.best_delay(rip)
        return search, delay, rip

    def _fit(self, effects, rows, cov, search, delay, rip):
        """The joint fit at the searched delay and ripple periods (``cov``: with the covariance)."""
        has_delay = "torque_delay" in effects
        _, bl = search.chi(delay, rip)
        theta, chi2, C, _ = self._solve(bl, self.res0(delay), rows, cov=cov)
        X = np.concatenate([b.X for b in bl], -1) if bl else np.zeros(self.base.shape + (0,))
        res = self.res0(delay) + (X @ theta if bl else 0.0)
        if cov and has_delay:
            # the delay's variance from the curvature of chi^2 (in noise units, per correlation time)
            s = 2e-4
            fp = search.chi(delay + s, rip)[0]
            fm = search.chi(max(delay - s, 0.0), rip)[0]
            curv = max((fp - 2 * chi2 + fm) / s**2, 1e-30)
            C2 = np.zeros((C.shape[0] + 1,) * 2)
            C2[:-1, :-1] = C
            C2[-1, -1] = 2.0 * max(self.tau, _corr_time(res[rows] / self.sigma)) / curv
            C = C2
            theta = np.append(theta, delay)
        elif has_delay:
            theta = np.append(theta, delay)
        return Fit(bl, theta, chi2, C, res, delay if has_delay else None, rip)

    def score(self, f, n_eff):
        return f.chi2 / self.tau + f.p * math.log(n_eff)


class _Search:
    """The searches of one joint fit (Engine.fit) of the linear effects ``lin`` (and the gain with
    ``has_gain``) on ``rows``: the delay and the ripple periods. The blocks that do not depend on
    the delay are factored once per choice of ripple periods (their orthonormal basis)."""

    def __init__(self, eng, lin, has_gain, rows):
        self.eng, self.lin, self.has_gain, self.rows = eng, lin, has_gain, rows
        self.qr_cache = {}

    def chi(self, delay, rip_idx):
        """chi^2 of the fit at this delay (and ripple periods): the blocks that do not depend on
        the delay are factored once (QR); the gain's column, which does, is a rank-one update."""
        eng, rows, has_gain = self.eng, self.rows, self.has_gain
        bl = [eng.blocks[e] for e in self.lin] + ([eng.ripple.block(rip_idx)] if rip_idx is not None else [])
        key = None if rip_idx is None else tuple(rip_idx)
        w = eng.sigma
        if key not in self.qr_cache:
            if bl:
                X = (np.concatenate([b.X for b in bl], -1)[rows] / w[:, None]).reshape(-1, sum(b.p for b in bl))
                nrm = np.linalg.norm(X, axis=0)
                X = X[:, nrm > 1e-12 * (nrm.max() + 1e-300)]  # a column that is zero here spans nothing
                Q = _span(X)  # and one that repeats others adds nothing (rank-safe)
            else:
                Q = np.zeros(((rows.size * eng.n_ae), 0))
            self.qr_cache[key] = Q
        Q = self.qr_cache[key]
        r = (eng.res0(delay)[rows] / w).reshape(-1)
        r = r - Q @ (Q.T @ r)
        c2 = float(r @ r)
        if has_gain:
            g = (eng.gain_block(delay).X[rows, :, 0] / w).reshape(-1)
            g = g - Q @ (Q.T @ g)
            gg = float(g @ g)
            if gg > 0:
                c2 -= float(g @ r) ** 2 / gg
        full = bl + ([eng.gain_block(delay)] if has_gain else [])
        return c2, full

    def best_delay(self, rip_idx):
        """The delay of least chi^2: a grid of 1 ms steps over the searched range, then a golden-
        section search between the best grid value's neighbours."""
        grid = np.arange(0.0, DELAY_MAX + 1e-12, 1e-3)
        vals = [self.chi(dd, rip_idx)[0] for dd in grid]
        k = int(np.argmin(vals))
        a, b = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
        g = (math.sqrt(5) - 1) / 2
        c, dd = b - g * (b - a), a + g * (b - a)
        fc, fd = self.chi(c, rip_idx)[0], self.chi(dd, rip_idx)[0]
        for _ in range(24):
            if fc < fd:
                b, dd, fd = dd, c, fc
                c = b - g * (b - a)
                fc = self.chi(c, rip_idx)[0]
            else:
                a, c, fc = c, dd, fd
                dd = a + g * (b - a)
                fd = self.chi(dd, rip_idx)[0]
        return 0.5 * (a + b)

    def best_ripple(self, delay, start):
        """Periods per motor: the exact profile of chi^2 over the searched grid, that motor's two
        columns fitted jointly with every other effect (their columns projected out, all grid
        values at once), motor by motor, twice."""
        eng, rows, ripple = self.eng, self.rows, self.eng.ripple
        idx = list(start)
        w = eng.sigma
        r0 = (eng.res0(delay)[rows] / w).reshape(-1)
        for sweep in range(2):
            for a in range(len(idx)):
                others = [eng.blocks[e] for e in self.lin] + ([eng.gain_block(delay)] if self.has_gain else [])
                mine = [b for b in range(len(idx)) if b != a and (sweep or b < a)]
                if mine:
                    others.append(ripple.block(idx, only=mine))
                pa = ripple.pos_a[a]
                nb = ripple.nbase[a]
                Ca = ripple.cols[a][rows, :nb] / w[pa]  # (n, nN, 2), nonzero in row pa only
                r = r0.copy()
                if others:
                    X = (np.concatenate([b.X for b in others], -1)[rows] / w[:, None])
                    Q = _span(X.reshape(-1, X.shape[-1]))  # rank-safe: dependent columns span nothing
                    r = r - Q @ (Q.T @ r)
                    Qa = Q.reshape(X.shape[0], X.shape[1], -1)[:, pa, :]  # row pa of the basis
                    proj = Qa.T @ Ca.reshape(Ca.shape[0], -1)  # Q^T C, (basis, nN * 2)
                    # C minus its projection on the basis (one matrix product for all grid values)
                    Cp = -(Q @ proj).reshape((X.shape[0], X.shape[1]) + Ca.shape[1:])
                    Cp[:, pa] += Ca
                else:
                    Cp = np.zeros((Ca.shape[0], eng.n_ae) + Ca.shape[1:])
                    Cp[:, pa] = Ca
                Cf = Cp.reshape(-1, *Ca.shape[1:])
                b = (r @ Cf.reshape(r.size, -1)).reshape(Ca.shape[1:])  # Cp^T r per grid value
                T = Cf.transpose(1, 2, 0)
                G = T @ T.transpose(0, 2, 1)  # Cp^T Cp per grid value, (nN, 2, 2)
                red = _reductions(G, b)
                idx[a] = int(np.argmax(red))
                if not ripple.integer[a]:  # a linear motor's pitch is any number: refine
                    idx[a] = ripple.refine(a, idx[a], r.reshape(-1, eng.n_ae)[:, pa], rows, w[pa])
        return idx


def _wald_threshold(p):
    """The chi^2_p quantile with the tail of three standard errors of one parameter (0.27%),
    by the Wilson-Hilferty approximation (9.1 for p = 1)."""
    z = 2.7822
    return p * (1 - 2 / (9 * p) + z * math.sqrt(2 / (9 * p))) ** 3


def _wald(theta, C):
    if theta.size == 0:
        return 0.0
    return float(theta @ np.linalg.pinv(C) @ theta)


# ---- the dynamic effects' parameters ---------------------------------------------------------------

def _dyn_parameters(desc, f: Fit, effect, engine):
    """(parameters, standard errors, the deviation from nominal and its covariance, physical)."""
    th, C = f.theta, f.cov
    if effect == "torque_delay":
        d, v = float(th[-1]), float(C[-1, -1])
        # below one sample the delay cannot be told from the zero-order hold itself (the command acts
        # half a sample late on average, more or less when it has steps): not a finding
        return (dict(delay=d), dict(delay=math.sqrt(v)), np.array([d]), np.array([[v]]),
                engine.prep.T <= d < DELAY_MAX - 1e-3)
    sl = f.block_slice(effect)
    t, Cb = th[sl], C[sl, sl]
    sd = np.sqrt(np.maximum(np.diag(Cb), 0))
    if effect in ("friction_active", "friction_passive"):
        joints = desc.idx_a if effect == "friction_active" else desc.idx_p
        n = len(joints)
        c, v, a = t[:n], t[n:2 * n], t[2 * n:]
        c0 = np.array([desc.joints[g].coulomb for g in joints])
        v0 = np.array([desc.joints[g].viscous for g in joints])
        a0 = np.array([getattr(desc.joints[g], "coulomb_asymmetry", 0.0) for g in joints])
        # physical: friction levels of the extended model not below zero beyond 2 standard errors,
        # the asymmetry not beyond the Coulomb level (friction never pushes)
        ok = bool(np.all(c0 + c >= -2 * sd[:n]) and np.all(v0 + v >= -2 * sd[n:2 * n])
                  and np.all(np.abs(a0 + a) <= np.maximum(c0 + c, 0) + 2 * sd[2 * n:] + 2 * sd[:n]))
        fl = lambda x: [float(y) for y in x]  # noqa: E731
        return (dict(joints=[desc.joints[g].name for g in joints], coulomb=fl(c), viscous=fl(v), asymmetry=fl(a)),
                dict(coulomb=fl(sd[:n]), viscous=fl(sd[n:2 * n]), asymmetry=fl(sd[2 * n:])), t, Cb, ok)
    if effect == "payload":
        kind, i = _effects.payload_target(desc)
        m0 = desc.platform.mass if kind == "platform" else desc.chains[i].tip_mass
        return dict(mass=float(t[0])), dict(mass=float(sd[0])), t, Cb, bool(m0 + t[0] >= -2 * sd[0])
    if effect == "stiffness":
        k0 = np.array([desc.joints[g].stiffness for g in desc.idx_e])
        k = k0 + t
        return (dict(joints=[desc.joints[g].name for g in desc.idx_e], stiffness=[float(x) for x in k],
                     factor=[float(x) for x in k / k0]),
                dict(stiffness=[float(x) for x in sd], factor=[float(x) for x in sd / k0]), t, Cb, bool(np.all(k > 0)))
    if effect == "actuator_gain":
        return dict(gain=1.0 + float(t[0])), dict(gain=float(sd[0])), t, Cb, bool(1.0 + t[0] > 0)
    if effect == "gravity_tilt":
        g0 = np.array(desc.gravity)
        e1, e2 = _effects.perp_basis(g0)
        dg = t[0] * e1 + t[1] * e2
        g = g0 + dg
        g = g / np.linalg.norm(g) * np.linalg.norm(g0)
        ang = math.atan2(np.linalg.norm(dg), np.linalg.norm(g0))
        ax = np.cross(g0, dg)  # the tilt's rotation axis: dg = angle (ax x g0) for a small tilt
        return (dict(angle=ang, azimuth=math.atan2(ax @ e2, ax @ e1) % (2 * math.pi), gravity=[float(x) for x in g]),
                dict(angle=float(np.sqrt(np.mean(sd**2))) / np.linalg.norm(g0)), t, Cb, True)
    if effect == "torque_ripple":
        amp, ph, per, sda = [], [], [], []
        for a, k in enumerate(f.ripple_idx):
            s, c = t[2 * a], t[2 * a + 1]
            A = math.hypot(s, c)
            amp.append(A)
            ph.append(math.atan2(c, s) % (2 * math.pi))
            per.append(float(engine.ripple.grids[a][k]))
            u = np.array([s, c]) / max(A, 1e-300)
            sda.append(float(math.sqrt(max(u @ Cb[2 * a:2 * a + 2, 2 * a:2 * a + 2] @ u, 0.0))))
        return (dict(joints=[desc.joints[g].name for g in desc.idx_a], amplitude=amp, periods=per, phase=ph),
                dict(amplitude=sda), t, Cb, True)
    raise ValueError(effect)


# ---- the kinematic channel ------------------------------------------------------------------------

class Kinematic:
    """The tip channel: residual, sensitivities and the joint fits of sets of geometric groups."""

    def __init__(self, desc, robot, m, sens):
        self.geo = _geometry.Geometry(desc)
        stride = max(1, int(round(KIN_STRIDE_S * m.rate)))
        idx = np.arange(0, len(m), stride)
        self.idx = idx
        self.t = m.t[idx]
        # joint states at the tip samples: encoders and gauge elongations, passive by the closure
        ae = list(robot.idx_ae)
        k_nom = np.array([desc.joints[g].stiffness for g in desc.idx_e])
        Y = np.zeros((idx.size, robot.n_ae))
        Y[:, [ae.index(g) for g in desc.idx_a]] = m.q[idx]
        if desc.idx_e:
            Y[:, [ae.index(g) for g in desc.idx_e]] = m.F[idx] / k_nom
        try:
            Q = robot.assemble_path(Y)[0]  # each sample's solve from the previous one's
        except StatusError as e:
            raise DiagnoseError(f"{m.source}: at t = {m.t[idx[e.row]]:.4f} s the measured positions do not close the "
                                f"loops of {desc.name!r} ({e}); is this the right robot?") from None
        self.Q0 = Q
        self.meas = m.ee[idx]
        S = self.geo.sensitivity(Q)
        self.S0 = S
        # noise per sample and dimension: the tip sensor's and the encoders' carried by the kinematics
        enc = [k for k, p in enumerate(self.geo.params) if p.kind == "encoder_offset"]
        var = sens["ee"][None, :] ** 2 + np.einsum("nda,a->nd", S[..., enc] ** 2, sens["q"] ** 2)
        self.sigma = np.sqrt(var)
        self.res0 = self.meas - self.geo.end_effector(Q)
        self.groups = {g: [k for k, p in enumerate(self.geo.params) if p.group == g] for g in self.geo.groups}
        self.n = idx.size
        fit_n = int(FIT_FRACTION * self.n)
        self.fit_rows, self.test_rows = np.arange(fit_n), np.arange(fit_n, self.n)
        self._lin = {}

    def linearize(self, groups):
        """(theta, Q, residual, sensitivity) with the groups' corrections fitted by Gauss-Newton on
        the fitting rows (the loops re-closed and the kinematics re-linearized each iteration)."""
        key = tuple(sorted(groups))
        if key not in self._lin:
            th = np.zeros(len(self.geo.params))
            S, res, Q = self.S0, self.res0, self.Q0
            cols = [k for g in groups for k in self.groups[g]]
            rows = self.fit_rows
            for _ in range(3 if cols else 0):
                A = (S[rows][..., cols] / self.sigma[rows][..., None]).reshape(-1, len(cols))
                r = (res[rows] / self.sigma[rows]).reshape(-1)
                D = np.linalg.norm(A, axis=0) + 1e-300
                th[cols] += np.linalg.lstsq(A / D, r, rcond=None)[0] / D
                Q = self.geo.solve(Q, th)
                res = self.meas - self.geo.end_effector(Q, th)
                S = self.geo.sensitivity(Q, th)
            self._lin[key] = (th, Q, res, S)
        return self._lin[key]

    def fit(self, groups, rows, cov=False, about=None):
        """Fit of the groups on ``rows``: one Gauss-Newton step from the refined fit of ``about``
        (default: all groups but the last, the one being tried)."""
        about = list(groups[:-1]) if about is None else about
        th0, _, res, S = self.linearize(about)
        cols = [k for g in groups for k in self.groups[g]]
        th = th0.copy()
        if cols:
            A = (S[rows][..., cols] / self.sigma[rows][..., None]).reshape(-1, len(cols))
            r = (res[rows] / self.sigma[rows]).reshape(-1)
            D = np.linalg.norm(A, axis=0) + 1e-300
            d = np.linalg.lstsq(A / D, r, rcond=None)[0] / D
            th[cols] += d
            e_all = res - S[..., cols] @ d
        else:
            e_all = res
        e = (e_all[rows] / self.sigma[rows]).reshape(-1)
        C = None
        if cov and cols:
            A = (S[rows][..., cols] / self.sigma[rows][..., None]).reshape(-1, len(cols))
            D = np.linalg.norm(A, axis=0) + 1e-300
            Ai = np.linalg.pinv((A / D).T @ (A / D))
            tc = _corr_time(e_all[rows] / self.sigma[rows])
            C = (Ai @ _newey_west(A / D, e, self.geo.ee_dims, int(math.ceil(3 * tc))) @ Ai.T) / np.outer(D, D)
        return dict(groups=list(groups), cols=cols, theta=th, chi2=float(e @ e), cov=C, res=e_all)

    def parameters(self, f, group):
        ks = self.groups[group]
        pos = [f["cols"].index(k) for k in ks]
        t = f["theta"][ks]
        C = f["cov"][np.ix_(pos, pos)]
        sd = np.sqrt(np.maximum(np.diag(C), 0))
        p0 = self.geo.params[ks[0]]
        desc = self.geo.desc
        if p0.kind == "encoder_offset":
            par = dict(joint=desc.joints[p0.joint].name, offset=float(t[0]))
            unc = dict(offset=float(sd[0]))
        elif p0.kind == "base_position":
            off = np.zeros(3)
            u = np.zeros(3)
            for k, v, s in zip(ks, t, sd):
                off += v * np.asarray(self.geo.params[k].vec)
                u += s * np.abs(np.asarray(self.geo.params[k].vec))
            par = dict(chain=desc.chains[p0.chain].name, offset=[float(x) for x in off])
            unc = dict(offset=[float(x) for x in u])
        else:
            L = self.geo.link_lengths()[p0.name]
            par = dict(joint=desc.joints[p0.joint].name, delta=float(t[0]), factor=float(1 + t[0] / L))
            unc = dict(delta=float(sd[0]), factor=float(sd[0] / L))
        return par, unc, t, C


# ---- forward selection ------------------------------------------------------------------------------

def _select(cands, fit_fn, score_fn, judge_fn, cv_fn, progress, label, refine=None):
    """Stepwise selection (see the module's step 4). Forward: add the effect that lowers the
    criterion most while it does and removes at least REL_MIN of the cross-validated misfit
    (a single effect's fit may be unphysical while another effect is still missing, so (c) and (d)
    wait). Backward: every named effect must hold in the joint model of all of them, physical,
    beyond three standard errors, lowering the criterion and removing REL_MIN of the cross-validated
    misfit of the model without it; the weakest that does not is dropped, until all hold. Returns
    (chosen, final fit, candidate table)."""
    chosen = []
    cur = fit_fn([], cov=False, final=True)
    table = {}
    while len(chosen) < len(cands):
        trials = []
        for e in cands:
            if e in chosen:
                continue
            f = fit_fn(chosen + [e], cov=True)
            W, thr, phys = judge_fn(f, e)
            trials.append((score_fn(f), e, f))
            table[e] = dict(effect=e, score_change=float(score_fn(f) - score_fn(cur)), wald=float(W),
                            wald_threshold=float(thr), physical=bool(phys), cv_gain=None, named=False,
                            step=len(chosen) + 1)
        trials.sort(key=lambda x: x[0])
        if refine is not None and trials:  # the best few refitted without linearization, then re-ranked
            for k in range(min(REFINE_TOP, len(trials))):
                e = trials[k][1]
                f = refine(chosen + [e])
                trials[k] = (score_fn(f), e, f)
                table[e]["score_change"] = float(score_fn(f) - score_fn(cur))
            trials.sort(key=lambda x: x[0])
        added = False
        for sc, e, f in trials:
            if sc >= score_fn(cur):
                break
            gain = 1.0 - cv_fn(chosen + [e]) / cv_fn(chosen)
            table[e]["cv_gain"] = float(gain)
            if gain < REL_MIN:
                continue
            chosen.append(e)
            cur = fit_fn(chosen, cov=False, final=True)
            added = True
            progress(f"{label}: {e} added (criterion {sc:.1f}, cross-validated gain {gain:.1%})")
            break
        if not added:
            break
    while chosen:
        f = fit_fn(chosen, cov=True, final=True)
        weakest = None
        for e in chosen:
            rest = [x for x in chosen if x != e]
            W, thr, phys = judge_fn(f, e)
            gain = 1.0 - cv_fn(chosen) / cv_fn(rest)
            dscore = score_fn(f) - score_fn(fit_fn(rest, cov=False, final=True))
            table[e].update(wald=float(W), wald_threshold=float(thr), physical=bool(phys), cv_gain=float(gain),
                            score_change=float(dscore), named=True)
            holds = phys and W > thr and gain >= REL_MIN and dscore < 0
            if not holds and (weakest is None or gain < weakest[1]):
                weakest = (e, gain)
        if weakest is None:
            return chosen, f, table
        chosen.remove(weakest[0])
        table[weakest[0]]["named"] = False
        progress(f"{label}: {weakest[0]} dropped (does not hold in the joint model)")
    return chosen, fit_fn(chosen, cov=True, final=True), table


# ---- consistency and excitation: before any cause -------------------------------------------------

# a channel whose peak-to-peak is at most this share of its magnitude (at least 1 unit) is constant:
# a dead sensor, an unconnected or a filled-in column
CONSTANT_REL = 1e-12
# the torque must cause the motion: the nominal model's inputs for the measured motion, with the
# friction columns of the menu, explain at least CAUSE_MIN of each motor's applied inputs' variance
# at a lag within CAUSE_LAG_S (the delays of the menu are below DELAY_MAX), and there better than at
# any other lag or reversed in time (another lag or the reversed series must not leave less than
# half of what is left unexplained near zero). On the battery's datasets (pytests/test_diagnose.py) it
# explains at least 84% (a TRIGLIDE torque ripple, which the friction columns do not carry; the
# HEXA's passive friction, 0.17 in correlation with the nominal inputs alone, 99.8%), and any other
# lag or the reversed series leaves at least 1.6 times what stays unexplained near zero; torque
# from another time, reversed or random is explained best elsewhere, or only by chance
CAUSE_MIN = 0.25
CAUSE_LAG_S = DELAY_MAX
# a motor whose applied inputs vary by less than this many noise levels of its row is not judged
# (its torque does not carry the motion: an excitation matter, see VIF_MAX)
CAUSE_SIGNAL = 3.0
# excitation, from the regressor's conditioning: within each linear effect of the menu whose
# motion the data command (friction of the actuated joints, payload, stiffness, gravity tilt, the
# gain), every parameter's column (in noise units on the fitting samples, scaled to unit norm) must
# stand apart from the others of its effect: its variance inflation factor [(A^T A)^-1]_jj, 1 for
# orthogonal columns and infinite for a combination of the others, at most VIF_MAX (the part of the
# column the others do not explain is at least 1 / sqrt(VIF_MAX) = 10% of it). On the battery's
# multi-sines it stays at most 6.1 (FIVE-BAR, TRIGLIDE, HEXA); the loop's reference move, one way, makes
# each drive's Coulomb friction and its asymmetry the same column (6.8e3). The passive joints'
# friction is reported, not judged: their motion is what the closure makes of the drives', and on a
# platform robot some passive axes barely turn on any motion (up to 525 on the battery's data)
VIF_MAX = 100.0
VIF_JUDGED = ("friction_active", "payload", "stiffness", "gravity_tilt", "actuator_gain")


class _Verdict(Exception):
    """The diagnosis stops before naming causes: ``verdict`` (inconsistent, insufficient_excitation)
    and the message for the user; ``checks``: what was measured."""

    def __init__(self, verdict, message, checks):
        super().__init__(message)
        self.verdict, self.message, self.checks = verdict, message, checks


def _check_channels(m, desc):
    """Columns that are not the robot's, and constant channels: (problems, notes)."""
    problems, notes = [], []
    if m.foreign:
        dims = "xyz"[:_measured.end_effector_dims(desc)]
        problems.append(f"columns {', '.join(m.foreign)} are not {desc.name}'s (it has {len(desc.idx_a)} actuated joints "
                        f"and {len(desc.chains)} chains: tau_1..tau_{len(desc.idx_a)}, q_1..q_{len(desc.idx_a)}, "
                        f"F_1..F_{len(desc.chains)}, tip {', '.join(dims)}): data of another robot?")
    if m.other:
        notes.append(f"columns {', '.join(m.other)} are not measured data of {desc.name} and were not used")
    const = []
    for pre, X in (("tau", m.tau), ("q", m.q), ("F", m.F)):
        for k, c in enumerate(X.T if X is not None else ()):
            if float(np.ptp(c)) <= CONSTANT_REL * max(1.0, float(np.max(np.abs(c)))):
                const.append(f"{pre}_{k + 1} = {float(c[0]):.6g}")
    for k, c in enumerate(m.ee.T if m.ee is not None else ()):
        if float(np.ptp(c)) <= CONSTANT_REL * max(1.0, float(np.max(np.abs(c)))):
            const.append(f"{'xyz'[k]} = {float(c[0]):.6g}")
    if const:
        problems.append(f"constant channels ({', '.join(const)} in every row): a dead sensor or a filled-in column "
                        "(a moving robot's commands, encoders, gauges and tip all vary)")
    return problems, notes


def _check_cause(prep, base, sigma, blocks):
    """Does the applied torque cause the measured motion? Per motor, the share of the applied
    inputs' variance explained by the nominal model's inputs for the measured motion together with
    the friction columns of its row (a friction of the menu can be most of a drive's torque: on the
    HEXA a passive joints' friction leaves a correlation of 0.17 with the nominal inputs alone), at
    every lag of the applied inputs (circular) and for them reversed in time (see CAUSE_MIN);
    (problems, table)."""
    desc = prep.robot.desc
    dt = float(prep.t[1] - prep.t[0])
    near = int(math.ceil(CAUSE_LAG_S / dt))
    n = prep.n
    cmd = prep.tau_applied()
    lags = np.unique(np.concatenate([np.arange(-near, near + 1), np.arange(-n // 2, n // 2 + 1, max(1, n // 400))]))
    is_near = np.abs(lags) <= near
    problems, table = [], []
    for a, pa in enumerate(prep.pos_a):
        y = cmd[:, a] - cmd[:, a].mean()
        name = f"tau_{a + 1}"
        if float(np.std(y)) < CAUSE_SIGNAL * float(sigma[pa]):
            table.append(dict(column=name, judged=False))
            continue
        fr = [blocks[e].X[:, pa, :] for e in ("friction_active", "friction_passive") if e in blocks]
        Q = _span(np.column_stack([np.ones(n), base[:, pa]] + fr))

        def explained(v):
            Y = np.stack([np.roll(v, int(k)) for k in lags], 1)  # Y[:, i][k] = v[k - lag]
            return np.sum((Q.T @ Y) ** 2, 0) / np.maximum(np.sum(Y ** 2, 0), 1e-300)

        r2, r2_rev = explained(y), explained(y[::-1])
        k_far = int(np.argmax(np.where(is_near, -np.inf, r2)))
        row = dict(column=name, judged=True, explained=float(np.max(r2[is_near])),
                   best_other_lag_s=float(lags[k_far] * dt), explained_other_lag=float(r2[k_far]),
                   explained_reversed=float(np.max(r2_rev[is_near])))
        table.append(row)
        left = 1.0 - row["explained"]
        if row["explained"] < CAUSE_MIN or 1.0 - row["explained_other_lag"] < 0.5 * left \
                or 1.0 - row["explained_reversed"] < 0.5 * left:
            why = (f"at a lag of {row['best_other_lag_s']:.3f} s it explains {row['explained_other_lag']:.0%}: shifted "
                   "in time?" if row["explained_other_lag"] >= max(row["explained_reversed"], CAUSE_MIN)
                   else f"reversed in time it explains {row['explained_reversed']:.0%}: the rows run backwards?"
                   if row["explained_reversed"] >= CAUSE_MIN else "at no lag: random, or another recording's torque?")
            problems.append(f"{name} does not cause the motion: the inputs {desc.name}'s model needs for the measured "
                            f"motion (with friction) explain {row['explained']:.0%} of its variance at lags within "
                            f"+-{CAUSE_LAG_S * 1e3:.0f} ms (at least {CAUSE_MIN:.0%}, and more than at any other lag or "
                            f"reversed); {why}")
    return problems, table


def _check_excitation(eng, rows):
    """Which parameters of the menu this motion does not excite (see VIF_MAX): (problems, table)."""
    blocks = [b for b in eng.blocks.values()] + [eng.gain_block(0.0)]
    problems, table = [], {}
    for b in blocks:
        A = (b.X[rows] / eng.sigma[:, None]).reshape(-1, b.p)
        vif = _vif(A)
        table[b.effect] = dict(zip(b.names, [float(v) for v in vif]))
        bad = [n for n, v in zip(b.names, vif) if not v <= VIF_MAX]
        if bad and b.effect in VIF_JUDGED:
            problems.append(f"{b.effect}: {', '.join(bad)} (variance inflation {_fmt_vif(max(vif))} > {VIF_MAX:g})")
    return problems, table


def _vif(A):
    """Variance inflation factors of the columns of A: [(An^T An)^-1]_jj with An the columns scaled
    to unit norm, by eigenvalues with the relative cutoff RANK_RCOND; infinite for a zero column or
    one with a share of a direction the columns do not span."""
    nrm = np.linalg.norm(A, axis=0)
    An = A / np.where(nrm > 0, nrm, 1.0)
    lam, V = np.linalg.eigh(An.T @ An)
    ok = lam > RANK_RCOND * max(float(lam[-1]), 1e-300)
    dead = np.sum(V[:, ~ok] ** 2, axis=1) > 1e-12
    vif = np.sum(V[:, ok] ** 2 / lam[ok], axis=1)
    return np.where(dead | (nrm == 0), math.inf, vif)


def _fmt_vif(v):
    return "infinite" if not math.isfinite(v) else f"{v:.3g}"


# ---- the diagnosis ----------------------------------------------------------------------------------

STOPPED = ("inconsistent", "insufficient_excitation")  # verdicts that name nothing and write no extended.toml
EXIT_CODES = {"inconsistent": 3, "insufficient_excitation": 4}  # of `scdd diagnose` (0: a diagnosis; 2: bad input)


def diagnose(robot_name, data, out=None, quiet=False, plots=True):
    """Run the diagnosis; returns the diagnosis dict (also written to out/diagnosis.json). Data that
    contradict the robot (verdict ``inconsistent``) or a motion that does not excite the menu
    (``insufficient_excitation``) name nothing and write no extended.toml; ``message`` says why."""
    t0 = time.perf_counter()
    ctx = {}
    try:
        return _diagnose(robot_name, data, out, quiet, plots, t0, ctx)
    except _Verdict as v:
        return _stopped(v, ctx, out, quiet, t0)


def _stopped(v, ctx, out, quiet, t0):
    desc, m = ctx["desc"], ctx["m"]
    data = dict(source=m.source, samples=len(m), rate_hz=m.rate)
    data.update(ctx.get("data", {}))
    result = dict(effect=v.verdict, verdict=[v.verdict], message=v.message, effects=[], parameters={}, uncertainty={},
                  confidence=None, evidence=v.message, unexplained=[], candidates=[], kinematic=None,
                  notes=ctx.get("notes", []), checks=v.checks, metric=METRIC, error_before=None, error_after=None,
                  gain=0.0, gain_rms=0.0, data=data, seconds=time.perf_counter() - t0)
    text = (f"scdd diagnose {desc.name}: {m.source}\n  {len(m)} samples at {m.rate:.0f} Hz\n"
            f"  verdict: {v.verdict}   (nothing named, no extended.toml)\n  {v.message}\n"
            + "".join(f"  note: {n}\n" for n in result["notes"]))
    if out:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        stale = out / "extended.toml"  # an earlier run's model is not this data's
        if stale.is_file() and not stale.is_symlink() and stale.read_text(errors="replace").startswith("# "):
            if "extended by scdd diagnose" in stale.read_text(errors="replace").splitlines()[0]:
                stale.unlink()
        outputs.write_text(out / "diagnosis.json", json.dumps(result, indent=1))
        outputs.write_text(out / "report.txt", text)
    if not quiet:
        print(text, end="")
    return result


def _diagnose(robot_name, data, out, quiet, plots, t0, ctx):
    say = lambda msg: _progress(quiet, f"{msg} ({time.perf_counter() - t0:.1f} s)")  # noqa: E731
    desc, m, notes = _load_checked(robot_name, data, ctx)
    sens = sensor_noise(m)
    robot = Robot(desc)
    # ---- kinematic channel
    kin_effects, kin_out = [], None
    if m.ee is None:
        notes.append("the tip (platform) channel is missing: kinematic errors (encoder offsets, base positions, "
                     "link lengths) cannot be checked; the dynamic diagnosis assumes the nominal geometry")
    else:
        say("kinematic channel")
        kin_effects, kin_out = _kinematic_channel(desc, robot, m, sens, say)
    # ---- the corrected geometry for the dynamics
    geo = _corrected_geometry(desc, robot, m, kin_effects)
    # ---- dynamic channel
    say("states and inverse model")
    d = _dynamic_states(desc, geo, m, sens, say, ctx)
    # ---- does the torque cause the motion, and does the motion excite the menu?
    checks = _check_data(desc, d)
    chosen, final, table, par_eng, chi_nom = _dynamic_selection(geo.desc_k, robot, d, say)
    dyn_effects = []
    for e in chosen:
        par, unc, _, _, _ = _dyn_parameters(geo.desc_k, final, e, par_eng)
        drop = d.eng.fit([x for x in chosen if x != e], d.fit).chi2
        dyn_effects.append(dict(effect=e, parameters=par, uncertainty=unc,
                                share=float((drop - final.chi2) / chi_nom), channel="dynamic"))
    say("selection")
    # ---- the extended description and the gain with it on the held-out part
    found = kin_effects + dyn_effects
    found.sort(key=lambda e: -e["share"])
    out = Path(out) if out else None
    x = _extended_model(desc, robot, geo, m, d, found)

    def metric(res):
        return float(np.sqrt(np.mean((res[d.test] / d.sigma) ** 2)))

    before, after = metric(x.res_before), metric(x.res_after)
    # every named effect is withheld when the extended model does not beat nominal on the held-out part
    worse = []
    if dyn_effects and not after < before:
        worse.append(f"dynamic channel {after:.3g} after, {before:.3g} before")
    if kin_effects and not kin_out["error_after"] < kin_out["error_before"]:
        worse.append(f"tip channel {kin_out['error_after']:.3g} after, {kin_out['error_before']:.3g} before")
    if worse:
        raise _Verdict("inconsistent", f"data inconsistent with {desc.name}: the extended model "
                       f"({', '.join(e['effect'] for e in found)}) does not beat the nominal one on the held-out data "
                       f"(RMS in noise levels: {'; '.join(worse)}): what fits the first {FIT_FRACTION:.0%} does not "
                       "hold on the rest", dict(held_out=worse, withheld=[e["effect"] for e in found]))
    if out:
        out.mkdir(parents=True, exist_ok=True)
        outputs.write_text(out / "extended.toml", x.ext_text)
    result = _result(desc, robot, m, sens, d, found, table, kin_out, x, before, after, chi_nom, checks, notes, t0)
    if out:
        outputs.write_text(out / "diagnosis.json", json.dumps(result, indent=1))
        outputs.write_text(out / "report.txt", summary(result, desc))
        if plots:
            say("plots")
            _plots(out, d.prep, x.res_before, x.res_after, d.n_fit, desc, "+".join(result["verdict"]) or "none")
        result["seconds"] = time.perf_counter() - t0
        outputs.write_text(out / "diagnosis.json", json.dumps(result, indent=1))
    if not quiet:
        print(summary(result, desc))
    return result


def _load_checked(robot_name, data, ctx):
    """The description and the data, checked against each other before any cause (the channels
    are the robot's and none is constant): (desc, measured, notes)."""
    desc = _description.load(robot_name)
    if len(desc.idx_e) not in (0, len(desc.chains)) or any(
            sum(j.role == "elastic" for j in c.joints) > 1 for c in desc.chains):
        raise DiagnoseError(f"{desc.source}: diagnose needs at most one elastic coordinate per chain, the one "
                            "its arm-force gauge measures (load the description as written, n_ek = 1)")
    m = data if isinstance(data, _measured.Measured) else _measured.read(data, desc)
    notes = []
    ctx.update(desc=desc, m=m, notes=notes)
    # ---- consistency of the data with the robot, before any cause
    problems, more = _check_channels(m, desc)
    notes += more
    if problems:
        raise _Verdict("inconsistent", f"data inconsistent with {desc.name}: " + "; ".join(problems),
                       dict(channels=problems))
    return desc, m, notes


def _kinematic_channel(desc, robot, m, sens, say):
    """The tip channel (the module's step 2): the geometric effects selected, their parameters and
    the channel's report, (kin_effects, kin_out)."""
    K = Kinematic(desc, robot, m, sens)
    n_eff_k = K.fit_rows.size * K.geo.ee_dims

    def kjudge(f, g):
        _, _, t, C = K.parameters(f, g)
        return _wald(t, C), _wald_threshold(t.size), True

    kcv_cache = {}

    def kcv(groups):
        key = tuple(sorted(groups))
        if key not in kcv_cache:
            kcv_cache[key] = _kcv(list(key))
        return kcv_cache[key]

    def _kcv(groups):
        h = K.fit_rows.size // 2
        a, b = K.fit_rows[:h], K.fit_rows[h:]
        tot = 0.0
        for x, y in ((a, b), (b, a)):  # one Gauss-Newton step on x from the groups' own fit
            f = K.fit(groups, x, about=groups)
            tot += float(np.mean((f["res"][y] / K.sigma[y]) ** 2))
        return math.sqrt(0.5 * tot)

    kchosen, kf, ktable = _select(
        K.geo.groups, lambda g, cov=False, final=False: K.fit(g, K.fit_rows, cov=cov, about=g if final else None),
        lambda f: f["chi2"] + len(f["cols"]) * math.log(n_eff_k), kjudge, kcv, say, "kinematic",
        refine=lambda g: K.fit(g, K.fit_rows, about=g))
    kf = K.fit(kchosen, K.fit_rows, cov=True, about=kchosen)
    chi0 = K.fit([], K.fit_rows)["chi2"]
    kin_effects = []
    for g in kchosen:
        par, unc, _, _ = K.parameters(kf, g)
        rest = [x for x in kchosen if x != g]
        drop = K.fit(rest, K.fit_rows, about=rest)["chi2"]
        kin_effects.append(dict(effect=K.geo.params[K.groups[g][0]].kind, parameters=par, uncertainty=unc,
                                share=float((drop - kf["chi2"]) / chi0), channel="tip"))

    def kmetric(res):
        return float(np.sqrt(np.mean((res[K.test_rows] / K.sigma[K.test_rows]) ** 2)))

    kin_out = dict(error_before=kmetric(K.res0), error_after=kmetric(kf["res"]),
                   gain=_gain(kmetric(K.res0), kmetric(kf["res"])) if kin_effects else 0.0,
                   misfit_before=float(np.sqrt(np.mean((K.res0 / K.sigma) ** 2))),
                   rms_before_m=float(np.sqrt(np.mean(K.res0**2))), rms_after_m=float(np.sqrt(np.mean(kf["res"]**2))),
                   noise_level_m=[float(x) for x in sens["ee"]], samples=int(K.n),
                   candidates=sorted(ktable.values(), key=lambda c: c["score_change"]))
    kin_out["unexplained"] = _unexplained_kin(K, kf)
    return kin_effects, kin_out


def _corrected_geometry(desc, robot, m, kin_effects):
    """The geometry the kinematic channel found, for the dynamics: the encoder offsets (added to
    the readings) and the structural corrections (a corrected description and its robot)."""
    geo_eff = [(e["effect"], e["parameters"]) for e in kin_effects]
    offsets = np.zeros(len(desc.idx_a))
    names_a = [desc.joints[g].name for g in desc.idx_a]
    for e, p in geo_eff:
        if e == "encoder_offset":
            offsets[names_a.index(p["joint"])] += p["offset"]
    struct = [(e, p) for e, p in geo_eff if e != "encoder_offset"]
    desc_k = _effects.describe(desc, struct) if struct else desc
    robot_k = Robot(desc_k) if struct else robot
    m_k = m if not offsets.any() else _measured.Measured(m.source, m.t, m.tau, m.q + offsets, m.ee, m.F)
    return SimpleNamespace(offsets=offsets, struct=struct, desc_k=desc_k, robot_k=robot_k, m_k=m_k)


def _dynamic_states(desc, geo, m, sens, say, ctx):
    """The dynamic channel's states, regressors and noise (the module's steps 1 and 3), the fitting
    and held-out rows and the fitting engine; stops with ``insufficient_excitation`` when the
    joints stand still in too much of the data."""
    robot_k, m_k = geo.robot_k, geo.m_k
    d = SimpleNamespace()
    d.k_gauge = [desc.joints[g].stiffness for g in desc.idx_e]
    d.prep = prep = Prepared(robot_k, m_k, d.k_gauge)
    # the residual's noise: the sensors' noise carried through the pipeline (module step 1)
    rng = np.random.default_rng(12345)
    qn = m_k.q + sens["q"] * rng.standard_normal(m_k.q.shape)
    Fn = m_k.F + sens["F"] * rng.standard_normal(m_k.F.shape) if m_k.F is not None else None
    d.prep_n = prep_n = Prepared(robot_k, _measured.Measured(m.source, m.t, m.tau, qn, m.ee, Fn), d.k_gauge)
    # the measured velocity's sign is uncertain within its noise: Coulomb friction is evaluated with
    # its smoothing widened to it (the expected sign given the measurement), in every model here
    d.eps_eff = _friction_eps(prep, prep_n)
    robot_k.params.friction_eps = d.eps_eff
    d.base_raw, W = prep.needed_raw(with_w=True)
    d.base, d.blocks = _blocks(prep, d.base_raw, W, say)
    d.ripple = Ripple(prep)
    d.noise_raw = prep_n.needed_raw()
    noise = prep.smooth(d.noise_raw) - d.base  # the applied inputs are the same in both
    # where a joint's velocity is within three noise levels of zero (a robot at rest, not a quick
    # reversal) the sign of its Coulomb friction is not resolved by the encoders: those samples
    # (and the filter window around them) are left out of fits and metrics
    d.keep = keep = _resolved(prep, prep_n)
    d.sigma = np.sqrt(np.mean(noise[keep] ** 2, axis=0)) + 1e-300
    d.tau_n = _corr_time(noise[keep] / d.sigma)
    say("noise levels")
    d.n_fit = n_fit = int(FIT_FRACTION * prep.n)
    fit, test = np.arange(n_fit), np.arange(n_fit, prep.n)
    d.fit, d.test = fit, test = fit[keep[fit]], test[keep[test]]
    ctx["data"] = dict(used=prep.n, fit=int(fit.size), held_out=int(test.size), left_out=_left_out(prep, keep))
    if fit.size < 0.25 * n_fit or test.size < 0.15 * (prep.n - n_fit):
        raise _Verdict("insufficient_excitation", f"insufficient excitation: the joints stand still in "
                       f"{1 - keep.mean():.0%} of the data (their velocity is within three noise levels of the encoders "
                       "of zero, where a friction's sign is not resolved): no effect can be identified from it; record "
                       f"a motion that keeps every joint moving, reversing at several speeds (`scdd hil {desc.name} "
                       "--trajectory sines`, or a multi-sine like `scdd synth`'s)", dict(at_rest=float(1 - keep.mean())))
    d.eng = Engine(prep, d.base, d.blocks, d.ripple, d.sigma, d.tau_n)
    return d


def _check_data(desc, d):
    """Does the torque cause the motion, and does the motion excite the menu? The checks' table, or
    the verdict that stops the diagnosis."""
    cause_problems, cause_table = _check_cause(d.prep, d.base, d.sigma, d.blocks)
    exc_problems, exc_table = _check_excitation(d.eng, d.fit)
    checks = dict(cause=cause_table, excitation=exc_table, vif_max=VIF_MAX, cause_min=CAUSE_MIN)
    if cause_problems:
        raise _Verdict("inconsistent", f"data inconsistent with {desc.name}: " + "; ".join(cause_problems), checks)
    if exc_problems:
        raise _Verdict("insufficient_excitation", "insufficient excitation: these parameters cannot be identified "
                       "from this motion, their regressors are (nearly) combinations of others of their effect: "
                       + "; ".join(exc_problems) + ". Record a motion that moves every joint both ways at several "
                       f"speeds and accelerations over the workspace (`scdd hil {desc.name} --trajectory sines`, or a "
                       "multi-sine like `scdd synth`'s); a single move one way makes a Coulomb friction and its "
                       "asymmetry the same column", checks)
    return checks


def _dynamic_selection(desc_k, robot, d, say):
    """The dynamic effects selected (the module's step 4), once more at the noise level of the
    fitted model when it carries the sensors' noise with more weight, and the bilinear pair
    relinearized: (chosen, final fit, candidate table, the engine of the parameters, nominal
    chi^2). Updates d's noise level, correlation time and engine."""
    prep, prep_n, fit, keep, base = d.prep, d.prep_n, d.fit, d.keep, d.base
    eng, sigma, tau_n = d.eng, d.sigma, d.tau_n
    n_eff = fit.size * robot.n_ae / tau_n
    cands = [e for e in _effects.DYNAMIC if e in d.blocks or e in ("actuator_gain", "torque_delay", "torque_ripple")]

    # the scale of each row's inputs: the applied commands (actuated rows), the needed spring
    # forces (elastic rows)
    scale = np.sqrt(np.mean(np.where(np.isin(np.arange(robot.n_ae), prep.pos_a)[None, :], prep.target(0.0), base)[fit]
                            ** 2, axis=0)) + 1e-300

    def djudge(f, e):
        _, _, t, C, phys = _dyn_parameters(desc_k, f, e, eng)
        # practically significant: the effect changes some row's needed inputs by PRACTICAL of
        # their scale (a statistically clear 1e-5 N on a drive that pushes 20 N is not a finding)
        if e == "torque_delay":
            contrib = eng.res0(f.delay) - eng.res0(0.0)
        else:
            sl = f.block_slice(e)
            X = np.concatenate([b.X for b in f.blocks], -1)[..., sl]
            contrib = X @ f.theta[sl]
        size = float(np.max(np.sqrt(np.mean(contrib[fit] ** 2, axis=0)) / scale))
        return _wald(t, C), _wald_threshold(t.size), phys and size >= PRACTICAL

    halves = (fit[: fit.size // 2], fit[fit.size // 2:])
    cv_cache = {}

    def dcv(effects):
        key = tuple(sorted(effects))
        if key not in cv_cache:
            tot = 0.0
            for a, b in (halves, halves[::-1]):
                f = eng.fit(list(effects), a)
                tot += float(np.mean((f.res[b] / sigma) ** 2))
            cv_cache[key] = math.sqrt(0.5 * tot)
        return cv_cache[key]

    chosen, final, table = _select(cands, lambda s, cov=False, final=False: eng.fit(s, fit, cov=cov),
                                   lambda f: eng.score(f, n_eff), djudge, dcv, say, "dynamic")
    if any(e in chosen for e in NOISE_CARRIERS):
        # the noise level is that of the model being fitted: friction, a heavier tool or a stiffer
        # spring carry the encoders' and gauges' noise with more weight than the nominal model
        r1, _ = _fitted_robot(desc_k, eng, eng.fit(chosen, fit), d.eps_eff)
        noise1 = prep.smooth(prep_n.needed_raw(r1) - prep.needed_raw(r1))
        sigma1 = np.sqrt(np.mean(noise1[keep] ** 2, axis=0)) + 1e-300
        if np.max(sigma1 / sigma) > 1.1:
            say("noise levels of the fitted model")
            sigma, tau_n = sigma1, _corr_time(noise1[keep] / sigma1)
            n_eff = fit.size * robot.n_ae / tau_n
            eng = Engine(prep, base, d.blocks, d.ripple, sigma, tau_n)
            cv_cache.clear()
            chosen, final, table = _select(cands, lambda s, cov=False, final=False: eng.fit(s, fit, cov=cov),
                                           lambda f: eng.score(f, n_eff), djudge, dcv, say, "dynamic")
    d.eng, d.sigma, d.tau_n = eng, sigma, tau_n
    chi_nom = eng.fit([], fit).chi2
    par_eng = eng
    if all(e in chosen for e in BILINEAR):
        say("relinearizing " + " x ".join(BILINEAR))
        for _ in range(2):
            par_eng = _relinearize(prep, desc_k, par_eng, chosen, par_eng.fit(chosen, fit), d.eps_eff)
        final = par_eng.fit(chosen, fit, cov=True)
    return chosen, final, table, par_eng, chi_nom


def _extended_model(desc, robot, geo, m, d, found):
    """The extended description of the named effects (its text, written once the held-out data
    confirm it), the residuals before (the nominal model on the data as measured) and after (the
    extended model), and where a misfit stays unexplained in the dynamic channel."""
    import tomllib

    prep, prep_n, robot_k = d.prep, d.prep_n, geo.robot_k
    x = SimpleNamespace()
    x.ext_text = extended_toml(desc, [(e["effect"], e["parameters"]) for e in found])
    # written below, once the held-out data confirm it (the file is this text: loading either is the same)
    x.ext_desc = ext_desc = _description.parse(tomllib.loads(x.ext_text), desc.source)
    ext = Robot(ext_desc) if found else robot_k
    ext.params.friction_eps = d.eps_eff  # evaluated on measured velocities like the fits (the file keeps its own)
    # the states are the corrected ones already (geometry and calibration as in ext_desc)
    raw_x = prep.needed_raw(ext) if ext is not robot_k else d.base_raw
    raw_xn = prep_n.needed_raw(ext) if ext is not robot_k else d.noise_raw
    needed_x = prep.smooth(raw_x) if ext is not robot_k else d.base
    x.res_after = prep.residual(needed_x, ext_desc.torque_delay)
    # the extended model's own noise level: the same second draw of sensor noise through it (a
    # stiffer spring or a heavier tool carries the gauge and encoder noise with more weight)
    sigma_x = d.sigma if ext is robot_k else np.sqrt(np.mean((prep.smooth(raw_xn) - needed_x)[d.keep] ** 2,
                                                             axis=0)) + 1e-300
    x.dyn_unexp = _unexplained_dyn(prep, x.res_after, prep.residual(d.base), sigma_x, d.tau_n, d.fit, desc)
    f_motion = _motion_band(m)
    x.spectral = dict(band_hz=[f_motion, 0.5 * m.rate], samples=int(raw_x.shape[0]), searched=x.dyn_unexp is None,
                      rule=SPECTRAL_RULE)
    if x.dyn_unexp is None:  # narrow-band misfit above the motion band, which the main filter hides
        x.dyn_unexp = _unexplained_spectral(prep, raw_x, raw_xn, ext_desc.torque_delay, desc, f_motion)
    # before: the nominal model on the data as measured (command units, like after)
    if geo.struct or geo.offsets.any():
        robot.params.friction_eps = d.eps_eff
        prep_0 = Prepared(robot, m, d.k_gauge)
        x.res_before = prep_0.residual(prep_0.needed())
    else:
        x.res_before = prep.residual(d.base)
    return x


def _result(desc, robot, m, sens, d, found, table, kin_out, x, before, after, chi_nom, checks, notes, t0):
    """The diagnosis dict (diagnosis.json)."""
    unexplained = [u for u in (x.dyn_unexp, kin_out["unexplained"] if kin_out else None) if u]
    verdict = [e["effect"] for e in found] + (["unexplained"] if unexplained else [])
    effect = found[0]["effect"] if found else ("unexplained" if unexplained else "none")
    gain = _gain(before, after) if found else 0.0
    candidates = sorted(table.values(), key=lambda c: c["score_change"])
    evidence = _evidence(found, candidates, unexplained, before, chi_nom, d.fit.size * robot.n_ae, kin_out)
    confidence = _confidence([candidates, kin_out["candidates"] if kin_out else []])
    prep, fit, test = d.prep, d.fit, d.test
    return dict(effect=effect, verdict=verdict, effects=found,
                parameters=found[0]["parameters"] if found else {},
                uncertainty=found[0]["uncertainty"] if found else {},
                confidence=confidence, evidence=evidence, unexplained=unexplained,
                candidates=candidates, kinematic=kin_out, notes=notes,
                metric=METRIC, error_before=before, error_after=after, gain=gain,
                gain_rms=1.0 - after / before if found else 0.0,
                data=dict(source=m.source, samples=len(m), rate_hz=m.rate, used=prep.n, fit=int(fit.size),
                          held_out=int(test.size), window_samples=prep.window, correlation_time=d.tau_n,
                          left_out=_left_out(prep, d.keep), spectral=x.spectral),
                checks=checks,
                noise_level=dict(zip([desc.joints[g].name for g in robot.idx_ae], map(float, d.sigma))),
                sensor_noise=dict(encoders=[float(v) for v in sens["q"]],
                                  gauges=[float(v) for v in sens["F"]] if sens["F"] is not None else None,
                                  tip=[float(v) for v in sens["ee"]] if sens["ee"] is not None else None),
                seconds=time.perf_counter() - t0)


# ---- unexplained misfit ----------------------------------------------------------------------------

def _phi(x):
    return 0.5 * (1.0 + math.erf(x / math.sqrt(2.0)))


def _spectrum_peak(x, dt):
    """Peak frequency of x (Hann-windowed periodogram) and the band around it above a quarter of
    the peak's power."""
    x = x - x.mean()
    P = np.abs(np.fft.rfft(x * np.hanning(x.size))) ** 2
    f = np.fft.rfftfreq(x.size, dt)
    k = 1 + int(np.argmax(P[1:]))
    lo = k
    while lo > 1 and P[lo - 1] > P[k] / 4:
        lo -= 1
    hi = k
    while hi < P.size - 1 and P[hi + 1] > P[k] / 4:
        hi += 1
    return float(f[k]), [float(f[lo]), float(f[hi])]


def _corr(x, s):
    s = s - s.mean()
    x = x - x.mean()
    d = math.sqrt(float(s @ s) * float(x @ x))
    return float(x @ s) / d if d > 0 else 0.0


def _best_signal(x, t, peak, signals):
    """The measured signal the residual x correlates with best: each signal, each signal beyond a
    level (saturation, dead zone), and time (a sinusoid at the residual's spectral peak)."""
    tone = np.column_stack([np.sin(2 * np.pi * peak * t), np.cos(2 * np.pi * peak * t)])
    coef = np.linalg.lstsq(tone, x - x.mean(), rcond=None)[0]
    best = ("time", f"an oscillation at {peak:.1f} Hz", abs(_corr(x, tone @ coef)))
    for name, s in signals:
        c = _corr(x, s)
        if abs(c) > abs(best[2]):
            best = (name.split()[0], name, c)
        for qlev in (0.5, 0.7, 0.8, 0.9, 0.95):
            lev = float(np.quantile(np.abs(s), qlev))
            z = np.sign(s) * np.maximum(np.abs(s) - lev, 0.0)
            if np.any(z):
                c = _corr(x, z)
                if abs(c) > abs(best[2]) + 0.05:  # a level must add to the plain signal to be named
                    best = (name.split()[0], f"{name} beyond +-{lev:.3g} (saturation or dead zone)", c)
    return dict(signal=best[0], description=best[1], correlation=float(best[2]))


def _friction_eps(prep, prep_n):
    """The Coulomb smoothing for measured velocities: sqrt(eps^2 + 2 sigma_v^2) (the smoothed sign
    v / sqrt(v^2 + e^2) then follows the expected sign of the true velocity given the measured one),
    sigma_v the median velocity noise of the joints that may have friction."""
    d = prep.robot.desc
    gv = list(d.idx_a) + list(d.idx_p)
    sv = float(np.median(np.std(prep_n._QD[:, gv] - prep._QD[:, gv], axis=0)))
    eps = float(prep.robot.params.friction_eps)
    return math.sqrt(eps * eps + 2.0 * sv * sv)


def _resolved(prep, prep_n, z=3.0):
    """Used samples whose main filter window holds at most 25% of fine samples at which one drive
    moves slower than z times its velocity noise (the second noise draw's difference): there the
    sign of its Coulomb friction is not resolved (a robot at rest or creeping; a reversal passes
    through zero in a few milliseconds)."""
    d = prep.robot.desc
    gv = list(d.idx_a)  # the drives: at rest, the robot is (the passive joints only pass through zero)
    sv = np.std(prep_n._QD[:, gv] - prep._QD[:, gv], axis=0)
    v = np.abs(prep._QD[:, gv])
    # a drive that barely turns has no resolvable friction sign anywhere; one that moves in 1% of the
    # data does (the 99th percentile: the loop's reference move, 0.3 s of motion and then rest, is a
    # drive at rest most of the time, which the median took for one that never turns once the
    # encoders are noisy: 1.2e-3 rad/s median against 10 z x 1.6e-3 of velocity noise)
    moving = np.quantile(v, 0.99, axis=0) > 10 * z * sv
    if not moving.any():
        return np.ones(prep.n, bool)
    amb = (v[:, moving] < z * sv[moving]).astype(float)
    hw = prep._w.size // 2
    # a reversal passes through zero in a few milliseconds (a small share of the window); a joint
    # at rest, or creeping, fills it: a window is left out when one joint is unresolved in a
    # quarter of it
    share = np.stack([np.convolve(c, np.ones(2 * hw + 1) / (2 * hw + 1), "same") for c in amb.T], 1)
    return ~(share.max(axis=1)[prep._sel] > 0.25)


# effects whose regressors depend on each other's parameters: a payload's weight under a tilted
# gravity (the linear fit misses the product of the two)
PRACTICAL = 0.01  # an effect must change some row's inputs by 1% of their RMS to be named
BILINEAR = ("payload", "gravity_tilt")
NOISE_CARRIERS = ("friction_active", "friction_passive", "payload", "stiffness")


def _relinearize(prep, desc, eng, chosen, f, eps):
    """One Gauss-Newton step of the joint fit: the regressors of the linear blocks recomputed with
    their current estimates in the model, the base shifted so that the parameters keep their
    meaning (offsets from nominal). Returns the new engine."""
    r1, th = _fitted_robot(desc, eng, f, eps)
    base_raw1, W1 = prep.needed_raw(r1, with_w=True)
    robot0, prep.robot = prep.robot, r1
    try:
        base1, blocks1 = _blocks(prep, base_raw1, W1, lambda msg: None)
    finally:
        prep.robot = robot0
    # the residual at the estimate minus the linear part it already holds: base + X theta stays the
    # model's residual, with X the regressors at the estimate
    shift = sum(blocks1[e].X @ t for e, t in th.items())
    return Engine(prep, base1 - shift, blocks1, eng.ripple, eng.sigma, eng.tau)


def _fitted_robot(desc, eng, f, eps):
    """A robot of ``desc`` with the fit's linear-block estimates in its parameters, and them."""
    r1 = Robot(desc)
    r1.params.friction_eps = eps
    lin = [b for b in f.blocks if b.effect in eng.blocks]
    th = {b.effect: f.theta[f.block_slice(b.effect)] for b in lin}
    d = desc
    for e, t in th.items():
        blk = eng.blocks[e]
        for name, v in zip(blk.names, t):
            if e in ("friction_active", "friction_passive"):
                kind, jn = name.split("[")
                g = [j.name for j in d.joints].index(jn[:-1])
                arr = {"coulomb": r1.params.coulomb, "viscous": r1.params.viscous,
                       "asymmetry": r1.params.coulomb_asymmetry}[kind]
                arr[g] += v
            elif e == "payload":
                kind, i = _effects.payload_target(d)
                if kind == "platform":
                    r1.params.platform_mass += v
                else:
                    r1.params.tip_mass[i] += v
            elif e == "stiffness":
                g = [j.name for j in d.joints].index(name[len("stiffness["):-1])
                r1.params.stiffness[g] += v
        if e == "gravity_tilt":
            e1, e2 = _effects.perp_basis(np.array(d.gravity))
            for c in range(3):
                r1.params.gravity[c] += t[0] * e1[c] + t[1] * e2[c]
    return r1, th


def _gain(before, after):
    """The share of the nominal model's error above the noise floor (RMS 1 in noise units) that the
    extended model removes: 1 - sqrt(after^2 - 1) / sqrt(before^2 - 1) (no model removes the noise)."""
    ex_b = math.sqrt(max(before * before - 1.0, 1e-12))
    ex_a = math.sqrt(max(after * after - 1.0, 0.0))
    return float(1.0 - min(ex_a / ex_b, 1.0))


def _unexplained_dyn(prep, res, res_nominal, sigma, tau, fit, desc):
    """Where the extended model's residual res (in units of its own noise level sigma) stays
    significantly above the noise, or None."""
    ms = np.mean((res[fit] / sigma) ** 2, axis=0)
    ms0 = np.mean((res_nominal[fit] / sigma) ** 2, axis=0)
    thr = max(UNEXPLAINED_RATIO, 1.0 + 5.0 * math.sqrt(2.0 * tau / fit.size))
    # significant against the noise, and a share of the nominal misfit (the filters' and the
    # linearization's own error grows with the effects the model explains)
    rows = [k for k in range(ms.size) if ms[k] > thr and ms[k] - 1.0 > UNEXPLAINED_SHARE * (ms0[k] - 1.0)]
    if not rows:
        return None
    names = [desc.joints[g].name for g in prep.robot.idx_ae]
    k = max(rows, key=lambda r: ms[r])
    x = res[:, k] / sigma[k]
    peak, band = _spectrum_peak(x, float(prep.t[1] - prep.t[0]))
    act = [desc.joints[g].name for g in desc.idx_a]
    cmd = prep.tau_applied()
    sig = []
    for a, pa in enumerate(prep.pos_a):
        sig += [(f"velocity {act[a]}", prep.v[:, pa]), (f"acceleration {act[a]}", prep.a[:, pa]),
                (f"position {act[a]}", prep.y[:, pa]), (f"command {act[a]}", cmd[:, a])]
    best = _best_signal(x, prep.t, peak, sig)
    return dict(channel="dynamic", rows=[names[r] for r in rows], misfit=[float(math.sqrt(ms[r])) for r in rows],
                threshold=float(math.sqrt(thr)), peak_hz=peak, band_hz=band, **best)


def _motion_band(m):
    """The motion band's upper end: where 99.9% of the actuated positions' power lies, times three
    (harmonics)."""
    Pq = sum(np.abs(np.fft.rfft((c - c.mean()) * np.hanning(len(c)))) ** 2 for c in m.q.T)
    fq = np.fft.rfftfreq(len(m), 1.0 / m.rate)
    cum = np.cumsum(Pq) / max(float(np.sum(Pq)), 1e-300)
    return 3.0 * float(fq[min(int(np.searchsorted(cum, 0.999)), fq.size - 1)])


def _left_out(prep, keep):
    """How many samples the fits and metrics do not use, and why."""
    m = prep.m
    hf = (len(m) - prep._Y.shape[0]) // 2
    hw = prep._w.size // 2
    edges = 2 * (hf + hw)
    stride = max(1, int(round(STRIDE_S * m.rate)))
    at_rest = int(np.sum(~keep))
    return dict(filter_edges=edges, between_used=len(m) - edges - prep.n, at_rest=at_rest,
                reason=f"{hf + hw} samples at each end are the filters' margins ({WINDOW_FINE} s and {WINDOW_S} s "
                       f"windows); of the smoothed series every {stride}th sample is used ({STRIDE_S * 1e3:g} ms: it is "
                       f"smooth over the {WINDOW_S} s window; the spectral search takes every sample); {at_rest} used "
                       "samples lie where a drive is at rest or creeping (its velocity within three noise levels of "
                       "zero: the Coulomb friction's sign is not resolved) and are left out of the fits and metrics")


SPECTRAL_RULE = ("a line of the extended model's residual at every sample, from three times the motion band up to the "
                 f"Nyquist frequency, with {SPECTRAL_RATIO:g} times the power of the noise there (the second noise draw "
                 f"through the same model, averaged over {SPECTRAL_BINS} bins); above {SPECTRAL_FMAX:g} of the sample "
                 "rate, where the light state filter attenuates the motion and the controller's reaction to the "
                 "encoder noise fills the command's high band, also that many times the median of the residual's own "
                 f"power over the {SPECTRAL_BINS} bins around it")


def _unexplained_spectral(prep, raw, raw_noisy, delay, desc, f_motion):
    """A spectral line of the extended model's residual at the full rate (fine states, the command
    held for one sample) above the motion band up to the Nyquist frequency (SPECTRAL_RULE)."""
    m, T = prep.m, prep.T
    n = raw.shape[0]
    hf = (len(m) - n) // 2
    x = np.arange(len(m), dtype=float)
    src = np.arange(n) + hf - 0.5 - delay / T
    res = raw.copy()
    for a, pa in enumerate(prep.pos_a):
        res[:, pa] -= np.interp(src, x, m.tau[:, a])
    noise = raw_noisy - raw
    f = np.fft.rfftfreq(n, T)
    high = f >= SPECTRAL_FMAX * m.rate
    # up to the Nyquist frequency, its own bin left out (a real signal's power there is folded)
    band = (f > f_motion) & (f < f[-1] - 0.5 / (n * T))
    win = np.hanning(n)
    best = None
    half = SPECTRAL_BINS // 2
    for row in range(res.shape[1]):
        P = np.abs(np.fft.rfft(res[:, row] * win)) ** 2
        Pn = np.convolve(np.abs(np.fft.rfft(noise[:, row] * win)) ** 2, np.ones(SPECTRAL_BINS) / SPECTRAL_BINS, "same")
        # the residual's own background: the median power of the bins around (a line is a few bins)
        Pp = np.pad(P, half, mode="edge")
        Pm = np.median(np.lib.stride_tricks.sliding_window_view(Pp, SPECTRAL_BINS), axis=1)
        ref = np.where(high, np.maximum(Pn, Pm), Pn)
        R = np.where(band, P / (ref + 1e-300), 0.0)
        k = int(np.argmax(R))
        if R[k] > SPECTRAL_RATIO and (best is None or R[k] > best[0]):
            best = (R[k], row, float(f[k]))
    if best is None:
        return None
    ratio, row, peak = best
    t = m.t[hf:hf + n]
    tone = np.column_stack([np.sin(2 * np.pi * peak * t), np.cos(2 * np.pi * peak * t)])
    coef = np.linalg.lstsq(tone, res[:, row] - res[:, row].mean(), rcond=None)[0]
    g = prep.robot.idx_ae[row]
    unit = "N m" if desc.joints[g].type == "revolute" else "N"
    return dict(channel="dynamic", rows=[desc.joints[g].name], misfit=[float(math.sqrt(ratio))],
                threshold=float(math.sqrt(SPECTRAL_RATIO)), peak_hz=peak, band_hz=[peak - 1 / (n * T), peak + 1 / (n * T)],
                signal="time", description=f"an oscillation of {math.hypot(*coef):.3g} {unit} at {peak:.2f} Hz "
                f"(above the motion band, {f_motion:.1f} Hz; power {ratio:.0f} times the noise's there)",
                correlation=float(_corr(res[:, row], tone @ coef)))


def _unexplained_kin(K, kf):
    res = kf["res"] / K.sigma
    ms = np.mean(res[K.fit_rows] ** 2, axis=0)
    thr = max(UNEXPLAINED_RATIO, 1.0 + 5.0 * math.sqrt(2.0 / K.fit_rows.size))
    rows = [k for k in range(ms.size) if ms[k] > thr]
    if not rows:
        return None
    k = max(rows, key=lambda r: ms[r])
    t = K.t
    desc = K.geo.desc
    peak, band = _spectrum_peak(res[:, k], float(t[1] - t[0]))
    sig = [(f"position {desc.joints[g].name}", K.Q0[:, g]) for g in desc.idx_a]
    best = _best_signal(res[:, k], t, peak, sig)
    return dict(channel="tip", rows=["xyz"[r] for r in rows], misfit=[float(math.sqrt(ms[r])) for r in rows],
                threshold=float(math.sqrt(thr)), peak_hz=peak, band_hz=band, **best)


def _confidence(tables):
    """How far the verdict is from the lines it had to cross, as a probability. A candidate's
    evidence is Phi(sqrt(W) - sqrt(W_3se)) (W its Wald statistic) if it also lowers the criterion
    and is physical, else 0. Named effects: the smallest evidence among them; nothing named: one
    minus the largest evidence among the candidates of the first step."""
    cands = [c for t in tables for c in t]

    def ev(c):
        if c["score_change"] >= 0 or not c["physical"]:
            return 0.0
        rel = 1.0 if c["cv_gain"] is None else min(1.0, max(c["cv_gain"], 0.0) / REL_MIN)
        return rel * _phi(math.sqrt(c["wald"]) - math.sqrt(c["wald_threshold"]))

    named = [c for c in cands if c["named"]]
    if named:
        return float(min(_phi(math.sqrt(c["wald"]) - math.sqrt(c["wald_threshold"])) for c in named))
    first = [ev(c) for c in cands if c["step"] == 1]
    return float(1.0 - max(first)) if first else 1.0


def _evidence(found, candidates, unexplained, before, chi_nom, n_rows, kin):
    parts = []
    if found:
        for e in found:
            parts.append(f"{e['effect']} removes {e['share']:.1%} of the nominal misfit ({e['channel']} channel)")
    else:
        top = candidates[0] if candidates else None
        parts.append("no effect of the menu is significant" + (
            f" (strongest candidate {top['effect']}: Wald {top['wald']:.1f} against {top['wald_threshold']:.1f} "
            f"for three standard errors{'' if top['physical'] else ', not physical'})" if top else ""))
    parts.append(f"nominal misfit {math.sqrt(chi_nom / n_rows):.2f} noise levels on the fitting part")
    for u in unexplained:
        parts.append(f"unexplained misfit in the {u['channel']} channel ({', '.join(u['rows'])}: "
                     f"{max(u['misfit']):.2f} noise levels, peak {u['peak_hz']:.1f} Hz), correlates best with "
                     f"{u['description']} (r = {u['correlation']:.2f})")
    if kin:
        parts.append(f"tip channel: {kin['misfit_before']:.2f} noise levels before, "
                     f"{kin['rms_before_m'] * 1e3:.3f} mm RMS -> {kin['rms_after_m'] * 1e3:.3f} mm")
    return "; ".join(parts)


# ---- the extended description ------------------------------------------------------------------------

def extended_toml(desc, found) -> str:
    """The description's own file (comments, order and layout kept) with every named effect:
    [(effect, parameters), ...]."""
    import tomlkit

    text = Path(desc.source).read_text()
    doc = tomlkit.parse(text)
    chains = doc["chain"]
    where = {j["name"]: j for c in chains for j in c["joint"]}
    chain_by = {c["name"]: c for c in chains}

    def inline(**kw):
        t = tomlkit.inline_table()
        t.update(kw)
        return t

    for effect, p in found:
        if effect in ("friction_active", "friction_passive"):
            for n, c, v, a in zip(p["joints"], p["coulomb"], p["viscous"], p["asymmetry"]):
                j = where[n]
                cc = max(0.0, float(j.get("coulomb", 0.0)) + c)
                j["coulomb"] = cc
                j["viscous"] = max(0.0, float(j.get("viscous", 0.0)) + v)
                if hasattr(desc.joints[0], "coulomb_asymmetry"):
                    j["coulomb_asymmetry"] = float(np.clip(float(j.get("coulomb_asymmetry", 0.0)) + a, -cc, cc))
        elif effect == "payload":
            kind, i = _effects.payload_target(desc)
            if kind == "platform":
                doc["platform"]["mass"] = float(doc["platform"]["mass"]) + p["mass"]
            else:
                ch = chain_by[desc.chains[i].name]
                ch["tip_mass"] = max(0.0, float(ch.get("tip_mass", 0.0)) + p["mass"])
        elif effect == "stiffness":
            for n, k in zip(p["joints"], p["stiffness"]):
                where[n]["stiffness"] = k
        elif effect == "actuator_gain":
            doc.setdefault("actuation", tomlkit.table())["gain"] = p["gain"]
        elif effect == "torque_delay":
            doc.setdefault("actuation", tomlkit.table())["delay"] = max(0.0, p["delay"])
        elif effect == "gravity_tilt":
            doc["robot"]["gravity"] = p["gravity"]
        elif effect == "torque_ripple":
            for n, A, N, ph in zip(p["joints"], p["amplitude"], p["periods"], p["phase"]):
                where[n]["ripple"] = inline(amplitude=A, periods=N, phase=ph)
        elif effect == "encoder_offset":
            cal = doc.setdefault("calibration", tomlkit.table())
            off = cal.setdefault("encoder_offset", tomlkit.inline_table())
            off[p["joint"]] = float(off.get(p["joint"], 0.0)) + p["offset"]
        elif effect == "base_position":
            ch = chain_by[p["chain"]]
            base = ch.setdefault("base", inline(xyz=[0.0, 0.0, 0.0]))
            xyz = [float(x) for x in base.get("xyz", [0.0, 0.0, 0.0])]
            base["xyz"] = [a + b for a, b in zip(xyz, p["offset"])]
        elif effect == "link_length":
            ci, slot, v = _effects.link_vector(desc, p["joint"])
            nv = [float(x) for x in v * (1.0 + p["delta"] / np.linalg.norm(v))]
            ch = chains[ci]
            if slot < 0:
                ch["tip"] = nv
            else:
                ch["joint"][slot]["xyz"] = nv
    names = ", ".join(e for e, _ in found) or "none (the nominal model explains the data)"
    head = f"# {desc.name} extended by scdd diagnose: {names}\n# from {outputs.comment_safe(desc.source)}\n"
    return head + tomlkit.dumps(doc)
def _fmt(v, u=None):
    if isinstance(v, list) and v and isinstance(v[0], float):
        return f"{[round(x, 6) for x in v]}" + (f" +- {[float(f'{x:.2g}') for x in u]}" if u else "")
    if isinstance(v, float):
        return f"{v:.6g}" + (f" +- {u:.2g}" if u else "")
    return str(v)


def summary(r, desc) -> str:
    lines = [f"scdd diagnose {desc.name}: {r['data']['source']}",
             f"  {r['data']['samples']} samples at {r['data']['rate_hz']:.0f} Hz; {r['data']['used']} used "
             f"({r['data']['fit']} fitting, {r['data']['held_out']} held out)",
             f"  left out: {r['data']['left_out']['reason']}",
             f"  spectral search for oscillations: {r['data']['spectral']['band_hz'][0]:.1f} to "
             f"{r['data']['spectral']['band_hz'][1]:.1f} Hz (the Nyquist frequency) over {r['data']['spectral']['samples']} "
             f"samples" + ("" if r['data']['spectral']['searched'] else " (not needed: the misfit is unexplained already)"),
             f"  verdict: {' + '.join(r['verdict']) or 'none'}   (effect {r['effect']}, confidence {r['confidence']:.2f})"]
    for e in r["effects"]:
        lines.append(f"  {e['effect']} ({e['channel']} channel, share {e['share']:.1%} of the nominal misfit)")
        for k, v in e["parameters"].items():
            lines.append(f"    {k} = {_fmt(v, e['uncertainty'].get(k))}")
    for u in r["unexplained"]:
        lines.append(f"  unexplained: {u['channel']} channel, rows {', '.join(u['rows'])} "
                     f"({', '.join(f'{x:.2f}' for x in u['misfit'])} noise levels, over {u['threshold']:.2f}); "
                     f"spectral peak {u['peak_hz']:.1f} Hz (band {u['band_hz'][0]:.1f} to {u['band_hz'][1]:.1f} Hz); "
                     f"correlates best with {u['description']} (r = {u['correlation']:.2f})")
    for n in r["notes"]:
        lines.append(f"  note: {n}")
    lines.append(f"  evidence: {r['evidence']}")
    lines.append("  dynamic candidates (BIC change when added, Wald statistic / threshold for 3 standard errors):")
    for c in r["candidates"]:
        lines.append(f"    {c['effect']:17s} {c['score_change']:12.1f}  {c['wald']:10.1f} / {c['wald_threshold']:5.1f}"
                     f"{'' if c['physical'] else '  not physical'}{'  named' if c['named'] else ''}")
    if r["kinematic"]:
        k = r["kinematic"]
        lines.append(f"  tip channel: {k['rms_before_m'] * 1e3:.4f} mm RMS before, {k['rms_after_m'] * 1e3:.4f} mm after "
                     f"(noise {', '.join(f'{x * 1e3:.4f}' for x in k['noise_level_m'])} mm)")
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
    outputs.save_figure(fig, out / "residual_time.png", dpi=90)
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
    outputs.save_figure(fig, out / "residual_vs_signals.png", dpi=90)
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
    outputs.save_figure(fig, out / "residual_spectra.png", dpi=90)
    plt.close(fig)
