"""The effects that measured data can show and the model can be extended by: their parameters,
realistic ranges for drawing hidden ones (``scdd synth``, ``scdd hil --effect``), how they change a
robot (its runtime parameters or its description) and how they are written into a robot file.

Dynamic effects (the inverse-dynamics residual sees them):
  friction_active, friction_passive  Coulomb (with its asymmetry) and viscous friction per joint
  payload            a mass at the tool (first closure chain's tip) or on the platform
  stiffness          the arm springs' stiffness, one factor
  actuator_gain      applied input = gain x command
  torque_delay       the command acts ``delay`` seconds late
  gravity_tilt       the base tilted: gravity turned by ``angle`` about a horizontal axis
  torque_ripple      a position-periodic input per motor: amplitude sin(periods q + phase)
Kinematic effects (the tip channel sees them):
  encoder_offset     joint coordinate = encoder reading + offset (one actuated joint)
  base_position      one chain's base moved (in the closure's plane for a planar robot)
  link_length        one link longer by delta (its vector to the next joint or to the tip)
Outside the menu (no model extension; the right verdict is "unexplained"):
  torque_limit       the amplifier clips the commands at ``fraction`` of the move's peak
  vibration          a sinusoidal input of ``amplitude`` at ``frequency`` Hz on one motor
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from ..model.description import Ripple
from ..model.description import plain as _plain
from ..errors import EffectError  # noqa: F401 (raised here)

DYNAMIC = ("friction_active", "friction_passive", "payload", "stiffness", "actuator_gain", "torque_delay",
           "gravity_tilt", "torque_ripple")
KINEMATIC = ("encoder_offset", "base_position", "link_length")
OUTSIDE = ("torque_limit", "vibration")
MENU = ("none",) + DYNAMIC + KINEMATIC  # what the diagnosis can name
ALL = MENU + OUTSIDE


def _revolute(desc, g):
    return desc.joints[g].type == "revolute"


def perp_basis(g):
    g = np.asarray(g, float)
    u = g / np.linalg.norm(g)
    a = np.eye(3)[int(np.argmin(np.abs(u)))]
    e1 = np.cross(u, a)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(u, e1)


def tilted_gravity(g, angle, azimuth):
    """g turned by ``angle`` about the horizontal axis at ``azimuth`` (magnitude kept)."""
    g = np.asarray(g, float)
    e1, e2 = perp_basis(g)
    ax = math.cos(azimuth) * e1 + math.sin(azimuth) * e2
    return g * math.cos(angle) + np.cross(ax, g) * math.sin(angle) + ax * (ax @ g) * (1 - math.cos(angle))


def payload_target(desc):
    """Where a payload rides: the platform (its mass) or the first closure chain's tip mass."""
    return ("platform", None) if desc.platform is not None else ("tip", desc.closure.chains[0])


def link_vector(desc, joint_name):
    """(chain index, slot, vector) of the link moved by ``joint_name``: its vector to the next joint
    (slot = that joint's index in the chain) or to the chain's tip (slot -1)."""
    for ci, ch in enumerate(desc.chains):
        for k, j in enumerate(ch.joints):
            if j.name == joint_name:
                if k + 1 < len(ch.joints):
                    return ci, k + 1, np.asarray(ch.joints[k + 1].xyz, float)
                return ci, -1, np.asarray(ch.tip, float)
    raise EffectError(f"no joint {joint_name!r}")


def length_links(desc):
    """Joints whose link has a length the description gives (a nonzero vector to the next joint)."""
    out = []
    for ch in desc.chains:
        for k, j in enumerate(ch.joints):
            v = ch.joints[k + 1].xyz if k + 1 < len(ch.joints) else ch.tip
            if np.linalg.norm(v) > 1e-9:
                out.append(j.name)
    return out


def draw(desc, effect, rng, given=None):
    """The effect's parameters: drawn in realistic ranges unless given (name -> value)."""
    given = dict(given or {})
    d = _Draws(given, rng)
    if effect == "none":
        p = {}
    elif effect in DYNAMIC:
        p = _draw_dynamic(desc, effect, d)
    elif effect in KINEMATIC + OUTSIDE:
        p = _draw_other(desc, effect, d)
    else:
        raise EffectError(f"unknown effect {effect!r}; allowed: {', '.join(ALL)}")
    if given:
        raise EffectError(f"effect {effect!r} has no parameter(s) {', '.join(given)}")
    check(desc, effect, p)
    return p


