"""`scdd synth`: measured data with a hidden effect, for testing `scdd diagnose`.

The plant is the robot of the description (its elastic model) with one effect added; a PD +
feedforward controller (feedforward: the nominal rigid model's inverse dynamics) tracks a random
multi-sine trajectory of the actuated joints at the sample rate; the commands are held for one
sample (zero-order hold). What is recorded is what a real logger sees:

- the commanded inputs, exactly;
- the sensors of the description's [sensors] table (scdd.model.description.Sensors; the defaults
  a typical drive's, as the loop's plant measures): encoder positions quantized (20 bit per turn
  for revolute joints, 0.1 um for prismatic ones) after white noise of one quantum; the tip (point
  closures) or platform centre with noise 1e-5 m; each chain's arm force from its strain gauge, the
  description's nominal stiffness times the true elongation, plus noise 0.5 N and its offset.

``noise_scale`` multiplies every noise (the tests use 10 for a noisy dataset)."""
from __future__ import annotations

import math

import numpy as np

from ..model import description as _description
from . import effects as _effects
from ..runtime import trajectory
from .effects import ALL as EFFECTS_ALL, MENU as EFFECTS, apply, payload_target, tilted_gravity  # noqa: F401
from .measured import Measured
from ..runtime.robot import Robot

# PD gains of the revolute drives (N m/rad, N m s/rad) and of linear drives (N/m, N s/m): stiff
# enough to track, damped within the sample rate (kd T / inertia well below 1)
GAINS = {"five_bar": (200.0, 6.0), "hexa": (80.0, 1.0)}
PRISMATIC_GAINS = (20000.0, 400.0)
# peak of the multi-sine excitation of the revolute drives (rad; linear drives: 0.04 m), inside the
# robot's workspace
AMPLITUDE = {"five_bar": 0.3, "hexa": 0.12}
SUBSTEPS = 20  # plant steps per sample (RK4; h = 50 us at 1 kHz, axial mode w h ~ 0.3)


def end_effector(robot: Robot, q):
    """Tip of the first chain (point closures) or platform centre, world frame."""
    from .measured import end_effector_dims

    nd = end_effector_dims(robot.desc)
    if robot.desc.platform is not None:
        return np.asarray(q[robot.n_j:robot.n_j + 3])[:nd]
    return robot.chain(0, "kinematics", q[robot.slices[0]])["tip"][:nd]


def multisine(rng, n, duration, rate, amp, f_lo=0.3, f_hi=3.5, k=4, ramp=1.0):
    """n random multi-sines (k components each, random frequencies and phases), scaled to peak
    ``amp`` and faded in over ``ramp`` s so that the motion starts at rest; positions, velocities
    and accelerations at the sample times."""
    t = np.arange(int(round(duration * rate)) + 1) / rate
    Q = np.zeros((t.size, n))
    Qd = np.zeros_like(Q)
    Qdd = np.zeros_like(Q)
    s = np.clip(t / ramp, 0, 1)
    w = 10 * s**3 - 15 * s**4 + 6 * s**5
    wd = (30 * s**2 - 60 * s**3 + 30 * s**4) / ramp * (t < ramp)
    wdd = (60 * s - 180 * s**2 + 120 * s**3) / ramp**2 * (t < ramp)
    for j in range(n):
        f = rng.uniform(f_lo, f_hi, k)
        ph = rng.uniform(0, 2 * np.pi, k)
        a = rng.uniform(0.5, 1.0, k)
        a *= amp[j] / a.sum()
        om = 2 * np.pi * f
        x = (a * np.sin(np.outer(t, om) + ph)).sum(1)
        xd = (a * om * np.cos(np.outer(t, om) + ph)).sum(1)
        xdd = -(a * om**2 * np.sin(np.outer(t, om) + ph)).sum(1)
        Q[:, j] = w * x
        Qd[:, j] = wd * x + w * xd
        Qdd[:, j] = wdd * x + 2 * wd * xd + w * xdd
    return t, Q, Qd, Qdd


def _effect_list(effect, params):
    """[(effect, given params or None), ...] from one name, or a list of names or pairs."""
    if isinstance(effect, str):
        return [(effect, params)]
    out = []
    for e in effect:
        out.append((e, None) if isinstance(e, str) else (e[0], e[1]))
    return out


