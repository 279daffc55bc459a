"""scdd import: MuJoCo XML and URDF to a description; export -> import keeps the dynamics."""
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from scdd.model import description as D
from scdd.model import importer
from scdd.verify import peers
from scdd.runtime.robot import Robot
from scdd.runtime.states import random_inputs, random_state

from conftest import get

DATA = Path(__file__).parent / "data"
ROUND_TRIP_REL = 1e-12
INVERSE_FORMS = (17, 20)


def _rel(a, b):
    return float(np.max(np.abs(a - b)) / max(1e-300, np.max(np.abs(a))))


def _load_text(text, path):
    path.write_text(text)
    return D.load(str(path))


def _compare(ref, imp, seed, n=4):
    """Largest relative difference of every forward method and inverse form on n random states
    (drawn on ``ref``, the same coordinates on ``imp``)."""
    assert imp.n_q == ref.n_q and imp.n_v == ref.n_v and list(imp.idx_ae) == list(ref.idx_ae)
    rng = np.random.default_rng(seed)
    worst = {}
    for _ in range(n):
        q, qd = random_state(ref, rng)
        tau = random_inputs(ref, rng)
        for m in ref.methods:
            a, b = ref.forward(q, qd, tau, method=m), imp.forward(q, qd, tau, method=m)
            worst[m] = max(worst.get(m, 0.0), _rel(a, b))
        qdd = ref.forward(q, qd, tau, method="scdd")
        for form in INVERSE_FORMS:
            a, b = ref.inverse(q, qd, qdd[ref.idx_ae], form=form), imp.inverse(q, qd, qdd[ref.idx_ae], form=form)
            worst[f"inverse{form}"] = max(worst.get(f"inverse{form}", 0.0), _rel(a, b))
    return worst


@pytest.mark.parametrize("name", ["five_bar", "triglide", "hexa"])
def test_mjcf_round_trip_keeps_the_dynamics(name, tmp_path):
    ref = get(name)
    xml = tmp_path / f"{name}.xml"
    xml.write_text(peers.mjcf(ref.desc))
    desc = _load_text(importer.mjcf_to_toml(xml), tmp_path / f"{name}.toml")
    a = ref.desc
    # the same robot, field by field (the chain base absorbs the first joint's placement)
    assert [c.name for c in desc.chains] == [c.name for c in a.chains]
    assert [j.name for j in desc.joints] == [j.name for j in a.joints]
    assert [j.role for j in desc.joints] == [j.role for j in a.joints]
    assert [j.bending for j in desc.joints] == [j.bending for j in a.joints]
    assert desc.closure == a.closure and desc.platform == a.platform and desc.home == a.home
    assert [c.tip_mass for c in desc.chains] == [c.tip_mass for c in a.chains]
    # n_ek > 1 works on the imported description (the bending tables came back)
    assert desc.with_elastic_dof(4).n_j == a.with_elastic_dof(4).n_j
    imp = Robot(desc)
    assert imp.methods == ref.methods
    worst = _compare(ref, imp, seed=7)
    print(f"{name}: export -> import, max relative difference: "
          + ", ".join(f"{k} {v:.1e}" for k, v in worst.items()))
    assert max(worst.values()) < ROUND_TRIP_REL
    # the home pose came back: the same assembly
    q_ae = ref.home[ref.idx_ae]
    assert _rel(ref.assemble(q_ae)[0], imp.assemble(q_ae)[0]) < 1e-12


def test_mjcf_as_a_user_writes_it(tmp_path):
    """The FIVE-BAR written by hand: degrees, a rotated base body, a top-level <default>, joint
    positions inside bodies, fullinertia and diaginertia, a welded tool body, a general actuator."""
    text = importer.mjcf_to_toml(DATA / "five_bar_hand.xml")
    assert "ctrlrange of actuator 'm1'" in text  # what was dropped is said in the header
    desc = _load_text(text, tmp_path / "hand.toml")
    a = D.load("five_bar")
    assert desc.chains[0].tip_mass == 0.3 and desc.chains[0].base_rpy[2] == pytest.approx(np.pi / 2, abs=1e-15)
    assert [j.role for j in desc.joints] == [j.role for j in a.joints]
    # MuJoCo needs positive inertias where the reference has zeros (1e-12 kg m^2 here): they
    # change the accelerations by about 1e-10 relative
    worst = _compare(get("five_bar"), Robot(desc), seed=8, n=2)
    assert max(worst.values()) < 1e-8


