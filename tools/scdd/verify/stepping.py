"""The largest stable fixed step of a robot, per integrator, for the generated header's
``<ROBOT>_H_MAX_<INTEGRATOR>`` macros (``scdd gen``).

An explicit integrator stays stable on the linearized robot while h times its highest natural
frequency omega_max stays inside the integrator's stability region. The springs' damping is light
on the reference robots, so the binding eigenvalues lie near the imaginary axis, where classical
RK4 is stable for |h lambda| <= 2 sqrt(2) and symplectic Euler for h omega < 2. omega_max is the
largest of ``scdd.verify.validate.omega_max`` over the home pose and random poses of the workspace (the
actuated coordinates spread as ``scdd.runtime.states.random_state`` with ``SPREAD``); the macro is MARGIN
times the bound at that omega, leaving room for a stiffer pose the sample missed."""
from __future__ import annotations

import numpy as np

from ..generator.codegen import MARGIN, POSES, STABILITY_BOUND  # noqa: F401 (stepping's constants)
from . import validate
from ..runtime.states import random_state

SPREAD = 3.0      # random_state spread: +-0.3 rad or +-6 cm on the actuated coordinates


def omega_max_over_workspace(r, poses=POSES, seed=0):
    """The highest natural frequency (rad/s) over home and ``poses`` random poses, and its pose."""
    q, qd = r.assemble(r.home[r.idx_ae])
    best = (validate.omega_max(r, q, np.zeros(r.n_v)), q)
    rng = np.random.default_rng(seed)
    for _ in range(poses):
        q, _ = random_state(r, rng, spread=SPREAD, v=0.0)
        w = validate.omega_max(r, q, np.zeros(r.n_v))
        if w > best[0]:
            best = (w, q)
    return best


def step_limits(desc, poses=POSES, seed=0) -> dict:
    """{"omega_max": rad/s, "rk4": s, "semi_implicit_euler": s} for a description (0 steps: no
    springs, no limit from them). Builds the robot (scdd.load's cache)."""
    from ..runtime.robot import Robot

    r = Robot(desc)
    w, _ = omega_max_over_workspace(r, poses, seed)
    out = {"omega_max": w}
    for name, bound in STABILITY_BOUND.items():
        out[name] = 0.0 if w == 0 else MARGIN * bound / w
    return out
