"""The fixed-step integrators converge at their order, on the tree state (SCDD, KKT) and on the
independent state (L-D'A), for every reference robot."""
import numpy as np
import pytest

from conftest import random_inputs, random_state, stable_step


def _final(r, q0, qd0, tau, h, T, method, integrator):
    n = int(round(T / h))
    _, Q, QD = r.simulate(q0, qd0, tau, h, n, method=method, integrator=integrator, stride=n)
    qf = Q[-1]
    # compare configurations in the tangent space (quaternions of a free platform)
    return qf, QD[-1]


def _diff(r, a, b):
    dq = a[0] - b[0]
    if r.desc.platform is not None and r.desc.platform.type == "free":
        dq = np.concatenate([dq[:r.n_j + 3], r.platform_pose_difference(a[0], b[0])[3:]])
    return np.linalg.norm(np.concatenate([dq, a[1] - b[1]]))


@pytest.mark.parametrize("method", ["scdd", "kkt", "lda"])
@pytest.mark.parametrize("integrator,order", [("rk4", 4), ("semi_implicit_euler", 1)])
def test_convergence_order(base_case, method, integrator, order):
    r = base_case
    rng = np.random.default_rng(50)
    q0, qd0 = random_state(r, rng, v=1.0)
    tau = r.inverse(q0, np.zeros(r.n_v), np.zeros(r.n_ae)) + random_inputs(r, rng, 0.05)
    h0 = stable_step(r, q0, qd0, wh=0.04)
    if integrator == "semi_implicit_euler":
        h0 /= 10  # first order: deeper into the asymptotic range
    T = 400 * h0
    hs = (2 * h0, h0, h0 / 2)
    ref = _final(r, q0, qd0, tau, h0 / 8, T, method, "rk4")
    errs = [_diff(r, _final(r, q0, qd0, tau, h, T, method, integrator), ref) for h in hs]
    rates = [np.log2(errs[k] / errs[k + 1]) for k in range(2)]
    print(r.desc.name, method, integrator, "errors", errs, "observed orders", rates)
    # observed order within 0.5 of the theoretical one on both halvings
    assert all(abs(p - order) < 0.5 for p in rates), rates


def test_semi_implicit_euler_has_no_energy_drift(robot):
    """Symplectic Euler keeps the energy error bounded (it oscillates, no secular drift)."""
    r = robot
    for k in range(r.n_j):
        r.params.damping[k] = 0.0
    q0, qd0 = random_state(r, np.random.default_rng(51), v=2.0)
    n = 40_000
    _, Q, QD = r.simulate(q0, qd0, np.zeros(4), 5e-6, n, method="lda", integrator="semi_implicit_euler",
                          stride=100)
    E = np.array([sum(r.energy(q, v)) for q, v in zip(Q, QD)])
    dev = np.abs(E - E[0]) / E[0]
    half = len(dev) // 2
    # the error in the second half is no larger than twice that of the first: bounded, not growing
    assert dev[half:].max() < 2 * dev[:half].max()
