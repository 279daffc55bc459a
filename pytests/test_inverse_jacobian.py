"""Inverse dynamics (17), (20) against the direct dynamics; the Jacobian G of (31)."""
import numpy as np
import pytest

import scdd
from conftest import BASE, case_id, get, random_inputs, random_state
from scdd.verify.validate import ee_diff as _ee_diff
from scdd.verify.validate import jacobian_fd


@pytest.mark.parametrize("form", [17, 20])
def test_inverse_then_forward_returns_the_accelerations(case, form):
    r = case
    rng = np.random.default_rng(10)
    for _ in range(10):
        q, qd = random_state(r, rng)
        qdd_ae = rng.uniform(-20, 20, r.n_ae)
        tau = r.inverse(q, qd, qdd_ae, form=form)
        for m in ("scdd", "lda", "kkt"):
            qdd = r.forward(q, qd, tau, method=m)
            # same bound and reason as the method agreement (round-off of the solves)
            assert np.linalg.norm(qdd[r.idx_ae] - qdd_ae) < 1e-9 * np.linalg.norm(qdd_ae), (m, form)


@pytest.mark.parametrize("c", BASE, ids=case_id)
def test_inverse_then_forward_rigid(c):
    r = get(c[0], rigid=True)
    rng = np.random.default_rng(15)
    for _ in range(10):
        q, qd = random_state(r, rng)
        a = rng.uniform(-20, 20, r.n_ae)
        tau = r.inverse(q, qd, a)
        assert np.linalg.norm(r.forward(q, qd, tau, method="scdd")[r.idx_ae] - a) < 1e-9 * np.linalg.norm(a)


def test_forms_17_and_20_agree(case):
    rng = np.random.default_rng(11)
    for _ in range(10):
        q, qd = random_state(case, rng)
        a = rng.uniform(-20, 20, case.n_ae)
        t17, t20 = case.inverse(q, qd, a, form=17), case.inverse(q, qd, a, form=20)
        assert np.linalg.norm(t17 - t20) < 1e-10 * np.linalg.norm(t17)


@pytest.mark.parametrize("c", BASE, ids=case_id)
def test_rigid_feedforward_is_the_elastic_models_actuated_rows(c):
    """Rigid-model feedforward: the actuated rows of the elastic model's inverse dynamics with the
    springs held undeflected equal the rigid model's inverse dynamics (same W columns of q_a)."""
    robot, rigid = get(c[0]), get(c[0], rigid=True)
    rng = np.random.default_rng(12)
    keep = [k for k, j in enumerate(robot.desc.joints) if j.role != "elastic"]
    for _ in range(5):
        qr, qdr = random_state(rigid, rng)
        a = rng.uniform(-20, 20, rigid.n_ae)
        tau_r = rigid.inverse(qr, qdr, a)
        q = np.zeros(robot.n_q)
        qd = np.zeros(robot.n_v)
        q[keep] = qr[:rigid.n_j]
        q[robot.n_j:] = qr[rigid.n_j:]
        qd[keep] = qdr[:rigid.n_j]
        qd[robot.n_j:] = qdr[rigid.n_j:]
        a_e = np.zeros(robot.n_ae)
        pos_a = [list(robot.idx_ae).index(g) for g in robot.idx_a]
        a_e[pos_a] = a
        tau_e = robot.inverse(q, qd, a_e)
        assert np.allclose(tau_e[pos_a], tau_r, rtol=1e-9, atol=1e-10)


