"""SCDD (exact), the chapter's loop, L-D'A and KKT solve the same constrained dynamics."""
import numpy as np
import pytest

from conftest import random_state

# All four methods solve the same linear problem exactly; they differ only by round-off in
# factorizations of matrices whose condition numbers here are below ~1e5 (chain inertias with
# rotor 2e-4 kg m^2 next to 1.5 kg arms), so their relative difference is ~1e5 * 2.2e-16 ~ 2e-11.
# 1e-9 leaves a margin of 50 while any modelling or coupling error (a wrong sign, a missing
# term) shows at 1e-3 or more.
REL = 1e-9


def rel(a, b):
    return np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-300)


def test_methods_agree_on_random_states(robot):
    rng = np.random.default_rng(1)
    worst = {"scdd": 0.0, "kkt": 0.0, "scdd_paper": 0.0}
    for _ in range(60):
        q, qd = random_state(robot, rng)
        tau = rng.uniform(-2, 2, robot.n_ae)
        tau[[list(robot.idx_ae).index(g) for g in robot.idx_e]] *= 50  # elastic inputs, N
        ref = robot.forward(q, qd, tau, method="lda")
        for m in ("scdd", "kkt"):
            worst[m] = max(worst[m], rel(robot.forward(q, qd, tau, method=m), ref))
        # the chapter loop converges linearly: enough sweeps reach the same fixed point
        got = robot.forward(q, qd, tau, method="scdd_paper", sweeps=200, guess=np.zeros(robot.n_ae))
        worst["scdd_paper"] = max(worst["scdd_paper"], rel(got, ref))
    print("max relative difference to L-D'A over 60 states:", worst)
    for m, w in worst.items():
        assert w < REL, (m, w)


def test_multipliers_and_tip_forces_agree(robot):
    rng = np.random.default_rng(2)
    for _ in range(20):
        q, qd = random_state(robot, rng)
        tau = rng.uniform(-2, 2, 2)
        robot.forward(q, qd, tau, method="kkt")
        lam_kkt = robot.multipliers()
        f_kkt = robot.tip_forces()
        robot.forward(q, qd, tau, method="scdd")
        lam = robot.multipliers()
        assert rel(lam, lam_kkt) < REL
        f = robot.tip_forces()
        assert rel(f, f_kkt) < REL
        # Newton's third law at the closure point: the two tips exert opposite forces
        assert np.linalg.norm(f[0] + f[1]) < 1e-9 * np.linalg.norm(f[0])
        # the chapter's loop ends with the same tip forces (39)-(41)
        robot.forward(q, qd, tau, method="scdd_paper", sweeps=200, guess=np.zeros(robot.n_ae))
        assert rel(robot.tip_forces(), f_kkt) < 1e-7


def test_constraint_acceleration_is_satisfied(robot):
    """The accelerations of every method satisfy the closure at acceleration level,
    A qdd + Adot qd = 0, checked by finite differences of the closure rate along the motion."""
    rng = np.random.default_rng(3)
    q, qd = random_state(robot, rng)
    tau = rng.uniform(-2, 2, 2)
    for m in ("scdd", "kkt", "lda"):
        qdd = robot.forward(q, qd, tau, method=m)
        eps = 1e-6
        _, r_plus = robot.closure_error(q + eps * qd, qd + eps * qdd)
        _, r_minus = robot.closure_error(q - eps * qd, qd - eps * qdd)
        # d/dt (A qd) by central differences: error O(eps^2) ~ 1e-12 times the third derivative
        assert np.max(np.abs(r_plus - r_minus) / (2 * eps)) < 1e-6, m


def test_paper_loop_convergence_rate(robot):
    """The chapter's loop is a linear fixed-point iteration: report its rate, and check that
    the error contracts by a constant factor per sweep (so k sweeps cost k chain solves)."""
    rng = np.random.default_rng(4)
    q, qd = random_state(robot, rng)
    tau = rng.uniform(-2, 2, 2)
    ref = robot.forward(q, qd, tau, method="scdd")
    errs = []
    for k in range(0, 40, 4):
        got = robot.forward(q, qd, tau, method="scdd_paper", sweeps=k, guess=np.zeros(robot.n_ae))
        errs.append(np.linalg.norm(got - ref))
    errs = np.array(errs)
    ratios = (errs[1:] / errs[:-1]) ** 0.25
    print("chapter loop: error after k = 0, 4, ..., 36 sweeps:", errs, "rate per sweep:", ratios)
    assert np.all(errs[1:] < errs[:-1])
    assert ratios.max() < 0.95


@pytest.mark.parametrize("method", ["scdd", "kkt", "lda", "scdd_paper"])
def test_rigid_model_methods_agree(rigid, method):
    rng = np.random.default_rng(5)
    for _ in range(20):
        q, qd = random_state(rigid, rng)
        tau = rng.uniform(-2, 2, 2)
        ref = rigid.forward(q, qd, tau, method="lda")
        got = rigid.forward(q, qd, tau, method=method, sweeps=200, guess=np.zeros(rigid.n_ae))
        assert rel(got, ref) < REL


def test_paper_loop_diverges_where_its_iteration_map_expands(robot):
    """The chapter's loop is exact at its fixed point but is not a contraction everywhere: with
    the upper arms turned +0.3 rad (left) and -0.3 rad (right) from home, extra sweeps move it away
    from the exact solution, while near home they converge. The exact form has no such limit."""
    def errors(d0, d2):
        y = robot.home[robot.idx_ae].copy()
        y[0] += d0
        y[2] += d2
        q, qd = robot.assemble(y, [0.2, 0.0, -0.1, 0.0])
        ref = robot.forward(q, qd, [0.3, -0.2], method="lda")
        assert np.linalg.norm(robot.forward(q, qd, [0.3, -0.2], method="scdd") - ref) < REL * np.linalg.norm(ref)
        return [np.linalg.norm(robot.forward(q, qd, [0.3, -0.2], method="scdd_paper", sweeps=k,
                                             guess=np.zeros(robot.n_ae)) - ref) for k in (10, 20)]

    near, far = errors(0.0, 0.0), errors(0.3, -0.3)
    print("chapter loop error after 10 and 20 sweeps: near home", near, "at (+0.3, -0.3) rad", far)
    assert near[1] < 0.05 * near[0]  # contracts by more than 0.74 per sweep
    assert far[1] > 20 * far[0]  # expands by more than 1.35 per sweep
