"""Float near the FIVE-BAR's parallel (type II) singularity, the collinear forearms: wherever the
float build's assemble or jacobian is off the double build by more than BOUND, it says so (the
warning bit SCDD_WARN_PASSIVE_SINGULAR, or SCDD_ERR_SINGULAR); far from the singularity neither
precision warns.

Why float goes wrong there: Newton accepts a closure residual of some ulps of the reach; at a
fold of the closure the dependent coordinates then sit off by that residual times ||Ad^-1||, and
W (the passive velocities, G) relatively by about its square. The generated code estimates this
from the LU it has (inverse.c.in, accuracy_check); the test checks the estimate against double."""
import math

import numpy as np
import pytest

import scdd

# the float build's acceptance figure (pytests/test_target.py FLOAT_BOUND): beyond it a result
# must come with the warning
BOUND = 1e-3
WARN = 1  # SCDD_WARN_PASSIVE_SINGULAR
A = math.acos(0.8)  # 0.1 + 0.25 cos(a) = 0.3: elbows 2 L2 apart, forearms collinear
Q_SINGULAR = np.array([math.pi - A, 0.0, -(math.pi - A), A, 0.0, math.pi - A])
QD_AE = np.array([1.0, 0.0, -0.5, 0.0])


@pytest.fixture(scope="module")
def robots():
    return scdd.load("five_bar"), scdd.load("five_bar", real="float")


def _call(robot, f):
    """(result or None for SCDD_ERR_SINGULAR, warning bits of this call)."""
    robot.data.warnings = 0
    try:
        return f(), int(robot.warnings)
    except scdd.StatusError as e:
        assert "singular" in str(e), e
        return None, int(robot.warnings)


def _cases(deltas):
    """(delta, q_ae, tree q) on the workspace side of the singularity, left and right drive moved."""
    out = []
    for d in deltas:
        for k, tree_k, sgn in ((0, 0, -1.0), (2, 3, 1.0)):
            q_ae = np.array([math.pi - A, 0.0, A, 0.0])
            q_ae[k] += sgn * d
            q = Q_SINGULAR.copy()
            q[tree_k] += sgn * d
            out.append((d, q_ae, q))
    return out


def _off(x, ref):
    return float(np.max(np.abs(x - ref)) / np.max(np.abs(ref)))


def test_float_near_the_singularity_warns_where_it_is_off(robots):
    rd, rf = robots
    checked = warned = 0
    for d, q_ae, q in _cases(np.geomspace(2e-6, 1e-5, 9)):
        (qD, qdD), wD = _call(rd, lambda: rd.assemble(q_ae, QD_AE, guess=Q_SINGULAR))
        GD, wjD = _call(rd, lambda: rd.jacobian(q)[0])
        assert GD is not None and not (wD | wjD) & WARN, d  # double: well inside its precision here
        F, wF = _call(rf, lambda: rf.assemble(q_ae, QD_AE, guess=Q_SINGULAR))
        GF, wjF = _call(rf, lambda: rf.jacobian(q)[0])
        for res, ref, w, what in ((None if F is None else F[1], qdD, wF, "assemble qd"), (GF, GD, wjF, "jacobian G")):
            if res is None:
                continue  # SCDD_ERR_SINGULAR: said so
            checked += 1
            if _off(res, ref) > BOUND:
                warned += 1
                assert w & WARN, f"{what} at {d:.1e} rad: {_off(res, ref):.1e} off double without the warning"
    assert checked >= 20 and warned >= 10  # the sweep does reach results beyond the bound


def test_far_from_the_singularity_no_warning(robots):
    """0.1 and 0.5 rad from the collinear forearms, and the home pose, in both precisions."""
    for r in robots:
        for d, q_ae, _q in _cases([0.1, 0.5]):
            (qa, _), w = _call(r, lambda: r.assemble(q_ae, QD_AE, guess=Q_SINGULAR))
            G, wj = _call(r, lambda: r.jacobian(qa)[0])
            assert G is not None and not (w | wj) & WARN, (r.real, d)
        G, wj = _call(r, lambda: r.jacobian(r.home)[0])
        assert G is not None and not wj & WARN, r.real
