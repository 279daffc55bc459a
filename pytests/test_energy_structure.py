"""Energy conservation and dissipation, skew symmetry of M' - 2C, and an independent planar
model of a FIVE-BAR chain written by hand from the description's geometry."""
import math

import numpy as np
import pytest

from conftest import random_state


def _no_damping(r):
    for k in range(r.n_t):
        r.params.damping[k] = 0.0
        r.params.viscous[k] = 0.0
        r.params.coulomb[k] = 0.0


def _omega_max(r, q, qd):
    """Highest natural frequency of the linearized robot at q: sqrt(max eig(M_c^-1 K_c))."""
    r.forward(q, qd, np.zeros(r.n_ae), method="lda")
    Mc = np.array([r.data.Mc[k] for k in range(r.n_ae ** 2)]).reshape(r.n_ae, r.n_ae)
    W = np.array([r.data.W[k] for k in range(r.n_t * r.n_ae)]).reshape(r.n_t, r.n_ae)
    K = np.diag([r.params.stiffness[k] for k in range(r.n_t)])
    return math.sqrt(max(np.linalg.eigvals(np.linalg.solve(Mc, W.T @ K @ W)).real))


def _energy_run(r, q0, qd0, h, T, method):
    n = int(round(T / h))
    _, Q, QD = r.simulate(q0, qd0, np.zeros(r.n_ae), h, n, method=method, stride=max(1, n // 200))
    E = np.array([sum(r.energy(q, v)) for q, v in zip(Q, QD)])
    return E


@pytest.mark.parametrize("method", ["scdd", "lda", "kkt"])
def test_energy_is_conserved_within_the_rk4_bound(robot, method):
    """No damping, no input: E = T + V is constant up to RK4's error. RK4's local error on an
    oscillation of frequency w is (w h)^5 / 120 of the amplitude, so over N steps the relative
    energy drift is at most 2 N (w_max h)^5 / 120, w_max the highest mode of the linearized robot.
    Halving h must also shrink the drift by at least 2^3 (RK4 is 4th order; 3 allows for noise)."""
    r = robot
    _no_damping(r)
    rng = np.random.default_rng(20)
    q0, qd0 = random_state(r, rng, e_spread=2e-5, v=2.0)
    w = _omega_max(r, q0, qd0)
    T = 0.2
    drifts = {}
    for h in (2e-5, 1e-5):
        E = _energy_run(r, q0, qd0, h, T, method)
        # gravity is out of the plane, so E is kinetic + spring energy (no arbitrary offset)
        assert r.energy(q0, qd0)[0] > 0
        drift = np.max(np.abs(E - E[0])) / abs(E[0])
        bound = 2 * (T / h) * (w * h) ** 5 / 120
        drifts[h] = drift
        print(f"{method}: h = {h:g} s, w_max = {w:.0f} rad/s, relative energy drift {drift:.3e}, bound {bound:.3e}")
        assert drift < bound
    assert drifts[2e-5] / drifts[1e-5] > 8


def test_energy_never_increases_with_damping(robot):
    r = robot  # default description: spring damping 40 N s/m
    rng = np.random.default_rng(21)
    q0, qd0 = random_state(r, rng, e_spread=2e-5, v=2.0)
    h, T = 1e-5, 0.1
    w = _omega_max(r, q0, qd0)
    E = _energy_run(r, q0, qd0, h, T, "scdd")
    steps_per_sample = int(round(T / h)) // 200
    # allowance per sample: RK4's own error over the sample (same bound as above)
    tol = 2 * steps_per_sample * (w * h) ** 5 / 120 * abs(E[0])
    assert np.all(np.diff(E) <= tol)
    assert E[-1] < E[0] - 100 * tol  # and it really dissipates


def test_coriolis_skew_symmetry_per_chain(robot):
    r = robot
    rng = np.random.default_rng(22)
    for _ in range(10):
        q, qd = random_state(r, rng, v=3.0)
        for i, sl in enumerate(r.slices):
            qi, vi = q[sl], qd[sl] + rng.uniform(-1, 1, sl.stop - sl.start)
            eps = 1e-6
            Mp = r.chain(i, "dynamics", qi + eps * vi, vi)["M"]
            Mm = r.chain(i, "dynamics", qi - eps * vi, vi)["M"]
            Mdot = (Mp - Mm) / (2 * eps)
            C = r.chain(i, "coriolis", qi, vi)
            S = Mdot - 2 * C
            assert np.abs(C).max() > 1e-3  # non-trivial
            # central differences: error O(eps^2) plus round-off eps_mach |M| / eps ~ 1e-10
            assert np.abs(S + S.T).max() < 1e-7 * np.abs(Mdot).max()


def test_bias_is_coriolis_plus_gravity_springs_damping(robot):
    """RNEA's bias (velocity terms) equals the Jacobian-form C qd: two independent derivations."""
    r = robot
    rng = np.random.default_rng(23)
    r.params.gravity[0] = 1.3  # tilt gravity into the plane so eta is not zero
    r.params.gravity[1] = -2.1
    for _ in range(10):
        q, qd = random_state(r, rng, v=3.0)
        for i, sl in enumerate(r.slices):
            qi, vi = q[sl], qd[sl]
            b = r.chain(i, "dynamics", qi, vi)["bias"]
            b0 = r.chain(i, "dynamics", qi, np.zeros_like(vi))["bias"]  # eta + K q (no velocity)
            damp = np.array([r.params.damping[sl.start + k] for k in range(len(vi))]) * vi
            C = r.chain(i, "coriolis", qi, vi)
            assert np.allclose(b - b0 - damp, C @ vi, rtol=1e-10, atol=1e-10)


def _hand_chain(q, base, L1, m1, m_elbow, m2, L2, I1, I2, m_tip, rotor, g):
    """Independent planar model of one FIVE-BAR chain [th_a, e, th_p]: M by the definition
    sum m J^T J + I J_w^T J_w, gravity torques by differentiating the potential."""
    def pts(q):
        th, e, tp = q
        u1 = np.array([math.cos(th), math.sin(th)])
        u2 = np.array([math.cos(th + tp), math.sin(th + tp)])
        el = base + (L1 + e) * u1
        return [base + L1 / 2 * u1, el, el + L2 / 2 * u2, el + L2 * u2]

    masses = [m1, m_elbow, m2, m_tip]
    eps = 1e-7
    J = []
    for k in range(3):
        dq = np.zeros(3)
        dq[k] = eps
        J.append([(a - b) / (2 * eps) for a, b in zip(pts(q + dq), pts(q - dq))])
    M = np.zeros((3, 3))
    for b, m in enumerate(masses):
        Jb = np.array([J[k][b] for k in range(3)]).T  # 2 x 3
        M += m * Jb.T @ Jb
    Jw1 = np.array([1.0, 0, 0])
    Jw2 = np.array([1.0, 0, 1.0])
    M += I1 * np.outer(Jw1, Jw1) + I2 * np.outer(Jw2, Jw2) + np.diag([rotor, 0, 0])
    V = lambda q: -sum(m * (g[:2] @ p) for m, p in zip(masses, pts(q)))  # noqa: E731
    eta = np.array([(V(q + eps * np.eye(3)[k]) - V(q - eps * np.eye(3)[k])) / (2 * eps) for k in range(3)])
    return M, eta


def test_chain_dynamics_against_a_hand_written_planar_model(robot):
    r = robot
    r.params.gravity[0] = 2.0
    r.params.gravity[1] = -9.81
    g = np.array([2.0, -9.81, -9.81])
    rng = np.random.default_rng(24)
    for _ in range(10):
        q, _ = random_state(r, rng)
        for i, (sl, bx) in enumerate(zip(r.slices, (-0.10, 0.10))):
            qi = q[sl]
            out = r.chain(i, "dynamics", qi, np.zeros(3))
            Mh, eta = _hand_chain(qi, np.array([bx, 0.0]), 0.25, 1.0, 0.2, 0.5, 0.30,
                                  1.0 * 0.25 ** 2 / 12, 0.5 * 0.30 ** 2 / 12, 0.3 if i == 0 else 0.0, 2e-4, g)
            # finite-difference Jacobians: error O(eps^2) ~ 1e-14, round-off ~ 1e-9 of the terms
            assert np.allclose(out["M"], Mh, rtol=1e-7, atol=1e-9)
            spring = np.array([0.0, 5.464e6 * qi[1], 0.0])
            assert np.allclose(out["bias"] - spring, eta, rtol=1e-6, atol=1e-7)