class _Draws:
    """A parameter given (taken out of ``given``) or drawn from ``rng``, in one of four ways."""

    def __init__(self, given, rng):
        self.given, self.rng = given, rng

    def pick(self, name, lo, hi, n=None):
        given, rng = self.given, self.rng
        if name in given:
            v = given.pop(name)
            return v if n is None else ([float(v)] * n if np.isscalar(v) else [float(x) for x in v])
        return float(rng.uniform(lo, hi)) if n is None else [float(x) for x in rng.uniform(lo, hi, n)]

    def two_sided(self, name, lo, hi):  # a factor away from 1 on either side
        if name in self.given:
            return float(self.given.pop(name))
        f = self.rng.uniform(lo, hi)
        return float(f if self.rng.random() < 0.5 else 1.0 / f)

    def choose(self, name, options):
        if name in self.given:
            v = self.given.pop(name)
            if v not in options:
                raise EffectError(f"--param {name}: must be one of {', '.join(map(str, options))}, got {_plain(v)!r}")
            return v
        return options[int(self.rng.integers(len(options)))]

    def signed(self, name, lo, hi):
        if name in self.given:
            return float(self.given.pop(name))
        return float(self.rng.uniform(lo, hi) * (1 if self.rng.random() < 0.5 else -1))


def _scale_a(desc):
    """Per actuated joint: 1 (revolute, N m) or 100 (linear drive, N), the scale of a drawn input."""
    return np.array([1.0 if _revolute(desc, g) else 100.0 for g in desc.idx_a])  # N m -> N for linear drives


def _draw_dynamic(desc, effect, d):
    """draw's parameters of a dynamic effect (DYNAMIC)."""
    given, pick, two_sided = d.given, d.pick, d.two_sided
    idx_a, n_a, n_p = desc.idx_a, len(desc.idx_a), len(desc.idx_p)
    scale_a = _scale_a(desc)
    if effect in ("friction_active", "friction_passive"):
        act = effect == "friction_active"
        n = n_a if act else n_p
        sc = scale_a if act else np.ones(n)
        had = {k: k in given for k in ("coulomb", "viscous", "asymmetry")}
        c = np.asarray(pick("coulomb", 0.05, 0.3 if act else 0.2, n)) * (1.0 if had["coulomb"] else sc)
        v = np.asarray(pick("viscous", 0.05 if act else 0.03, 0.3 if act else 0.15, n)) * (1.0 if had["viscous"] else sc)
        a = np.asarray(pick("asymmetry", -0.3, 0.3, n))
        a = a if had["asymmetry"] else a * c  # drawn as a fraction of the Coulomb level
        return dict(coulomb=[float(x) for x in c], viscous=[float(x) for x in v], asymmetry=[float(x) for x in a])
    if effect == "payload":
        return dict(mass=pick("mass", 0.2, 1.0))
    if effect == "stiffness":
        return dict(factor=two_sided("factor", 1.4, 2.0))
    if effect == "actuator_gain":
        return dict(gain=two_sided("gain", 1.12, 1.35))
    if effect == "torque_delay":
        return dict(delay=pick("delay", 0.002, 0.010))
    if effect == "gravity_tilt":
        return dict(angle=pick("angle", math.radians(1.0), math.radians(5.0)),
                    azimuth=pick("azimuth", 0.0, 2 * math.pi))
    assert effect == "torque_ripple", effect
    # one motor type: the same number of periods per revolution on every motor (linear drives:
    # a pole pitch of 20 to 40 mm, periods = 2 pi / pitch per metre), amplitude and phase per motor
    rev = _revolute(desc, idx_a[0])
    had = {k: k in given for k in ("periods", "amplitude")}
    per = pick("periods", 8, 25) if rev else pick("periods", 2 * math.pi / 0.04, 2 * math.pi / 0.02)
    if rev and not had["periods"]:
        per = float(int(per))
    amp = np.asarray(pick("amplitude", 0.02, 0.06, n_a)) * (1.0 if had["amplitude"] else scale_a)
    return dict(amplitude=[float(x) for x in amp], periods=[float(x) for x in np.broadcast_to(per, n_a)],
                phase=pick("phase", 0.0, 2 * math.pi, n_a))


