"""The build cache shares one compiled library between descriptions that differ only in parameter
values (a fitted payload, drawn friction, a stiffness factor: the diagnosis and synth build one per
dataset). Each Robot must still compute with its own description's values: bit for bit what a
build of that description alone computes."""
import tomllib

import numpy as np

from scdd.runtime import build

from scdd.model import description
from scdd.resources import ROBOTS
from scdd.runtime.robot import Robot


def _five_bar(replace=()):
    text = (ROBOTS / "five_bar.toml").read_text()
    for a, b in replace:
        assert a in text
        text = text.replace(a, b)
    return description.parse(tomllib.loads(text), "five_bar.toml")


# other masses, springs and friction than the reference robot's: parameters only, no structure
OTHER = (("stiffness = 5.464e6", "stiffness = 3.1e6"), ("mass = 0.5", "mass = 0.77"))


def _outputs(robot):
    """The params struct as bytes, and forward dynamics and a short simulation from a state off home."""
    rng = np.random.default_rng(7)
    q, qd = robot.assemble(np.array(robot.home)[robot.idx_ae] + 0.05 * rng.standard_normal(robot.n_ae),
                           0.3 * rng.standard_normal(robot.n_ae))
    tau = rng.standard_normal(robot.n_a)
    qdd = robot.forward(q, qd, tau, method="scdd")
    _, Q, _ = robot.simulate(q, qd, tau, h=1e-5, n_steps=200, method="lda", stride=50)
    return bytes(robot.ffi.buffer(robot.params)), qdd, Q


def test_descriptions_that_differ_in_parameters_share_a_library(tmp_path, monkeypatch):
    base, other = _five_bar(), _five_bar(OTHER)
    assert repr(base) != repr(other)
    alone = tmp_path / "alone"
    monkeypatch.setenv("SCDD_BUILD_DIR", str(alone))
    ref = Robot(other)
    ref_out = _outputs(ref)
    # the Python side's parameters equal the C <robot>_default_params of the description's own build
    own = ref.ffi.new("five_bar_params *")
    ref.lib.five_bar_default_params(own)
    assert bytes(ref.ffi.buffer(own)) == ref_out[0]

    shared = tmp_path / "shared"
    monkeypatch.setenv("SCDD_BUILD_DIR", str(shared))
    first = Robot(base)
    second = Robot(other)
    libs = sorted((shared / "by-code").glob("five_bar-*.so"))
    assert len(libs) == 1 and libs[0].stat().st_nlink == 3, libs  # one compile, linked into both builds
    # the shared library's C defaults are the first description's; the second robot has its own
    mine = second.ffi.new("five_bar_params *")
    second.lib.five_bar_default_params(mine)
    assert bytes(second.ffi.buffer(mine)) == _outputs(first)[0] != ref_out[0]
    out = _outputs(second)
    assert out[0] == ref_out[0]
    assert np.array_equal(out[1], ref_out[1]) and np.array_equal(out[2], ref_out[2])
    # reset restores the description's values, not the library's
    second.param("tip_mass")[0] = 9.0
    second.reset()
    assert _outputs(second)[0] == ref_out[0]


def test_a_structural_change_is_compiled_anew(tmp_path, monkeypatch):
    """A change the code folds (a link's centre of mass off its axis: a structural zero of com
    becomes non-zero) gets its own library, and computes otherwise than the reference."""
    monkeypatch.setenv("SCDD_BUILD_DIR", str(tmp_path))
    assert build.build_root() == tmp_path
    a = Robot(_five_bar())
    b = Robot(_five_bar([("com = [0.15, 0.0, 0.0]", "com = [0.15, 0.01, 0.0]")]))
    assert len(sorted((tmp_path / "by-code").glob("five_bar-*.so"))) == 2
    assert not np.array_equal(_outputs(a)[1], _outputs(b)[1])


def test_assemble_path_is_a_loop_of_assemble_calls():
    """Robot.assemble_path (the diagnosis assembles every sample of a record with it) against a loop
    of assemble calls, each from the previous result: bit for bit; a row that does not close is named."""
    import pytest

    from scdd.runtime.robot import StatusError

    r = Robot(_five_bar())
    rng = np.random.default_rng(3)
    home = np.array(r.home)[r.idx_ae]
    Y = home + 0.02 * np.cumsum(rng.standard_normal((50, r.n_ae)), axis=0) / 7
    V = rng.standard_normal((50, r.n_ae))
    Q, QD = r.assemble_path(Y, V)
    guess = np.array(r.home)
    for k in range(len(Y)):
        q, qd = r.assemble(Y[k], V[k], guess=guess)
        assert np.array_equal(q, Q[k]) and np.array_equal(qd, QD[k]), k
        guess = q
    Y[30] = np.nan
    with pytest.raises(StatusError) as e:
        r.assemble_path(Y, V)
    assert e.value.row == 30