def synth(robot_name, effect="none", params=None, seed=0, duration=8.0, rate=1000.0, noise_scale=1.0,
          gains=None, excitation_scale=1.0):
    """(Measured, truth) for the robot with the hidden effects. ``effect``: one name (its given
    parameters in ``params``) or a list of names or (name, params) pairs, any of
    ``scdd.analysis.effects.ALL``. ``gains``: PD gains (kp, kd) of the revolute actuated joints (N m/rad,
    N m s/rad; default per robot, GAINS) and of the prismatic ones (N/m, N s/m: PRISMATIC_GAINS). ``excitation_scale`` scales the trajectory's
    amplitude, ``noise_scale`` every sensor noise."""
    desc = _description.load(robot_name)
    rng = np.random.default_rng(seed)
    effects = _hidden_effects(desc, effect, params, rng)
    if not (excitation_scale > 0 and math.isfinite(excitation_scale)):
        raise _effects.EffectError(f"--excitation-scale: must be a positive number, "
                                   f"got {_description.plain(excitation_scale)!r}")
    structural = [(e, p) for e, p in effects if e in _effects.STRUCTURAL and e != "encoder_offset"]
    plant = Robot(_effects.describe(desc, structural) if structural else desc)
    for e, p in effects:
        apply(plant, e, p)
    plant.set_baumgarte(("default", 1.0 / (rate * SUBSTEPS)))
    rigid = Robot(desc.rigid())
    n_a = len(desc.idx_a)
    prism = np.array([desc.joints[g].type == "prismatic" for g in desc.idx_a])
    amp = np.where(prism, 0.04, AMPLITUDE.get(desc.name, 0.3)) * excitation_scale
    t, Qa, Qad, Qadd = multisine(rng, n_a, duration, rate, amp)
    home_a = np.array([desc.home[g] for g in desc.idx_a])
    Qa = Qa + home_a
    # feedforward: the nominal rigid model along the desired motion (at the sample times)
    # (each sample's closure solved from the previous one's, all samples' inverse in one C call)
    Q_ff, QD_ff = rigid.assemble_path(Qa, Qad, guess=np.array(rigid.home))
    ff = rigid.inverse_batch(Q_ff, QD_ff, Qadd)
    pos_a = [list(plant.idx_ae).index(g) for g in desc.idx_a]
    q0 = _plant_start(plant, Qa[0], pos_a)
    gains = gains or GAINS.get(desc.name, GAINS["five_bar"])
    pd = (np.where(prism, PRISMATIC_GAINS[0], gains[0]), np.where(prism, PRISMATIC_GAINS[1], gains[1]))
    out_tau, out_q, out_ee, out_F = _closed_loop(plant, desc, dict(effects), t, Qa, Qad, ff, pd, pos_a, q0, rate,
                                                 noise_scale, rng)
    names = "+".join(e for e, _ in effects) or "none"
    m = Measured(f"scdd synth {robot_name} --effect {names} --seed {seed}", t, out_tau, out_q, out_ee,
                 out_F if desc.idx_e else None)
    truth = dict(robot=desc.name, effect=effects[0][0] if len(effects) == 1 else (names if effects else "none"),
                 effects=[dict(effect=e, parameters=p) for e, p in effects],
                 parameters=effects[0][1] if len(effects) == 1 else {}, seed=seed, duration=duration, rate=rate,
                 noise_scale=noise_scale, excitation_scale=excitation_scale)
    return m, truth


def _hidden_effects(desc, effect, params, rng):
    """[(effect, its parameters), ...]: each named effect once, its parameters given or drawn."""
    effects = []
    for e, given in _effect_list(effect, params):
        if e not in EFFECTS_ALL:
            raise _effects.EffectError(f"unknown effect {e!r}; allowed: {', '.join(EFFECTS_ALL)}")
        if e != "none":
            if any(e == x for x, _ in effects):
                raise _effects.EffectError(f"effect {e!r} given twice")
            effects.append((e, _effects.draw(desc, e, rng, given)))
    return effects