def _draw_other(desc, effect, d):
    """draw's parameters of a kinematic effect (KINEMATIC) or one outside the menu (OUTSIDE)."""
    given, rng, pick, choose, signed = d.given, d.rng, d.pick, d.choose, d.signed
    idx_a = desc.idx_a
    if effect == "encoder_offset":
        names = [desc.joints[g].name for g in idx_a]
        joint = choose("joint", names)
        g = idx_a[names.index(joint)]
        return dict(joint=joint, offset=signed("offset", 0.002, 0.008) if _revolute(desc, g) else
                    signed("offset", 2e-4, 1e-3))
    if effect == "base_position":
        names = [c.name for c in desc.chains]
        chain = choose("chain", names)
        planar = desc.platform is None and desc.closure.type == "point2d"
        if "offset" in given:
            off = [float(x) for x in np.broadcast_to(given.pop("offset"), 3)]
        else:
            v = rng.standard_normal(3)
            if planar:
                v[[k for k in range(3) if k not in desc.closure.dims]] = 0.0
            v /= np.linalg.norm(v)
            off = [float(x) for x in v * rng.uniform(1e-3, 5e-3)]
        return dict(chain=chain, offset=off)
    if effect == "link_length":
        joint = choose("joint", length_links(desc))
        _, _, v = link_vector(desc, joint)
        f = signed("factor", 0.005, 0.02) if "factor" not in given else float(given.pop("factor")) - 1.0
        return dict(joint=joint, factor=1.0 + f, delta=float(f * np.linalg.norm(v)))
    if effect == "torque_limit":
        return dict(fraction=pick("fraction", 0.8, 0.9))
    assert effect == "vibration", effect
    names = [desc.joints[g].name for g in idx_a]
    joint = choose("joint", names)
    g = idx_a[names.index(joint)]
    return dict(joint=joint, amplitude=pick("amplitude", 0.02, 0.04) * (1.0 if _revolute(desc, g) else 100.0),
                frequency=pick("frequency", 15.0, 30.0), phase=pick("phase", 0.0, 2 * math.pi))


def check(desc, effect, p):
    """What the physics allows: finite values, masses and friction levels >= 0, factors > 0."""
    bounds = {"coulomb": (0.0, False), "viscous": (0.0, False), "mass": (0.0, False), "delay": (0.0, False),
              "factor": (0.0, True), "gain": (0.0, True), "amplitude": (0.0, False), "periods": (0.0, True),
              "fraction": (0.0, True), "frequency": (0.0, True)}
    for name, v in p.items():
        if isinstance(v, str):
            continue
        vals = np.atleast_1d(np.asarray(v, dtype=float))
        if not np.isfinite(vals).all():
            raise EffectError(f"--param {name}: must be finite, got {_plain(v)!r}")
        if name in bounds:
            lo, strict = bounds[name]
            if (vals <= lo).any() if strict else (vals < lo).any():
                raise EffectError(f"--param {name}: must be {'>' if strict else '>='} {lo:g}, got {_plain(v)!r}")
    if effect in ("friction_active", "friction_passive") and any(
            abs(a) > c + 1e-12 for a, c in zip(p["asymmetry"], p["coulomb"])):
        raise EffectError("--param asymmetry: at most the Coulomb level in magnitude (else friction would push)")
    if effect == "torque_limit" and p["fraction"] > 1.0:
        raise EffectError(f"--param fraction: at most 1, got {_plain(p['fraction'])!r}")


# ---- applying effects -------------------------------------------------------------------------

STRUCTURAL = ("torque_ripple", "base_position", "link_length", "encoder_offset")


def describe(desc, effects):
    """The description with the structural effects (those that change the generated code: torque
    ripple, base position, link length, encoder calibration) built in; the others are runtime
    parameters (``apply``). ``effects``: [(effect, params), ...]."""
    chains = list(desc.chains)
    offsets = list(getattr(desc, "encoder_offset", ()) or [0.0] * len(desc.idx_a))
    for effect, p in effects:
        if effect == "base_position":
            ci = [c.name for c in chains].index(p["chain"])
            ch = chains[ci]
            chains[ci] = replace(ch, base_xyz=tuple(float(a + b) for a, b in zip(ch.base_xyz, p["offset"])))
        elif effect == "link_length":
            ci, slot, v = link_vector(replace(desc, chains=tuple(chains)), p["joint"])
            ch = chains[ci]
            nv = tuple(float(x) for x in v * (1.0 + p["delta"] / np.linalg.norm(v)))
            if slot < 0:
                chains[ci] = replace(ch, tip=nv)
            else:
                js = list(ch.joints)
                js[slot] = replace(js[slot], xyz=nv)
                chains[ci] = replace(ch, joints=tuple(js))
        elif effect == "torque_ripple":
            names = [desc.joints[g].name for g in desc.idx_a]
            for ci, ch in enumerate(chains):
                js = list(ch.joints)
                for k, j in enumerate(js):
                    if j.name in names:
                        a = names.index(j.name)
                        js[k] = replace(j, ripple=Ripple(float(p["amplitude"][a]), float(p["periods"][a]),
                                                         float(p["phase"][a])))
                chains[ci] = replace(ch, joints=tuple(js))
        elif effect == "encoder_offset":
            names = [desc.joints[g].name for g in desc.idx_a]
            offsets[names.index(p["joint"])] += p["offset"]
    out = replace(desc, chains=tuple(chains))
    if any(e == "encoder_offset" for e, _ in effects):
        out = replace(out, encoder_offset=tuple(float(x) for x in offsets))
    return out


