import numpy as np
import pytest

import scdd


@pytest.fixture(scope="session")
def five_bar():
    return scdd.load("five_bar")


@pytest.fixture(scope="session")
def five_bar_rigid():
    return scdd.load("five_bar", rigid=True)


@pytest.fixture
def robot(five_bar):
    """The elastic FIVE-BAR with fresh parameters and options (tests may change them)."""
    r = five_bar
    r.lib.five_bar_default_params(r.params)
    r.lib.five_bar_default_options(r.options, 0.0)
    r.data.warnings = 0
    for k in range(r.n_ae):
        r.data.qdd_guess[k] = 0.0
    return r


@pytest.fixture
def rigid(five_bar_rigid):
    r = five_bar_rigid
    r.lib.five_bar_rigid_default_params(r.params)
    r.lib.five_bar_rigid_default_options(r.options, 0.0)
    return r


def random_state(robot, rng, spread=0.15, e_spread=2e-5, v=1.0):
    """A consistent tree state near the home pose: random actuated angles and spring
    deflections, passive joints by the closure; random independent velocities."""
    home = robot.home
    for _ in range(100):
        q_ae = home[robot.idx_ae].copy()
        qd_ae = np.zeros(robot.n_ae)
        for k, g in enumerate(robot.idx_ae):
            if robot.desc.joints[g].role == "elastic":
                q_ae[k] = rng.uniform(-e_spread, e_spread)
                qd_ae[k] = rng.uniform(-0.02, 0.02) * v
            else:
                q_ae[k] += rng.uniform(-spread, spread)
                qd_ae[k] = rng.uniform(-v, v)
        try:
            return robot.assemble(q_ae, qd_ae)
        except scdd.ScddError:
            continue
    raise RuntimeError("no consistent random state found")