def test_connect_body_anchor_is_taken_at_qpos0_as_mujoco_does(tmp_path):
    src = (DATA / "five_bar_hand.xml").read_text()
    p = tmp_path / "anchor.xml"
    # the anchor closes the loop at qpos0 (MuJoCo computes anchor2 there): the home pose is qpos0 too,
    # not the keyframe of the site-based model, so that the description's loops close at home
    src = re.sub(r"\s*<keyframe>.*?</keyframe>", "", src, flags=re.S)
    p.write_text(src.replace('site1="left_tip" site2="right_tip"', 'body1="fore1" anchor="0.2 0 0" body2="fore2"'))
    d = D.parse(tomllib.loads(importer.mjcf_to_toml(p)))
    assert d.chains[0].tip == pytest.approx((0.3, 0, 0), abs=1e-15)
    # MuJoCo's compiled connect: anchor2 = (0.1, 0, 0) in fore2 (its joint frame)
    assert d.chains[1].tip == pytest.approx((0.1, 0, 0), abs=1e-15)
    assert d.closure.chains == (0, 1)


def test_actuator_gear_becomes_the_actuation_gain(tmp_path):
    src = (DATA / "five_bar_hand.xml").read_text()
    p = tmp_path / "gear.xml"
    p.write_text(src.replace('<motor name="m1" joint="th_a1" ctrlrange="-5 5"/>',
                             '<motor name="m1" joint="th_a1" gear="2.5"/>'))
    d = D.parse(tomllib.loads(importer.mjcf_to_toml(p)))
    assert d.actuator_gain == (2.5, 1.0)
    # and back: export writes the gain as the gear
    assert 'gear="2.5"' in peers.mjcf(d)


def _bad(tmp_path, old, new, also=None):
    src = (DATA / "five_bar_hand.xml").read_text()
    for o, n in [(old, new)] + ([also] if also else []):
        assert o in src, o
        src = src.replace(o, n, 1)
    p = tmp_path / "bad.xml"
    p.write_text(src)
    with pytest.raises(importer.ImportModelError) as e:
        importer.mjcf_to_toml(p)
    msg = str(e.value)
    assert msg.startswith(str(p)), msg
    return msg


