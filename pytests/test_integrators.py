"""The fixed-step integrators converge at their order, on the tree state (SCDD, KKT) and on the
independent state (L-D'A)."""
import numpy as np
import pytest

from conftest import random_state

T = 0.02  # s: about 12 periods of the 600 Hz arm modes


def _final(r, q0, qd0, h, method, integrator):
    n = int(round(T / h))
    _, Q, QD = r.simulate(q0, qd0, np.array([0.2, 0.0, -0.1, 0.0]), h, n, method=method,
                          integrator=integrator, stride=n)
    return np.concatenate([Q[-1], QD[-1]])


@pytest.mark.parametrize("method", ["scdd", "kkt", "lda"])
@pytest.mark.parametrize("integrator,order", [("rk4", 4), ("semi_implicit_euler", 1)])
def test_convergence_order(robot, method, integrator, order):
    rng = np.random.default_rng(50)
    q0, qd0 = random_state(robot, rng, v=1.0)
    hs = (2e-5, 1e-5, 5e-6) if integrator == "rk4" else (2e-6, 1e-6, 5e-7)
    ref_h = hs[-1] / 4
    ref = _final(robot, q0, qd0, ref_h, method, "rk4")
    errs = [np.linalg.norm(_final(robot, q0, qd0, h, method, integrator) - ref) for h in hs]
    rates = [np.log2(errs[k] / errs[k + 1]) for k in range(2)]
    print(method, integrator, "errors", errs, "observed orders", rates)
    # observed order within 0.5 of the theoretical one on both halvings
    assert all(abs(p - order) < 0.5 for p in rates), rates


def test_semi_implicit_euler_has_no_energy_drift(robot):
    """Symplectic Euler keeps the energy error bounded (it oscillates, no secular drift)."""
    r = robot
    for k in range(r.n_t):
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
