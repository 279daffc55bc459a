"""forward over a batch of states (one C call, <robot>_forward_batch) against the loop of single
forward calls, and the failing row named."""
import numpy as np
import pytest

import scdd
from conftest import BASE, case_id, get, random_inputs, random_state


def _states(r, n, seed):
    rng = np.random.default_rng(seed)
    rows = [random_state(r, rng) for _ in range(n)]
    q = np.array([a for a, _ in rows])
    qd = np.array([b for _, b in rows])
    tau = np.array([random_inputs(r, rng) for _ in range(n)])
    return q, qd, tau


@pytest.mark.parametrize("c", BASE + [("five_bar", 4)], ids=case_id)
@pytest.mark.parametrize("method", ["scdd", "lda", "kkt"])
def test_batch_equals_loop(c, method):
    """On the FIVE-BAR, SCDD runs in structure-of-arrays blocks of 4 (scdd.generator.soa): 23 rows are five
    blocks and three rows through forward."""
    r = get(*c)
    q, qd, tau = _states(r, 23, 1)
    one = np.array([r.forward(q[k], qd[k], tau[k], method=method) for k in range(len(q))])
    many = r.forward(q, qd, tau, method=method)
    assert many.shape == (len(q), r.n_v)
    assert np.array_equal(many, one)  # the same per-state code: bit for bit
    # and it is the dynamics: another method agrees to round-off
    other = r.forward(q, qd, tau, method="lda" if method != "lda" else "kkt")
    assert np.allclose(many, other, rtol=1e-7, atol=1e-7 * np.abs(other).max())


def test_batch_paper_guess_carries_like_the_loop(robot):
    q, qd, tau = _states(robot, 10, 2)
    one = np.array([robot.forward(q[k], qd[k], tau[k], method="scdd_paper", sweeps=3,
                                  guess=np.zeros(robot.n_ae) if k == 0 else None) for k in range(len(q))])
    many = robot.forward(q, qd, tau, method="scdd_paper", sweeps=3, guess=np.zeros(robot.n_ae))
    assert np.array_equal(many, one)


def test_batch_actuated_inputs_only(robot):
    q, qd, tau = _states(robot, 5, 3)
    ta = tau[:, [list(robot.idx_ae).index(g) for g in robot.idx_a]]
    assert np.array_equal(robot.forward(q, qd, ta), robot.forward(q, qd, tau))


def test_batch_bad_row_is_named(robot):
    q, qd, tau = _states(robot, 8, 4)
    q[5, 0] = np.nan
    qd[6, 1] = np.inf
    with pytest.raises(scdd.StatusError, match=r"row 5 of 8") as e:
        robot.forward(q, qd, tau)
    assert e.value.row == 5
    assert e.value.code == scdd.runtime.robot.ERR_NONFINITE_INPUT
    st = e.value.status
    assert list(np.flatnonzero(st)) == [5, 6] and st[5] == st[6] == scdd.runtime.robot.ERR_NONFINITE_INPUT


def test_batch_good_rows_still_computed(robot):
    """The C entry point writes every good row and zeroes the bad ones."""
    q, qd, tau = _states(robot, 4, 5)
    ref = robot.forward(q, qd, tau)
    q[2, 1] = np.nan
    out = np.full((4, robot.n_v), 7.0)
    st = np.full(4, 99, dtype=np.intc)
    ffi, fb = robot.ffi, lambda a: robot.ffi.from_buffer("double[]", a)
    rc = robot.lib.five_bar_forward_batch(robot.params, robot.options, 0, 4, fb(np.ascontiguousarray(q)),
                                          fb(np.ascontiguousarray(qd)), fb(np.ascontiguousarray(tau)), fb(out),
                                          ffi.cast("scdd_status *", ffi.from_buffer("int[]", st)), robot.data)
    assert rc == scdd.runtime.robot.ERR_NONFINITE_INPUT
    assert list(st) == [0, 0, rc, 0]
    assert np.array_equal(out[[0, 1, 3]], ref[[0, 1, 3]]) and not out[2].any()
    assert robot.lib.five_bar_forward_batch(robot.params, robot.options, 0, -1, fb(out), fb(out), fb(out), fb(out),
                                            ffi.cast("scdd_status *", ffi.from_buffer("int[]", st)),
                                            robot.data) == scdd.runtime.robot.ERR_BAD_ARGUMENT
    assert robot.lib.five_bar_forward_batch(robot.params, robot.options, 0, 0, ffi.NULL, fb(out), fb(out), fb(out),
                                            ffi.cast("scdd_status *", ffi.from_buffer("int[]", st)),
                                            robot.data) == scdd.runtime.robot.ERR_NULL


