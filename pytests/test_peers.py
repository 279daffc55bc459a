"""Cross-validation with a peer: Pinocchio's constrained forward dynamics (constraintDynamics) on
the same robot built from the same description (scdd.peers.pinocchio_model)."""
import numpy as np
import pytest

from conftest import random_inputs, random_state

pytest.importorskip("pinocchio")
from scdd import peers  # noqa: E402

# Pinocchio solves the same constrained dynamics with its own algorithms (ABA-based, proximal
# KKT with mu = 1e-14); both are exact up to round-off in well-conditioned factorizations, so
# the accelerations agree to about 1e-15 relative at n_ek = 1 and 1e-11 at n_ek = 16 here. The
# bound is the 1e-8 relative: any difference in a mass, axis, placement, spring, armature,
# gravity or closure shows at 1e-3 or more.
REL = 1e-8


def test_accelerations_agree_with_pinocchio(case):
    r = case
    pm = peers.pinocchio_model(r.desc)
    rng = np.random.default_rng(60)
    worst = 0.0
    for _ in range(10):
        q, qd = random_state(r, rng)
        tau = random_inputs(r, rng)
        ours = r.forward(q, qd, tau, method="scdd")
        theirs = peers.pinocchio_forward(r, pm, q, qd, tau)
        worst = max(worst, np.linalg.norm(ours - theirs) / np.linalg.norm(ours))
    print(f"{r.desc.name}: max relative difference to Pinocchio constraintDynamics: {worst:.2e}")
    assert worst < REL


def test_pinocchio_check_can_fail(robot):
    """The comparison is not vacuous: a 10 % heavier forearm in the Pinocchio model is seen."""
    import dataclasses

    d = robot.desc
    j = d.chains[0].joints[2]
    heavier = dataclasses.replace(j, link=dataclasses.replace(j.link, mass=j.link.mass * 1.1))
    c0 = dataclasses.replace(d.chains[0], joints=(d.chains[0].joints[0], d.chains[0].joints[1], heavier))
    pm = peers.pinocchio_model(dataclasses.replace(d, chains=(c0, d.chains[1])))
    q, qd = random_state(robot, np.random.default_rng(61))
    tau = random_inputs(robot, np.random.default_rng(62))
    ours = robot.forward(q, qd, tau)
    theirs = peers.pinocchio_forward(robot, pm, q, qd, tau)
    assert np.linalg.norm(ours - theirs) / np.linalg.norm(ours) > 1e-4
