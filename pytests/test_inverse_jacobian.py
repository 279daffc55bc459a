"""Inverse dynamics (17), (20) against the direct dynamics; the Jacobian G of (31)."""
import numpy as np
import pytest

from conftest import random_state


@pytest.mark.parametrize("model", ["elastic", "rigid"])
@pytest.mark.parametrize("form", [17, 20])
def test_inverse_then_forward_returns_the_accelerations(robot, rigid, model, form):
    r = robot if model == "elastic" else rigid
    rng = np.random.default_rng(10)
    for _ in range(30):
        q, qd = random_state(r, rng)
        qdd_ae = rng.uniform(-20, 20, r.n_ae)
        tau = r.inverse(q, qd, qdd_ae, form=form)
        for m in ("scdd", "lda", "kkt"):
            qdd = r.forward(q, qd, tau, method=m)
            # same bound and reason as the method agreement (round-off of well-conditioned solves)
            assert np.linalg.norm(qdd[r.idx_ae] - qdd_ae) < 1e-9 * np.linalg.norm(qdd_ae), (m, form)


def test_forms_17_and_20_agree(robot):
    rng = np.random.default_rng(11)
    for _ in range(20):
        q, qd = random_state(robot, rng)
        a = rng.uniform(-20, 20, robot.n_ae)
        t17, t20 = robot.inverse(q, qd, a, form=17), robot.inverse(q, qd, a, form=20)
        assert np.linalg.norm(t17 - t20) < 1e-10 * np.linalg.norm(t17)


def test_rigid_feedforward_is_the_elastic_models_actuated_rows(robot, rigid):
    """Rigid-model feedforward: the actuated rows of the elastic model's inverse dynamics with the
    springs held undeflected equal the rigid model's inverse dynamics (same W columns of q_a)."""
    rng = np.random.default_rng(12)
    for _ in range(10):
        qr, qdr = random_state(rigid, rng)
        a = rng.uniform(-20, 20, rigid.n_ae)
        tau_r = rigid.inverse(qr, qdr, a)
        keep = [k for k, j in enumerate(robot.desc.joints) if j.role != "elastic"]
        q = np.zeros(robot.n_t)
        qd = np.zeros(robot.n_t)
        q[keep], qd[keep] = qr, qdr
        a_e = np.zeros(robot.n_ae)
        pos_a = [list(robot.idx_ae).index(g) for g in robot.idx_a]
        a_e[pos_a] = a
        tau_e = robot.inverse(q, qd, a_e)
        assert np.allclose(tau_e[pos_a], tau_r, rtol=1e-10, atol=1e-12)


def _tip(r, q):
    return r.chain(0, "kinematics", q[r.slices[0]])["tip"][:2]


def test_jacobian_G_against_finite_differences_and_velocity_map(robot):
    rng = np.random.default_rng(13)
    for _ in range(10):
        q, qd = random_state(robot, rng)
        G, GpT = robot.jacobian(q)
        assert G.shape == (2, robot.n_ae) and GpT.shape == (robot.n_ae, 2)
        # (31) is the transpose of the velocity map for a point end-effector
        assert np.allclose(GpT, G.T, rtol=0, atol=1e-14 * np.abs(G).max())
        # velocity map: tip velocity of either chain, J_i qd_i, equals G qd_ae
        v = G @ qd[robot.idx_ae]
        for i, sl in enumerate(robot.slices):
            Ji = robot.chain(i, "kinematics", q[sl])["J"]
            assert np.allclose(Ji @ qd[sl], v, rtol=1e-12, atol=1e-14)
        # finite differences of the tip position over the independent coordinates, with the
        # passive joints re-solved by the closure (central differences, error O(eps^2))
        eps = 1e-7
        Gfd = np.zeros_like(G)
        for k in range(robot.n_ae):
            dq = np.zeros(robot.n_ae)
            dq[k] = eps
            qp, _ = robot.assemble(q[robot.idx_ae] + dq, guess=q)
            qm, _ = robot.assemble(q[robot.idx_ae] - dq, guess=q)
            Gfd[:, k] = (_tip(robot, qp) - _tip(robot, qm)) / (2 * eps)
        assert np.allclose(G, Gfd, rtol=1e-6, atol=1e-7), (G, Gfd)


def test_force_map_is_virtual_work(robot):
    """(32): an end-effector force f needs drive inputs tau_ae = G^{+T} f in statics; check it
    by virtual work against the tip displacement of a small independent-coordinate motion."""
    rng = np.random.default_rng(14)
    q, _ = random_state(robot, rng)
    _, GpT = robot.jacobian(q)
    f = rng.uniform(-10, 10, 2)
    dq = rng.uniform(-1, 1, robot.n_ae) * 1e-7
    qp, _ = robot.assemble(q[robot.idx_ae] + dq, guess=q)
    qm, _ = robot.assemble(q[robot.idx_ae] - dq, guess=q)
    work_tip = f @ (_tip(robot, qp) - _tip(robot, qm)) / 2
    work_joints = (GpT @ f) @ dq
    assert abs(work_tip - work_joints) < 1e-6 * abs(work_joints)
