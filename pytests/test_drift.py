"""Closure drift over 1e5 RK4 steps: without Baumgarte, with it, and the chapter's lagged loop."""
import numpy as np

from conftest import random_state, stable_step
from scdd.verify.validate import closure_history as _closure_history
from scdd.verify.validate import drive as _drive


def test_closure_drift(case):
    r = case
    rng = np.random.default_rng(30)
    q0, qd0 = random_state(r, rng, v=0.2)
    h = stable_step(r, q0, qd0)
    n = 100_000 if r.desc.n_ek == 1 else 20_000
    tau = _drive(r, q0, n, h)
    free = _closure_history(r, q0, qd0, tau, h, n, "scdd", None)
    stab = _closure_history(r, q0, qd0, tau, h, n, "scdd", ("default", h))
    free_e = _closure_history(r, q0, qd0, tau, h, n, "scdd", None, "semi_implicit_euler")
    stab_e = _closure_history(r, q0, qd0, tau, h, n, "scdd", ("default", h), "semi_implicit_euler")
    print(f"{r.desc.name}: closure error after {n} steps of {h:.2e} s: RK4 no Baumgarte {free[-1]:.3e} m "
          f"(max {free.max():.3e}), Baumgarte {stab[-1]:.3e} m (max {stab.max():.3e}); semi-implicit "
          f"Euler {free_e[-1]:.3e} m, Baumgarte {stab_e[-1]:.3e} m")
    # without stabilization nothing pulls the error back: it grows from the start (which is
    # assembled to the Newton tolerance)
    assert free[-1] > free[0]
    # with Baumgarte the error obeys e'' + 2 w e' + w^2 e = (per-step errors); its steady state is
    # about the per-step error (round-off ~ eps * 1 m ~ 2e-16 m, RK4 truncation smaller) times
    # 1 / (w h) = 20: ~4e-15 m. The bound 1e-12 m leaves a margin of 250.
    assert stab.max() < 1e-12
    # RK4 with compensated summation of the state drifts only by its truncation error and the
    # round-off of the accelerations, which is too little to separate from the stabilized run here;
    # the first-order semi-implicit Euler drifts by O(h) per unit time, which Baumgarte must remove
    assert free_e[-1] > free_e[0]
    assert free_e[-1] > 10 * stab_e[-1]


def test_chapter_loop_drifts_more(robot):
    """The chapter's loop with k = 0 uses the previous step's accelerations: the closure is
    violated at acceleration level by O(h) every step, so it drifts far more than the exact form."""
    r = robot
    rng = np.random.default_rng(31)
    q0, qd0 = random_state(r, rng, v=0.5)
    h, n = 1e-5, 100_000
    tau = _drive(r, q0, n, h)
    free = _closure_history(r, q0, qd0, tau, h, n, "scdd", None)
    paper = _closure_history(r, q0, qd0, tau, h, n, "scdd_paper", None)
    print(f"five_bar: closure error after {n} steps: exact {free[-1]:.3e} m, chapter loop k=0 {paper[-1]:.3e} m")
    assert paper.max() > 100 * free.max()