def apply(robot, effect, p):
    """Set a runtime effect's parameters in a robot's C parameters (the plant, or a model)."""
    d = robot.desc
    if effect in ("friction_active", "friction_passive"):
        joints = d.idx_a if effect == "friction_active" else d.idx_p
        for k, g in enumerate(joints):
            robot.params.coulomb[g] += p["coulomb"][k]
            robot.params.viscous[g] += p["viscous"][k]
            if any(p.get("asymmetry", ())):
                robot.params.coulomb_asymmetry[g] += p["asymmetry"][k]
    elif effect == "payload":
        kind, i = payload_target(d)
        if kind == "platform":
            robot.params.platform_mass += p["mass"]
        else:
            robot.params.tip_mass[i] += p["mass"]
    elif effect == "stiffness":
        for g in d.idx_e:
            robot.params.stiffness[g] *= p["factor"]
    elif effect == "actuator_gain":
        for g in d.idx_a:
            robot.params.actuator_gain[g] *= p["gain"]
    elif effect == "gravity_tilt":
        g = tilted_gravity([robot.params.gravity[k] for k in range(3)], p["angle"], p["azimuth"])
        for k in range(3):
            robot.params.gravity[k] = g[k]


def bake(desc, effects):
    """The description of a plant with every effect of the menu built in (its values, not a
    runtime change): friction, payload, stiffness, gain, delay and gravity as description values,
    the structural ones as ``describe``. Outside-the-menu effects have no description; they are
    refused here (a loop injects them in the plant program)."""
    chains = [list(c.joints) for c in desc.chains]
    by_name = {j.name: (ci, k) for ci, c in enumerate(desc.chains) for k, j in enumerate(c.joints)}
    names = lambda idx: [desc.joints[g].name for g in idx]  # noqa: E731
    out = desc
    gain = list(desc.actuator_gain or [1.0] * len(desc.idx_a))
    gravity, delay = desc.gravity, desc.torque_delay
    tip_mass = [c.tip_mass for c in desc.chains]
    platform = desc.platform
    for effect, p in effects:
        if effect in OUTSIDE:
            raise EffectError(f"{effect} is outside the model: it has no description to bake")
        if effect in ("friction_active", "friction_passive"):
            joints = names(desc.idx_a if effect == "friction_active" else desc.idx_p)
            for k, n in enumerate(joints):
                ci, j = by_name[n]
                jt = chains[ci][j]
                chains[ci][j] = replace(jt, coulomb=jt.coulomb + p["coulomb"][k], viscous=jt.viscous + p["viscous"][k],
                                        coulomb_asymmetry=jt.coulomb_asymmetry + p.get("asymmetry", [0.0] * len(joints))[k])
        elif effect == "stiffness":
            for g in desc.idx_e:
                ci, j = by_name[desc.joints[g].name]
                chains[ci][j] = replace(chains[ci][j], stiffness=chains[ci][j].stiffness * p["factor"])
        elif effect == "payload":
            kind, i = payload_target(desc)
            if kind == "platform":
                platform = replace(platform, mass=platform.mass + p["mass"])
            else:
                tip_mass[i] += p["mass"]
        elif effect == "actuator_gain":
            gain = [x * p["gain"] for x in gain]
        elif effect == "torque_delay":
            delay = delay + p["delay"]
        elif effect == "gravity_tilt":
            gravity = tuple(float(x) for x in tilted_gravity(gravity, p["angle"], p["azimuth"]))
    out = replace(desc, chains=tuple(replace(c, joints=tuple(chains[ci]), tip_mass=float(tip_mass[ci]))
                                     for ci, c in enumerate(desc.chains)),
                  actuator_gain=tuple(float(x) for x in gain), torque_delay=float(delay), gravity=tuple(gravity),
                  platform=platform)
    return describe(out, [(e, p) for e, p in effects if e in STRUCTURAL])


def parse_params(names, texts):
    """[(effect, given parameters)] from effect names and ``[EFFECT.]NAME=VALUE[,VALUE...]`` texts
    (numbers, or a joint or chain name); without ``EFFECT.`` a parameter belongs to the only effect."""
    given = {e: {} for e in names}
    for text in texts or []:
        if "=" not in text:
            raise EffectError(f"--param wants [EFFECT.]NAME=VALUE[,VALUE...], got {text!r}")
        k, v = (x.strip() for x in text.split("=", 1))
        eff, _, name = k.rpartition(".")
        if not eff:
            if len(names) != 1:
                raise EffectError(f"--param {k}: say which effect it belongs to ({', '.join(names)}): EFFECT.{k}=...")
            eff = names[0]
        if eff not in given:
            raise EffectError(f"--param {k}: {eff!r} is not one of the --effect names ({', '.join(names)})")
        try:
            vals = [float(x) for x in v.split(",")]
            given[eff][name] = vals[0] if len(vals) == 1 else vals
        except ValueError:
            given[eff][name] = v  # a name (joint, chain)
    return [(e, given[e] or None) for e in names]
