"""Robot descriptions: the reference file is robots/five_bar.toml, and every malformed file
gets an error that names the file, the field and what is allowed."""
import math
import re
import tomllib

import pytest

import scdd
from scdd.model import description as D

FIVE_BAR = D.ROBOTS_DIR / "five_bar.toml"


def test_five_bar_holds_design_values():
    d = D.load("five_bar")
    left, right = d.chains
    assert [c.name for c in d.chains] == ["left", "right"]
    assert left.base_xyz == (-0.10, 0.0, 0.0) and right.base_xyz == (0.10, 0.0, 0.0)
    assert [j.role for j in d.joints] == ["active", "elastic", "passive"] * 2
    for c in d.chains:
        a, e, p = c.joints
        assert a.link.mass == 1.0 and math.isclose(a.link.inertia[2], 1.0 * 0.25 ** 2 / 12)
        assert a.link.com == (0.125, 0.0, 0.0) and a.rotor_inertia == 2e-4
        assert e.xyz == (0.25, 0.0, 0.0) and e.stiffness == 5.464e6 and e.damping == 40.0
        assert e.link.mass == 0.2
        assert p.link.mass == 0.5 and math.isclose(p.link.inertia[2], 0.5 * 0.30 ** 2 / 12)
        assert c.tip == (0.30, 0.0, 0.0)
    assert left.tip_mass == 0.3 and right.tip_mass == 0.0
    assert d.gravity == (0.0, 0.0, -9.81)
    assert d.closure.type == "point2d" and d.n_c == 2


def test_home_pose_is_elbows_out_and_consistent(robot):
    five_bar = robot
    q, _ = five_bar.assemble(five_bar.home[five_bar.idx_ae])
    assert abs(q - five_bar.home).max() < 1e-9
    tip = five_bar.chain(0, "kinematics", q[0:3])["tip"][:2]
    assert abs(tip - [0.01, 0.40]).max() < 1e-9
    # elbows out: left elbow left of the line base->tip of chain 1, right elbow right of chain 2's
    for i, (bx, side) in enumerate(((-0.10, 1.0), (0.10, -1.0))):
        th = q[3 * i]
        elbow = [bx + 0.25 * math.cos(th), 0.25 * math.sin(th)]
        cross = (tip[0] - bx) * elbow[1] - tip[1] * (elbow[0] - bx)
        assert side * cross > 0


def _mutate(text, old, new, count=1):
    assert old in text, old
    return text.replace(old, new, count)


BASE = FIVE_BAR.read_text()
J0 = 'name = "th_a1"'

