"""Robot descriptions from MuJoCo XML (MJCF) and URDF: the reverse of ``scdd export --mjcf``.

``mjcf_to_toml(path)`` and ``urdf_to_toml(path, closure=...)`` return the text of a description
file in the layout of the reference robots (robots/*.toml), with comments saying where each part
came from. The text is validated by ``description.parse`` before it is returned. Every element or
attribute the importer cannot carry into a description is an :class:`ImportModelError` that names
the file, the element (its name and line) and what is allowed.

MJCF, what maps to what:

* ``worldbody``: every body with hinge/slide joints starts a chain (its placement, and that of its
  jointless ancestors, is the chain's base); a chain is a path of bodies, each with one or more
  hinge (revolute) or slide (prismatic) joints; jointless bodies are welded to their parent (their
  inertia merges into its link; one with a point mass at the chain's tip is the chain's tip_mass).
  A body with a free joint, or three slide joints along x, y, z, is the platform (free /
  translation); its coordinates are MuJoCo's qpos.
* joint ``stiffness`` > 0: role elastic (``damping`` its damping); a joint driven by an actuator:
  role active; else passive (``damping`` its viscous friction); ``armature``: rotor_inertia;
  ``frictionloss``: coulomb (scdd's friction is the smooth model of the description, not MuJoCo's
  friction-loss constraint).
* ``inertial`` (pos, mass, diaginertia with an orientation, or fullinertia): the link's com and
  inertia about the com in the link frame. Bodies without ``inertial`` are refused (no geom-derived
  inertia).
* ``equality/connect`` (site1/site2, or body1/anchor[/body2], body2's point taken at qpos0 as
  MuJoCo does): the closure. Chain tip to chain tip: a point closure (point2d when each chain has
  two active + passive joints, in the plane normal to the revolute axes; point3d with three);
  chain tip to platform: a platform closure.
* ``actuator/motor`` or ``general`` (fixed gain, no bias, no dynamics) on a joint: that joint is
  active; a gear other than 1 becomes ``[actuation] gain``.
* ``keyframe/key`` named "home" (else the first): the home pose.
* The ``custom/text`` entries that ``peers.mjcf`` writes (``scdd_inertial_padding``: the tiny
  mass and inertia added for MuJoCo, removed again; ``scdd_bending:<joint>``: a joint's bending
  table) make export -> import lossless.
"""
from __future__ import annotations

import json
import math
import os
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path
from xml.parsers import expat

import numpy as np

from ..errors import ImportModelError  # noqa: F401 (raised here)
from . import description as _d
from . import rotations
from .. import outputs

MAX_XML_BYTES = 16 << 20
# counted while parsing, so that a huge model is refused in the parser (before its tree is built and
# walked): a description holds at most MAX_CHAINS chains of MAX_JOINTS_PER_CHAIN joints; a model of it
# has about one joint element per joint (twice that allows for URDF transmissions and MJCF defaults),
# as many bodies or links, and bodies (a chain's links plus welded ones) nested at most twice a
# chain's joints deep; more than that cannot become a description
MAX_MODEL_ELEMENTS = 2 * _d.MAX_CHAINS * _d.MAX_JOINTS_PER_CHAIN  # of each of <joint>, <body>, <link>
MAX_BODY_DEPTH = 2 * _d.MAX_JOINTS_PER_CHAIN


# ---------------------------------------------------------------------------------------------
# XML with line numbers


def _parse_xml(path: Path):
    import stat

    try:  # not waiting on a pipe, not reading a device (/dev/zero) or a huge file into memory
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
        with os.fdopen(fd, "rb") as f:
            if not stat.S_ISREG(os.fstat(f.fileno()).st_mode):
                raise ImportModelError(f"{path}: not a regular file (a pipe, a device or a folder)")
            data = f.read(MAX_XML_BYTES + 1)
    except OSError as e:
        raise ImportModelError(f"{path}: cannot read: {e.strerror}") from None
    if len(data) > MAX_XML_BYTES:
        raise ImportModelError(f"{path}: more than {MAX_XML_BYTES} bytes: at most {MAX_XML_BYTES} are read")
    tb = ET.TreeBuilder()
    p = expat.ParserCreate()
    lines = {}

    counts = {"joint": 0, "body": 0, "link": 0}
    depth = [0]  # open <body> elements

    def refuse(tag, msg):
        raise ImportModelError(f"{path}:{p.CurrentLineNumber}: <{tag}>: {msg}; refused while reading (a description "
                               f"holds at most {_d.MAX_CHAINS} chains of {_d.MAX_JOINTS_PER_CHAIN} joints)")

    def start(tag, attrs):
        if tag in counts:
            counts[tag] += 1
            if counts[tag] > MAX_MODEL_ELEMENTS:
                refuse(tag, f"more than {MAX_MODEL_ELEMENTS} <{tag}> elements")
            if tag == "body":
                depth[0] += 1
                if depth[0] > MAX_BODY_DEPTH:
                    refuse(tag, f"bodies nested more than {MAX_BODY_DEPTH} deep")
        lines[tb.start(tag, attrs)] = p.CurrentLineNumber

    def end(tag):
        if tag == "body":
            depth[0] -= 1
        tb.end(tag)

    def doctype(*_a):
        raise ImportModelError(f"{path}:{p.CurrentLineNumber}: a DOCTYPE is not allowed in a model file")

    p.StartElementHandler = start
    p.EndElementHandler = end
    p.StartDoctypeDeclHandler = doctype
    try:
        p.Parse(data, True)
    except expat.ExpatError as e:
        raise ImportModelError(f"{path}:{e.lineno}: not well-formed XML: {expat.ErrorString(e.code)}") from None
    return tb.close(), lines


class _Ctx:
    def __init__(self, path, lines):
        self.path = path
        self.lines = lines
        self.defaults = {}
        self.notes = []  # what was dropped or approximated, for the header

    def where(self, el):
        name = el.get("name")
        return f"{self.path}:{self.lines.get(el, '?')}: <{el.tag}" + (f' name="{name}"' if name else "") + ">"

    def fail(self, el, msg):
        raise ImportModelError(f"{self.where(el)}: {msg}")

    def attrs(self, el, allowed, ignored=(), must=None):
        """el's attributes (with the <default> ones under them), checked against ``allowed`` (used)
        and ``ignored`` (accepted, no effect on a description); ``must``: {attr: (value, why)}."""
        a = dict(self.defaults.get(el.tag, {}))
        a.update(el.attrib)
        if "class" in a or "childclass" in a:
            self.fail(el, "default classes (class=, childclass=) are not supported: write the attributes on the "
                      "element, or use one top-level <default> without classes")
        for k in a:
            if k not in allowed and k not in ignored:
                ok = sorted(set(allowed) | set(ignored))
                self.fail(el, f"attribute {k!r} is not supported here; allowed: {', '.join(ok) or 'none'}")
        for k, (val, why) in (must or {}).items():
            if k in a and not _same(a[k], val):
                self.fail(el, f"{k}={a[k]!r} is not supported ({why}); allowed: {k}={val!r} or leave it out")
        return a

    def children(self, el, allowed, ignored=()):
        for c in el:
            if c.tag not in allowed and c.tag not in ignored:
                ok = sorted(set(allowed) | set(ignored))
                self.fail(c, f"element <{c.tag}> is not supported inside <{el.tag}>; "
                          f"allowed: {', '.join(ok) or 'none'}")
        return [c for c in el if c.tag in allowed]

    def floats(self, el, a, key, n=None, default=None):
        if key not in a:
            if default is None:
                self.fail(el, f"missing attribute {key!r}" + (f" ({n} numbers)" if n else ""))
            return np.array(default, float)
        try:
            v = [float(x) for x in a[key].split()]
        except ValueError:
            self.fail(el, f"{key}={a[key]!r}: not a list of numbers")
        if n is not None and len(v) != n:
            self.fail(el, f"{key}={a[key]!r}: must be {n} number{'s' if n > 1 else ''}, got {len(v)}")
        if not all(math.isfinite(x) for x in v):
            self.fail(el, f"{key}={a[key]!r}: must be finite")
        return np.array(v)

    def number(self, el, a, key, default):
        return float(self.floats(el, a, key, 1, [default])[0])


def _same(text, val):
    """An attribute's value equals ``val`` (as numbers when both are numbers)."""
    try:
        return [float(x) for x in text.split()] == [float(x) for x in val.split()]
    except ValueError:
        return text.strip() == val


# ---------------------------------------------------------------------------------------------
# rotations and placements