def test_bad_mjcf_inputs_give_named_errors(tmp_path):
    msg = _bad(tmp_path, '<connect name="closure" site1="left_tip" site2="right_tip"/>', "")
    assert "no <equality><connect>" in msg and "closed" in msg
    msg = _bad(tmp_path, '<joint name="th_p1" type="hinge"', '<joint name="th_p1" type="ball"')
    assert '<joint name="th_p1">' in msg and "type='ball' is not supported" in msg and "hinge" in msg
    assert ":20:" in msg  # the line
    msg = _bad(tmp_path, '<inertial pos="0.15 0 0" mass="0.5" diaginertia="1e-12 3.75e-3 3.75e-3"/>', "")
    assert '<body name="fore2">' in msg and "has no <inertial>" in msg and "geom-derived" in msg
    msg = _bad(tmp_path, 'armature="2e-4"/>', 'armature="2e-4" springref="0.1"/>')
    assert "springref" in msg and "relaxed at q = 0" in msg
    msg = _bad(tmp_path, 'stiffness="5.464e6"', 'stiffness="5.464e6" frictionloss="0.1"')
    assert '<joint name="e1"' in msg and "elastic joint (a spring) has no friction" in msg
    msg = _bad(tmp_path, 'stiffness="5.464e6"', 'stiffnes="5.464e6"')
    assert "attribute 'stiffnes' is not supported" in msg and "stiffness" in msg
    msg = _bad(tmp_path, "<equality>", '<equality><weld body1="fore1" body2="fore2"/>')
    assert "equality <weld> is not supported" in msg and "connect" in msg
    msg = _bad(tmp_path, '<motor name="m1" joint="th_a1" ctrlrange="-5 5"/>', '<position name="m1" joint="th_a1"/>')
    assert "actuator <position> is not supported" in msg
    msg = _bad(tmp_path, '<compiler angle="degree"/>', '<compiler angle="degree" inertiafromgeom="true"/>')
    assert "inertiafromgeom" in msg
    msg = _bad(tmp_path, '<connect name="closure" site1="left_tip" site2="right_tip"/>',
               '<connect name="closure" site1="left_tip" site2="nowhere"/>')
    assert "no site named 'nowhere'" in msg
    msg = _bad(tmp_path, "<worldbody>", "<worldbody><frame/>")
    assert "element <frame> is not supported" in msg
    msg = _bad(tmp_path, '<site name="right_tip" pos="0.3 0 0"/>', "")
    assert "no site named 'right_tip'" in msg
    # a closure point on a middle body of a chain
    msg = _bad(tmp_path, '<body name="fore2" euler="0 0 0">', '<site name="mid"/><body name="fore2" euler="0 0 0">',
               also=('site2="right_tip"', 'site2="mid"'))
    assert "not on the last body of its chain" in msg and "'e2'" in msg
    # a chain that ends in no closure (three chains, one connect)
    msg = _bad(tmp_path, "    </body>\n  </worldbody>", """      <body name="upper3" pos="0 0.2 0">
        <joint name="th_a3"/>
        <inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/>
      </body>
    </body>
  </worldbody>""")
    assert "'upper3' is in no closure" in msg
    msg = _bad(tmp_path, "</mujoco>", "</mujoco")
    assert "not well-formed XML" in msg


