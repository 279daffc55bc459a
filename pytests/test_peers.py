"""Cross-validation with a peer: Pinocchio's constrained forward dynamics (constraintDynamics) on
the same robot built from the same description (scdd.verify.peers.pinocchio_model)."""
import numpy as np
import pytest

from conftest import random_inputs, random_state

pytest.importorskip("pinocchio")
from scdd.verify import peers  # noqa: E402

# Pinocchio solves the same constrained dynamics with its own algorithms (ABA-based, proximal
# KKT with mu = 1e-14); both are exact up to round-off in well-conditioned factorizations, so
# the accelerations agree to about 1e-15 relative at n_ek = 1 and 1e-11 at n_ek = 16 here. The
# bound is the 1e-8 relative: any difference in a mass, axis, placement, spring, armature,
# gravity or closure shows at 1e-3 or more. (Shared with `scdd validate`.)
from scdd.verify.validate import MJ_REL, PEER_REL as REL  # noqa: E402


def _worst(r, peer_forward, n, seed):
    """Largest relative difference of the accelerations over n random states."""
    rng = np.random.default_rng(seed)
    worst = 0.0
    for _ in range(n):
        q, qd = random_state(r, rng)
        tau = random_inputs(r, rng)
        ours = r.forward(q, qd, tau, method="scdd")
        worst = max(worst, np.linalg.norm(ours - peer_forward(q, qd, tau)) / np.linalg.norm(ours))
    return worst


def test_accelerations_agree_with_pinocchio(case):
    r = case
    pm = peers.pinocchio_model(r.desc)
    worst = _worst(r, lambda q, qd, tau: peers.pinocchio_forward(r, pm, q, qd, tau), 10, 60)
    print(f"{r.desc.name}: max relative difference to Pinocchio constraintDynamics: {worst:.2e}")
    assert worst < REL


def test_pinocchio_check_can_fail(robot):
    """The comparison is not vacuous: a 10 % heavier forearm in the Pinocchio model is seen."""
    import dataclasses

    d = robot.desc
    j = d.chains[0].joints[2]
    heavier = dataclasses.replace(j, link=dataclasses.replace(j.link, mass=j.link.mass * 1.1))
    c0 = dataclasses.replace(d.chains[0], joints=(d.chains[0].joints[0], d.chains[0].joints[1], heavier))
    pm = peers.pinocchio_model(dataclasses.replace(d, chains=(c0, d.chains[1])))
    q, qd = random_state(robot, np.random.default_rng(61))
    tau = random_inputs(robot, np.random.default_rng(62))
    ours = robot.forward(q, qd, tau)
    theirs = peers.pinocchio_forward(robot, pm, q, qd, tau)
    assert np.linalg.norm(ours - theirs) / np.linalg.norm(ours) > 1e-4


# MuJoCo enforces the closures as soft constraints: with impedance 0.9999 and a time constant
# of two 1e-5 s steps (peers.MJ_SOLIMP, MJ_SOLREF) its constraint forces differ from the exact ones
# by about 1e-4 relative, plus the tiny masses and inertias it needs on massless or axially thin
# bodies (peers.MJ_MIN_*). Measured: 1e-6 to 2e-4 relative. Bound: MJ_REL = 1e-3 (scdd.verify.validate).


def test_accelerations_agree_with_mujoco(case):
    mujoco = pytest.importorskip("mujoco")
    r = case
    m = mujoco.MjModel.from_xml_string(peers.mjcf(r.desc))
    assert m.nq == r.n_q and m.nv == r.n_v and m.nu == len(r.idx_a) and m.neq == len(r.desc.closure.chains) - (r.desc.platform is None)
    worst = _worst(r, lambda q, qd, tau: peers.mujoco_forward(r, m, q, qd, tau), 5, 63)
    print(f"{r.desc.name}: max relative difference to MuJoCo mj_forward: {worst:.2e}")
    assert worst < MJ_REL


def test_short_simulation_agrees_with_pinocchio_stepping(robot):
    """A 20 ms trajectory: scdd's RK4 loop against RK4 on Pinocchio's accelerations (same step)."""
    r = robot
    pm = peers.pinocchio_model(r.desc)
    q0, qd0 = random_state(r, np.random.default_rng(64))
    tau = random_inputs(r, np.random.default_rng(65))
    h, n = 1e-5, 2000
    _, Q, QD = r.simulate(q0, qd0, tau, h, n, method="scdd", stride=n)
    q, v = q0.copy(), qd0.copy()
    f = lambda q, v: peers.pinocchio_forward(r, pm, q, v, tau)  # noqa: E731
    for _ in range(n):
        a1 = f(q, v)
        a2 = f(q + h / 2 * v, v + h / 2 * a1)
        a3 = f(q + h / 2 * (v + h / 2 * a1), v + h / 2 * a2)
        a4 = f(q + h * (v + h / 2 * a2), v + h * a3)
        q = q + h * v + h * h / 6 * (a1 + a2 + a3)
        v = v + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
    # the same RK4 formulas (written here in Runge-Kutta-Nystrom form) on accelerations that agree
    # to ~1e-15: the trajectories differ by round-off carried through 2000 steps of a lightly damped
    # 600 Hz mode; 1e-8 rad (m) and 1e-5 rad/s (m/s) leave a wide margin above it
    assert np.abs(Q[-1] - q).max() < 1e-8 and np.abs(QD[-1] - v).max() < 1e-5


def test_mjcf_escapes_free_text_names(tmp_path):
    """Chain names are free text in a description: the MuJoCo export escapes them, and MuJoCo loads
    the file."""
    import mujoco

    from scdd.model import description as D
    from scdd.verify import peers

    text = (D.ROBOTS_DIR / "five_bar.toml").read_text().replace('name = "left"', 'name = "left <arm> & \\"1\\""')
    text = text.replace('chains = ["left", "right"]', 'chains = ["left <arm> & \\"1\\"", "right"]')
    (tmp_path / "fb.toml").write_text(text)
    desc = D.load(str(tmp_path / "fb.toml"))
    assert desc.chains[0].name == 'left <arm> & "1"'
    out = tmp_path / "fb.xml"
    out.write_text(peers.mjcf(desc))
    m = mujoco.MjModel.from_xml_path(str(out))
    assert m.nsite >= 2
