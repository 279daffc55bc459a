"""The numerical battery on one description (``scdd validate ROBOT``): the checks of the test suite
(method agreement, inverse/forward round trip, the Jacobian G, energy, closure drift, peers) as
functions that return a measured figure, its bound and the reason for the bound.

    from scdd.verify import validate
    report = validate.run("five_bar", states=10)
    report.ok, report.table()

The tests in pytests/ use the same helpers and bounds (REL, PEER_REL, MJ_REL, ...)."""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from ..model import description as _description
from ..runtime.robot import Robot, StatusError
from ..runtime.states import random_inputs, random_state

EPS = np.finfo(float).eps

# All four methods solve the same linear problem exactly; they differ only by round-off in
# factorizations of matrices whose condition numbers stay below ~1e6 on the reference robots
# (chain inertias with small segment and rotor inertias next to kilogram arms), so their relative
# difference is at most ~1e6 * 2.2e-16 ~ 2e-10. 1e-9 keeps a margin of 5 while any modelling or
# coupling error (a wrong sign, a missing term) shows at 1e-3 or more. A description whose matrices
# are worse conditioned gets the same margin on its own condition number (agreement_bound).
REL = 1e-9
KAPPA_REF = 1e6  # the condition number REL allows for
# Pinocchio solves the same constrained dynamics with its own algorithms (ABA-based, proximal KKT
# with mu = 1e-14): agreement about 1e-15 relative at n_ek = 1, 1e-11 at n_ek = 16; any difference
# in a mass, axis, placement, spring, armature, gravity or closure shows at 1e-3 or more.
PEER_REL = 1e-8
# MuJoCo enforces the closures as soft constraints (impedance 0.9999, time constant two 1e-5 s
# steps, peers.MJ_SOLIMP, MJ_SOLREF) and pads massless bodies (peers.MJ_MIN_*): 1e-6 to 2e-4
# relative measured.
MJ_REL = 1e-3
# Baumgarte-stabilized closure error: steady state ~ per-step error (round-off ~ eps * 1 m) times
# 1 / (w h) = 20, ~4e-15 m; 1e-12 m (per metre of reach) leaves a margin of 250.
DRIFT_ABS = 1e-12


def rel(a, b):
    """Relative difference |a - b| / |b|."""
    return float(np.linalg.norm(np.asarray(a) - np.asarray(b)) / max(np.linalg.norm(b), 1e-300))


# ---------------------------------------------------------------- shared helpers (tests too)
def n_states(r):
    """The tests' default number of random states for the agreement battery."""
    return 60 if r.n_v <= 30 else 15


def reduced_mass_matrix(r, q, qd):
    """M_c (n_ae x n_ae) of L-D'A at (q, qd)."""
    r.forward(q, qd, np.zeros(r.n_ae), method="lda")
    n = r.n_ae
    return np.array([r.data.Mc[k] for k in range(n * n)]).reshape(n, n)


def conditioning(r, q, qd):
    """The largest condition number among the chains' mass matrices and M_c at q."""
    kappa = np.linalg.cond(reduced_mass_matrix(r, q, qd))
    for i, sl in enumerate(r.slices):
        M = r.chain(i, "dynamics", q[sl], np.zeros(sl.stop - sl.start))["M"]
        kappa = max(kappa, np.linalg.cond(M))
    return float(kappa)


def agreement_bound(kappa):
    """REL, or the same margin on a worse condition number than the reference robots'."""
    return max(REL, REL / KAPPA_REF * kappa)


def omega_max(r, q, qd):
    """Highest natural frequency of the linearized robot at q: sqrt(max eig(M_c^-1 K_c)) (0 without
    springs)."""
    Mc = reduced_mass_matrix(r, q, qd)
    n = r.n_ae
    W = np.array([r.data.W[k] for k in range(r.n_v * n)]).reshape(r.n_v, n)
    K = np.zeros((r.n_v, r.n_v))
    for k in range(r.n_j):
        K[k, k] = r.params.stiffness[k]
    return math.sqrt(max(0.0, max(np.linalg.eigvals(np.linalg.solve(Mc, W.T @ K @ W)).real)))


