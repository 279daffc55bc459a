"""Bad numbers and bad configurations give defined error codes, never NaN or a crash."""
import math
import re
import warnings

import numpy as np
import pytest

import scdd
from scdd.runtime.robot import ERR_CLOSURE, ERR_NONFINITE_INPUT, ERR_SINGULAR, ERR_BAD_ARGUMENT
from scdd.runtime.robot import ERR_BAD_PARAMETER, WARN_CLOSURE_ERROR

from conftest import random_inputs, random_state

METHODS = ["scdd", "scdd_paper", "lda", "kkt"]


def _raw_forward(r, method, q, qd, tau):
    """Call the C entry point directly with an output buffer full of NaN."""
    out = np.full(r.n_v, np.nan)
    fb = lambda a: r.ffi.from_buffer("double[]", np.ascontiguousarray(a, dtype=float))  # noqa: E731
    rc = getattr(r.lib, f"{r.desc.name}_forward")(r.params, r.options, scdd.METHODS[method], fb(q), fb(qd),
                                                  fb(tau), r.ffi.from_buffer("double[]", out), r.data)
    return rc, out


@pytest.mark.parametrize("where", ["tau", "q", "qd", "param"])
def test_nonfinite_inputs_every_robot(case, where):
    r = case
    q, qd = random_state(r, np.random.default_rng(44))
    tau = random_inputs(r, np.random.default_rng(45))
    if where == "tau":
        tau[0] = math.nan
    elif where == "q":
        q[-1] = math.inf  # the platform's last coordinate, or a joint
    elif where == "qd":
        qd[r.n_v // 2] = math.nan
    else:
        assert r.params.mass[0] > 0  # a parameter that every method uses
        r.params.mass[0] = math.nan
    for m in METHODS:
        rc, out = _raw_forward(r, m, q, qd, tau)
        assert rc == ERR_NONFINITE_INPUT and np.all(out == 0.0), m
    with pytest.raises(scdd.StatusError, match="non-finite input"):
        r.simulate(q, qd, tau, 1e-6, 3)
    with pytest.raises(scdd.StatusError, match="non-finite input"):
        r.forward(q, qd, tau)


def test_nonfinite_parameter_the_structure_leaves_unused(robot):
    """The planar FIVE-BAR never reads gravity's z component (the generator folds it away): the C
    forward, which checks parameters through its result, returns the right accelerations; the
    explicit parameter check and the Python side (strict) report it."""
    q, qd = random_state(robot, np.random.default_rng(46))
    tau = random_inputs(robot, np.random.default_rng(47))
    ref = _raw_forward(robot, "scdd", q, qd, tau)[1]
    robot.params.gravity[2] = math.nan
    rc, out = _raw_forward(robot, "scdd", q, qd, tau)
    assert rc == 0 and np.array_equal(out, ref)
    assert getattr(robot.lib, f"{robot.desc.name}_check_params")(robot.params) == ERR_NONFINITE_INPUT
    with pytest.raises(scdd.StatusError, match="non-finite input"):
        robot.forward(q, qd, tau)


@pytest.mark.parametrize("bad", [("gravity", 2, math.nan), ("gravity", 2, math.inf), ("gravity", 1, -math.inf)],
                         ids=["nan_gravity_z", "inf_gravity_z", "minus_inf_gravity_y"])
def test_simulate_checks_the_parameters_as_forward_does(robot, bad):
    """`simulate` from Python runs the same strict parameter check as forward, inverse, assemble,
    energy and the batches: a NaN or infinite gravity z (which the planar FIVE-BAR's C never reads,
    so the C simulate alone succeeds) raises, as an infinite gravity y (which the C reads) did
    already, and the state given is left as it was."""
    name, k, value = bad
    q, qd = random_state(robot, np.random.default_rng(48))
    q0, qd0 = q.copy(), qd.copy()
    robot.param(name)[k] = value
    with pytest.raises(scdd.StatusError, match="simulate: parameters: non-finite input") as e:
        robot.simulate(q, qd, np.zeros(2), 1e-4, 5)
    assert e.value.code == ERR_NONFINITE_INPUT
    assert np.array_equal(q, q0) and np.array_equal(qd, qd0)
    for call in (lambda: robot.forward(q, qd, np.zeros(2)), lambda: robot.energy(q, qd)):
        with pytest.raises(scdd.StatusError, match="non-finite input"):
            call()  # the reference: what the other entry points say of the same parameters


def test_arrays_that_are_not_real_numbers_are_refused_by_name(robot):
    """Complex arrays (numpy's cast to float would drop the imaginary part with only a warning),
    object and text arrays, and ragged nesting, given to the batch and the single-state entry points,
    the simulation and the parameters: a TypeError naming the argument, before any C call (the
    parameters and the results of a later call are unchanged)."""
    import warnings

    q, qd = random_state(robot, np.random.default_rng(49))
    tau = np.zeros(2)
    n_ae = robot.n_ae
    ref = robot.forward(q, qd, tau)
    cq = q.astype(complex)
    cq[0] += 1e-3j
    Q, QD, A = q[None], qd[None], np.zeros((1, n_ae))
    cases = [
        ("q", lambda: robot.forward(cq, qd, tau)),
        ("tau", lambda: robot.forward(q, qd, tau + 1j)),
        ("q", lambda: robot.forward(cq[None], QD, tau[None])),
        ("qd", lambda: robot.forward(Q, QD.astype(complex), tau[None])),
        ("tau", lambda: robot.forward(Q, QD, np.array([["0.1", "0"]]))),
        ("qdd_ae", lambda: robot.inverse(q, qd, np.zeros(n_ae, complex))),
        ("qdd_ae", lambda: robot.inverse_batch(Q, QD, A.astype(object))),
        ("q", lambda: robot.inverse_batch(cq[None], QD, A)),
        ("q_ae", lambda: robot.assemble(np.array(robot.home[robot.idx_ae], dtype=complex))),
        ("guess", lambda: robot.assemble(robot.home[robot.idx_ae], guess=robot.home.astype(object))),
        ("q", lambda: robot.jacobian(cq)),
        ("q", lambda: robot.closure_error(cq)),
        ("qd", lambda: robot.energy(q, [*qd[:-1], [1.0, 2.0]])),
        ("q0", lambda: robot.simulate(cq, qd, tau, 1e-4, 3)),
        ("tau", lambda: robot.simulate(q, qd, tau.astype(complex), 1e-4, 3)),
        ("h", lambda: robot.simulate(q, qd, tau, 1e-4 + 0j, 3)),
        ("gravity", lambda: setattr(robot.p, "gravity", [0.0, 0.0, -9.81 + 1j])),
    ]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a ComplexWarning would mean numpy dropped the imaginary part
        for what, call in cases:
            with pytest.raises(TypeError, match=f"^(parameter )?{what}\\b.*real number"):
                call()
    assert list(robot.p.gravity) == list(scdd.load("five_bar").p.gravity)
    assert np.array_equal(robot.forward(q, qd, tau), ref)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_nonfinite_torque(robot, method, bad):
    q, qd = random_state(robot, np.random.default_rng(40))
    tau = np.array([0.1, 0.0, bad, 0.0])
    rc, out = _raw_forward(robot, method, q, qd, tau)
    assert rc == ERR_NONFINITE_INPUT
    assert np.all(out == 0.0)  # defined output, no NaN
    with pytest.raises(scdd.StatusError, match="non-finite input") as e:
        robot.forward(q, qd, tau, method=method)
    assert e.value.code == ERR_NONFINITE_INPUT


@pytest.mark.parametrize("where", ["q", "qd", "param"])
def test_nonfinite_state_or_parameter(robot, where):
    q, qd = random_state(robot, np.random.default_rng(41))
    if where == "q":
        q[2] = math.nan
    elif where == "qd":
        qd[0] = math.inf
    else:
        robot.params.mass[4] = math.nan
    for m in METHODS:
        rc, out = _raw_forward(robot, m, q, qd, np.zeros(4))
        assert rc == ERR_NONFINITE_INPUT and np.all(out == 0.0)
    with pytest.raises(scdd.StatusError):
        robot.energy(q, qd)


def test_unreachable_closure(robot):
    # elbows 0.7 m apart with 0.3 m forearms: the tips cannot meet
    q_ae = np.array([math.pi, 0.0, 0.0, 0.0])
    with pytest.raises(scdd.StatusError, match="closure cannot be satisfied") as e:
        robot.assemble(q_ae)
    assert e.value.code == ERR_CLOSURE
    q = robot.home.copy()
    q[robot.idx_ae] = q_ae
    rc, out = _raw_forward(robot, "lda", q, np.zeros(6), np.zeros(4))
    assert rc == ERR_CLOSURE and np.all(out == 0.0)


def _aligned_forearms():
    """Forearms collinear (type II singularity): elbows 2 L2 = 0.6 m apart, tip between them."""
    a = math.acos(0.8)  # 0.1 + 0.25 cos(a) = 0.3
    q = np.array([math.pi - a, 0.0, -(math.pi - a), a, 0.0, math.pi - a])
    return q


def test_singular_configuration(robot):
    q = _aligned_forearms()
    e, _ = robot.closure_error(q)
    assert np.abs(e).max() < 1e-15  # a consistent state
    qd = np.zeros(6)
    tau = np.array([0.2, 0.0, -0.1, 0.0])
    # parametrizing by q_ae needs the passive closure Jacobian: singular here
    for m in ("lda", "scdd_paper"):
        rc, out = _raw_forward(robot, m, q, qd, tau)
        assert rc == ERR_SINGULAR and np.all(out == 0.0), m
    with pytest.raises(scdd.StatusError, match="singular"):
        robot.jacobian(q)
    assert robot.warnings & 1  # SCDD_WARN_PASSIVE_SINGULAR
    # the tree forms need only A of full rank, which the elastic arms keep: finite, and they agree
    a = robot.forward(q, qd, tau, method="scdd")
    b = robot.forward(q, qd, tau, method="kkt")
    assert np.all(np.isfinite(a)) and np.linalg.norm(a - b) < 1e-9 * np.linalg.norm(b)


def test_bad_method_and_step(robot):
    q, qd = random_state(robot, np.random.default_rng(42))
    with pytest.raises(ValueError, match="method must be one of"):
        robot.forward(q, qd, np.zeros(4), method="euler")
    rc, out = _raw_forward(robot, "scdd", q, qd, np.zeros(4))
    assert rc == 0
    fb = lambda a: robot.ffi.from_buffer("double[]", np.ascontiguousarray(a, dtype=float))  # noqa: E731
    q2, qd2 = q.copy(), qd.copy()
    for h in (0.0, -1e-3, math.nan):
        rc = robot.lib.five_bar_step(robot.params, robot.options, 0, 0, h, fb(np.zeros(4)), fb(np.zeros(4)),
                                     robot.ffi.from_buffer("double[]", q2), robot.ffi.from_buffer("double[]", qd2),
                                     robot.data)
        assert rc == ERR_BAD_ARGUMENT
    assert np.array_equal(q2, q) and np.array_equal(qd2, qd)  # nothing lost
    rc = robot.lib.five_bar_forward(robot.params, robot.options, 7, fb(q), fb(qd), fb(np.zeros(4)),
                                    robot.ffi.from_buffer("double[]", np.zeros(6)), robot.data)
    assert rc == ERR_BAD_ARGUMENT


def test_simulation_error_keeps_the_last_good_state(robot):
    """A NaN torque in the middle of a run stops it with the state of the last good step."""
    q, qd = random_state(robot, np.random.default_rng(43))
    tau = np.zeros((101, 4))
    tau[60, 0] = math.nan
    with pytest.raises(scdd.StatusError, match="step 59"):
        robot.simulate(q, qd, tau, 1e-5, 100)


def test_error_messages_cover_every_code(robot):
    msgs = {robot.ffi.string(robot._error_message(c)).decode() for c in range(0, -8, -1)}
    assert len(msgs) == 8
    assert robot.ffi.string(robot._error_message(-99)).decode() == "unknown scdd error code"


def test_finite_inputs_whose_results_overflow(robot):
    """Velocities of 1e200 are finite but their energy and their tree velocities are not: a
    defined error and zero (energy) or untouched (assemble) outputs, no inf. Found by the fuzzer."""
    from scdd.runtime.robot import ERR_NONFINITE_RESULT

    q, qd = random_state(robot, np.random.default_rng(48))
    fb = lambda a: robot.ffi.from_buffer("double[]", a)  # noqa: E731
    e = np.full(2, np.nan)
    rc = robot.lib.five_bar_energy(robot.params, fb(q), fb(qd * 1e200), fb(e))
    assert rc == ERR_NONFINITE_RESULT and np.all(e == 0.0)
    q2, qd2 = q.copy(), np.zeros(robot.n_v)
    y = np.ascontiguousarray(q[robot.idx_ae])
    v = np.full(robot.n_ae, 1.7e308)  # the passive velocities sum several of them: inf
    rc = robot.lib.five_bar_assemble(robot.params, robot.options, fb(y), fb(v), fb(q2), fb(qd2), robot.data)
    assert rc == ERR_NONFINITE_RESULT and np.array_equal(q2, q) and np.all(qd2 == 0.0)
    with pytest.raises(scdd.StatusError, match="non-finite"):
        robot.energy(q, qd * 1e200)


def test_description_that_is_not_utf8(tmp_path):
    """Found by the description fuzzer: bytes that are not UTF-8 gave a UnicodeDecodeError."""
    path = tmp_path / "bad.toml"
    path.write_bytes(b"[robot]\nname = \"x\x8b\"\n")
    with pytest.raises(scdd.DescriptionError, match=r"bad.toml: not valid TOML: not UTF-8 text at byte 17"):
        scdd.model.description.load(str(path))


def test_null_pointers(robot):
    from scdd.runtime.robot import ERR_NULL

    q, qd = random_state(robot, np.random.default_rng(49))
    fb = lambda a: robot.ffi.from_buffer("double[]", np.ascontiguousarray(a, dtype=float))  # noqa: E731
    N = robot.ffi.NULL
    out = np.zeros(robot.n_v)
    assert robot.lib.five_bar_forward(robot.params, robot.options, 0, N, fb(qd), fb(np.zeros(4)), fb(out),
                                      robot.data) == ERR_NULL
    assert robot.lib.five_bar_forward(N, robot.options, 0, fb(q), fb(qd), fb(np.zeros(4)), fb(out),
                                      robot.data) == ERR_NULL
    assert robot.lib.five_bar_check_params(N) == ERR_NULL
    assert robot.lib.five_bar_energy(robot.params, fb(q), N, fb(np.zeros(2))) == ERR_NULL


def test_optional_arrays_are_size_checked(robot):
    """Every array that reaches C is checked, the optional ones too: a guess of the wrong length
    would let C write NQ entries into a shorter buffer."""
    q, qd = robot.assemble([2.1, 0, 0.98, 0])
    with pytest.raises(ValueError, match="guess"):
        robot.assemble([2.1, 0, 0.98, 0], guess=q[:5])
    with pytest.raises(ValueError, match="guess"):
        robot.assemble([2.1, 0, 0.98, 0], guess=np.append(q, 0.0))
    with pytest.raises(ValueError, match="guess"):
        robot.forward(q, qd, [0.1, 0.2], method="scdd_paper", guess=[0.0, 0.0])


def test_simulate_arguments_and_its_last_row(robot):
    q, qd = robot.assemble([2.1, 0, 0.98, 0])
    for bad in (dict(stride=0), dict(stride=-1), dict(n_steps=-1), dict(h=0.0), dict(h=float("nan"))):
        args = dict(h=1e-5, n_steps=10, stride=1) | bad
        with pytest.raises(ValueError):
            robot.simulate(q, qd, [0.1, 0.0], args["h"], args["n_steps"], stride=args["stride"])
    # 10 steps sampled every 4: rows at steps 0, 4, 8 and the final state at step 10
    t, Q, _ = robot.simulate(q, qd, [0.1, 0.0], 1e-5, 10, stride=4)
    t10, Q10, _ = robot.simulate(q, qd, [0.1, 0.0], 1e-5, 10, stride=10)
    assert np.allclose(t, [0, 4e-5, 8e-5, 1e-4]) and (Q[-1] == Q10[-1]).all()


def test_float_build_refuses_values_beyond_its_range():
    r = scdd.load("five_bar", real="float")
    q, qd = r.assemble([2.1, 0, 0.98, 0])
    with pytest.raises(ValueError, match="float build's range"):
        r.forward(q, qd, [1e-3, 1e50])
    with pytest.raises(ValueError, match="float build represents"):
        r.simulate(q, qd, [0.1, 0.0], 1e-50, 3)


def _off_closure(robot, q, dth):
    """q with the passive joint th_p1 turned by dth: the left chain's tip leaves the right's."""
    q = np.array(q, dtype=float)
    q[robot.joint_names.index("th_p1")] += dth
    return q


def _closure_bit(robot, f):
    """SCDD_WARN_CLOSURE_ERROR after f(), the bit cleared before (it is sticky in C)."""
    robot.data.warnings = 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", scdd.ClosureWarning)
        f()
    return bool(robot.warnings & WARN_CLOSURE_ERROR)


def test_a_state_off_its_closure_is_flagged(robot):
    """forward (every method), inverse and jacobian set SCDD_WARN_CLOSURE_ERROR, and Python warns,
    exactly when the configuration's closure error (the closure entry point's h(q)) passes
    FIVE_BAR_VALID_CLOSURE, which is 0.1 % of the length scale the description gives (codegen):
    th_p1 off by 0.2 rad (about 4 cm) warns, a closed state never does."""
    from scdd.generator.codegen import VALID_CLOSURE, length_scale

    tol = robot.valid_closure
    assert tol == pytest.approx(VALID_CLOSURE * length_scale(robot.desc), rel=1e-12)
    q0, qd = robot.assemble(np.array([2.0, 0.0, 1.0, 0.0]), np.array([0.5, 0.0, -0.3, 0.0]))
    tau, a = np.array([0.2, 0.0, -0.1, 0.0]), np.zeros(4)
    calls = {**{m: (lambda q, m=m: robot.forward(q, qd, tau, method=m)) for m in METHODS},
             "inverse": lambda q: robot.inverse(q, qd, a), "jacobian": lambda q: robot.jacobian(q)}
    far = _off_closure(robot, q0, 0.2)
    assert np.abs(robot.closure_error(far)[0]).max() > 0.02
    for what, f in calls.items():
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # a closed state: no warning at all
            robot.data.warnings = 0
            f(q0)
            assert robot.warnings == 0, what
        with pytest.warns(scdd.ClosureWarning, match=r"closure error 0\.04\d+ m passes FIVE_BAR_VALID_CLOSURE"):
            f(far)
        assert robot.warnings & WARN_CLOSURE_ERROR, what
        # the threshold: flagged exactly beyond the tolerance (a few states either side of it)
        for dth in (0.2, 0.5, 0.9, 1.1, 2.0, 5.0):
            q = _off_closure(robot, q0, dth * tol / 0.21)  # |dh/dth_p1| is about 0.21 m/rad here
            err = float(np.abs(robot.closure_error(q)[0]).max())
            assert _closure_bit(robot, lambda: f(q)) == (err > tol), (what, dth, err, tol)
    # the batch flags its rows as forward does: row by row, and in the blocks of forward_batch
    # (the Python library's build has them: 40 rows are blocks but for the last few)
    for n, bad in ((2, 1), (40, 17)):
        Q = np.repeat(q0[None], n, axis=0)
        Q[bad] = far
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            robot.forward(np.repeat(q0[None], n, axis=0), np.repeat(qd[None], n, axis=0), np.repeat(tau[None], n, axis=0))
        with pytest.warns(scdd.ClosureWarning, match=rf"row {bad} of {n}"):
            robot.forward(Q, np.repeat(qd[None], n, axis=0), np.repeat(tau[None], n, axis=0))


def test_a_platform_robot_off_its_closure_is_flagged():
    """The TRIGLIDE (a platform closure): its platform moved 1 cm off the chains' tips is flagged
    on forward, inverse and jacobian; its assembled state is not."""
    from conftest import get

    r = get("triglide")
    q, qd = random_state(r, np.random.default_rng(7))
    off = q.copy()
    off[r.n_j] += 0.01  # the platform's x
    assert np.abs(r.closure_error(off)[0]).max() > 10 * r.valid_closure
    for f in (lambda x: r.forward(x, qd, np.zeros(r.n_ae)), lambda x: r.inverse(x, qd, np.zeros(r.n_ae)),
              lambda x: r.jacobian(x)):
        assert not _closure_bit(r, lambda: f(q))
        assert _closure_bit(r, lambda: f(off))


@pytest.mark.parametrize("field, entry, value, allowed", [
    ("stiffness", 1, -5.0, ">= 0"), ("damping", 4, -0.01, ">= 0"), ("mass", 0, -0.1, ">= 0"),
    ("viscous", 2, -1e-3, ">= 0"), ("coulomb", 5, -0.1, ">= 0"), ("rotor_inertia", 0, -1e-6, ">= 0"),
    ("tip_mass", 1, -0.5, ">= 0"), ("friction_eps", None, 0.0, "> 0"), ("actuator_gain", 3, 0.0, "> 0"),
    ("inertia", 2, [1e-3, 1e-3, 3e-3, 0, 0, 0], "triangle inequality"),
    ("inertia", 0, [1e-3, 1e-3, 1e-3, 2e-3, 0, 0], "positive semi-definite")])
def test_a_parameter_outside_its_physical_range_is_refused_naming_it(robot, field, entry, value, allowed):
    """<robot>_check_params_at returns SCDD_ERR_BAD_PARAMETER with the field (its number in the
    generated table, FIVE_BAR_PARAM_*, named by five_bar_param_name) and the entry; check_params and
    a failing forward return the same code; Python's setter refuses the value and keeps the old
    one, and a value written through a view is refused by the next forward, both naming it."""
    P = robot.desc.name
    fn = lambda name: getattr(robot.lib, f"{P}_{name}")  # noqa: E731
    fld, ent = robot.ffi.new("int *"), robot.ffi.new("int *")
    assert fn("check_params_at")(robot.params, fld, ent) == 0 and (fld[0], ent[0]) == (-1, -1)
    state = random_state(robot, np.random.default_rng(3))
    old = np.array(getattr(robot.p, field), dtype=float)
    who = (f"chain {robot.desc.chains[entry].name}" if field == "tip_mass" else
           f"joint {robot.joint_names[entry]}" if entry is not None else "")
    joint = "" if entry is None else rf"\[{entry}\] \({who}\)"
    with pytest.raises(scdd.ParameterError, match=rf"parameter {field}{joint} = .*{re.escape(allowed)}") as e:
        if entry is None:
            setattr(robot.p, field, value)
        else:
            new = old.copy()
            new[entry] = value
            setattr(robot.p, field, new)
    assert e.value.code == ERR_BAD_PARAMETER and e.value.field == field
    assert np.array_equal(np.array(getattr(robot.p, field), dtype=float), old)  # nothing changed
    if entry is None:
        setattr(robot.params, field, value)
    else:
        robot.param(field)[entry] = value
    assert fn("check_params_at")(robot.params, fld, ent) == ERR_BAD_PARAMETER
    assert robot.ffi.string(fn("param_name")(fld[0])).decode() == field
    assert ent[0] == (0 if entry is None else entry * (6 if field == "inertia" else 1))
    assert fn("check_params")(robot.params) == ERR_BAD_PARAMETER
    with pytest.raises(scdd.ParameterError, match=rf"forward: parameters: parameter {field}{joint}"):
        robot.forward(*state, np.zeros(4))
    rc, out = _raw_forward(robot, "scdd", *state, np.zeros(4))  # C: the parameter, where the call fails
    assert rc in (0, ERR_BAD_PARAMETER) and (rc == 0 or np.all(out == 0.0))


def test_the_parameter_table_names_every_field(robot):
    """five_bar_param_name(k) for k < FIVE_BAR_PARAM_COUNT is the k-th field of the params struct
    (scdd.generator.schema order, as the Python views), "?" outside; a non-finite value is named by field and
    entry too (SCDD_ERR_NONFINITE_INPUT)."""
    P = robot.desc.name
    names = [robot.ffi.string(getattr(robot.lib, f"{P}_param_name")(k)).decode() for k in range(len(robot.p.fields()))]
    assert names == robot.p.fields()
    assert robot.ffi.string(getattr(robot.lib, f"{P}_param_name")(len(names))).decode() == "?"
    assert robot.ffi.string(getattr(robot.lib, f"{P}_param_name")(-1)).decode() == "?"
    robot.param("joint_xyz")[3, 1] = math.inf
    fld, ent = robot.ffi.new("int *"), robot.ffi.new("int *")
    assert getattr(robot.lib, f"{P}_check_params_at")(robot.params, fld, ent) == ERR_NONFINITE_INPUT
    assert (names[fld[0]], ent[0]) == ("joint_xyz", 3 * 3 + 1)
    with pytest.raises(scdd.ParameterError, match=r"non-finite input: parameter joint_xyz\[3, 1\] \(joint th_a2\) = inf"):
        robot.forward(robot.home, np.zeros(6), np.zeros(4))


def test_physical_check_accepts_what_the_description_accepts():
    """The C rule for inertias (second moments tr(I)/2 1 - I positive semi-definite) against the
    description's (eigenvalues, triangle inequality): random inertias near the boundary get the
    same verdict from both (inside 1e-9 of the trace either way); a point mass and a thin rod pass."""
    from conftest import get

    r = get("five_bar")
    rng = np.random.default_rng(11)
    P = r.desc.name
    agree = 0
    for k in range(300):
        R, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        ev = rng.uniform(0.1, 1.0, 3)
        ev[2] = ev[0] + ev[1] + rng.uniform(-0.3, 0.3) * (k % 3 != 0)  # on either side of the triangle
        if k % 7 == 0:
            ev[0] = rng.uniform(-0.05, 0.05)  # and of semi-definiteness
        I = 1e-3 * R @ np.diag(ev) @ R.T
        six = [I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]
        e = np.sort(np.linalg.eigvalsh(I))
        margin = min(e[0], e[0] + e[1] - e[2]) / np.trace(I)
        r.reset()
        r.param("inertia")[1] = six
        ok = getattr(r.lib, f"{P}_check_params")(r.params) == 0
        # on the boundary (a thin rod's moments, margin 0 up to round-off) both accept
        assert ok == (margin > -1e-9), (ev, margin)
        agree += abs(margin) < 1e-9
    assert agree > 50  # the boundary itself was tried
    for six in ([0] * 6, [0.0, 2e-3, 2e-3, 0, 0, 0]):
        r.reset()
        r.param("inertia")[1] = six
        assert getattr(r.lib, f"{P}_check_params")(r.params) == 0
    r.reset()


def test_assemble_at_a_singular_pose_has_one_verdict_whatever_the_guess(robot):
    """The FIVE-BAR's forearms collinear (a parallel singularity, the closure at a fold): assemble
    returns SCDD_ERR_SINGULAR from the exact pose as the guess (the LU of Ad fails) and from the
    home pose and random guesses too (Newton stops a round-off distance from the fold, where a
    singular configuration closes as well as its result: it returned OK there), leaving the caller's
    q and qd as they were; 2e-6 rad from the fold every guess gives OK and a closed state."""
    q_sing = _aligned_forearms()
    q_ae, qd_ae = q_sing[robot.idx_ae], np.array([1.0, 0.0, -0.5, 0.0])
    rng = np.random.default_rng(5)
    guesses = [q_sing, robot.home] + [q_sing + rng.normal(scale=s, size=6) for s in (1e-9, 1e-6, 1e-3, 1e-2, 0.1)]
    fb = lambda a: robot.ffi.from_buffer("double[]", a)  # noqa: E731
    for g in guesses:
        with pytest.raises(scdd.StatusError, match="singular") as e:
            robot.assemble(q_ae, qd_ae, guess=g)
        assert e.value.code == ERR_SINGULAR
        q, qd = np.array(g, dtype=float), np.full(6, 7.0)
        rc = robot.lib.five_bar_assemble(robot.params, robot.options, fb(q_ae.copy()), fb(qd_ae.copy()), fb(q), fb(qd),
                                         robot.data)
        assert rc == ERR_SINGULAR and np.array_equal(q, g) and np.all(qd == 7.0)  # nothing lost
    near = q_ae.copy()
    near[0] -= 2e-6  # the left drive turned away from the fold, into the workspace
    for g in guesses:  # OK, closed, on one of the fold's two branches (elbow 1e-3 rad either way)
        q, qd = robot.assemble(near, qd_ae, guess=g)
        assert np.abs(robot.closure_error(q)[0]).max() < 1e-12 and np.all(np.isfinite(qd))