def test_batch_shapes_checked(robot):
    q, qd, tau = _states(robot, 3, 6)
    with pytest.raises(ValueError, match="qd must have shape"):
        robot.forward(q, qd[:2], tau)
    with pytest.raises(ValueError, match="tau must have shape"):
        robot.forward(q, qd, tau[:, :1])


def test_batch_empty(robot):
    out = robot.forward(np.zeros((0, robot.n_q)), np.zeros((0, robot.n_v)), np.zeros((0, robot.n_ae)))
    assert out.shape == (0, robot.n_v)


def test_soa_blocks_are_generated_for_the_five_bar_only():
    from scdd.generator import soa

    for name, has in (("five_bar", True), ("triglide", False), ("hexa", False)):
        text = (get(name).gen_dir / f"{name}.c").read_text()
        assert (f"{name}_chain0_dynamics_x{soa.BLOCK}(" in text) == has, name


def test_batch_nonfinite_parameter_named_in_a_block(robot):
    """A NaN parameter inside an SoA block: every row fails as SCDD_ERR_NONFINITE_INPUT, as forward
    reports it (checked in C, bypassing Python's check_params)."""
    q, qd, tau = _states(robot, 8, 7)
    robot.param("tip_mass")[0] = np.nan
    st = np.full(8, 99, dtype=np.intc)
    out = np.ones((8, robot.n_v))
    ffi, fb = robot.ffi, lambda a: robot.ffi.from_buffer("double[]", a)
    rc = robot.lib.five_bar_forward_batch(robot.params, robot.options, 0, 8, fb(np.ascontiguousarray(q)),
                                          fb(np.ascontiguousarray(qd)), fb(np.ascontiguousarray(tau)), fb(out),
                                          ffi.cast("scdd_status *", ffi.from_buffer("int[]", st)), robot.data)
    single = robot.lib.five_bar_forward(robot.params, robot.options, 0, fb(np.ascontiguousarray(q[0])),
                                        fb(np.ascontiguousarray(qd[0])), fb(np.ascontiguousarray(tau[0])),
                                        fb(np.zeros(robot.n_v)), robot.data)
    assert rc == single == scdd.runtime.robot.ERR_NONFINITE_INPUT
    assert (st == rc).all() and not out.any()
    with pytest.raises(scdd.StatusError, match="parameters"):
        robot.forward(q, qd, tau)


def test_batch_float_build_equals_its_loop(robot):
    """The float build's blocks against its own single calls (float32 results)."""
    f = scdd.load("five_bar", real="float")
    q, qd, tau = _states(robot, 9, 8)
    many = f.forward(q, qd, tau)
    assert many.dtype == np.float32
    assert np.array_equal(many, np.array([f.forward(q[k], qd[k], tau[k]) for k in range(len(q))]))


def test_batch_blocks_with_torque_ripple_equal_the_loop():
    """A robot with torque ripple (its free accelerations take the configuration too) keeps the
    block form exact."""
    from scdd.model import description
    from scdd.analysis import effects

    d = description.load("five_bar")
    p = effects.draw(d, "torque_ripple", np.random.default_rng(4))
    r = scdd.runtime.robot.Robot(effects.describe(d, [("torque_ripple", p)]))
    q, qd, tau = _states(r, 9, 3)
    one = np.array([r.forward(q[k], qd[k], tau[k]) for k in range(len(q))])
    assert np.array_equal(r.forward(q, qd, tau), one)


def _batch_c(robot, q, qd, tau):
    """five_bar_forward_batch called directly: (status, result rows, return code)."""
    n = len(q)
    out = np.full((n, robot.n_v), 7.0)
    st = np.full(n, 99, dtype=np.intc)
    ffi, fb = robot.ffi, lambda a: robot.ffi.from_buffer("double[]", a)
    rc = robot.lib.five_bar_forward_batch(robot.params, robot.options, 0, n, fb(np.ascontiguousarray(q)),
                                          fb(np.ascontiguousarray(qd)), fb(np.ascontiguousarray(tau)), fb(out),
                                          ffi.cast("scdd_status *", ffi.from_buffer("int[]", st)), robot.data)
    return st, out, rc