def test_jacobian_G_against_finite_differences_and_velocity_map(case):
    r = case
    rng = np.random.default_rng(13)
    for _ in range(3):
        q, qd = random_state(r, rng)
        G, GpT = r.jacobian(q)
        assert G.shape == (r.n_ee, r.n_ae) and GpT.shape == (r.n_ae, r.n_ee)
        # (31) is the transpose of the velocity map
        assert np.allclose(GpT, G.T, rtol=0, atol=1e-14 * np.abs(G).max())
        # velocity map: the platform twist (or the meeting point's velocity, J_i qd_i) is G qd_ae
        v = G @ qd[r.idx_ae]
        if r.desc.platform is not None:
            assert np.allclose(qd[r.n_j:], v, rtol=1e-10, atol=1e-12)
        else:
            for i, sl in enumerate(r.slices):
                assert np.allclose(r.chain(i, "kinematics", q[sl])["J"] @ qd[sl], v, rtol=1e-10, atol=1e-12)
        # central differences over the independent coordinates, the dependent ones re-solved
        Gfd = jacobian_fd(r, q, eps=1e-7)
        # error O(eps^2) plus the Newton tolerance (2e-14 m) / eps ~ 2e-7 per entry
        assert np.allclose(G, Gfd, rtol=1e-5, atol=1e-6), np.abs(G - Gfd).max()


def test_force_map_is_virtual_work(case):
    """(32): an end-effector load f needs drive inputs tau_ae = G^{+T} f in statics; check it by
    virtual work against the end-effector displacement of a small motion of q_ae."""
    r = case
    rng = np.random.default_rng(14)
    q, _ = random_state(r, rng)
    _, GpT = r.jacobian(q)
    f = rng.uniform(-10, 10, r.n_ee)
    dq = rng.uniform(-1, 1, r.n_ae) * 1e-6
    qp, _ = r.assemble(q[r.idx_ae] + dq, guess=q)
    qm, _ = r.assemble(q[r.idx_ae] - dq, guess=q)
    work_ee = f @ _ee_diff(r, qp, qm) / 2
    work_joints = (GpT @ f) @ dq
    assert abs(work_ee - work_joints) < 1e-5 * abs(work_joints)


@pytest.mark.parametrize("method", ["scdd", "scdd_paper", "lda", "kkt"])
def test_actuator_gain_scales_the_applied_input(robot, method):
    """applied = gain x commanded: forward with gains k and commands tau equals forward with unit
    gains and k tau; inverse returns the command, the needed input divided by k (independent
    reference: the same model with unit gains)."""
    rng = np.random.default_rng(7)
    q, qd = random_state(robot, rng)
    tau = random_inputs(robot, rng)
    k = np.ones(robot.n_j)
    k[robot.idx_a] = rng.uniform(0.6, 1.4, len(robot.idx_a))
    scaled = tau.copy()
    for c, g in enumerate(robot.idx_ae):
        scaled[c] *= k[g]
    ref = robot.forward(q, qd, scaled, method=method, guess=np.zeros(robot.n_ae))
    qdd_ae = ref[robot.idx_ae]
    need = robot.inverse(q, qd, qdd_ae)
    for g in range(robot.n_j):
        robot.params.actuator_gain[g] = k[g]
    out = robot.forward(q, qd, tau, method=method, guess=np.zeros(robot.n_ae))
    assert np.allclose(out, ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())
    cmd = robot.inverse(q, qd, qdd_ae)
    assert np.allclose(cmd, need / k[robot.idx_ae], rtol=1e-12, atol=1e-12)


def test_actuation_table_reaches_the_generated_defaults(tmp_path):
    text = scdd.model.description.resolve("five_bar").read_text() + "\n[actuation]\ngain = [0.8, 1.25]\ndelay = 0.004\n"
    path = tmp_path / "five_bar.toml"
    path.write_text(text)
    r = scdd.runtime.robot.Robot(scdd.model.description.load(str(path)))
    assert [r.params.actuator_gain[g] for g in r.idx_a] == [0.8, 1.25]
    assert r.desc.torque_delay == 0.004
    assert "FIVE_BAR_TORQUE_DELAY SCDD_C(0.004)" in (r.gen_dir / "five_bar.h").read_text()


