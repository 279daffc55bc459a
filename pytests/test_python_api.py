"""The Python API around the C: joint names and info, repr, docstrings, parameter views."""
import inspect
import re

import numpy as np
import pytest

import scdd
from conftest import get, random_inputs, random_state


def test_joint_names_are_the_headers_tree_order(robot):
    header = (robot.gen_dir / "five_bar.h").read_text()
    enum = {m.group(1).lower(): int(m.group(2)) for m in re.finditer(r"FIVE_BAR_J_(\w+) = (\d+),", header)}
    assert robot.joint_names == sorted(enum, key=enum.get)
    assert robot.input_names == [robot.joint_names[k] for k in robot.idx_ae]


@pytest.mark.parametrize("name", ["five_bar", "triglide", "hexa"])
def test_joint_info_against_the_description(name):
    r = get(name)
    desc = scdd.load_description(name)
    for k, j in enumerate(desc.joints):
        info = r.joint(j.name)
        assert r.joint(k).name == j.name
        assert (info.index, info.name, info.role, info.type) == (k, j.name, j.role, j.type)
        sl = r.slices[info.chain]
        assert sl.start <= k < sl.stop
        assert info.parent == (None if k == sl.start else desc.joints[k - 1].name)
        assert info.input == (list(desc.idx_ae).index(k) if j.role != "passive" else None)
        assert info.stiffness == pytest.approx(j.stiffness) and info.params["damping"] == pytest.approx(j.damping)
        assert info.mass == pytest.approx(j.link.mass if j.link else 0.0)
        assert np.array_equal(info.com, r.param("com")[k])


def test_joint_params_are_the_values_now(robot):
    robot.p.stiffness[1] = 123.0
    assert robot.joint("e1").stiffness == 123.0


def test_joint_unknown(robot):
    with pytest.raises(KeyError, match="no joint 'nope'.*th_a1"):
        robot.joint("nope")
    with pytest.raises(IndexError):
        robot.joint(robot.n_j)


def test_repr(robot):
    text = repr(robot)
    for part in ("five_bar", f"n_q={robot.n_q}", f"n_v={robot.n_v}", f"n_ae={robot.n_ae}", f"n_c={robot.n_c}",
                 "scdd,scdd_paper,lda,kkt", "real=double"):
        assert part in text
    r = scdd.load("five_bar", methods=["scdd", "lda"], real="float")
    assert "methods=scdd,lda" in repr(r) and "real=float" in repr(r)


def test_public_methods_have_docstrings_with_shapes():
    for name, fn in inspect.getmembers(scdd.Robot, inspect.isfunction):
        if name.startswith("_"):
            continue
        assert fn.__doc__ and len(fn.__doc__) > 30, name
    for name in ("forward", "inverse", "assemble", "jacobian", "closure_error", "energy", "simulate", "chain"):
        assert re.search(r"\((n_|N, |[0-9])", getattr(scdd.Robot, name).__doc__), name
    assert "(N, n_q)" in scdd.Robot.forward.__doc__


def test_p_views_share_the_struct(robot):
    rng = np.random.default_rng(0)
    q, qd = random_state(robot, rng)
    tau = random_inputs(robot, rng)
    base = robot.forward(q, qd, tau)
    v = robot.p.tip_mass
    assert v.shape == (2,) and np.shares_memory(v, robot.param("tip_mass"))
    v[0] += 0.4
    assert robot.params.tip_mass[0] == pytest.approx(robot.desc.chains[0].tip_mass + 0.4)
    changed = robot.forward(q, qd, tau)
    robot.params.tip_mass[0] = robot.desc.chains[0].tip_mass  # through the cdata struct, as before
    assert v[0] == pytest.approx(robot.desc.chains[0].tip_mass)
    assert np.array_equal(robot.forward(q, qd, tau), base) and not np.allclose(changed, base)


def test_p_assignment_and_scalars(robot):
    robot.p.gravity = [0.0, 0.0, -1.0]
    assert [robot.params.gravity[k] for k in range(3)] == [0.0, 0.0, -1.0]
    robot.p.friction_eps = 0.25
    assert robot.params.friction_eps == 0.25 and robot.p.friction_eps == 0.25
    with pytest.raises(ValueError):
        robot.p.gravity = [1.0, 2.0]
    robot.reset()
    assert robot.p.gravity[2] == robot.params.gravity[2]  # the view survives reset
    assert "tip_mass" in dir(robot.p) and "platform_mass" not in robot.p.fields()
    with pytest.raises(AttributeError, match="no parameter 'tip_masss'"):
        robot.p.tip_masss
    assert str(robot.ffi.typeof(robot.params)) == "struct five_bar_params *" or "five_bar_params" in str(
        robot.ffi.typeof(robot.params))


def test_baumgarte_gains_are_checked(robot):
    """set_baumgarte took NaN (forward then said "the dynamics overflowed", not the gain) and any
    number of gains ("too many values to unpack")."""
    for bad, what in (([np.nan, 1.0], "finite"), ([-1.0, 1.0], ">= 0"), ([1.0, 2.0, 3.0], "two numbers")):
        with pytest.raises((ValueError, TypeError), match=what):
            robot.set_baumgarte(bad)
    robot.set_baumgarte((1.0, 2.0))
    assert (robot.options.baumgarte_alpha, robot.options.baumgarte_beta) == (1.0, 2.0)


@pytest.mark.parametrize("call,says", [
    (lambda r, q, qd: r.forward(q, qd, [0.0, 0.0], method="scdd_paper", sweeps=float("nan")),
     "sweeps (extra sweeps of the chapter loop) must be an integer in 0..10000, got nan"),
    (lambda r, q, qd: r.chain(0, "bogus", q[:3]), "kernel must be one of dynamics, kinematics"),
    (lambda r, q, qd: r.simulate(q, qd, [0.0, 0.0], 1e-4, 10**12), "n_steps and stride are C ints"),
    (lambda r, q, qd: r.simulate(q, qd, [0.0, 0.0], 1e-4, 10, stride=10**12), "n_steps and stride are C ints"),
    # 2e9 rows of 12 doubles (192 GB) are more than the test machines have
    (lambda r, q, qd: r.simulate(q, qd, [0.0, 0.0], 1e-4, 2 * 10**9), "raise stride or split the run"),
], ids=["sweeps-nan", "kernel", "n_steps-beyond-int", "stride-beyond-int", "output-beyond-memory"])
def test_odd_counts_and_names_get_a_message(robot, call, says):
    """Found by an adversarial pass: a NaN sweep count gave numpy's bare "cannot convert float NaN
    to integer", an unknown kernel an AttributeError from cffi, counts beyond a C int an
    OverflowError and an output beyond memory numpy's MemoryError."""
    q, qd = robot.assemble(np.array(robot.home)[robot.idx_ae])
    with pytest.raises(ValueError, match=re.escape(says)):
        call(robot, q, qd)