def _single_c(robot, q, qd, tau):
    out = np.full(robot.n_v, 7.0)
    fb = lambda a: robot.ffi.from_buffer("double[]", a)  # noqa: E731
    rc = robot.lib.five_bar_forward(robot.params, robot.options, 0, fb(np.ascontiguousarray(q)),
                                    fb(np.ascontiguousarray(qd)), fb(np.ascontiguousarray(tau)), fb(out), robot.data)
    return rc, out


def test_batch_angle_beyond_the_lane_range_goes_row_by_row(robot):
    """A joint angle beyond the branch-free sine-cosine's range (|x| > 8e5: libm's sin and cos in
    forward): its block runs row by row through forward; every row as the single call gives it,
    bit for bit, and the other blocks unchanged."""
    q, qd, tau = _states(robot, 12, 9)
    ref = robot.forward(q, qd, tau)
    q[5, 0] += 2.0 * np.pi * 2 ** 18  # 1.6e6: the same angle for the dynamics, beyond the lane range
    q[9, 3] = -9.0e5 + 0.3
    st, out, rc = _batch_c(robot, q, qd, tau)
    one = [_single_c(robot, q[k], qd[k], tau[k]) for k in range(len(q))]
    assert rc == 0 and not st.any() and all(r == 0 for r, _ in one)
    assert np.array_equal(out, np.array([o for _, o in one]))
    others = [k for k in range(12) if k not in (5, 9)]
    assert np.array_equal(out[others], ref[others])
    assert np.allclose(out[5], ref[5], rtol=1e-6, atol=1e-6 * np.abs(ref[5]).max())


def test_batch_nonfinite_result_in_a_block(robot):
    """A row whose inputs are finite but whose result is not (a velocity that overflows the bias
    forces): the block's branch-free pass flags it, forward redoes it (its status, its zeroed row);
    the block's other rows keep their results bit for bit."""
    q, qd, tau = _states(robot, 8, 10)
    ref = robot.forward(q, qd, tau)
    qd[2] = 1e200
    tau[6, 0] = 1e308
    st, out, rc = _batch_c(robot, q, qd, tau)
    singles = [_single_c(robot, q[k], qd[k], tau[k]) for k in range(8)]
    assert [int(s) for s in st] == [r for r, _ in singles]
    assert st[2] != 0 and st[6] != 0 and rc == st[2]
    assert not out[2].any() and not out[6].any()
    good = [0, 1, 3, 4, 5, 7]
    assert not st[good].any()
    assert np.array_equal(out[good], ref[good])
    assert np.array_equal(out, np.array([o for _, o in singles]))


def test_batch_not_positive_definite_in_the_blocks(robot):
    """A joint that moves no mass (th_p1: its link's mass and inertia, its rotor inertia and the
    chain's tip mass zero, each in its physical range) makes the chain inertia singular: the
    blocks' factorizations run to the end and flag the rows, forward redoes them: every row
    SCDD_ERR_NOT_POSITIVE_DEFINITE and zeroed, as the single calls give it. (A negative tip mass,
    which made it indefinite, is now refused as a parameter: SCDD_ERR_BAD_PARAMETER.)"""
    q, qd, tau = _states(robot, 9, 13)
    g = robot.joint_names.index("th_p1")
    for name in ("mass", "rotor_inertia", "inertia"):
        robot.param(name)[g] = 0.0
    robot.param("tip_mass")[0] = 0.0
    st, out, rc = _batch_c(robot, q, qd, tau)
    singles = [_single_c(robot, q[k], qd[k], tau[k]) for k in range(9)]
    assert rc == scdd.runtime.robot.ERR_NOT_PD
    assert [int(s) for s in st] == [r for r, _ in singles] == [scdd.runtime.robot.ERR_NOT_PD] * 9
    assert not out.any()


@pytest.mark.parametrize("n", [8, 9])
def test_batch_side_outputs_are_the_last_rows(robot, n):
    """After a batch the data structure holds the last row's side outputs (multipliers, tip
    forces), as after a loop of forward, whether the last row was in a block (8) or not (9)."""
    q, qd, tau = _states(robot, n, 14)
    robot.forward(q, qd, tau)
    lam, f = robot.multipliers(), robot.tip_forces()
    robot.forward(q[0], qd[0], tau[0])
    robot.forward(q[-1], qd[-1], tau[-1])
    assert np.array_equal(lam, robot.multipliers()) and np.array_equal(f, robot.tip_forces())
