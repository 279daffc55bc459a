"""`scdd synth`: measured data with a hidden effect, for testing `scdd diagnose`.

The plant is the robot of the description (its elastic model) with one effect added; a PD +
feedforward controller (feedforward: the nominal rigid model's inverse dynamics) tracks a random
multi-sine trajectory of the actuated joints at the sample rate; the commands are held for one
sample (zero-order hold). What is recorded is what a real logger sees:

- the commanded inputs, exactly;
- encoder positions: quantized (20 bit per turn for revolute joints, 0.1 um for prismatic ones)
  after white noise of one quantum;
- the tip (point closures) or platform centre with noise ``TIP_NOISE``;
- each chain's arm force from its strain gauge: the description's nominal stiffness times the
  true elongation, plus noise ``FORCE_NOISE``.

``noise_scale`` multiplies every noise (the tests use 10 for a noisy dataset)."""
from __future__ import annotations

import math

import numpy as np

from . import description as _description
from . import trajectory
from .measured import Measured
from .robot import Robot

EFFECTS = ("none", "friction_active", "friction_passive", "payload", "stiffness", "actuator_gain",
           "torque_delay", "gravity_tilt")

ENCODER_BITS = 20
PRISMATIC_QUANTUM = 1e-7  # m
TIP_NOISE = 1e-5  # m
FORCE_NOISE = 0.5  # N
SUBSTEPS = 20  # plant steps per sample (RK4; h = 50 us at 1 kHz, axial mode w h ~ 0.3)


def draw_params(desc, effect, rng, given=None):
    """The hidden effect's parameters: drawn in realistic ranges unless given (name -> value)."""
    given = dict(given or {})
    n_a, n_p = len(desc.idx_a), len(desc.idx_p)

    def pick(name, lo, hi, n=None):
        if name in given:
            v = given.pop(name)
            return v if n is None else ([float(v)] * n if np.isscalar(v) else [float(x) for x in v])
        return float(rng.uniform(lo, hi)) if n is None else [float(x) for x in rng.uniform(lo, hi, n)]

    def two_sided(name, lo, hi):  # a factor away from 1 on either side
        if name in given:
            return float(given.pop(name))
        f = rng.uniform(lo, hi)
        return float(f if rng.random() < 0.5 else 1.0 / f)

    if effect == "none":
        p = {}
    elif effect == "friction_active":
        p = dict(coulomb=pick("coulomb", 0.05, 0.3, n_a), viscous=pick("viscous", 0.05, 0.3, n_a))
    elif effect == "friction_passive":
        p = dict(coulomb=pick("coulomb", 0.05, 0.2, n_p), viscous=pick("viscous", 0.03, 0.15, n_p))
    elif effect == "payload":
        p = dict(mass=pick("mass", 0.2, 1.0))
    elif effect == "stiffness":
        p = dict(factor=two_sided("factor", 1.4, 2.0))
    elif effect == "actuator_gain":
        p = dict(gain=two_sided("gain", 1.12, 1.35))
    elif effect == "torque_delay":
        p = dict(delay=pick("delay", 0.002, 0.010))
    elif effect == "gravity_tilt":
        p = dict(angle=pick("angle", math.radians(1.0), math.radians(5.0)),
                 azimuth=pick("azimuth", 0.0, 2 * math.pi))
    else:
        raise ValueError(f"unknown effect {effect!r}; allowed: {', '.join(EFFECTS)}")
    if given:
        raise ValueError(f"effect {effect!r} has no parameter(s) {', '.join(given)}")
    # what the physics allows: finite values, masses and friction >= 0, factors and gains > 0
    bounds = {"coulomb": (0.0, False), "viscous": (0.0, False), "mass": (0.0, False), "delay": (0.0, False),
              "factor": (0.0, True), "gain": (0.0, True)}
    for name, v in p.items():
        vals = np.atleast_1d(np.asarray(v, dtype=float))
        if not np.isfinite(vals).all():
            raise ValueError(f"--param {name}: must be finite, got {v!r}")
        if name in bounds:
            lo, strict = bounds[name]
            if (vals <= lo).any() if strict else (vals < lo).any():
                raise ValueError(f"--param {name}: must be {'>' if strict else '>='} {lo:g}, got {v!r}")
    return p


def _perp_basis(g):
    g = np.asarray(g, float)
    u = g / np.linalg.norm(g)
    a = np.eye(3)[int(np.argmin(np.abs(u)))]
    e1 = np.cross(u, a)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(u, e1)


def tilted_gravity(g, angle, azimuth):
    """g turned by ``angle`` about the horizontal axis at ``azimuth`` (magnitude kept)."""
    g = np.asarray(g, float)
    e1, e2 = _perp_basis(g)
    ax = math.cos(azimuth) * e1 + math.sin(azimuth) * e2
    # Rodrigues
    return g * math.cos(angle) + np.cross(ax, g) * math.sin(angle) + ax * (ax @ g) * (1 - math.cos(angle))


def payload_target(desc):
    """Where a payload rides: the platform (its mass) or the first closure chain's tip mass."""
    return ("platform", None) if desc.platform is not None else ("tip", desc.closure.chains[0])