def test_cli_import_writes_the_file_and_reports_errors(tmp_path):
    env_py = [sys.executable, "-m", "scdd"]
    out = tmp_path / "fb.toml"
    r = subprocess.run(env_py + ["import", str(DATA / "five_bar_hand.xml"), "-o", str(out)], capture_output=True,
                       text=True)
    assert r.returncode == 0, r.stderr
    assert "five_bar" in r.stdout and D.load(str(out)).n_j == 6
    r = subprocess.run(env_py + ["import", str(DATA / "five_bar_hand.xml"), "-o", str(out)], capture_output=True,
                       text=True)
    assert r.returncode == 2 and "exists" in r.stderr and "--force" in r.stderr
    bad = tmp_path / "bad.xml"
    bad.write_text((DATA / "five_bar_hand.xml").read_text().replace('type="slide"', 'type="ball"', 1))
    r = subprocess.run(env_py + ["import", str(bad), "-o", str(tmp_path / "x.toml")], capture_output=True, text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr and "type='ball'" in r.stderr
    r = subprocess.run(env_py + ["import", str(tmp_path / "none.xml"), "-o", str(tmp_path / "x.toml")],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr and "none.xml" in r.stderr
    r = subprocess.run(env_py + ["import", str(DATA / "five_bar_hand.xml"), "-o", str(tmp_path / "y.toml"),
                                 "--closure", "point2d:a,b"], capture_output=True, text=True)
    assert r.returncode == 2 and "--closure" in r.stderr and "URDF" in r.stderr


# ---------------------------------------------------------------------------------------------
# URDF


def _five_bar_urdf(desc):
    """The FIVE-BAR as URDF: every joint with its link, a fixed joint to a tool link at each tip
    (the tip mass), transmissions on the motors. No springs, no rotor inertia, no loop: those come
    from the command line."""
    def origin(xyz, rpy):
        return f'<origin xyz="{" ".join(map(repr, xyz))}" rpy="{" ".join(map(repr, rpy))}"/>'

    def inertial(m, com, i6):
        ixx, iyy, izz, ixy, ixz, iyz = i6
        return (f'<inertial>{origin(com, (0, 0, 0))}<mass value="{m!r}"/><inertia ixx="{ixx!r}" ixy="{ixy!r}" '
                f'ixz="{ixz!r}" iyy="{iyy!r}" iyz="{iyz!r}" izz="{izz!r}"/></inertial>')

    L = ['<?xml version="1.0"?>', f'<robot name="{desc.name}">', '  <link name="base"/>']
    for c in desc.chains:
        parent = "base"
        for k, j in enumerate(c.joints):
            xyz, rpy = (c.base_xyz, c.base_rpy) if k == 0 else (j.xyz, j.rpy)
            lk = j.link
            body = inertial(lk.mass, lk.com, lk.inertia) if lk else ""
            L.append(f'  <link name="{j.name}_link">{body}</link>')
            jt = "continuous" if j.type == "revolute" else "prismatic"
            lim = '<limit lower="-0.1" upper="0.1" effort="1000" velocity="10"/>' if jt == "prismatic" else ""
            L.append(f'  <joint name="{j.name}" type="{jt}"><parent link="{parent}"/><child link="{j.name}_link"/>'
                     f'{origin(xyz, rpy)}<axis xyz="{" ".join(map(repr, j.axis))}"/>{lim}</joint>')
            parent = f"{j.name}_link"
        L.append(f'  <link name="{c.name}">' + (inertial(c.tip_mass, (0, 0, 0), (0,) * 6) if c.tip_mass else "")
                 + "</link>")
        L.append(f'  <joint name="{c.name}_fix" type="fixed"><parent link="{parent}"/><child link="{c.name}"/>'
                 f'{origin(c.tip, (0, 0, 0))}</joint>')
    for j in desc.joints:
        if j.role == "active":
            L.append(f'  <transmission name="{j.name}_tr"><type>transmission_interface/SimpleTransmission</type>'
                     f'<joint name="{j.name}"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>'
                     f'<actuator name="{j.name}_motor"><mechanicalReduction>1</mechanicalReduction></actuator>'
                     "</transmission>")
    L.append("</robot>")
    return "\n".join(L) + "\n"


def _urdf_args(a):
    el = ",".join(f"{j.name}={j.stiffness!r}:{j.damping!r}" for j in a.joints if j.role == "elastic")
    ri = ",".join(f"{j.name}={j.rotor_inertia!r}" for j in a.joints if j.rotor_inertia)
    return dict(closure="point2d:left,right", elastic=el, rotor_inertia=ri, home=",".join(map(repr, a.home)))


def test_urdf_five_bar_has_the_reference_dynamics(tmp_path):
    a = D.load("five_bar")
    p = tmp_path / "five_bar.urdf"
    p.write_text(_five_bar_urdf(a))
    args = _urdf_args(a)
    text = importer.urdf_to_toml(p, **args)
    # the command line gives the same file
    out = tmp_path / "cli.toml"
    r = subprocess.run([sys.executable, "-m", "scdd", "import", str(p), "-o", str(out), "--closure", args["closure"],
                        "--elastic", args["elastic"], "--rotor-inertia", args["rotor_inertia"], "--home", args["home"]],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert out.read_text() == text
    desc = _load_text(text, tmp_path / "five_bar.toml")
    assert [j.role for j in desc.joints] == [j.role for j in a.joints]
    assert [c.tip_mass for c in desc.chains] == [0.3, 0.0] and desc.closure == a.closure
    worst = _compare(get("five_bar"), Robot(desc), seed=9)
    print("five_bar from URDF, max relative difference: " + ", ".join(f"{k} {v:.1e}" for k, v in worst.items()))
    assert max(worst.values()) < ROUND_TRIP_REL


def test_urdf_bad_inputs(tmp_path):
    a = D.load("five_bar")
    p = tmp_path / "fb.urdf"
    p.write_text(_five_bar_urdf(a))
    args = _urdf_args(a)
    with pytest.raises(importer.ImportModelError, match="--closure"):
        importer.urdf_to_toml(p, **{**args, "closure": None})
    with pytest.raises(importer.ImportModelError, match="no link named 'lefty'"):
        importer.urdf_to_toml(p, **{**args, "closure": "point2d:lefty,right"})
    with pytest.raises(importer.ImportModelError, match="--elastic.*no joint named 'e9'"):
        importer.urdf_to_toml(p, **{**args, "elastic": "e9=1e6"})
    f = tmp_path / "friction.urdf"
    f.write_text(p.read_text().replace('<joint name="e1" type="prismatic">',
                                       '<joint name="e1" type="prismatic"><dynamics friction="0.1"/>'))
    assert f.read_text() != p.read_text()
    with pytest.raises(importer.ImportModelError, match="'e1' is elastic.*has friction"):
        importer.urdf_to_toml(f, **args)
    q = tmp_path / "ball.urdf"
    q.write_text(p.read_text().replace('name="th_p1" type="continuous"', 'name="th_p1" type="floating"'))
    with pytest.raises(importer.ImportModelError, match=r'<joint name="th_p1">.*floating.*allowed'):
        importer.urdf_to_toml(q, **args)
    q.write_text(p.read_text().replace('<link name="th_p1_link"><inertial>',
                                       '<link name="th_p1_link"><inertial><foo/>'))
    with pytest.raises(importer.ImportModelError, match="<foo>"):
        importer.urdf_to_toml(q, **args)


def test_huge_models_are_refused_while_parsing(tmp_path):
    """2 x 50000 nested bodies (12.7 MB) and 20000 sibling bodies: refused at the element that passes
    the limit (its line in the message, far before the end of the file), not after the whole tree
    was built and walked. The limits follow from the description's: 64 chains of 64 joints."""
    body = '<body name="b{i}_{k}" pos="0 0 0.1"><joint name="j{i}_{k}" type="hinge"/><inertial pos="0 0 0" mass="1" ' \
           'diaginertia="1 1 1"/>\n'
    chains = "".join("".join(body.format(i=i, k=k) for k in range(50000)) + "</body>" * 50000 for i in range(2))
    nested = tmp_path / "nested.xml"
    nested.write_text(f'<mujoco model="deep">\n<worldbody>\n{chains}</worldbody>\n</mujoco>\n')
    assert nested.stat().st_size > 12e6
    with pytest.raises(importer.ImportModelError, match=f"nested more than {importer.MAX_BODY_DEPTH} deep") as e:
        importer.mjcf_to_toml(nested)
    line = int(re.search(r"nested\.xml:(\d+):", str(e.value)).group(1))
    assert line == importer.MAX_BODY_DEPTH + 3  # the first body too deep (two header lines before the first body)
    flat = tmp_path / "flat.urdf"
    flat.write_text('<robot name="flat">\n' + "".join(f'<link name="l{k}"/>\n' for k in range(20000)) + "</robot>\n")
    with pytest.raises(importer.ImportModelError, match=f"more than {importer.MAX_MODEL_ELEMENTS} <link>") as e:
        importer.urdf_to_toml(flat, closure="point2d:l0,l1")
    assert f"flat.urdf:{importer.MAX_MODEL_ELEMENTS + 2}:" in str(e.value)


def test_a_pipe_or_a_device_is_not_read_as_a_model(tmp_path):
    """A FIFO named model.xml waited forever for a writer; a link to /dev/zero (or a huge file)
    was read whole into memory before the size check (a MemoryError traceback). Both are refused
    at once, naming the file; a file past the size limit is refused after reading the limit."""
    import os

    os.mkfifo(tmp_path / "pipe.xml")
    (tmp_path / "zero.xml").symlink_to("/dev/zero")
    for name in ("pipe.xml", "zero.xml"):
        with pytest.raises(importer.ImportModelError, match="not a regular file"):
            importer.mjcf_to_toml(tmp_path / name)
    big = tmp_path / "big.xml"
    with open(big, "wb") as f:
        f.truncate(importer.MAX_XML_BYTES + 10)
    with pytest.raises(importer.ImportModelError, match=f"more than {importer.MAX_XML_BYTES} bytes"):
        importer.mjcf_to_toml(big)
