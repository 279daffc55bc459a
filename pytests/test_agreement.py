"""SCDD (exact), the chapter's loop, L-D'A and KKT solve the same constrained dynamics, on every
reference robot and with many elastic DOF per chain."""
import numpy as np
import pytest

from conftest import random_inputs, random_state
# REL = 1e-9: round-off of factorizations with condition numbers below ~1e6 (the reason in
# scdd/validate.py, which `scdd validate` shares)
from scdd.verify.validate import REL, rel
from scdd.verify.validate import n_states as _n_states


def test_methods_agree_on_random_states(case):
    r = case
    rng = np.random.default_rng(1)
    worst = {"scdd": 0.0, "kkt": 0.0, "scdd_paper_fixed_point": 0.0}
    for _ in range(_n_states(r)):
        q, qd = random_state(r, rng)
        tau = random_inputs(r, rng)
        ref = r.forward(q, qd, tau, method="lda")
        for m in ("scdd", "kkt"):
            worst[m] = max(worst[m], rel(r.forward(q, qd, tau, method=m), ref))
        # the chapter's loop is exact at its fixed point: fed the exact accelerations, one pass
        # of (35)-(41), (34) returns them
        got = r.forward(q, qd, tau, method="scdd_paper", sweeps=0, guess=ref[r.idx_ae])
        worst["scdd_paper_fixed_point"] = max(worst["scdd_paper_fixed_point"], rel(got, ref))
    print(f"{r.desc.name}: max relative difference to L-D'A:", worst)
    for m, w in worst.items():
        assert w < REL, (m, w)


def test_multipliers_and_tip_forces_agree(case):
    r = case
    rng = np.random.default_rng(2)
    for _ in range(10):
        q, qd = random_state(r, rng)
        tau = random_inputs(r, rng)
        qdd = r.forward(q, qd, tau, method="kkt")
        lam_kkt, f_kkt = r.multipliers(), r.tip_forces()
        r.forward(q, qd, tau, method="scdd")
        assert rel(r.multipliers(), lam_kkt) < REL
        f = r.tip_forces()
        assert rel(f, f_kkt) < REL
        if r.desc.platform is None:
            # Newton's third law at the meeting point: the two tips exert opposite forces
            assert np.linalg.norm(f[0] + f[1]) < 1e-9 * np.linalg.norm(f[0])
        else:
            # Newton-Euler of the platform: the chains' tip forces give M_x nudot + b_x
            nj = r.n_j
            pd = r.platform("dynamics", q[nj:], qd[nj:])
            wrench = sum(pd["A"][b].T @ f[r.desc.closure.chains[b]] for b in range(len(f)))
            need = pd["M"] @ qdd[nj:] + pd["bias"]
            assert np.linalg.norm(wrench - need) < 1e-9 * np.linalg.norm(need)
        # the chapter's loop at its fixed point ends with the same tip forces (39)-(41)
        r.forward(q, qd, tau, method="scdd_paper", sweeps=0, guess=qdd[r.idx_ae])
        assert rel(r.tip_forces(), f_kkt) < 1e-8


def test_constraint_acceleration_is_satisfied(case):
    """The accelerations satisfy the closure at acceleration level, A qdd + Adot qd = 0, checked
    by central differences of the closure rate along the motion."""
    r = case
    rng = np.random.default_rng(3)
    q, qd = random_state(r, rng)
    tau = random_inputs(r, rng)
    for m in ("scdd", "kkt", "lda"):
        qdd = r.forward(q, qd, tau, method=m)
        eps = 1e-6
        _, r_plus = r.closure_error(r.q_add(q, qd, eps), qd + eps * qdd)
        _, r_minus = r.closure_error(r.q_add(q, qd, -eps), qd - eps * qdd)
        # error O(eps^2) times the third derivative of the closure along the motion
        assert np.max(np.abs(r_plus - r_minus) / (2 * eps)) < 1e-6 * max(1.0, np.abs(qdd).max()), m


def test_paper_loop_convergence_rate(robot):
    """On the FIVE-BAR near home the chapter's loop is a contracting linear fixed-point
    iteration: report its rate and check that every sweep shrinks the error."""
    rng = np.random.default_rng(4)
    q, qd = random_state(robot, rng)
    tau = random_inputs(robot, rng)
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


def _iteration_radius(r, q, qd, tau):
    """Spectral radius of the chapter loop's (affine) sweep map, by finite differences."""
    ref = r.forward(q, qd, tau, method="lda")[r.idx_ae]
    base = r.forward(q, qd, tau, method="scdd_paper", sweeps=0, guess=ref)[r.idx_ae]
    B = np.zeros((r.n_ae, r.n_ae))
    for k in range(r.n_ae):
        g = ref.copy()
        g[k] += 1.0
        B[:, k] = r.forward(q, qd, tau, method="scdd_paper", sweeps=0, guess=g)[r.idx_ae] - base
    return np.abs(np.linalg.eigvals(B)).max()


def test_paper_loop_iteration_radius(base_case):
    """Where the chapter's loop converges is a property of the robot: its sweep map contracts on
    the FIVE-BAR at home and expands on TRIGLIDE and HEXA (their platform's inertia comes back
    through (40) amplified). Reported, and pinned so that a change is noticed."""
    r = base_case
    q, qd = r.assemble(r.home[r.idx_ae])
    rho = _iteration_radius(r, q, qd, random_inputs(r, np.random.default_rng(5)))
    print(f"{r.desc.name}: spectral radius of the chapter loop's sweep at home: {rho:.3f}")
    if r.desc.platform is None:
        assert rho < 0.9
    else:
        assert rho > 1.0


def test_paper_loop_diverges_where_its_iteration_map_expands(robot):
    """On the FIVE-BAR too the loop is not a contraction everywhere: with the upper arms turned
    +0.3 rad (left) and -0.3 rad (right) from home, extra sweeps move it away from the exact
    solution, while near home they converge. The exact form has no such limit."""
    def errors(d0, d2):
        y = robot.home[robot.idx_ae].copy()
        y[0] += d0
        y[2] += d2
        q, qd = robot.assemble(y, [0.2, 0.0, -0.1, 0.0])
        ref = robot.forward(q, qd, [0.3, -0.2], method="lda")
        assert rel(robot.forward(q, qd, [0.3, -0.2], method="scdd"), ref) < REL
        return [np.linalg.norm(robot.forward(q, qd, [0.3, -0.2], method="scdd_paper", sweeps=k,
                                             guess=np.zeros(robot.n_ae)) - ref) for k in (10, 20)]

    near, far = errors(0.0, 0.0), errors(0.3, -0.3)
    print("chapter loop error after 10 and 20 sweeps: near home", near, "at (+0.3, -0.3) rad", far)
    assert near[1] < 0.05 * near[0]  # contracts by more than 0.74 per sweep
    assert far[1] > 20 * far[0]  # expands by more than 1.35 per sweep


@pytest.mark.parametrize("name", ["five_bar", "triglide", "hexa"])
def test_rigid_model_methods_agree(name):
    from conftest import get

    r = get(name, rigid=True)
    rng = np.random.default_rng(6)
    for _ in range(10):
        q, qd = random_state(r, rng)
        tau = random_inputs(r, rng)
        ref = r.forward(q, qd, tau, method="lda")
        for m in ("scdd", "kkt"):
            assert rel(r.forward(q, qd, tau, method=m), ref) < REL
        got = r.forward(q, qd, tau, method="scdd_paper", sweeps=0, guess=ref[r.idx_ae])
        assert rel(got, ref) < REL
