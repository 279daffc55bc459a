"""Energy conservation and dissipation, skew symmetry of M' - 2C, the CRBA against the Jacobian
form of M, and an independent planar model of a FIVE-BAR chain written by hand."""
import math

import numpy as np
import pytest

from conftest import omega_max, random_state
from scdd.model.kinematics import ChainModel, NumParams
from scdd.verify.validate import energy_run as _energy_run
from scdd.verify.validate import no_damping as _no_damping


def test_energy_is_conserved_within_the_rk4_bound(case):
    """No damping, no input: E = T + V is constant up to RK4's error. RK4's local error on an
    oscillation of frequency w is (w h)^5 / 120 of the amplitude, so over N steps the relative
    drift of the energy above its rest value is at most 2 N (w_max h)^5 / 120, w_max the highest
    mode of the linearized robot. Halving h must shrink the drift by at least 2^3 (4th order; 3
    allows for noise). Steps: w_max h = 0.08 and 0.04, 2000 and 4000 of them."""
    r = case
    _no_damping(r)
    rng = np.random.default_rng(20)
    q0, qd0 = random_state(r, rng, v=2.0)
    w = omega_max(r, q0, qd0)
    T0, _ = r.energy(q0, qd0)
    # the energy in motion: kinetic plus spring energy (gravity's share is an arbitrary offset)
    scale = T0 + sum(0.5 * r.params.stiffness[k] * q0[k] ** 2 for k in range(r.n_j))
    drifts = {}
    for wh, n in ((0.08, 2000), (0.04, 4000)):
        h = wh / w
        for method in ("scdd", "lda"):
            E = _energy_run(r, q0, qd0, h, n, method)
            drift = np.max(np.abs(E - E[0])) / scale
            bound = 2 * n * wh ** 5 / 120
            drifts[(wh, method)] = drift
            print(f"{r.desc.name} {method}: h = {h:.2e} s (w_max = {w:.0f} rad/s), drift {drift:.3e}, bound {bound:.3e}")
            assert drift < bound
    for method in ("scdd", "lda"):
        assert drifts[(0.08, method)] / drifts[(0.04, method)] > 8


def test_energy_never_increases_with_damping(base_case):
    r = base_case  # described spring damping
    rng = np.random.default_rng(21)
    q0, qd0 = random_state(r, rng, v=2.0)
    w = omega_max(r, q0, qd0)
    h, n = 0.04 / w, 4000
    E = _energy_run(r, q0, qd0, h, n, "scdd")
    steps = n // 200
    # allowance per sample: RK4's own error over the sample (same bound as above)
    tol = 2 * steps * 0.04 ** 5 / 120 * r.energy(q0, qd0)[0]
    assert np.all(np.diff(E) <= tol)
    assert E[-1] < E[0] - 100 * tol  # and it really dissipates


def test_coriolis_skew_symmetry_per_chain(case):
    """M' - 2C skew symmetric (chains with a Coriolis kernel); for longer chains the passivity
    identity qd^T (M' - 2C) qd = 0 with C qd from the bias."""
    r = case
    for k in range(r.n_j):
        r.params.damping[k] = 0.0
        r.params.stiffness[k] = 0.0
    for c in range(3):
        r.params.gravity[c] = 0.0
    rng = np.random.default_rng(22)
    for _ in range(3):
        q, qd = random_state(r, rng, v=3.0)
        for i, sl in enumerate(r.slices):
            n = sl.stop - sl.start
            qi, vi = q[sl], qd[sl] + rng.uniform(-1, 1, n)
            eps = 1e-6
            Mdot = (r.chain(i, "dynamics", qi + eps * vi, vi)["M"] - r.chain(i, "dynamics", qi - eps * vi, vi)["M"]) / (2 * eps)
            Cq = r.chain(i, "dynamics", qi, vi)["bias"]  # no gravity, springs, damping: C qd
            # central differences: error O(eps^2) plus round-off eps_mach |M| / eps ~ 1e-10
            scale = np.abs(Mdot).max() * np.abs(vi).max() ** 2
            assert abs(vi @ Mdot @ vi - 2 * vi @ Cq) < 1e-7 * scale
            if hasattr(r.lib, f"{r.desc.name}_chain{i}_coriolis"):
                C = r.chain(i, "coriolis", qi, vi)
                assert np.abs(C).max() > 1e-3
                S = Mdot - 2 * C
                assert np.abs(S + S.T).max() < 1e-7 * np.abs(Mdot).max()
                # two derivations of the velocity terms: RNEA's bias and the Jacobian-form C
                assert np.allclose(C @ vi, Cq, rtol=1e-9, atol=1e-9 * np.abs(Cq).max())


def test_crba_equals_the_jacobian_form(case):
    """The generated mass matrix (composite rigid bodies) equals sum m J^T J + J_w^T I J_w
    evaluated independently in Python."""
    r = case
    P = NumParams(r.desc)
    rng = np.random.default_rng(25)
    q, _ = random_state(r, rng)
    for i, sl in enumerate(r.slices):
        ref = np.array(ChainModel(r.desc, i, P).mass_matrix_jacobian(list(q[sl])))
        got = r.chain(i, "dynamics", q[sl], np.zeros(sl.stop - sl.start))["M"]
        assert np.allclose(got, ref, rtol=1e-12, atol=1e-14 * np.abs(ref).max())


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


def test_platform_inertia_against_its_kinetic_energy(base_case):
    """The platform's M_x is the Hessian of its kinetic energy in the twist (independent kernels)."""
    r = base_case
    if r.desc.platform is None:
        pytest.skip("no platform")
    rng = np.random.default_rng(26)
    q, _ = random_state(r, rng)
    x = q[r.n_j:]
    nu = rng.uniform(-1, 1, r.desc.dx)
    M = r.platform("dynamics", x, nu)["M"]
    e = np.zeros(2)
    fb = lambda a: r.ffi.from_buffer("double[]", np.ascontiguousarray(a, dtype=float))  # noqa: E731
    r.lib.__getattr__(f"{r.desc.name}_platform_energy")(r.params, fb(x), fb(nu), r.ffi.from_buffer("double[]", e))
    assert math.isclose(e[0], 0.5 * nu @ M @ nu, rel_tol=1e-12)