MALFORMED = [
    # (what, mutation, field expected in the message, words of the allowed values)
    ("missing field", lambda t: _mutate(t, 'type = "revolute"\n  role = "active"', 'role = "active"'),
     "chain[0].joint[0].type", "missing required field"),
    ("wrong type", lambda t: _mutate(t, "tip_mass = 0.3", 'tip_mass = "heavy"'),
     "chain[0].tip_mass", "must be a number"),
    ("unknown role", lambda t: _mutate(t, 'role = "passive"', 'role = "floating"'),
     "chain[0].joint[2].role", "allowed: active, passive, elastic"),
    ("unknown joint type", lambda t: _mutate(t, 'type = "prismatic"', 'type = "helical"'),
     "chain[0].joint[1].type", "allowed: revolute, prismatic"),
    ("zero mass", lambda t: _mutate(t, "mass = 0.5,", "mass = 0.0,"),
     "chain[0].joint[2].link.mass", "must be > 0"),
    ("inertia not positive semi-definite",
     lambda t: _mutate(t, "inertia = [0.0, 3.75e-3, 3.75e-3, 0.0, 0.0, 0.0]", "inertia = [1e-3, 3.75e-3, 3.75e-3, 0.0, 0.0, 9e-3]"),
     "chain[0].joint[2].link.inertia", "positive semi-definite"),
    ("inertia violating the triangle inequality",
     lambda t: _mutate(t, "inertia = [0.0, 3.75e-3, 3.75e-3, 0.0, 0.0, 0.0]", "inertia = [0.0, 1e-3, 3.75e-3, 0.0, 0.0, 0.0]"),
     "chain[0].joint[2].link.inertia", "triangle inequality"),
    ("non-unit axis", lambda t: _mutate(t, "axis = [1.0, 0.0, 0.0]\n  stiffness", "axis = [1.0, 0.1, 0.0]\n  stiffness"),
     "chain[0].joint[1].axis", "unit vector"),
    ("axis of wrong length", lambda t: _mutate(t, "axis = [1.0, 0.0, 0.0]\n  stiffness", "axis = [1.0, 0.0]\n  stiffness"),
     "chain[0].joint[1].axis", "list of 3 numbers"),
    ("chain without an active joint", lambda t: _mutate(t, 'role = "active"', 'role = "passive"'),
     "chain[0].joint", "no active joint"),
    ("closure naming a missing chain", lambda t: _mutate(t, 'chains = ["left", "right"]', 'chains = ["left", "middle"]'),
     "closure.chains[1]", "no chain named 'middle'"),
    ("unknown closure type", lambda t: _mutate(t, 'type = "point2d"', 'type = "sphere"'),
     "closure.type", "allowed: point2d"),
    ("negative stiffness", lambda t: _mutate(t, "stiffness = 5.464e6", "stiffness = -5.0"),
     "chain[0].joint[1].stiffness", "must be > 0"),
    ("stiffness on a rigid joint", lambda t: _mutate(t, "rotor_inertia = 2e-4", "rotor_inertia = 2e-4\n  stiffness = 1.0"),
     "chain[0].joint[0].stiffness", "only an elastic joint"),
    ("friction on an elastic joint", lambda t: _mutate(t, "stiffness = 5.464e6", "stiffness = 5.464e6\n  coulomb = 0.1"),
     "chain[0].joint[1].coulomb", "an elastic joint has no friction"),
    ("misspelled field", lambda t: _mutate(t, "rotor_inertia = 2e-4", "rotor_inertai = 2e-4"),
     "chain[0].joint[0].rotor_inertai", "unknown field; allowed:"),
    ("duplicate chain name", lambda t: _mutate(t, 'name = "right"', 'name = "left"'),
     "chain[1].name", "duplicate chain name"),
    ("passive joints not matching the closure", lambda t: _mutate(_mutate(t, 'role = "passive"', 'role = "active"'),
                                                                   'role = "passive"', 'role = "active"'),
     "closure", "must be equal"),
    ("gravity not a vector", lambda t: _mutate(t, "gravity = [0.0, 0.0, -9.81]", "gravity = -9.81"),
     "robot.gravity", "list of 3 numbers"),
    ("non-finite number", lambda t: _mutate(t, "damping = 40.0", "damping = nan"),
     "chain[0].joint[1].damping", "must be finite"),
    ("actuator gain not positive", lambda t: t + "\n[actuation]\ngain = [1.0, 0.0]\n",
     "actuation.gain[1]", "must be > 0"),
    ("actuator gain of the wrong length", lambda t: t + "\n[actuation]\ngain = [1.0, 1.0, 1.0]\n",
     "actuation.gain", "list of 2 numbers"),
    ("negative torque delay", lambda t: t + "\n[actuation]\ndelay = -0.001\n",
     "actuation.delay", "must be >= 0"),
    ("home of the wrong length", lambda t: _mutate(t, "q = [2.101853128183469, 0.0,", "q = ["),
     "home.q", "list of 6 numbers"),
    ("robot name a C keyword", lambda t: _mutate(t, 'name = "five_bar"', 'name = "int"'),
     "robot.name", "is a C keyword"),
    ("robot name too long", lambda t: _mutate(t, 'name = "five_bar"', f'name = "{"r" * 60}"'),
     "robot.name", "at most 48"),
    ("robot name reserved", lambda t: _mutate(t, 'name = "five_bar"', 'name = "__fb"'),
     "robot.name", "reserved in C"),
    ("joint name not an identifier", lambda t: _mutate(t, 'name = "th_a1"', 'name = "th-a1"'),
     "chain[0].joint[0].name", "must be a C identifier"),
    ("joint names equal after upper-casing", lambda t: _mutate(t, 'name = "th_p1"', 'name = "TH_A1"'),
     "chain[0].joint[2].name", "compared upper-cased"),
]


def _expect_error(tmp_path, text, field, allowed):
    path = tmp_path / "bad_robot.toml"
    path.write_text(text)
    with pytest.raises(D.DescriptionError) as e:
        D.load(str(path))
    msg = str(e.value)
    assert msg.startswith(f"{path}: "), msg  # names the file
    assert f": {field}: " in msg, msg  # names the field
    assert allowed in msg, msg  # says what is allowed


@pytest.mark.parametrize("what,mutate,field,allowed", MALFORMED, ids=[m[0] for m in MALFORMED])
def test_malformed_description(tmp_path, what, mutate, field, allowed):
    _expect_error(tmp_path, mutate(BASE), field, allowed)