def stable_step(r, q, qd, wh=0.04):
    """A RK4 step with omega_max h = wh, and never above 1e-5 s."""
    w = omega_max(r, q, qd)
    return 1e-5 if w == 0 else min(1e-5, wh / w)


def no_damping(r):
    """Zero every dissipative parameter (spring damping, viscous and Coulomb friction)."""
    for k in range(r.n_j):
        r.params.damping[k] = 0.0
        r.params.viscous[k] = 0.0
        r.params.coulomb[k] = 0.0
        if hasattr(r.params, "coulomb_asymmetry"):
            r.params.coulomb_asymmetry[k] = 0.0


def energy_run(r, q0, qd0, h, n, method, samples=200):
    """Total energy T + V along a simulation without input, sampled about ``samples`` times."""
    _, Q, QD = r.simulate(q0, qd0, np.zeros(r.n_ae), h, n, method=method, stride=max(1, n // samples))
    return np.array([sum(r.energy(q, v)) for q, v in zip(Q, QD)])


def ee(r, q):
    """End-effector position: the platform pose, or chain 1's tip."""
    if r.desc.platform is not None:
        return q
    return r.chain(0, "kinematics", q[r.slices[0]])["tip"][list(r.desc.closure.dims)]


def ee_diff(r, qa, qb):
    if r.desc.platform is not None:
        return r.platform_pose_difference(qa, qb)
    return ee(r, qa) - ee(r, qb)


def jacobian_fd(r, q, eps=1e-7):
    """G by central differences over the independent coordinates, the dependent ones re-solved."""
    G = np.zeros((r.n_ee, r.n_ae))
    for k in range(r.n_ae):
        dq = np.zeros(r.n_ae)
        dq[k] = eps
        qp, _ = r.assemble(q[r.idx_ae] + dq, guess=q)
        qm, _ = r.assemble(q[r.idx_ae] - dq, guess=q)
        G[:, k] = ee_diff(r, qp, qm) / (2 * eps)
    return G


def drive(r, q0, n, h):
    """Gravity-compensating inputs at the start (rigid statics) plus slow sines on the drives:
    the robot swings around its start without feedback."""
    tau0 = r.inverse(q0, np.zeros(r.n_v), np.zeros(r.n_ae))
    pos = [list(r.idx_ae).index(g) for g in r.idx_a]
    t = np.arange(n + 1) * h
    tau = np.zeros((n + 1, r.n_ae))
    for k, p in enumerate(pos):
        amp = 0.05 if r.desc.joints[r.idx_ae[p]].type == "revolute" else 0.5
        tau[:, p] = tau0[p] + amp * np.sin(2 * np.pi * (2 + k) * t)
    return tau


def closure_history(r, q0, qd0, tau, h, n, method, baumgarte, integrator="rk4"):
    """|h(q)| sampled 101 times along a simulation (Baumgarte gains as Robot.set_baumgarte)."""
    r.set_baumgarte(baumgarte)
    for k in range(r.n_ae):
        r.data.qdd_guess[k] = 0.0
    try:
        _, Q, _ = r.simulate(q0, qd0, tau, h, n, method=method, integrator=integrator, stride=max(1, n // 100))
    finally:
        r.set_baumgarte(None)
    return np.array([np.linalg.norm(r.closure_error(q)[0]) for q in Q])


def reach(desc):
    """A length scale of the robot, m: the longest chain's sum of joint offsets and tip."""
    return max(sum(np.linalg.norm(j.xyz) for j in c.joints) + np.linalg.norm(c.tip) for c in desc.chains)


# ---------------------------------------------------------------- checks
@dataclass
class Check:
    name: str
    figure: float | None  # the measured figure (None: skipped)
    bound: float | None
    reason: str  # why the bound (or why skipped)
    sense: str = "<"  # pass when figure < bound ("<") or figure > bound (">")
    status: str = ""  # pass, fail, skip
    detail: str = ""

    def __post_init__(self):
        if not self.status:
            if self.figure is None:
                self.status = "skip"
            else:
                ok = self.figure < self.bound if self.sense == "<" else self.figure > self.bound
                self.status = "pass" if ok and math.isfinite(self.figure) else "fail"


def _skip(name, reason):
    return Check(name, None, None, reason, status="skip")


@dataclass
class Report:
    robot: str
    source: str
    settings: dict
    checks: list = field(default_factory=list)

    @property
    def ok(self):
        return all(c.status != "fail" for c in self.checks)

    def failed(self):
        return [c for c in self.checks if c.status == "fail"]

    def as_dict(self):
        return {"robot": self.robot, "source": self.source, "settings": self.settings, "ok": self.ok,
                "checks": [dataclasses.asdict(c) for c in self.checks]}

    def table(self):
        w = max(len(c.name) for c in self.checks)
        lines = [f"scdd validate {self.robot} ({self.source}; " + ", ".join(f"{k} {v}" for k, v in self.settings.items())
                 + ")", f"  {'check':{w}s}  {'figure':>9s}    {'bound':>9s}  result  reason"]
        for c in self.checks:
            fig = "-" if c.figure is None else f"{c.figure:9.2e}"
            bnd = "-" if c.bound is None else f"{c.bound:9.2e}"
            rel_ = " " if c.figure is None else c.sense
            lines.append(f"  {c.name:{w}s}  {fig:>9s} {rel_:>2s} {bnd:>9s}  {c.status:6s}  {c.reason}"
                         + (f" [{c.detail}]" if c.detail else ""))
        n = {s: sum(c.status == s for c in self.checks) for s in ("pass", "fail", "skip")}
        lines.append(f"{'OK' if self.ok else 'FAILED'}: {n['pass']} passed, {n['fail']} failed, {n['skip']} skipped")
        return "\n".join(lines)


def method_agreement(r, states, seed=1, reference=None):
    """SCDD, KKT and the chapter's loop at its fixed point against L-D'A on random states: one check
    per method. ``reference``: the robot whose L-D'A is the reference (default ``r``; another one
    only to show that the check can fail)."""
    ref_r = r if reference is None else reference
    rng = np.random.default_rng(seed)
    others = [m for m in ("scdd", "kkt") if m in r.methods]
    paper = "scdd_paper" in r.methods
    worst = {m: 0.0 for m in others + (["scdd_paper"] if paper else [])}
    kappa = 0.0
    for _ in range(states):
        q, qd = random_state(r, rng)
        tau = random_inputs(r, rng)
        kappa = max(kappa, conditioning(r, q, qd))
        ref = ref_r.forward(q, qd, tau, method="lda")
        for m in others:
            worst[m] = max(worst[m], rel(r.forward(q, qd, tau, method=m), ref))
        if paper:
            # the chapter's loop is exact at its fixed point: fed the exact accelerations, one pass of
            # (35)-(41), (34) returns them (the loop itself converges only where its sweep contracts)
            got = r.forward(q, qd, tau, method="scdd_paper", sweeps=0, guess=ref[r.idx_ae])
            worst["scdd_paper"] = max(worst["scdd_paper"], rel(got, ref))
    bound = agreement_bound(kappa)
    why = (f"round-off of the solves: max(1e-9, 1e-9 * kappa / 1e6), kappa = {kappa:.1e} (chain M, M_c); "
           "a model error shows at 1e-3")
    out = []
    for m, v in worst.items():
        label = "scdd_paper (fixed point)" if m == "scdd_paper" else m
        out.append(Check(f"agreement {label} vs lda", v, bound, why, detail=f"{states} states"))
    return out


def round_trip(r, states, seed=10, reference=None, form=17):
    """inverse then forward returns the accelerations (scdd, lda, kkt), and forward then inverse
    returns the inputs; ``reference`` (default ``r``) computes the inverse side."""
    inv_r = r if reference is None else reference
    rng = np.random.default_rng(seed)
    worst, kappa = 0.0, 0.0
    for _ in range(states):
        q, qd = random_state(r, rng)
        kappa = max(kappa, conditioning(r, q, qd))
        qdd_ae = rng.uniform(-20, 20, r.n_ae)
        tau = inv_r.inverse(q, qd, qdd_ae, form=form)
        for m in ("scdd", "lda", "kkt"):
            if m in r.methods:
                worst = max(worst, rel(r.forward(q, qd, tau, method=m)[r.idx_ae], qdd_ae))
        tau_in = random_inputs(r, rng)
        qdd = r.forward(q, qd, tau_in, method="scdd" if "scdd" in r.methods else r.methods[0])
        worst = max(worst, rel(inv_r.inverse(q, qd, qdd[r.idx_ae], form=form), tau_in))
    return Check(f"round trip inverse form ({form})", worst, agreement_bound(kappa),
                 "the same round-off as the method agreement", detail=f"{states} states, both directions")


def jacobian(r, states=3, seed=13):
    """G against central differences of the tip (or platform pose), and G qd_ae against the tip
    velocity J_i qd_i (or the platform twist)."""
    rng = np.random.default_rng(seed)
    fd, vel, transp = 0.0, 0.0, 0.0
    for _ in range(states):
        q, qd = random_state(r, rng)
        G, GpT = r.jacobian(q)
        transp = max(transp, np.abs(GpT - G.T).max() / np.abs(G).max())
        v = G @ qd[r.idx_ae]
        if r.desc.platform is not None:
            vel = max(vel, np.abs(qd[r.n_j:] - v).max() / (1e-2 + np.abs(v).max()))
        else:
            for i, sl in enumerate(r.slices):
                Jv = r.chain(i, "kinematics", q[sl])["J"] @ qd[sl]
                vel = max(vel, np.abs(Jv - v).max() / (1e-2 + np.abs(v).max()))
        Gfd = jacobian_fd(r, q)
        fd = max(fd, float((np.abs(G - Gfd) / (1e-6 + 1e-5 * np.abs(Gfd))).max()))
    return [
        Check("jacobian G vs finite differences", fd, 1.0,
              "|G - G_fd| in units of 1e-6 + 1e-5 |G_fd| per entry: O(eps^2) plus Newton tolerance / eps (2e-7)",
              detail=f"{states} states, eps 1e-7"),
        Check("jacobian G qd_ae = tip velocity", vel, 1e-10,
              "round-off of the kinematics (relative to |v| + 0.01)", detail=f"{states} states"),
        Check("jacobian G^+T = G^T", transp, 1e-14, "(31) is the transpose of the velocity map: round-off"),
    ]


def _has_ripple(r):
    return r.desc.has_ripple


def energy_conservation(r, steps=2000, seed=20):
    """No damping, no input: E = T + V constant up to RK4's error. RK4's local error on an
    oscillation of frequency w is (w h)^5 / 120 of the amplitude, so over N steps the relative drift
    above the rest energy is at most 2 N (w_max h)^5 / 120 = (2 t w_max / 120) (w_max h)^4 over the
    time t; halving h must shrink the drift at least 8 times (4th order; 3 allows for noise). Steps:
    w_max h = 0.08 and 0.04, ``steps`` and 2 ``steps`` of them, with scdd and lda."""
    if _has_ripple(r):
        return [_skip("energy conserved (no damping)", "torque ripple does work that energy() does not count")]
    no_damping(r)
    try:
        rng = np.random.default_rng(seed)
        q0, qd0 = random_state(r, rng, v=2.0)
        w = omega_max(r, q0, qd0)
        note = ""
        if w == 0:
            w, note = 100.0, "no springs: w_max taken as 100 rad/s"
        T0, _ = r.energy(q0, qd0)
        # the energy in motion: kinetic plus spring energy (gravity's share is an arbitrary offset)
        scale = T0 + sum(0.5 * r.params.stiffness[k] * q0[k] ** 2 for k in range(r.n_j))
        drifts, out = {}, []
        methods = [m for m in ("scdd", "lda") if m in r.methods]
        for wh, n in ((0.08, steps), (0.04, 2 * steps)):
            h = wh / w
            bound = 2 * n * wh ** 5 / 120
            for method in methods:
                E = energy_run(r, q0, qd0, h, n, method)
                drifts[(wh, method)] = float(np.max(np.abs(E - E[0])) / scale)
                out.append(Check(f"energy conserved {method} w h = {wh}", drifts[(wh, method)], bound,
                                 "RK4: 2 N (w_max h)^5 / 120 relative (scales with h^4 over a fixed time)",
                                 detail=f"h {h:.2e} s, {n} steps, w_max {w:.0f} rad/s" + (f"; {note}" if note else "")))
        for method in methods:
            ratio = drifts[(0.08, method)] / max(drifts[(0.04, method)], 1e-300)
            out.append(Check(f"energy RK4 order {method}", ratio, 8.0,
                             "drift(h) / drift(h/2) of a 4th-order method: 16, 8 allows for noise", sense=">"))
        return out
    finally:
        r.reset()


def energy_dissipation(r, steps=4000, seed=21):
    """With the described damping, energy never increases (up to RK4's error per sample) and it
    really dissipates."""
    d = r.desc
    if not any(j.damping > 0 or j.viscous > 0 or j.coulomb > 0 for j in d.joints):
        return [_skip("energy never increases (damped)", "the description has no damping or friction")]
    if _has_ripple(r):
        return [_skip("energy never increases (damped)", "torque ripple does work that energy() does not count")]
    rng = np.random.default_rng(seed)
    q0, qd0 = random_state(r, rng, v=2.0)
    w = omega_max(r, q0, qd0) or 100.0
    h, n = 0.04 / w, steps
    E = energy_run(r, q0, qd0, h, n, "scdd" if "scdd" in r.methods else r.methods[0])
    per = max(1, n // 200)
    # allowance per sample: RK4's own error over the sample (the bound of the conservation check)
    tol = 2 * per * 0.04 ** 5 / 120 * r.energy(q0, qd0)[0]
    return [Check("energy never increases (damped)", max(0.0, float(np.max(np.diff(E)))), tol,
                  "largest rise between samples, J; allowance: RK4's error over a sample",
                  detail=f"h {h:.2e} s, {n} steps"),
            Check("energy dissipates (damped)", float(E[0] - E[-1]), 100 * tol,
                  "energy lost over the run, J, above 100 times the allowance", sense=">")]


def closure_drift(r, steps=20_000, seed=30):
    """Closure error with Baumgarte over a driven RK4 simulation (step omega_max h = 0.04)."""
    rng = np.random.default_rng(seed)
    q0, qd0 = random_state(r, rng, v=0.2)
    h = stable_step(r, q0, qd0)
    tau = drive(r, q0, steps, h)
    stab = closure_history(r, q0, qd0, tau, h, steps, "scdd" if "scdd" in r.methods else r.methods[0], ("default", h))
    L = max(1.0, reach(r.desc))
    return Check("closure drift with Baumgarte", float(stab.max()), DRIFT_ABS * L,
                 "max |h(q)|, m: steady state ~ eps * 1 m / (w h) ~ 4e-15 m; 1e-12 m per metre of reach",
                 detail=f"{steps} RK4 steps of {h:.2e} s, reach {L:.2f} m")


def _peer_support(desc, peer):
    """None when peers.py models everything in the description for ``peer``, else why not."""
    j = desc.joints
    if any(x.ripple is not None for x in j):
        return "torque ripple is not in the peer model"
    if any(x.coulomb > 0 or x.coulomb_asymmetry != 0 for x in j):
        return "Coulomb friction is not in the peer model"
    if peer == "pinocchio":
        if any(x.viscous > 0 for x in j):
            return "viscous friction is not in peers.pinocchio_state"
        if desc.actuator_gain and any(g != 1.0 for g in desc.actuator_gain):
            return "actuation gains are not in peers.pinocchio_state"
    return None


def peers_check(r, states=10, seed=60, reference=None):
    """Accelerations against Pinocchio constraintDynamics and MuJoCo mj_forward on random states,
    where installed and where scdd.verify.peers models the description. ``reference``: the description
    the peer models are built from (default r's; another one only to show the check can fail)."""
    from . import peers

    pdesc = r.desc if reference is None else (reference.desc if isinstance(reference, Robot) else reference)
    out = []

    def worst(fwd, n, seed):
        rng = np.random.default_rng(seed)
        w = 0.0
        for _ in range(n):
            q, qd = random_state(r, rng)
            tau = random_inputs(r, rng)
            w = max(w, rel(fwd(q, qd, tau), r.forward(q, qd, tau, method="scdd")))
        return w

    name = "peer Pinocchio constraintDynamics"
    why = _peer_support(pdesc, "pinocchio")
    try:
        import pinocchio  # noqa: F401
    except ImportError:
        why = "pinocchio not installed (pip install 'scdd[peers]')"
    if why:
        out.append(_skip(name, why))
    else:
        pm = peers.pinocchio_model(pdesc)
        n = min(states, 10)
        out.append(Check(name, worst(lambda q, qd, tau: peers.pinocchio_forward(r, pm, q, qd, tau), n, seed), PEER_REL,
                         "both exact up to round-off (proximal mu 1e-14); a model difference shows at 1e-3",
                         detail=f"{n} states"))
    name = "peer MuJoCo mj_forward"
    why = _peer_support(pdesc, "mujoco")
    try:
        import mujoco
    except ImportError:
        why = "mujoco not installed (pip install 'scdd[peers]')"
    if why:
        out.append(_skip(name, why))
    else:
        m = mujoco.MjModel.from_xml_string(peers.mjcf(pdesc))
        n = min(states, 5)
        out.append(Check(name, worst(lambda q, qd, tau: peers.mujoco_forward(r, m, q, qd, tau), n, seed + 3), MJ_REL,
                         "soft closure (solimp 0.9999, solref 2e-5 s) and padded massless bodies: 1e-6..2e-4 measured",
                         detail=f"{n} states"))
    return out


def _guard(name, fn):
    """A check's result, or a failed check when the dynamics refuse a state on the way."""
    try:
        res = fn()
    except (StatusError, RuntimeError) as e:
        return [Check(name, float("nan"), 0.0, "the check could not run", status="fail", detail=str(e))]
    return res if isinstance(res, list) else [res]


def run(robot, states=None, n_ek=1, seed=0, steps=2000, drift_steps=20_000, peers=True, reference=None,
        progress=None):
    """The battery on ``robot`` (a name, a .toml path, a Description or a Robot): a Report.
    ``states``: random states per check (default the tests': 60, 15 above 30 velocity coordinates);
    ``n_ek``: elastic coordinates per chain; ``steps``: RK4 steps of the energy runs (and twice as
    many at half the step); ``drift_steps``: RK4 steps of the drift run; ``peers``: compare with
    Pinocchio and MuJoCo where installed; ``reference``: a Robot (or Description for the peers) that
    stands in for the other side of the agreement, round-trip and peer comparisons -- only to show
    that the checks can fail."""
    if isinstance(robot, Robot):
        r = robot.reset()
    else:
        desc = robot if isinstance(robot, _description.Description) else _description.load(robot)
        if n_ek != 1:
            desc = desc.with_elastic_dof(n_ek)
        r = Robot(desc)
    states = n_states(r) if states is None else int(states)
    rs = [s + seed for s in (1, 10, 15, 13, 20, 21, 30, 60)]  # the checks' seeds (seed 0: the tests')
    say = progress or (lambda msg: None)
    rep = Report(r.desc.name, str(r.desc.source), {"states": states, "n_ek": r.desc.n_ek, "seed": seed,
                                                   "energy steps": steps, "drift steps": drift_steps})
    ref = reference if isinstance(reference, Robot) or reference is None else None
    plan = [("method agreement", lambda: method_agreement(r, states, rs[0], ref)),
            ("round trip (17)", lambda: round_trip(r, max(1, states // 2), rs[1], ref, 17)),
            ("round trip (20)", lambda: round_trip(r, max(1, states // 2), rs[2], ref, 20)),
            ("jacobian", lambda: jacobian(r, min(states, 3), rs[3])),
            ("energy conserved", lambda: energy_conservation(r, steps, rs[4])),
            ("energy damped", lambda: energy_dissipation(r, 2 * steps, rs[5])),
            ("closure drift", lambda: closure_drift(r, drift_steps, rs[6]))]
    if peers:
        plan.append(("peers", lambda: peers_check(r, states, rs[7], reference)))
    for name, fn in plan:
        say(f"validate {r.desc.name}: {name}")
        rep.checks += _guard(name, fn)
        r.reset()
    if not peers:
        rep.checks.append(_skip("peers", "left out (--no-peers)"))
    return rep