def _rot(axis, ang):
    x, y, z = np.asarray(axis, float) / np.linalg.norm(axis)
    c, s = math.cos(ang), math.sin(ang)
    C = 1 - c
    return np.array([[c + x * x * C, x * y * C - z * s, x * z * C + y * s],
                     [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
                     [z * x * C - y * s, z * y * C + x * s, c + z * z * C]])


def _quat_R(q):
    w, x, y, z = np.asarray(q, float) / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


_ORIENT = ("quat", "axisangle", "euler", "xyaxes", "zaxis")


class _Frame:
    """A placement (R, p): x_parent = R x_child + p."""

    def __init__(self, R=None, p=None):
        self.R = np.eye(3) if R is None else np.asarray(R, float)
        self.p = np.zeros(3) if p is None else np.asarray(p, float)

    def __mul__(self, o):
        return _Frame(self.R @ o.R, self.p + self.R @ o.p)

    def inv(self):
        return _Frame(self.R.T, -self.R.T @ self.p)

    def point(self, x):
        return self.p + self.R @ np.asarray(x, float)


def _orientation(ctx, el, a, compiler):
    given = [k for k in _ORIENT if k in a]
    if len(given) > 1:
        ctx.fail(el, f"orientation given twice ({', '.join(given)}); allowed: one of {', '.join(_ORIENT)}")
    if not given:
        return np.eye(3)
    k = given[0]
    unit = 1.0 if compiler["angle"] == "radian" else math.pi / 180
    if k == "quat":
        q = ctx.floats(el, a, k, 4)
        if np.linalg.norm(q) == 0:
            ctx.fail(el, "quat: must not be zero")
        return _quat_R(q)
    if k == "axisangle":
        v = ctx.floats(el, a, k, 4)
        if np.linalg.norm(v[:3]) == 0:
            ctx.fail(el, "axisangle: the axis must not be zero")
        return _rot(v[:3], v[3] * unit)
    if k == "euler":
        v = ctx.floats(el, a, k, 3) * unit
        R = np.eye(3)
        for ax, ang in zip(compiler["eulerseq"], v):
            Ri = _rot(np.eye(3)["xyz".index(ax.lower())], ang)
            R = R @ Ri if ax.islower() else Ri @ R  # lower case: moving axes; upper case: fixed axes
        return R
    if k == "xyaxes":
        v = ctx.floats(el, a, k, 6)
        x = v[:3] / np.linalg.norm(v[:3])
        y = v[3:] - x * (x @ v[3:])
        if np.linalg.norm(y) < 1e-12:
            ctx.fail(el, "xyaxes: the two axes must not be parallel")
        y = y / np.linalg.norm(y)
        return np.column_stack([x, y, np.cross(x, y)])
    z = ctx.floats(el, a, k, 3)
    z = z / np.linalg.norm(z)
    ez = np.array([0.0, 0.0, 1.0])
    c = np.cross(ez, z)
    if np.linalg.norm(c) < 1e-14:
        return np.eye(3) if z[2] > 0 else _rot([1, 0, 0], math.pi)
    return _rot(c, math.atan2(np.linalg.norm(c), z[2]))


def _clean(v, tol=1e-15):
    return [0.0 if abs(float(x)) < tol else float(x) for x in v]


def _rpy(R):
    out = []
    for x in _d.matrix_rpy(R):
        k = round(x / (math.pi / 2))  # recover exact multiples of pi/2 lost in round-off
        out.append(k * (math.pi / 2) if abs(x - k * math.pi / 2) < 4e-15 else float(x))
    return _clean(out)


# ---------------------------------------------------------------------------------------------
# MJCF


_COMPILER_IGNORED = ("meshdir", "texturedir", "assetdir", "discardvisual", "strippath", "fusestatic", "autolimits",
                     "usethread", "convexhull", "fitaabb", "exactmeshinertia", "inertiagrouprange", "saveinertial",
                     "alignfree", "lengthrange")
_OPTION_IGNORED = ("timestep", "integrator", "iterations", "tolerance", "solver", "cone", "jacobian", "impratio",
                   "noslip_iterations", "noslip_tolerance", "ls_iterations", "ls_tolerance", "ccd_iterations",
                   "ccd_tolerance", "sdf_iterations", "sdf_initpoints", "apirate", "o_margin", "o_solref",
                   "o_solimp", "o_friction", "magnetic", "mpr_iterations", "mpr_tolerance", "actuatorgroupdisable")
_TOP_IGNORED = ("size", "visual", "statistic", "asset", "contact", "sensor")
_JOINT_USED = ("name", "type", "axis", "pos", "stiffness", "damping", "frictionloss", "armature", "springref", "ref")
_JOINT_IGNORED = ("limited", "range", "margin", "solreflimit", "solimplimit", "solreffriction", "solimpfriction",
                  "group", "user", "actuatorfrclimited", "actuatorfrcrange")
_SITE_IGNORED = ("type", "size", "rgba", "group", "material", "user", "fromto") + _ORIENT
_GEOM_NOTE = "geoms (visual and collision shapes; scdd models no contact)"


class _Link:
    def __init__(self):
        self.parts = []  # (mass, com, I (3x3 about com), point?) in the link frame


class _Chain:
    def __init__(self, index):
        self.index = index
        self.base = None  # _Frame of the first joint in the world
        self.joints = []  # dicts
        self.links = []  # _Link per joint
        self.first_body = None


def mjcf_to_toml(path, name=None, plane=None) -> str:
    """The description (TOML text) of a MuJoCo model file."""
    path = Path(path)
    root, lines = _parse_xml(path)
    ctx = _Ctx(path, lines)
    if root.tag != "mujoco":
        ctx.fail(root, "the root element of an MJCF file must be <mujoco>")
    ctx.attrs(root, ("model",))
    top = ctx.children(root, ("compiler", "option", "worldbody", "equality", "actuator", "keyframe", "custom",
                              "default"), _TOP_IGNORED)
    for c in root:
        if c.tag in ("contact", "sensor") and len(c):
            ctx.notes.append(f"<{c.tag}> ({len(c)} entries): not part of a description")
    compiler, gravity, padding, bending = _mj_settings(ctx, top)
    wb = [e for e in top if e.tag == "worldbody"]
    if len(wb) != 1:
        ctx.fail(root, f"needs exactly one <worldbody>, found {len(wb)}")
    st = _MjState(ctx, compiler, padding)
    st.scan(wb[0], _Frame(), top=True)
    if len(st.chains) < 2:
        ctx.fail(wb[0], f"found {len(st.chains)} chain(s) (bodies with hinge or slide joints under the world); "
                 "a parallel robot needs at least two")
    gear = _mj_actuators(ctx, top, st)
    _mj_roles(ctx, st, gear, bending)
    cons, pairs = _mj_connects(ctx, root, top, st)
    closure, tips = _closure(ctx, st, cons, pairs, plane)
    chains_out = _mj_chains_out(st, tips)
    home = st.home([e for e in top if e.tag == "keyframe"])
    gains = []
    for ch in st.chains:
        for j in ch.joints:
            if j["role"] == "active":
                gains.append(gear[j["name"]][0])
    robot_name = name or root.get("model") or path.stem
    return _finish(ctx, robot_name, f"MuJoCo XML {path.name}", gravity, chains_out, closure, st.platform, home,
                   gains, st.home_note)


def _mj_settings(ctx, top):
    """(compiler, gravity, padding, bending) from <compiler>, <option>, <default> and <custom>, in
    the file's order (<default> fills ctx.defaults)."""
    compiler = {"angle": "degree", "eulerseq": "xyz"}
    gravity = [0.0, 0.0, -9.81]
    padding = None
    bending = {}
    for el in top:
        if el.tag == "compiler":
            _mj_compiler(ctx, el, compiler)
        elif el.tag == "option":
            gravity = _mj_option(ctx, el, gravity)
        elif el.tag == "default":
            _mj_default(ctx, el)
        elif el.tag == "custom":
            padding = _mj_custom(ctx, el, padding, bending)
    return compiler, gravity, padding, bending


def _mj_compiler(ctx, el, compiler):
    """<compiler>: its angle unit and Euler sequence into ``compiler``; the rest must be as written."""
    a = ctx.attrs(el, ("angle", "eulerseq", "inertiafromgeom", "coordinate", "balanceinertia", "boundmass",
                       "boundinertia", "settotalmass"), _COMPILER_IGNORED,
                  must={"inertiafromgeom": ("false", "the inertia comes from <inertial> only"),
                        "coordinate": ("local", "placements are relative to the parent body"),
                        "balanceinertia": ("false", "inertias are taken as written"),
                        "boundmass": ("0", "masses are taken as written"),
                        "boundinertia": ("0", "inertias are taken as written"),
                        "settotalmass": ("-1", "masses are taken as written")})
    if a.get("inertiafromgeom", "auto") not in ("auto", "false"):
        ctx.fail(el, "inertiafromgeom: geom-derived inertia is not supported; allowed: false, auto")
    compiler["angle"] = a.get("angle", "degree")
    if compiler["angle"] not in ("degree", "radian"):
        ctx.fail(el, f"angle={compiler['angle']!r}; allowed: degree, radian")
    compiler["eulerseq"] = a.get("eulerseq", "xyz")
    if len(compiler["eulerseq"]) != 3 or any(c not in "xyzXYZ" for c in compiler["eulerseq"]):
        ctx.fail(el, f"eulerseq={compiler['eulerseq']!r}; allowed: three of x, y, z, X, Y, Z")
    ctx.children(el, ())


def _mj_option(ctx, el, gravity):
    """<option>: the gravity (``gravity`` until it gives one; zeros when its flag disables gravity)."""
    a = ctx.attrs(el, ("gravity", "density", "viscosity", "wind"), _OPTION_IGNORED,
                  must={"density": ("0", "no fluid forces in a description"),
                        "viscosity": ("0", "no fluid forces in a description"),
                        "wind": ("0 0 0", "no fluid forces in a description")})
    gravity = list(ctx.floats(el, a, "gravity", 3, gravity))
    for f in ctx.children(el, ("flag",)):
        fa = ctx.attrs(f, ("gravity",), ("contact", "constraint", "equality", "frictionloss", "limit",
                                         "clampctrl", "warmstart", "filterparent", "actuation", "refsafe",
                                         "sensor", "midphase", "eulerdamp", "energy", "fwdinv", "invdiscrete",
                                         "multiccd", "island", "nativeccd", "passive", "spring", "damper",
                                         "override", "autoreset", "sleep"))
        if fa.get("gravity", "enable") == "disable":
            gravity = [0.0, 0.0, 0.0]
    return gravity


def _mj_default(ctx, el):
    """<default>: one level of default attributes per element kind, into ctx.defaults."""
    ctx.attrs(el, ())
    for c in el:
        if c.tag == "default":
            ctx.fail(c, "nested default classes are not supported; allowed: one top-level <default> "
                     "holding <joint>, <site>, <motor>, <general>, <geom>")
        if c.tag not in ("joint", "site", "motor", "general", "geom", "inertial", "equality", "connect"):
            ctx.fail(c, "not supported in <default>; allowed: joint, site, motor, general, geom")
        ctx.defaults[c.tag] = dict(c.attrib)


def _mj_custom(ctx, el, padding, bending):
    """<custom>: the texts scdd's export writes; returns the inertial padding (``padding`` when it
    has none) and fills ``bending`` (joint name -> its bending table)."""
    for t in ctx.children(el, ("text",), ("numeric", "tuple")):
        a = ctx.attrs(t, ("name", "data"))
        nm, data = a.get("name", ""), a.get("data", "")
        if nm == "scdd_inertial_padding":
            kv = _kv(ctx, t, data, ("mass", "inertia"))
            padding = (kv["mass"][0], kv["inertia"][0])
        elif nm.startswith("scdd_bending:"):
            kv = _kv(ctx, t, data, ("length", "axis", "bend_axis", "tip_stiffness", "damping_per_stiffness"))
            bending[nm.split(":", 1)[1]] = {"length": kv["length"][0], "axis": _clean(kv["axis"]),
                                            "bend_axis": _clean(kv["bend_axis"]),
                                            "tip_stiffness": kv["tip_stiffness"][0],
                                            "damping_per_stiffness": kv["damping_per_stiffness"][0]}
    return padding


def _mj_actuators(ctx, top, st):
    """joint name -> (gain, actuator name) from the <actuator> sections."""
    gear = {}
    for act in [e for e in top if e.tag == "actuator"]:
        ctx.attrs(act, ())
        for m in act:
            _mj_actuator(ctx, m, st, gear)
    return gear


def _mj_actuator(ctx, m, st, gear):
    """One <motor> or <general>: its joint's gain into ``gear``."""
    if m.tag not in ("motor", "general"):
        ctx.fail(m, f"actuator <{m.tag}> is not supported; allowed: motor, general (fixed gain, no bias, no "
                 "dynamics): a description's active joint takes a force or torque")
    a = ctx.attrs(m, ("name", "joint", "gear", "gaintype", "gainprm", "biastype", "biasprm", "dyntype",
                      "dynprm"), ("ctrlrange", "ctrllimited", "forcerange", "forcelimited", "group", "user",
                                  "actlimited", "actrange", "actdim", "actearly"),
                  must={"gaintype": ("fixed", "the input is a force or torque"),
                        "biastype": ("none", "the input is a force or torque"),
                        "dyntype": ("none", "the input acts without actuator dynamics")})
    if "joint" not in a:
        ctx.fail(m, "needs joint=: only joint transmissions are supported (no tendon, site or body)")
    g = ctx.floats(m, a, "gear", None, [1.0])
    if np.any(g[1:] != 0):
        ctx.fail(m, f"gear={a['gear']!r}: only the first component acts on a joint; allowed: one number")
    gain = g[0]
    if m.tag == "general":
        gp = ctx.floats(m, a, "gainprm", None, [1.0])
        if np.any(gp[1:] != 0):
            ctx.fail(m, f"gainprm={a['gainprm']!r}: allowed: a constant gain (one number)")
        gain *= gp[0]
        if "biasprm" in a and np.any(ctx.floats(m, a, "biasprm") != 0):
            ctx.fail(m, "biasprm: allowed: zeros (no bias force)")
    jn = a["joint"]
    if jn not in st.joint_by_name:
        ctx.fail(m, f"joint={jn!r}: no hinge or slide joint of a chain has that name")
    if jn in gear:
        ctx.fail(m, f"joint {jn!r} has a second actuator; allowed: one per joint")
    if not gain > 0:
        ctx.fail(m, f"the gain (gear x gainprm) must be > 0, got {gain}")
    gear[jn] = (gain, m.get("name"))
    for k in ("ctrlrange", "forcerange"):
        if k in a:
            ctx.notes.append(f"{k} of actuator {m.get('name') or jn!r} (the dynamics take any input)")


def _mj_roles(ctx, st, gear, bending):
    """Every joint's role: elastic (stiffness > 0), active (an actuator drives it) or passive."""
    for ch in st.chains:
        for j in ch.joints:
            el = j["el"]
            if j["stiffness"] > 0:
                if j["name"] in gear:
                    ctx.fail(el, "has stiffness and an actuator: a description's joint is elastic (a spring) or "
                             "active (driven), not both; put the spring on a joint of its own")
                if j["coulomb"] > 0:
                    ctx.fail(el, "has stiffness and frictionloss: a description's elastic joint (a spring) has no "
                             "friction, its losses are its damping; put the friction on a joint of its own")
                j["role"] = "elastic"
            else:
                j["role"] = "active" if j["name"] in gear else "passive"
                j["viscous"], j["damping"] = j["damping"], 0.0
            j["bending"] = bending.get(j["name"])
            if j["name"] in gear:
                j["comment"] += f", driven by <{st.act_tag(gear, j['name'])}"


def _mj_connects(ctx, root, top, st):
    """(the <connect> elements, the pair of chain ends each one joins)."""
    eqs = [e for e in top if e.tag == "equality"]
    cons = []
    for eq in eqs:
        ctx.attrs(eq, ())
        for c in eq:
            if c.tag != "connect":
                ctx.fail(c, f"equality <{c.tag}> is not supported; allowed: connect (a closure: a chain's tip held "
                         "at another chain's tip or at the platform)")
            cons.append(c)
    if not cons:
        ctx.fail(eqs[0] if eqs else root, "no <equality><connect>: a parallel robot's chains must be closed "
                 "(connect site1/site2, or body1/anchor[/body2])")
    pairs = []
    for c in cons:
        a = ctx.attrs(c, ("name", "site1", "site2", "body1", "body2", "anchor", "active"), ("solref", "solimp"),
                      must={"active": ("true", "an inactive closure leaves the chains open")})
        if "site1" in a or "site2" in a:
            if "site1" not in a or "site2" not in a or "body1" in a or "anchor" in a:
                ctx.fail(c, "give site1 and site2, or body1, anchor and (optionally) body2")
            pairs.append((st.site_end(c, a["site1"]), st.site_end(c, a["site2"])))
        else:
            if "body1" not in a or "anchor" not in a:
                ctx.fail(c, "give site1 and site2, or body1, anchor and (optionally) body2")
            b1, b2 = a["body1"], a.get("body2", "world")
            anchor = ctx.floats(c, a, "anchor", 3)
            e1 = st.body_end(c, b1, anchor)
            world = st.world_of(c, b1).point(anchor)
            e2 = st.body_end(c, b2, st.world_of(c, b2).inv().point(world))
            pairs.append((e1, e2))
    return cons, pairs


def _mj_chains_out(st, tips):
    """The chains as _finish takes them: a point mass at the tip becomes the tip mass, each link's
    parts merged."""
    chains_out = []
    for ch in st.chains:
        tip = tips[ch.index]
        last = ch.links[-1]
        tip_mass = 0.0
        keep = []
        for part in last.parts:
            m, com, I, point = part
            if point and np.allclose(com, tip, rtol=0, atol=1e-15) and tip_mass == 0.0:
                tip_mass = m
            else:
                keep.append(part)
        last.parts = keep
        for j, lk in zip(ch.joints, ch.links):
            j["link"] = _merge(lk.parts)
        chains_out.append({"name": ch.name, "base": ch.base, "tip": _clean(tip), "tip_mass": tip_mass,
                           "joints": ch.joints, "comment": ch.comment})
    return chains_out


def _kv(ctx, el, text, keys):
    out, cur = {}, None
    for tok in text.split():
        if tok in keys:
            cur = tok
            out[cur] = []
        elif cur is None:
            ctx.fail(el, f"data: expected one of {', '.join(keys)} before {tok!r}")
        else:
            try:
                out[cur].append(float(tok))
            except ValueError:
                ctx.fail(el, f"data: {tok!r} is not a number")
    for k in keys:
        if k not in out or not out[k]:
            ctx.fail(el, f"data: missing {k}")
    return out


def _merge(parts):
    link = None
    for m, com, I, _ in parts:
        if m <= 0:
            continue
        link = _d._merge_links(link, _d.Link(m, tuple(com), _d._i6(I)), np.zeros(3), np.eye(3))
    return link


class _MjState:
    def __init__(self, ctx, compiler, padding):
        self.ctx = ctx
        self.compiler = compiler
        self.padding = padding
        self.chains = []
        self.platform = None
        self.sites = {}  # name -> ("chain", ci, k, point in link frame) | ("platform", point) | ("world", point)
        self.bodies = {"world": (("world",), _Frame(), _Frame())}  # name -> (owner, body in owner frame, body in world)
        self.joint_by_name = {}
        self.qpos = []  # MuJoCo's qpos order: ("chain", ci, k) or ("platform", n)
        self.home_note = ""
        self.plat_frame = None

    def act_tag(self, gear, jn):
        nm = gear[jn][1]
        return "actuator" + (f' name="{nm}">' if nm else ">")

    def place(self, el, a):
        return _Frame(_orientation(self.ctx, el, a, self.compiler), self.ctx.floats(el, a, "pos", 3, [0, 0, 0]))

    def inertial(self, body):
        ctx = self.ctx
        els = [c for c in body if c.tag == "inertial"]
        if not els:
            ctx.fail(body, "has no <inertial>: geom-derived inertia is not supported; give <inertial pos=... "
                     "mass=... diaginertia=... (or fullinertia=...)/> (mass 0 for a massless connector)")
        if len(els) > 1:
            ctx.fail(els[1], "a body has at most one <inertial>")
        el = els[0]
        a = ctx.attrs(el, ("pos", "mass", "diaginertia", "fullinertia") + _ORIENT)
        pos = ctx.floats(el, a, "pos", 3)
        mass = ctx.number(el, a, "mass", None) if "mass" in a else ctx.fail(el, "missing attribute 'mass'")
        if mass < 0:
            ctx.fail(el, f"mass must be >= 0, got {mass}")
        if "fullinertia" in a:
            if "diaginertia" in a or any(k in a for k in _ORIENT):
                ctx.fail(el, "fullinertia goes alone (in the body frame); allowed: fullinertia, or diaginertia with "
                         "an orientation")
            f = ctx.floats(el, a, "fullinertia", 6)
            I = _d.inertia_matrix(f)
        elif "diaginertia" in a:
            R = _orientation(ctx, el, a, self.compiler)
            I = R @ np.diag(ctx.floats(el, a, "diaginertia", 3)) @ R.T
        else:
            ctx.fail(el, "needs diaginertia or fullinertia (about the centre of mass)")
        point = False
        if self.padding is not None:
            pm, pi = self.padding
            I = I - pi * np.eye(3)
            I[np.abs(I) < 1e-15] = 0.0
            if mass <= pm:
                mass = 0.0
        if not np.any(I):
            point = True
        return mass, pos, I, point

    def scan(self, el, F, top=False):
        """Static parts of the tree: bodies without joints (and their subtrees without joints)."""
        ctx = self.ctx
        for c in ctx.children(el, ("body", "site"), ("geom", "light", "camera")):
            if c.tag == "site":
                a = ctx.attrs(c, ("name", "pos"), _SITE_IGNORED)
                if "name" in a:
                    self.site(c, a["name"], ("world", F.point(ctx.floats(c, a, "pos", 3, [0, 0, 0]))))
                continue
            a = ctx.attrs(c, ("name", "pos", "mocap", "gravcomp") + _ORIENT, ("user",),
                          must={"mocap": ("false", "a mocap body is not part of a description"),
                                "gravcomp": ("0", "gravity acts on every body in a description")})
            B = F * self.place(c, a)
            js = [j for j in c if j.tag in ("joint", "freejoint")]
            if js:
                if self._is_platform(c, js):
                    self.platform_body(c, B)
                else:
                    self.chain(c, F)
            else:
                if "name" in a:
                    self.body(c, ("world",), B, B)
                if _has_joint(c):
                    self.scan(c, B)
                else:
                    self.weld(c, ("world",), B, B, None)

    def _is_platform(self, c, js):
        if any(j.tag == "freejoint" or j.get("type", self.ctx.defaults.get("joint", {}).get("type")) == "free"
               for j in js):
            return True
        return (len(js) == 3 and all(j.get("type", self.ctx.defaults.get("joint", {}).get("type")) == "slide"
                                     for j in js) and not any(_has_joint(b) for b in c if b.tag == "body"))

    def site(self, el, name, end):
        if name in self.sites:
            self.ctx.fail(el, f"duplicate site name {name!r}")
        self.sites[name] = end

    def body(self, el, name_owner, inowner, world):
        nm = el.get("name")
        if nm is not None:
            if nm in self.bodies:
                self.ctx.fail(el, f"duplicate body name {nm!r}")
            self.bodies[nm] = (name_owner, inowner, world)

    def weld(self, el, owner, A, W, link):
        """A jointless subtree fixed to ``owner`` (A: the body in the owner's frame, W: in the world)."""
        ctx = self.ctx
        if owner != ("world",) and el.tag == "body":
            m, com, I, point = self.inertial(el)
            if link is not None:
                link.parts.append((m, A.point(com), A.R @ I @ A.R.T, point))
        for c in ctx.children(el, ("body", "site"), ("geom", "light", "camera", "inertial")):
            if c.tag == "site":
                a = ctx.attrs(c, ("name", "pos"), _SITE_IGNORED)
                if "name" in a:
                    p = ctx.floats(c, a, "pos", 3, [0, 0, 0])
                    self.site(c, a["name"], owner + (A.point(p),))
                continue
            a = ctx.attrs(c, ("name", "pos", "gravcomp") + _ORIENT, ("user",),
                          must={"gravcomp": ("0", "gravity acts on every body in a description")})
            P = self.place(c, a)
            self.body(c, owner, A * P, W * P)
            self.weld(c, owner, A * P, W * P, link)

    def chain(self, first, F):
        ctx = self.ctx
        ch = _Chain(len(self.chains))
        ch.first_body = first
        self.chains.append(ch)
        A = F  # the current body's parent frame, in the current link frame (the world before the first joint)
        W = F  # the same in the world
        body = first
        while body is not None:
            a = ctx.attrs(body, ("name", "pos", "gravcomp") + _ORIENT, ("user",),
                          must={"gravcomp": ("0", "gravity acts on every body in a description")})
            P = self.place(body, a)
            A, W = A * P, W * P  # the body frame
            js = [j for j in body if j.tag in ("joint", "freejoint")]
            prev = None
            for j in js:
                A, prev = self._chain_joint(ch, j, body, A, W, prev)
            if not ch.joints:
                ctx.fail(body, "internal: chain without joint")
            k = len(ch.joints) - 1
            owner = ("chain", ch.index, k)
            self.body(body, owner, A, W)
            m, com, I, point = self.inertial(body)
            ch.links[k].parts.append((m, A.point(com), A.R @ I @ A.R.T, point))
            body = self._chain_children(ch, body, owner, A, W)

    def _chain_joint(self, ch, j, body, A, W, prev):
        """One hinge or slide joint of a chain's body: appended to the chain with a new link; returns
        (the body frame in the new link frame, the joint's pos)."""
        ctx = self.ctx
        if j.tag == "freejoint":
            ctx.fail(j, "a free joint inside a chain; allowed: hinge, slide (a free joint makes the platform, "
                     "a body of its own under the world)")
        ja = ctx.attrs(j, _JOINT_USED, _JOINT_IGNORED,
                       must={"springref": ("0", "a description's spring is relaxed at q = 0"),
                             "ref": ("0", "a description's joint coordinate is 0 in the placement as written")})
        jt = ja.get("type", "hinge")
        if jt not in ("hinge", "slide"):
            ctx.fail(j, f"type={jt!r} is not supported in a chain; allowed: hinge (revolute), slide "
                     "(prismatic); a ball joint is three hinges in a row")
        jp = ctx.floats(j, ja, "pos", 3, [0, 0, 0])
        axis = ctx.floats(j, ja, "axis", 3, [0, 0, 1])
        if np.linalg.norm(axis) < 1e-12:
            ctx.fail(j, "axis must not be zero")
        # the joint frame: the body frame moved to the joint's pos (a second joint in the same body:
        # relative to the first one's frame, as MuJoCo composes them)
        place = A * _Frame(None, jp) if prev is None else _Frame(None, jp - prev)
        if not ch.joints:
            ch.base = place
            place = _Frame()
        prev = jp
        A = _Frame(None, -jp)  # the body frame in the new link frame
        nm = ja.get("name") or f"chain{ch.index}_j{len(ch.joints)}"
        if nm in self.joint_by_name:
            ctx.fail(j, f"duplicate joint name {nm!r}")
        if "range" in ja and ja.get("limited", "auto") != "false":
            ctx.notes.append(f"range of joint {nm!r} (no joint limits in a description)")
        jd = {"el": j, "name": nm, "type": "revolute" if jt == "hinge" else "prismatic",
              "xyz": _clean(place.p), "rpy": _rpy(place.R), "axis": _clean(axis / np.linalg.norm(axis)),
              "rotor_inertia": ctx.number(j, ja, "armature", 0.0),
              "stiffness": ctx.number(j, ja, "stiffness", 0.0),
              "damping": ctx.number(j, ja, "damping", 0.0),
              "coulomb": ctx.number(j, ja, "frictionloss", 0.0),
              "world_axis": (W.R @ axis) / np.linalg.norm(axis),
              "comment": f'<joint name="{ja.get("name", "")}"> in <body name="{body.get("name", "")}"> '
                         f"(line {ctx.lines.get(j, '?')})"}
        for k in ("rotor_inertia", "stiffness", "damping", "coulomb"):
            if jd[k] < 0:
                ctx.fail(j, f"{ {'rotor_inertia': 'armature', 'coulomb': 'frictionloss'}.get(k, k)} "
                         f"must be >= 0, got {jd[k]}")
        if jd["coulomb"] > 0:
            ctx.notes.append(f"frictionloss of joint {nm!r} became coulomb (scdd's smooth Coulomb model)")
        self.joint_by_name[nm] = (ch.index, len(ch.joints))
        self.qpos.append(("chain", ch.index, len(ch.joints)))
        ch.joints.append(jd)
        ch.links.append(_Link())
        return A, prev

    def _chain_children(self, ch, body, owner, A, W):
        """A chain body's sites and jointless children (welded to its link); returns the one child
        with joints (the chain's next body) or None at the tip."""
        ctx = self.ctx
        k = owner[2]
        nxt = None
        for c in ctx.children(body, ("body", "site"), ("geom", "light", "camera", "inertial", "joint",
                                                      "freejoint")):
            if c.tag == "site":
                sa = ctx.attrs(c, ("name", "pos"), _SITE_IGNORED)
                if "name" in sa:
                    self.site(c, sa["name"], owner + (A.point(ctx.floats(c, sa, "pos", 3, [0, 0, 0])),))
            elif _has_joint(c):
                if nxt is not None:
                    ctx.fail(c, f"the chain branches at body {body.get('name')!r}: a second child with joints; "
                             "a chain is a path from the base to the tip (the platform is a body under the world)")
                nxt = c
            else:
                ca = ctx.attrs(c, ("name", "pos", "gravcomp") + _ORIENT, ("user",),
                               must={"gravcomp": ("0", "gravity acts on every body in a description")})
                Pc = self.place(c, ca)
                self.body(c, owner, A * Pc, W * Pc)
                self.weld(c, owner, A * Pc, W * Pc, ch.links[k])
        return nxt

    def platform_body(self, c, B):
        ctx = self.ctx
        if self.platform is not None:
            ctx.fail(c, "a second platform (a body with a free joint or three slide joints); allowed: one")
        js = [j for j in c if j.tag in ("joint", "freejoint")]
        if js[0].tag == "freejoint" or js[0].get("type", ctx.defaults.get("joint", {}).get("type")) == "free":
            if len(js) != 1:
                ctx.fail(js[1], "a body with a free joint has no other joints")
            ja = ctx.attrs(js[0], ("name", "type"), ("group", "align"))
            ptype = "free"
            F = _Frame()  # the platform frame is the body frame; MuJoCo's qpos is its pose in the world
            self.qpos.append(("platform", 7))
            self.home_platform = list(B.p) + list(_d_quat(B.R))
        else:
            for n, (j, ax) in enumerate(zip(js, np.eye(3))):
                ja = ctx.attrs(j, ("name", "type", "axis", "pos"), _JOINT_IGNORED + ("armature", "damping",
                                                                                      "stiffness", "frictionloss"),
                               must={"armature": ("0", "the platform has no rotor"),
                                     "damping": ("0", "the platform joints have no friction"),
                                     "stiffness": ("0", "the platform joints have no spring"),
                                     "frictionloss": ("0", "the platform joints have no friction")})
                axis = ctx.floats(j, ja, "axis", 3, [0, 0, 1])
                if not np.allclose(B.R @ axis / np.linalg.norm(axis), ax, atol=1e-12):
                    ctx.fail(j, f"a translation platform's three slide joints must be along the world's x, y, z in "
                             f"this order; joint {n} is along {_clean(B.R @ axis)}")
            ptype = "translation"
            F = _Frame(B.R, B.p)  # platform coordinates = MuJoCo's slide qpos: the frame at the origin at q = 0
            self.qpos.append(("platform", 3))
            self.home_platform = [0.0, 0.0, 0.0]
        m, com, I, point = self.inertial(c)
        link = _Link()
        link.parts.append((m, F.point(com), F.R @ I @ F.R.T, point))
        self.plat_frame = F
        self.body(c, ("platform",), F, B)
        for ch in c:
            if ch.tag == "site":
                sa = ctx.attrs(ch, ("name", "pos"), _SITE_IGNORED)
                if "name" in sa:
                    self.site(ch, sa["name"], ("platform", F.point(ctx.floats(ch, sa, "pos", 3, [0, 0, 0]))))
            elif ch.tag == "body":
                ca = ctx.attrs(ch, ("name", "pos", "gravcomp") + _ORIENT, ("user",))
                Pc = self.place(ch, ca)
                self.body(ch, ("platform",), F * Pc, B * Pc)
                self.weld(ch, ("platform",), F * Pc, B * Pc, link)
            elif ch.tag not in ("joint", "freejoint", "inertial", "geom", "light", "camera"):
                ctx.fail(ch, f"element <{ch.tag}> is not supported in the platform body")
        lk = _merge(link.parts)
        if lk is None:
            ctx.fail(c, "the platform needs a mass > 0")
        self.platform = {"type": ptype, "mass": lk.mass, "com": list(lk.com), "inertia": list(lk.inertia),
                         "el": c}

    def site_end(self, el, name):
        if name not in self.sites:
            self.ctx.fail(el, f"no site named {name!r}")
        return self.sites[name] + (("site", name),)

    def world_of(self, el, name):
        if name not in self.bodies:
            self.ctx.fail(el, f"no body named {name!r}")
        return self.bodies[name][2]

    def body_end(self, el, name, point):
        if name not in self.bodies:
            self.ctx.fail(el, f"no body named {name!r}")
        owner, A, _ = self.bodies[name]
        return owner + (A.point(point), ("body", name))

    def home(self, keyframes):
        ctx = self.ctx
        keys = [k for kf in keyframes for k in ctx.children(kf, ("key",))]
        n_j = sum(len(c.joints) for c in self.chains)
        nq = n_j + (0 if self.platform is None else (7 if self.platform["type"] == "free" else 3))
        if not keys:
            self.home_note = "no keyframe in the file: joints at 0 (MuJoCo's qpos0); edit before use"
            q = [0.0] * n_j + (self.home_platform if self.platform else [])
            return q
        key = next((k for k in keys if k.get("name") == "home"), keys[0])
        a = ctx.attrs(key, ("name", "qpos"), ("time", "qvel", "act", "ctrl", "mpos", "mquat"))
        qp = ctx.floats(key, a, "qpos", nq, None) if "qpos" in a else None
        if qp is None:
            self.home_note = f"keyframe {key.get('name') or 0} has no qpos: joints at 0"
            return [0.0] * n_j + (self.home_platform if self.platform else [])
        self.home_note = f'from <key name="{key.get("name", "")}"> (line {ctx.lines.get(key, "?")})'
        home = [0.0] * n_j
        plat = []
        idx = {}
        k0 = 0
        for ci, ch in enumerate(self.chains):
            for k in range(len(ch.joints)):
                idx[(ci, k)] = k0
                k0 += 1
        pos = 0
        for item in self.qpos:
            if item[0] == "chain":
                home[idx[(item[1], item[2])]] = float(qp[pos])
                pos += 1
            else:
                plat = [float(x) for x in qp[pos:pos + item[1]]]
                pos += item[1]
        return home + plat


def _d_quat(R):
    return [float(x) for x in rotations.quat_wxyz(R)]


def _has_joint(el):
    return any(e.tag in ("joint", "freejoint") for e in el.iter())


def _closure(ctx, st, cons, pairs, plane):
    chains = st.chains
    tips = {}
    tipsrc = {}

    def set_tip(end, c):
        if end[0] != "chain":
            ctx.fail(c, f"{end[-1][0]} {end[-1][1]!r} is on the {end[0]}; allowed: a closure joins a chain's tip to "
                     "another chain's tip or to the platform")
        ci, k, p = end[1], end[2], end[3]
        ch = chains[ci]
        if k != len(ch.joints) - 1:
            ctx.fail(c, f"{end[-1][0]} {end[-1][1]!r} is on the body of joint {ch.joints[k]['name']!r}, not on the "
                     f"last body of its chain (after joint {ch.joints[-1]['name']!r}): the closure point must be "
                     "the chain's tip")
        if ci in tips and not np.allclose(tips[ci], p, rtol=0, atol=1e-12):
            ctx.fail(c, f"chain {ci} ends at two different points ({_clean(tips[ci])} and {_clean(p)}); allowed: "
                     "one tip per chain")
        tips[ci] = p
        tipsrc.setdefault(ci, end[-1])
        return ci

    def every_chain_closed():
        for ch in chains:
            if ch.index not in tips:
                ctx.fail(cons[0], f"the chain starting at body {ch.first_body.get('name')!r} is in no closure: every "
                         "chain must end in a connect")

    if st.platform is not None:
        closure = _platform_closure(ctx, cons, pairs, set_tip, every_chain_closed)
    else:
        closure = _point_closure(ctx, chains, cons, pairs, plane, set_tip, every_chain_closed)
    for ch in chains:
        kind, nm = tipsrc[ch.index]
        ch.name = nm[:-4] if kind == "site" and nm.endswith("_tip") else (
            ch.first_body.get("name") or f"chain{ch.index}")
        ch.comment = f"tip: {kind} {nm!r}"
    names = [ch.name for ch in chains]
    closure["chains"] = [names[i] for i in closure["chains"]]
    return closure, tips


def _platform_closure(ctx, cons, pairs, set_tip, every_chain_closed):
    """The platform closure (chain indices in ``chains``): every connect joins a chain's tip to the platform."""
    order, attach = [], []
    for c, (e1, e2) in zip(cons, pairs):
        if e1[0] == "platform":
            e1, e2 = e2, e1
        if e2[0] != "platform":
            ctx.fail(c, "with a platform every connect joins a chain's tip to the platform")
        ci = set_tip(e1, c)
        if ci in order:
            ctx.fail(c, f"chain {ci} is connected to the platform twice")
        order.append(ci)
        attach.append(_clean(e2[1]))
    every_chain_closed()
    return {"type": "platform", "chains": order, "attach": attach}


def _point_closure(ctx, chains, cons, pairs, plane, set_tip, every_chain_closed):
    """The point closure (chain indices in ``chains``, the reference chain first): one chain in every
    connect; point2d or point3d by the chains' active + passive joints."""
    ends = []
    for c, (e1, e2) in zip(cons, pairs):
        ends.append((set_tip(e1, c), set_tip(e2, c), c))
    every_chain_closed()
    common = set(ends[0][:2])
    for e in ends[1:]:
        common &= set(e[:2])
    if not common:
        ctx.fail(ends[-1][2], "a point closure connects one reference chain's tip to each other chain's tip; no "
                 "chain is in every connect")
    ref = ends[0][0] if ends[0][0] in common else min(common)
    order = [ref] + [e[1] if e[0] == ref else e[0] for e in ends]
    if len(set(order)) != len(order):
        ctx.fail(ends[-1][2], "a chain is connected to the reference chain twice")
    nap = {sum(1 for j in ch.joints if j["role"] != "elastic") for ch in chains}
    if nap == {2}:
        ctype = "point2d"
    elif nap == {3}:
        ctype = "point3d"
    else:
        ctx.fail(cons[0], f"chains with {sorted(nap)} active + passive joints: a point closure needs 2 in every "
                 "chain (point2d) or 3 (point3d)")
    closure = {"type": ctype, "chains": order}
    if ctype == "point2d":
        closure["plane"] = _closure_plane(ctx, chains, cons) if plane is None else plane
    return closure


def _closure_plane(ctx, chains, cons):
    """A point2d closure's plane, normal to the revolute axes (all along one of x, y, z)."""
    axes = [j["world_axis"] for ch in chains for j in ch.joints if j["type"] == "revolute"]
    normals = {int(np.argmax(np.abs(a))) for a in axes if np.max(np.abs(a)) > 1 - 1e-12}
    if len(normals) != 1 or len(axes) == 0 or any(np.max(np.abs(a)) < 1 - 1e-12 for a in axes):
        ctx.fail(cons[0], "point2d closure: the plane cannot be told from the revolute axes (not all "
                 "along one of x, y, z); give it (--plane xy, yz or xz)")
    return {2: "xy", 0: "yz", 1: "xz"}[normals.pop()]


# ---------------------------------------------------------------------------------------------
# the TOML text


def _f(x):
    x = float(x)
    return "0.0" if x == 0 else repr(x)


def _v(v):
    return "[" + ", ".join(_f(x) for x in v) + "]"


def _s(x):
    return json.dumps(str(x))


def _finish(ctx, robot_name, origin, gravity, chains, closure, platform, home, gains, home_note, extra=()):
    from .. import __version__

    L = [f"# {robot_name.upper()}: imported from {outputs.comment_safe(origin)} by scdd import (scdd {__version__}).",
         "# Chains from the base to the tip; roles from the model: " + ", ".join(
             f"{c['name']} [{', '.join(j['role'] for j in c['joints'])}]" for c in chains) + ".",
         f"# Closure: {closure['type']}" + (f" in the {closure['plane']} plane" if "plane" in closure else "") + ".",
         "# Units as in the model file (SI assumed). Home: " + home_note + "."]
    for e in extra:
        L.append(f"# {e}")
    notes = list(dict.fromkeys(ctx.notes))
    if notes:
        L.append("# Not carried over (no counterpart in a description):")
        for n in notes:
            L.append(f"#   - {n}")
    L += ["", "[robot]", f"name = {_s(robot_name)}", f"summary = {_s('imported from ' + origin)}",
          f"gravity = {_v(gravity)}", ""]
    for c in chains:
        L.append("[[chain]]" + f"                    # {c['comment']}")
        L.append(f"name = {_s(c['name'])}")
        b = c["base"]
        parts = [f"xyz = {_v(_clean(b.p))}"]
        rpy = _rpy(b.R)
        if any(rpy):
            parts.append(f"rpy = {_v(rpy)}")
        L.append("base = { " + ", ".join(parts) + " }")
        L.append(f"tip = {_v(c['tip'])}")
        if c["tip_mass"]:
            L.append(f"tip_mass = {_f(c['tip_mass'])}")
        L.append("")
        for j in c["joints"]:
            L.append(f"  [[chain.joint]]            # {j['comment']}")
            L.append(f"  name = {_s(j['name'])}")
            L.append(f"  type = {_s(j['type'])}")
            L.append(f"  role = {_s(j['role'])}")
            if any(j["xyz"]):
                L.append(f"  xyz = {_v(j['xyz'])}")
            if any(j["rpy"]):
                L.append(f"  rpy = {_v(j['rpy'])}")
            L.append(f"  axis = {_v(j['axis'])}")
            for k in ("rotor_inertia", "stiffness", "damping", "coulomb", "viscous"):
                if j.get(k):
                    L.append(f"  {k} = {_f(j[k])}")
            lk = j["link"]
            if lk is not None:
                L.append(f"  link = {{ mass = {_f(lk.mass)}, com = {_v(_clean(lk.com))}, "
                         f"inertia = {_v(_clean(lk.inertia))} }}")
            else:
                L.append("  # massless connector (no link)")
            bd = j.get("bending")
            if bd:
                L.append(f"  bending = {{ length = {_f(bd['length'])}, axis = {_v(bd['axis'])}, bend_axis = "
                         f"{_v(bd['bend_axis'])}, tip_stiffness = {_f(bd['tip_stiffness'])}, damping_per_stiffness = "
                         f"{_f(bd['damping_per_stiffness'])} }}")
            L.append("")
    if platform is not None:
        L += ["[platform]", f"type = {_s(platform['type'])}", f"mass = {_f(platform['mass'])}",
              f"com = {_v(_clean(platform['com']))}", f"inertia = {_v(_clean(platform['inertia']))}",
              "attach = [" + ", ".join(_v(a) for a in closure["attach"]) + "]   # per closure chain, platform frame",
              ""]
    L += ["[closure]", f"type = {_s(closure['type'])}",
          "chains = [" + ", ".join(_s(n) for n in closure["chains"]) + "]"]
    if "plane" in closure:
        L.append(f"plane = {_s(closure['plane'])}")
    L.append("")
    if any(g != 1.0 for g in gains):
        L += ["[actuation]", "# applied = gain x commanded, per active joint in tree order (the actuators' gear)",
              f"gain = {_v(gains)}", ""]
    L += ["[home]", f"# {home_note}", f"q = {_v(home)}", ""]
    text = "\n".join(L)
    try:
        _d.parse(tomllib.loads(text), f"{ctx.path} (imported)")
    except _d.DescriptionError as e:
        raise ImportModelError(f"{ctx.path}: the imported description is not valid: {e}"
                               + (" (--name gives the robot another name)" if "robot.name" in str(e) else "")) from None
    return text


# ---------------------------------------------------------------------------------------------
# URDF


def _pairs(ctx_path, opt, text, allowed_names, what):
    """NAME=VALUE[:VALUE],... of a command-line option into {name: [values]}."""
    out = {}
    if not text:
        return out
    for item in text.split(","):
        item = item.strip()
        if not item:
            continue
        if "=" not in item:
            raise ImportModelError(f"{ctx_path}: --{opt}: expected NAME={what}, got {item!r}")
        k, v = item.split("=", 1)
        k = k.strip()
        if k not in allowed_names:
            raise ImportModelError(f"{ctx_path}: --{opt}: no joint named {k!r}; joints: {', '.join(allowed_names)}")
        try:
            vals = [float(x) for x in v.split(":")]
        except ValueError:
            raise ImportModelError(f"{ctx_path}: --{opt}: {k}: not a number: {v!r} (expected {what})") from None
        if not all(math.isfinite(x) and x >= 0 for x in vals):
            raise ImportModelError(f"{ctx_path}: --{opt}: {k}: values must be finite and >= 0, got {v!r}")
        out[k] = vals
    return out


def _urdf_origin(ctx, el):
    o = [c for c in el if c.tag == "origin"]
    if not o:
        return _Frame()
    a = ctx.attrs(o[0], ("xyz", "rpy"))
    return _Frame(_d.rpy_matrix(ctx.floats(o[0], a, "rpy", 3, [0, 0, 0])), ctx.floats(o[0], a, "xyz", 3, [0, 0, 0]))


def _urdf_inertial(ctx, link):
    ctx.children(link, ("inertial",), ("visual", "collision"))
    els = [c for c in link if c.tag == "inertial"]
    if not els:
        return 0.0, np.zeros(3), np.zeros((3, 3))
    el = els[0]
    ctx.children(el, ("origin", "mass", "inertia"))
    F = _urdf_origin(ctx, el)
    m = [c for c in el if c.tag == "mass"]
    if not m:
        ctx.fail(el, "missing <mass value=.../>")
    mass = ctx.number(m[0], ctx.attrs(m[0], ("value",)), "value", None)
    if mass < 0:
        ctx.fail(m[0], f"mass must be >= 0, got {mass}")
    i = [c for c in el if c.tag == "inertia"]
    if i:
        ia = ctx.attrs(i[0], ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"))
        v = [ctx.number(i[0], ia, k, 0.0) for k in ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")]
        I = _d.inertia_matrix(v)
    else:
        I = np.zeros((3, 3))
    return mass, F.p, F.R @ I @ F.R.T


def urdf_to_toml(path, closure=None, active=None, elastic=None, rotor_inertia=None, home=None, gravity=None,
                 name=None, plane=None) -> str:
    """The description (TOML text) of a URDF file. URDF has no loops, springs or rotor inertia:
    ``closure`` "point2d:TIP,TIP[,...]" or "point3d:..." names the closure type and the links at
    the chains' tips (the closure point is each tip link's origin; the first is the reference
    chain); ``elastic`` "JOINT=STIFFNESS[:DAMPING],..."; ``rotor_inertia`` "JOINT=VALUE,...";
    ``active`` "JOINT,..." (default: the joints of the file's <transmission>s); ``home`` the
    home pose, comma-separated (default zeros); ``gravity`` "X,Y,Z"."""
    path = Path(path)
    root, lines = _parse_xml(path)
    ctx = _Ctx(path, lines)
    if root.tag != "robot":
        ctx.fail(root, "the root element of a URDF file must be <robot>")
    ctx.attrs(root, ("name",), ("version",))
    ctx.children(root, ("link", "joint", "transmission"), ("material", "gazebo"))
    if not closure:
        raise ImportModelError(f"{path}: URDF has no closed loops: give --closure TYPE:TIP,TIP[,...] (TYPE point2d "
                               "or point3d; the links at the chains' tips, whose origins meet)")
    ctype, _, tips = closure.partition(":")
    if ctype not in ("point2d", "point3d"):
        raise ImportModelError(f"{path}: --closure {closure!r}: type {ctype!r}; allowed: point2d, point3d (a platform "
                               "closure: import from MuJoCo XML, or write [platform] by hand)")
    tips = [t.strip() for t in tips.split(",") if t.strip()]
    links = _urdf_links(ctx, root)
    joints, parent_of = _urdf_joints(ctx, root, links)
    roots = [n for n in links if n not in parent_of]
    if len(roots) != 1:
        raise ImportModelError(f"{path}: the links must form one tree; roots: {', '.join(roots) or 'none (a loop)'}")
    moving = [n for n, el in joints.items() if el.get("type") != "fixed"]
    act, src_active = _urdf_active(path, root, joints, moving, active)
    el_map = _pairs(path, "elastic", elastic, moving, "STIFFNESS[:DAMPING]")
    ri_map = _pairs(path, "rotor-inertia", rotor_inertia, moving, "VALUE")
    for n, v in el_map.items():
        if len(v) > 2 or not v[0] > 0:
            raise ImportModelError(f"{path}: --elastic: {n}: expected STIFFNESS[:DAMPING] with STIFFNESS > 0")
        if n in act:
            raise ImportModelError(f"{path}: --elastic: {n} is also active ({src_active}); a joint is one or the other")
    if len(tips) < 2:
        raise ImportModelError(f"{path}: --closure {closure!r}: name at least two tip links")
    used, on_path = set(), set()
    roles = (el_map, ri_map, act)
    chains = [_urdf_chain(ctx, ci, tip, links, parent_of, used, on_path, roles) for ci, tip in enumerate(tips)]
    _urdf_all_on_chains(ctx, links, parent_of, on_path, joints, moving, used, roles)
    cl = {"type": ctype, "chains": tips}
    if ctype == "point2d":
        cl["plane"] = _urdf_plane(path, chains) if plane is None else plane
    q, note = _urdf_home(path, home, sum(len(c["joints"]) for c in chains))
    g = [0.0, 0.0, -9.81]
    if gravity is not None:
        try:
            g = [float(x) for x in gravity.split(",")]
        except ValueError:
            g = []
        if len(g) != 3:
            raise ImportModelError(f"{path}: --gravity {gravity!r}: expected X,Y,Z")
    extra = [f"Active joints from {src_active}; springs and rotor inertias from the command line (URDF has none)."]
    return _finish(ctx, name or root.get("name") or path.stem, f"URDF {path.name}", g, chains, cl, None, q,
                   [1.0] * sum(1 for c in chains for j in c["joints"] if j["role"] == "active"), note, extra)


def _urdf_links(ctx, root):
    """link name -> its element."""
    links = {}
    for el in root:
        if el.tag == "link":
            ctx.attrs(el, ("name",))
            if el.get("name") in links:
                ctx.fail(el, "duplicate link name")
            links[el.get("name")] = el
    return links


def _urdf_joints(ctx, root, links):
    """(joint name -> its element, child link name -> its parent joint's element)."""
    joints, parent_of = {}, {}
    for el in root:
        if el.tag != "joint":
            continue
        a = ctx.attrs(el, ("name", "type"))
        jt = a.get("type")
        if jt not in ("revolute", "continuous", "prismatic", "fixed"):
            ctx.fail(el, f"type={jt!r} is not supported; allowed: revolute, continuous, prismatic, fixed")
        ctx.children(el, ("origin", "parent", "child", "axis", "dynamics"), ("limit", "calibration",
                                                                               "safety_controller"))
        pc = {}
        for t in ("parent", "child"):
            e = [c for c in el if c.tag == t]
            if len(e) != 1:
                ctx.fail(el, f"needs one <{t} link=.../>")
            ln = ctx.attrs(e[0], ("link",)).get("link")
            if ln not in links:
                ctx.fail(e[0], f"no link named {ln!r}")
            pc[t] = ln
        if pc["child"] in parent_of:
            ctx.fail(el, f"link {pc['child']!r} has two parent joints: URDF is a tree")
        parent_of[pc["child"]] = el
        joints[a.get("name")] = el
    return joints, parent_of


def _urdf_active(path, root, joints, moving, active):
    """(the active joints, where they came from): --active, else the <transmission>s' joints."""
    if active is None:
        act = []
        for t in root:
            if t.tag == "transmission":
                for j in t:
                    if j.tag == "joint" and j.get("name") in joints:
                        act.append(j.get("name"))
        return act, "the <transmission>s"
    act = [s.strip() for s in active.split(",") if s.strip()]
    for n in act:
        if n not in moving:
            raise ImportModelError(f"{path}: --active: no moving joint named {n!r}; joints: {', '.join(moving)}")
    return act, "--active"


def _urdf_chain(ctx, ci, tip, links, parent_of, used, on_path, roles):
    """The chain from the root to link ``tip`` as _finish takes it (its moving joints into ``used``,
    its links into ``on_path``); ``roles``: (elastic map, rotor-inertia map, active joints)."""
    path = ctx.path
    if tip not in links:
        raise ImportModelError(f"{path}: --closure: no link named {tip!r}; links: {', '.join(links)}")
    path_j = []
    ln = tip
    while ln in parent_of:
        path_j.append(parent_of[ln])
        ln = [c for c in path_j[-1] if c.tag == "parent"][0].get("link")
    path_j.reverse()
    on_path.update([tip] + [[c for c in el if c.tag == "parent"][0].get("link") for el in path_j])
    ch = _Chain(ci)
    ch.name, ch.comment = tip, f"tip: the origin of link {tip!r}"
    pend = _Frame()
    W = _Frame()
    for jel in path_j:
        jn = jel.get("name")
        child = [c for c in jel if c.tag == "child"][0].get("link")
        P = _urdf_origin(ctx, jel)
        W = W * P
        if jel.get("type") == "fixed":
            pend = pend * P
            if ch.joints:
                m, com, I = _urdf_inertial(ctx, links[child])
                ch.links[-1].parts.append((m, pend.point(com), pend.R @ I @ pend.R.T, not np.any(I)))
            continue
        if jn in used:
            ctx.fail(jel, "is on two chains' paths: the chains must share only fixed links at the base")
        used.add(jn)
        place = pend * P
        if not ch.joints:
            ch.base, place = place, _Frame()
        pend = _Frame()
        ch.joints.append(_urdf_joint(ctx, jel, child, place, W, roles))
        lk = _Link()
        m, com, I = _urdf_inertial(ctx, links[child])
        lk.parts.append((m, com, I, not np.any(I)))
        ch.links.append(lk)
    if not ch.joints:
        raise ImportModelError(f"{path}: --closure: link {tip!r} is reached through fixed joints only")
    tip_p = pend.p
    tip_mass = 0.0
    keep = []
    for part in ch.links[-1].parts:
        if part[3] and part[0] > 0 and np.allclose(part[1], tip_p, rtol=0, atol=1e-15) and tip_mass == 0.0 \
                and part is not ch.links[-1].parts[0]:
            tip_mass = part[0]
        else:
            keep.append(part)
    ch.links[-1].parts = keep
    for j, lk in zip(ch.joints, ch.links):
        j["link"] = _merge(lk.parts)
    return {"name": tip, "base": ch.base, "tip": _clean(tip_p), "tip_mass": tip_mass,
            "joints": ch.joints, "comment": ch.comment}


def _urdf_joint(ctx, jel, child, place, W, roles):
    """A moving joint of a chain (``place``: its frame in the previous link's, W: in the world), with
    its role, spring and rotor inertia from ``roles`` (elastic map, rotor-inertia map, active joints)."""
    el_map, ri_map, act = roles
    jn = jel.get("name")
    ax_el = [c for c in jel if c.tag == "axis"]
    axis = ctx.floats(ax_el[0], ctx.attrs(ax_el[0], ("xyz",)), "xyz", 3, [1, 0, 0]) if ax_el else \
        np.array([1.0, 0.0, 0.0])
    if np.linalg.norm(axis) < 1e-12:
        ctx.fail(jel, "axis must not be zero")
    if any(c.tag in ("limit", "safety_controller") for c in jel):
        ctx.notes.append(f"limits of joint {jn!r} (no joint limits in a description)")
    dyn = [c for c in jel if c.tag == "dynamics"]
    da = ctx.attrs(dyn[0], ("damping", "friction")) if dyn else {}
    damp = ctx.number(dyn[0], da, "damping", 0.0) if dyn else 0.0
    fric = ctx.number(dyn[0], da, "friction", 0.0) if dyn else 0.0
    role = "elastic" if jn in el_map else ("active" if jn in act else "passive")
    jd = {"el": jel, "name": jn, "type": "prismatic" if jel.get("type") == "prismatic" else "revolute",
          "xyz": _clean(place.p), "rpy": _rpy(place.R), "axis": _clean(axis / np.linalg.norm(axis)),
          "rotor_inertia": ri_map.get(jn, [0.0])[0], "role": role, "coulomb": fric, "bending": None,
          "world_axis": W.R @ axis / np.linalg.norm(axis),
          "comment": f'<joint name="{jn}"> (line {ctx.lines.get(jel, "?")}), child link {child!r}'}
    if role == "elastic":
        if fric > 0:
            ctx.fail(dyn[0], f"joint {jn!r} is elastic (--elastic) and has friction: a description's "
                     "elastic joint (a spring) has no friction, its losses are its damping")
        jd["stiffness"] = el_map[jn][0]
        jd["damping"] = el_map[jn][1] if len(el_map[jn]) > 1 else damp
        jd["comment"] += ", spring from --elastic"
    else:
        jd["viscous"] = damp
    return jd


def _urdf_all_on_chains(ctx, links, parent_of, on_path, joints, moving, used, roles):
    """No link with mass welded beside a chain, no moving joint and no joint named on the command
    line outside the chains."""
    el_map, ri_map, act = roles
    for ln in links:
        up = ln
        while up in parent_of and up not in on_path and parent_of[up].get("type") == "fixed":
            up = [c for c in parent_of[up] if c.tag == "parent"][0].get("link")
        static = up not in parent_of or all(
            el.get("type") == "fixed" for el in _up(parent_of, up))
        if ln not in on_path and not static and _urdf_inertial(ctx, links[ln])[0] > 0:
            ctx.fail(links[ln], "a link with mass welded beside a chain is not supported; allowed: links on the paths "
                     "from the root to the --closure tips (merge it into its parent's <inertial>)")
    for n in moving:
        if n not in used:
            ctx.fail(joints[n], "is on no chain (the paths from the root to the --closure tip links)")
    for n in act + list(el_map) + list(ri_map):
        if n not in used:
            raise ImportModelError(f"{ctx.path}: joint {n!r} is on no chain")


def _urdf_plane(path, chains):
    """A point2d closure's plane, normal to the revolute axes (all along one of x, y, z)."""
    axes = [j["world_axis"] for c in chains for j in c["joints"] if j["type"] == "revolute"]
    normals = {int(np.argmax(np.abs(a))) for a in axes}
    if not axes or len(normals) != 1 or any(np.max(np.abs(a)) < 1 - 1e-12 for a in axes):
        raise ImportModelError(f"{path}: point2d closure: the plane cannot be told from the revolute axes "
                               "(not all along one of x, y, z); give --plane xy, yz or xz")
    return {2: "xy", 0: "yz", 1: "xz"}[normals.pop()]


def _urdf_home(path, home, n_j):
    """(the home pose, where it came from): --home, else zeros."""
    if home is None:
        return [0.0] * n_j, "not in URDF: zeros (give --home); edit before use"
    try:
        q = [float(x) for x in home.split(",")]
    except ValueError:
        raise ImportModelError(f"{path}: --home {home!r}: not a comma-separated list of numbers") from None
    if len(q) != n_j:
        raise ImportModelError(f"{path}: --home: {len(q)} numbers for {n_j} joints (chain by chain, in chain "
                               "order)")
    return q, "from --home"


def _up(parent_of, ln):
    while ln in parent_of:
        el = parent_of[ln]
        yield el
        ln = [c for c in el if c.tag == "parent"][0].get("link")