@pytest.mark.parametrize("c", BASE, ids=case_id)
@pytest.mark.parametrize("form", [17, 20])
def test_inverse_batch_equals_loop(c, form):
    """Many states in one C call (<robot>_inverse_batch, what the diagnosis uses) against a loop of
    single inverse calls: the same per-state code, so bit for bit, W included."""
    r = get(*c)
    rng = np.random.default_rng(21)
    rows = [random_state(r, rng) for _ in range(9)]
    q = np.array([a for a, _ in rows])
    qd = np.array([b for _, b in rows])
    a = rng.uniform(-20, 20, (len(q), r.n_ae))
    one, Ws = [], []
    for k in range(len(q)):
        one.append(r.inverse(q[k], qd[k], a[k], form=form))
        Ws.append(np.array(r.data_view("W")).reshape(r.n_v, r.n_ae))
    tau, W = r.inverse_batch(q, qd, a, form=form, with_w=True)
    assert np.array_equal(tau, np.array(one)) and np.array_equal(W, np.array(Ws))
    assert np.array_equal(r.inverse(q, qd, a, form=form), tau)  # (N, ...) arrays dispatch to it


def test_inverse_batch_bad_row_named(robot):
    rng = np.random.default_rng(22)
    rows = [random_state(robot, rng) for _ in range(6)]
    q = np.array([x for x, _ in rows])
    qd = np.array([v for _, v in rows])
    a = rng.uniform(-5, 5, (6, robot.n_ae))
    good = robot.inverse_batch(q, qd, a)
    qd[3, 0] = np.nan
    with pytest.raises(scdd.StatusError, match="row 3 of 6") as e:
        robot.inverse_batch(q, qd, a)
    assert e.value.row == 3 and list(np.flatnonzero(e.value.status)) == [3]
    with pytest.raises(ValueError, match=r"qdd_ae must have shape \(N, "):
        robot.inverse_batch(q, qd, a[:5])
    assert good.shape == (6, robot.n_ae)


@pytest.mark.parametrize("c", BASE, ids=case_id)
def test_tip_is_the_forward_kinematics(c):
    """<robot>_tip (Robot.tip) against scdd.model.geometry's numpy kinematics of the description (an
    independent implementation): at consistent random states the tip where the chains meet (its
    three world coordinates) or the platform's pose at which geometry's closure equations vanish;
    from the independent coordinates alone (the dependent ones a poor guess, or the home pose) the
    same pose as at the assembled state; from coordinates no configuration closes at (the TRIGLIDE's
    drives 5 m out), StatusError."""
    from scdd.model.geometry import Geometry

    r = get(*c)
    geo = Geometry(r.desc)
    corr = geo._corr(np.zeros(len(geo.params)))
    rng = np.random.default_rng(21)
    for _ in range(8):
        q, _qd = random_state(r, rng)
        x = r.tip(q)
        if r.desc.platform is None:
            i = r.desc.closure.chains[0]
            ref = geo.chain_tip(i, q[None, r.slices[i]], corr)[0]
        else:
            ref = q[r.n_j:]
            h, _ee = geo.closure(np.concatenate([q[:r.n_j], x])[None], corr)
            assert np.abs(h).max() < 1e-12  # the pose closes the chains in the reference's kinematics
        assert x.shape == ((3,) if r.desc.platform is None else (r.n_q - r.n_j,))
        assert np.abs(x - ref).max() < 1e-12, (x, ref)
        off = q.copy()
        off[r.idx_d[:1]] += 0.02  # a poor guess of the dependent coordinates
        assert np.abs(r.tip(off) - x).max() < 1e-10
        assert np.abs(r.tip(q[r.idx_ae]) - x).max() < 1e-10  # the independent coordinates, home as the guess
    if r.desc.joints[r.idx_a[0]].type == "prismatic":  # the TRIGLIDE's drives 5 m out: no closure
        far = r.home.copy()
        far[r.idx_a] += 5.0
        with pytest.raises(scdd.StatusError, match="closure"):
            r.tip(far)