def _plant_start(plant, qa0, pos_a):
    """The plant's start: at rest at the first desired position ``qa0``, the springs in their static
    equilibrium (the plant's own holding inputs, so that a hidden effect does not start with a jump)."""
    y0 = np.zeros(plant.n_ae)
    y0[pos_a] = qa0
    q0, qd0 = plant.assemble(y0)
    tau_full = np.zeros(plant.n_ae)
    tau_full[pos_a] = plant.inverse(q0, np.zeros(plant.n_v), np.zeros(plant.n_ae))[pos_a]
    return trajectory.static_equilibrium(plant, q0, tau_full)


def _closed_loop(plant, desc, by, t, Qa, Qad, ff, pd, pos_a, q0, rate, noise_scale, rng):
    """The PD + feedforward loop at the sample rate on the plant with the hidden effects ``by``
    (name -> parameters), ``pd`` the gains (kp, kd) per actuated joint: (commands, encoder
    readings, tip, arm forces) per sample, as a logger records them."""
    joints = desc.joints
    n_a = len(desc.idx_a)
    kp, kd = pd
    sensors = desc.sensors
    quantum = np.array(sensors.encoder_quantum(desc))
    gauge_offset = np.array(sensors.offsets(desc))
    T = 1.0 / rate
    h = T / SUBSTEPS
    delay = by.get("torque_delay", {}).get("delay", 0.0)
    enc_off = np.zeros(n_a)
    if "encoder_offset" in by:
        enc_off[[joints[g].name for g in desc.idx_a].index(by["encoder_offset"]["joint"])] = by["encoder_offset"]["offset"]
    limit = None
    if "torque_limit" in by:  # the amplifier's limit: a fraction of the move's peak input per motor
        limit = by["torque_limit"]["fraction"] * np.max(np.abs(ff), axis=0)
    vib = by.get("vibration")
    if vib:
        vib_k = pos_a[[joints[g].name for g in desc.idx_a].index(vib["joint"])]
    k_nom = np.array([joints[g].stiffness for g in desc.idx_e])
    ndim = 3 if desc.platform is not None or desc.closure.type != "point2d" else 2
    N = t.size
    out_tau, out_q = np.zeros((N, n_a)), np.zeros((N, n_a))
    out_ee, out_F = np.zeros((N, ndim)), np.zeros((N, len(desc.idx_e)))
    q, qd = q0, np.zeros(plant.n_v)
    v_est = np.zeros(n_a)
    q_prev = None
    alpha = math.exp(-2 * math.pi * 100.0 * T)  # velocity estimate: first-order low pass at 100 Hz
    table = np.zeros((SUBSTEPS + 1, plant.n_ae))
    idx_a, idx_e = list(desc.idx_a), list(desc.idx_e)
    steps = np.minimum(np.arange(SUBSTEPS + 1), SUBSTEPS - 1e-6)  # the last row belongs to this sample period
    for k in range(N):
        qa_true = q[idx_a] - enc_off  # what the encoders read: joint = reading + offset
        qm = np.round((qa_true + noise_scale * sensors.encoder_noise * quantum * rng.standard_normal(n_a))
                      / quantum) * quantum
        if q_prev is not None:
            v_est = alpha * v_est + (1 - alpha) * (qm - q_prev) / T
        q_prev = qm
        cmd = ff[k] + kp * (Qa[k] - qm) + kd * (Qad[k] - v_est)
        out_tau[k], out_q[k] = cmd, qm
        out_ee[k] = end_effector(plant, q) + noise_scale * sensors.tip_noise * rng.standard_normal(ndim)
        out_F[k] = (k_nom * q[idx_e] + gauge_offset
                    + noise_scale * sensors.gauge_noise * rng.standard_normal(len(idx_e)))
        if k == N - 1:
            break
        # zero-order hold, late by the hidden delay: the command of sample floor((t - d) / T), at
        # every substep boundary at once
        src = np.clip(np.floor((t[k] + steps * h - delay) / T + 1e-9).astype(int), 0, k)
        table[:, pos_a] = out_tau[src] if limit is None else np.clip(out_tau[src], -limit, limit)
        if vib:
            for j in range(SUBSTEPS + 1):
                table[j, vib_k] += vib["amplitude"] * math.sin(2 * math.pi * vib["frequency"] * (t[k] + j * h)
                                                              + vib["phase"])
        _, Q, QD = plant.simulate(q, qd, table, h, SUBSTEPS, stride=SUBSTEPS)
        q, qd = Q[-1], QD[-1]
    return out_tau, out_q, out_ee, out_F