def test_not_toml(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text("[robot\nname = 1\n")
    with pytest.raises(D.DescriptionError, match=re.escape(str(path)) + ": not valid TOML"):
        D.load(str(path))


def test_unknown_robot_name():
    with pytest.raises(D.DescriptionError, match="no robot of that name in robots/ .have: .*five_bar"):
        D.load("six_bar")


def test_cli_reports_the_error_and_exits_2(tmp_path, capsys):
    from scdd.cli import main

    path = tmp_path / "bad.toml"
    path.write_text(_mutate(BASE, 'role = "passive"', 'role = "floating"'))
    assert main(["gen", str(path), "-o", str(tmp_path / "gen")]) == 2
    err = capsys.readouterr().err
    assert "chain[0].joint[2].role" in err and "Traceback" not in err
    assert not (tmp_path / "gen").exists()  # nothing half-written


def test_rigid_variant_keeps_mass_and_geometry():
    d = D.load("five_bar")
    r = d.rigid()
    assert r.n_j == 4 and [j.role for j in r.joints] == ["active", "passive"] * 2
    m_el = sum(j.link.mass for j in d.joints if j.link)
    m_r = sum(j.link.mass for j in r.joints if j.link)
    assert math.isclose(m_el, m_r)
    a = r.chains[0].joints[0].link  # upper arm + elbow housing
    assert math.isclose(a.com[0], (1.0 * 0.125 + 0.2 * 0.25) / 1.2)
    assert r.chains[0].joints[1].xyz == (0.25, 0.0, 0.0)
    # the merged body's inertia about its com: rod + point mass, parallel-axis theorem
    c = a.com[0]
    izz = 1.0 * 0.25 ** 2 / 12 + 1.0 * (0.125 - c) ** 2 + 0.2 * (0.25 - c) ** 2
    assert math.isclose(a.inertia[2], izz)


def test_toml_reader_is_the_standard_library():
    # the format is plain TOML: the file parses with tomllib alone
    assert "robot" in tomllib.loads(BASE)
    assert scdd.load_description is D.load


@pytest.mark.parametrize("name", ["five_bar", "triglide", "hexa"])
@pytest.mark.parametrize("n_ek", [2, 4, 16])
def test_bending_segments_keep_tip_stiffness_mass_and_inertia(name, n_ek):
    """The split arm: static lateral stiffness at the rod's end (rod clamped at its joint), mass
    and inertia about the rod's joint are those of the description for every n_ek."""
    import numpy as np

    from scdd.model.kinematics import ChainModel, NumParams

    d0 = D.load(name)
    d = d0.with_elastic_dof(n_ek)
    c0, c = d0.chains[0], d.chains[0]
    k0 = [k for k, j in enumerate(c0.joints) if j.bending][0]
    b = c0.joints[k0].bending
    segs = [k for k, j in enumerate(c.joints) if j.name.startswith(c0.joints[k0].name + "_b")]
    assert len(segs) == n_ek - 1 and len(c.joints) == len(c0.joints) + n_ek - 1
    assert sum(j.link.mass for j in c.joints if j.link) == pytest.approx(sum(j.link.mass for j in c0.joints if j.link))
    # lateral force F at the rod's end, along the bending direction (bend_axis x rod axis)
    cm = ChainModel(d, 0, NumParams(d))
    q = [0.0] * len(c.joints)
    fk = cm.fk(q)
    end = k0 + n_ek  # the joint after the last segment sits at the rod's end (or the tip)
    point = fk["o"][end] if end < len(c.joints) else fk["tip"]
    Jv, _ = cm.jac_point(fk, point, len(c.joints) - 1)
    Jv = np.array(Jv)[:, segs]
    R = np.array(fk["R"][k0])
    lateral = R @ np.cross(b.bend_axis, b.axis)
    tau = Jv.T @ lateral  # unit force
    k = np.array([c.joints[s].stiffness for s in segs])
    delta = lateral @ (Jv @ (tau / k))
    assert 1.0 / delta == pytest.approx(b.tip_stiffness, rel=1e-9)
    # rod inertia about its joint axis: m L^2 / 3 for the uniform rod, whatever n_ek
    ax = R @ np.array(b.bend_axis)
    o = np.array(fk["o"][k0])
    I = 0.0
    for s in [k0] + segs:
        lk = c.joints[s].link
        cw = np.array(fk["c"][s]) - o
        Iw = np.array(cm.inertia_world(fk, s))
        I += ax @ Iw @ ax + lk.mass * (cw @ cw - (ax @ cw) ** 2)
    lk0 = c0.joints[k0].link
    assert I == pytest.approx(lk0.mass * b.length ** 2 / 3, rel=1e-9)


PLATFORM_BASE = (D.ROBOTS_DIR / "hexa.toml").read_text()

PLATFORM_MALFORMED = [
    ("platform without its table", lambda t: t.split("[platform]")[0] + "[closure]" + t.split("[closure]")[1],
     "platform", "needs a [platform] table"),
    ("unknown platform type", lambda t: _mutate(t, 'type = "free"', 'type = "rotation"'),
     "platform.type", "allowed: translation, free"),
    ("attachments of the wrong count", lambda t: _mutate(t, "attach = [[", "attach = [[0.0, 0.0, 0.0], ["),
     "platform.attach", "list of 6 points"),
    ("non-unit home quaternion", lambda t: _mutate(t, "-0.35, 1.0, 0.0, 0.0, 0.0]", "-0.35, 2.0, 0.0, 0.0, 0.0]"),
     "home.q", "quaternion"),
    ("bending rod not uniform", lambda t: _mutate(t, "bending = { length = 0.4,", "bending = { length = 0.3,"),
     "chain[0].joint[3].bending", "uniform rod"),
    ("bending axis along the rod", lambda t: _mutate(t, "bend_axis = [0.0, 1.0, 0.0]", "bend_axis = [1.0, 0.0, 0.0]"),
     "chain[0].joint[3].bending.bend_axis", "perpendicular"),
]


@pytest.mark.parametrize("what,mutate,field,allowed", PLATFORM_MALFORMED, ids=[m[0] for m in PLATFORM_MALFORMED])
def test_malformed_platform_description(tmp_path, what, mutate, field, allowed):
    _expect_error(tmp_path, mutate(PLATFORM_BASE), field, allowed)


def test_home_poses_are_away_from_singularities(capsys):
    """At each reference robot's home pose the closure Jacobian of the dependent coordinates and
    every chain's square Jacobian of (39) are well conditioned (reported)."""
    import numpy as np

    from conftest import get

    for name in ("five_bar", "triglide", "hexa"):
        r = get(name)
        q, qd = r.assemble(r.home[r.idx_ae])
        r.forward(q, qd, np.zeros(r.n_ae), method="lda")
        nd = len(r.idx_d)
        A = np.array([r.data.A[k] for k in range(r.n_c * r.n_v)]).reshape(r.n_c, r.n_v)
        cond_d = np.linalg.cond(A[:, r.idx_d])
        conds = []
        for i, sl in enumerate(r.slices):
            J = r.chain(i, "kinematics", q[sl])["J"]
            loc = [k for k, j in enumerate(r.desc.chains[i].joints) if j.role in ("active", "passive")]
            conds.append(np.linalg.cond(J[:, loc]))
        print(f"{name}: cond(A_d) = {cond_d:.1f} ({nd} x {nd}), cond(J_ap) per chain = "
              f"{', '.join(f'{c:.1f}' for c in conds)}")
        assert cond_d < 1e3 and max(conds) < 1e3


def test_prefix_is_checked_before_anything_is_written(tmp_path, capsys):
    """--prefix becomes file names and symbols: a path separator or a non-identifier is refused
    (nothing is written outside -o, or at all)."""
    from scdd.generator import codegen
    from scdd.cli import main

    for bad in ("../evil", "a/b", "int", "9lives", "x" * 60):
        assert main(["gen", "five_bar", "-o", str(tmp_path / "g"), "--prefix", bad]) == 2
        assert "--prefix" in capsys.readouterr().err
        with pytest.raises(ValueError, match="prefix"):
            codegen.generate(D.load("five_bar"), tmp_path / "g2", prefix=bad)
    assert not (tmp_path / "g").exists() and not (tmp_path / "evil.h").exists() and not (tmp_path / "g2").exists()


def test_simulate_step_count_at_int_max():
    """n_steps = INT_MAX with a 2-row input table: refused, no signed overflow in the check."""
    import numpy as np
    import scdd

    r = scdd.load("five_bar")
    q, qd = r.assemble([2.1, 0, 0.98, 0])
    fb = lambda a: r.ffi.from_buffer("double[]", a)  # noqa: E731
    tau = np.zeros((2, r.n_ae))
    oq, oqd = np.zeros((2, r.n_q)), np.zeros((2, r.n_v))
    done = r.ffi.new("int *")
    rc = r.lib.five_bar_simulate(r.params, r.options, 0, 0, 1e-5, 2**31 - 1, 1, fb(tau), 2, fb(q.copy()),
                                 fb(qd.copy()), fb(oq), fb(oqd), r.data, done)
    assert rc == scdd.runtime.robot.ERR_BAD_ARGUMENT and done[0] == 0


def test_a_geometry_whose_loops_cannot_close_at_home_is_refused(tmp_path):
    """A base moved 1 m away (an extended.toml gone wrong): the chains cannot meet, so the file is
    refused on load, naming home.q; moved 2 mm, it loads and the loops close."""
    src = D.resolve("five_bar").read_text()
    far = tmp_path / "far.toml"
    far.write_text(src.replace("base = { xyz = [-0.10, 0.0, 0.0] }", "base = { xyz = [-1.10, 0.0, 0.0] }", 1))
    with pytest.raises(D.DescriptionError, match=r"home\.q: the closure does not assemble from the home pose"):
        D.load(str(far))
    near = tmp_path / "near.toml"
    near.write_text(src.replace("base = { xyz = [-0.10, 0.0, 0.0] }", "base = { xyz = [-0.102, 0.0, 0.0] }", 1))
    assert D.load(str(near)).chains[0].base_xyz[0] == -0.102