def apply(robot: Robot, effect, p):
    """Set the effect's parameters in a robot's C parameters (the plant, or an extended model)."""
    d = robot.desc
    if effect == "friction_active":
        for g, c, v in zip(d.idx_a, p["coulomb"], p["viscous"]):
            robot.params.coulomb[g] += c
            robot.params.viscous[g] += v
    elif effect == "friction_passive":
        for g, c, v in zip(d.idx_p, p["coulomb"], p["viscous"]):
            robot.params.coulomb[g] += c
            robot.params.viscous[g] += v
    elif effect == "payload":
        kind, i = payload_target(d)
        if kind == "platform":
            robot.params.platform_mass += p["mass"]
        else:
            robot.params.tip_mass[i] += p["mass"]
    elif effect == "stiffness":
        for g in d.idx_e:
            robot.params.stiffness[g] *= p["factor"]
    elif effect == "actuator_gain":
        for g in d.idx_a:
            robot.params.actuator_gain[g] *= p["gain"]
    elif effect == "gravity_tilt":
        g = tilted_gravity([robot.params.gravity[k] for k in range(3)], p["angle"], p["azimuth"])
        for k in range(3):
            robot.params.gravity[k] = g[k]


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


def synth(robot_name, effect="none", params=None, seed=0, duration=8.0, rate=1000.0, noise_scale=1.0,
          gains=(200.0, 6.0)):
    """(Measured, truth) for the robot with the hidden effect. ``gains``: PD gains per actuated
    joint (N m/rad, N m s/rad; prismatic joints: the same numbers x 1e3 in N/m and N s/m)."""
    desc = _description.load(robot_name)
    if effect not in EFFECTS:
        raise ValueError(f"unknown effect {effect!r}; allowed: {', '.join(EFFECTS)}")
    rng = np.random.default_rng(seed)
    p = draw_params(desc, effect, rng, params)
    plant = Robot(desc)
    apply(plant, effect, p)
    plant.set_baumgarte(("default", 1.0 / (rate * SUBSTEPS)))
    rigid = Robot(desc.rigid())
    joints = desc.joints
    n_a = len(desc.idx_a)
    prism = np.array([joints[g].type == "prismatic" for g in desc.idx_a])
    quantum = np.where(prism, PRISMATIC_QUANTUM, 2 * np.pi / 2**ENCODER_BITS)
    amp = np.where(prism, 0.04, 0.3)
    t, Qa, Qad, Qadd = multisine(rng, n_a, duration, rate, amp)
    home_a = np.array([desc.home[g] for g in desc.idx_a])
    Qa = Qa + home_a
    # feedforward: the nominal rigid model along the desired motion (at the sample times)
    ff = np.zeros((t.size, n_a))
    guess = np.array(rigid.home)
    for k in range(t.size):
        q, qd = rigid.assemble(Qa[k], Qad[k], guess=guess)
        guess = q
        ff[k] = rigid.inverse(q, qd, Qadd[k])
    # plant start: at rest at the first desired position, the springs in their static equilibrium
    # (the plant's own holding inputs, so that a hidden effect does not start with a jump)
    y0 = np.zeros(plant.n_ae)
    pos_a = [list(plant.idx_ae).index(g) for g in desc.idx_a]
    y0[pos_a] = Qa[0]
    q0, qd0 = plant.assemble(y0)
    tau_full = np.zeros(plant.n_ae)
    tau_full[pos_a] = plant.inverse(q0, np.zeros(plant.n_v), np.zeros(plant.n_ae))[pos_a]
    q0 = trajectory.static_equilibrium(plant, q0, tau_full)
    qd0 = np.zeros(plant.n_v)
    kp = np.where(prism, gains[0] * 1e3, gains[0])
    kd = np.where(prism, gains[1] * 1e3, gains[1])
    T = 1.0 / rate
    h = T / SUBSTEPS
    delay = p.get("delay", 0.0)
    k_nom = np.array([joints[g].stiffness for g in desc.idx_e])
    ndim = 3 if desc.platform is not None or desc.closure.type != "point2d" else 2
    N = t.size
    out_tau, out_q = np.zeros((N, n_a)), np.zeros((N, n_a))
    out_ee, out_F = np.zeros((N, ndim)), np.zeros((N, len(desc.idx_e)))
    q, qd = q0, qd0
    v_est = np.zeros(n_a)
    q_prev = None
    alpha = math.exp(-2 * math.pi * 100.0 * T)  # velocity estimate: first-order low pass at 100 Hz
    table = np.zeros((SUBSTEPS + 1, plant.n_ae))
    for k in range(N):
        qa_true = q[desc.idx_a]
        qm = np.round((qa_true + noise_scale * quantum * rng.standard_normal(n_a)) / quantum) * quantum
        if q_prev is not None:
            v_est = alpha * v_est + (1 - alpha) * (qm - q_prev) / T
        q_prev = qm
        cmd = ff[k] + kp * (Qa[k] - qm) + kd * (Qad[k] - v_est)
        out_tau[k], out_q[k] = cmd, qm
        out_ee[k] = end_effector(plant, q) + noise_scale * TIP_NOISE * rng.standard_normal(ndim)
        out_F[k] = k_nom * q[desc.idx_e] + noise_scale * FORCE_NOISE * rng.standard_normal(len(desc.idx_e))
        if k == N - 1:
            break
        # zero-order hold, late by the hidden delay: the command of sample floor((t - d) / T)
        for j in range(SUBSTEPS + 1):
            ts = t[k] + min(j, SUBSTEPS - 1e-6) * h  # the last row belongs to this sample period
            src = int(math.floor((ts - delay) / T + 1e-9))
            table[j, pos_a] = out_tau[min(max(src, 0), k)]
        _, Q, QD = plant.simulate(q, qd, table, h, SUBSTEPS, stride=SUBSTEPS)
        q, qd = Q[-1], QD[-1]
    m = Measured(f"scdd synth {robot_name} --effect {effect} --seed {seed}", t, out_tau, out_q, out_ee,
                 out_F if desc.idx_e else None)
    truth = dict(robot=desc.name, effect=effect, parameters=p, seed=seed, duration=duration, rate=rate,
                 noise_scale=noise_scale)
    return m, truth
