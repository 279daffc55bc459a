"""Closure drift over 1e5 RK4 steps: without Baumgarte, with it, and the chapter's lagged loop."""
import numpy as np

from conftest import random_state

H = 1e-5
N = 100_000


def _closure_history(r, q0, qd0, method, baumgarte):
    r.set_baumgarte(baumgarte)
    for k in range(r.n_ae):
        r.data.qdd_guess[k] = 0.0
    # drive torques that swing the robot around its start (1 s of 2 and 3 Hz), no feedback
    t = np.arange(N + 1) * H
    tau = np.zeros((N + 1, r.n_ae))
    tau[:, 0] = 0.5 * np.sin(2 * np.pi * 2 * t)
    tau[:, 2] = -0.4 * np.sin(2 * np.pi * 3 * t)
    _, Q, QD = r.simulate(q0, qd0, tau, H, N, method=method, stride=N // 100)
    e = np.array([np.linalg.norm(r.closure_error(q)[0]) for q in Q])
    r.set_baumgarte(None)
    return e


def test_closure_drift(robot):
    r = robot
    rng = np.random.default_rng(30)
    q0, qd0 = random_state(r, rng, v=0.5)
    free = _closure_history(r, q0, qd0, "scdd", None)
    stab = _closure_history(r, q0, qd0, "scdd", ("default", H))
    paper = _closure_history(r, q0, qd0, "scdd_paper", None)
    print(f"closure error after {N} steps of {H:g} s: no Baumgarte {free[-1]:.3e} m (max {free.max():.3e}), "
          f"Baumgarte {stab[-1]:.3e} m (max {stab.max():.3e}), chapter loop k=0 {paper[-1]:.3e} m "
          f"(max {paper.max():.3e})")
    # without stabilization nothing pulls the error back: it grows from the initial round-off
    assert free[-1] > 10 * max(free[0], 1e-16)
    # with Baumgarte the error obeys e'' + 2 w e' + w^2 e = (per-step errors); its steady state is
    # about the per-step error (round-off ~ eps * 0.5 m ~ 1e-16 m, RK4 truncation smaller) times
    # 1 / (w h) = 20: ~1e-14 m. The bound 1e-12 m leaves a margin of 100.
    assert stab.max() < 1e-12
    assert stab[-1] < free[-1]
    # the chapter's loop with k = 0 uses the previous step's accelerations: the closure is violated
    # at acceleration level by O(h) every step, so it drifts far more than the exact form
    assert paper.max() > 100 * free.max()
