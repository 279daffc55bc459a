"""Random consistent states and inputs near a robot's home pose (tests, float checks, target runs)."""
from __future__ import annotations

import numpy as np

from .robot import StatusError


def random_state(robot, rng, spread=1.0, e_spread=1.0, v=1.0):
    """A consistent tree state near the home pose: random actuated coordinates (0.1 rad or 0.02 m
    times ``spread``) and spring deflections (20 um or 2e-4 rad times ``e_spread``), dependent
    coordinates by the closure; random independent velocities (``v`` rad/s or 0.1 v m/s)."""
    home = robot.home
    for _ in range(100):
        q_ae = home[robot.idx_ae].copy()
        qd_ae = np.zeros(robot.n_ae)
        for k, g in enumerate(robot.idx_ae):
            j = robot.desc.joints[g]
            lin = j.type == "prismatic"
            if j.role == "elastic":
                q_ae[k] = rng.uniform(-1, 1) * e_spread * (2e-5 if lin else 2e-4)
                qd_ae[k] = rng.uniform(-1, 1) * v * (0.02 if lin else 0.2)
            else:
                q_ae[k] += rng.uniform(-1, 1) * spread * (0.02 if lin else 0.1)
                qd_ae[k] = rng.uniform(-1, 1) * v * (0.1 if lin else 1.0)
        try:
            return robot.assemble(q_ae, qd_ae)
        except StatusError:
            continue
    raise RuntimeError("no consistent random state found")


def random_inputs(robot, rng, scale=1.0):
    """Drive inputs (N m or N) on the actuated coordinates, none on the springs."""
    tau = np.zeros(robot.n_ae)
    pos = [list(robot.idx_ae).index(g) for g in robot.idx_a]
    tau[pos] = rng.uniform(-2, 2, len(pos)) * scale
    return tau
