"""Robot description files (TOML): loading, validation, and the rigid variant.

A description is chains of joints from a fixed base to a tip, and a closure that says how the tips
are joined. Every error names the file, the field and what is allowed.
"""
from __future__ import annotations

import math
import sys
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..errors import DescriptionError  # noqa: F401 (raised here)
from ..resources import ROBOTS as ROBOTS_DIR
from .geometry import Geometry
from .rotations import matrix_rpy, rpy_matrix  # noqa: F401 (also the description's own names)

JOINT_TYPES = ("revolute", "prismatic")
ROLES = ("active", "passive", "elastic")
CLOSURE_TYPES = ("point2d", "point3d", "platform")
PLATFORM_TYPES = ("translation", "free")
PLANES = {"xy": (0, 1), "yz": (1, 2), "xz": (0, 2)}


@dataclass(frozen=True)
class Link:
    mass: float
    com: tuple  # (3,) in the link frame, m
    inertia: tuple  # (ixx, iyy, izz, ixy, ixz, iyz) about the com, link frame, kg m^2


@dataclass(frozen=True)
class Joint:
    name: str
    type: str
    role: str
    xyz: tuple  # joint frame origin in the parent link frame
    rpy: tuple  # joint frame orientation in the parent link frame (roll, pitch, yaw), rad
    axis: tuple  # unit axis in the joint frame
    link: Link | None  # the body moved by this joint; None = massless connector
    rotor_inertia: float = 0.0
    stiffness: float = 0.0
    damping: float = 0.0
    coulomb: float = 0.0
    viscous: float = 0.0
    bending: "Bending | None" = None
    # friction = coulomb s + coulomb_asymmetry s^2 + viscous qd, s = qd / sqrt(qd^2 + eps^2): the
    # Coulomb level is coulomb + coulomb_asymmetry moving forward, coulomb - coulomb_asymmetry back
    coulomb_asymmetry: float = 0.0
    ripple: "Ripple | None" = None  # torque ripple of an active joint's drive (None: none)


@dataclass(frozen=True)
class Ripple:
    """Torque ripple (cogging) of an actuated joint: the input acting on the joint is
    actuator_gain x command + amplitude sin(periods q + phase)."""

    amplitude: float  # N m or N, >= 0
    periods: float  # N in sin(N q + phase), > 0: periods per revolution (revolute); rad/m (prismatic)
    phase: float = 0.0  # rad


@dataclass(frozen=True)
class Bending:
    """How this joint's link (a uniform rod) splits into segments joined by revolute bending
    springs when more elastic DOF per chain are asked for (``Description.with_elastic_dof``)."""

    length: float  # rod length along ``axis`` from the joint origin, m
    axis: tuple  # rod axis in the link frame
    bend_axis: tuple  # axis of the bending springs, perpendicular to the rod
    tip_stiffness: float  # static lateral stiffness at the rod's end, N/m (kept for every n_ek)
    damping_per_stiffness: float  # spring damping = this * stiffness, s


@dataclass(frozen=True)
class Platform:
    type: str  # translation (3 DOF, orientation fixed) or free (6 DOF)
    mass: float
    com: tuple  # platform frame
    inertia: tuple  # about the com, platform frame
    attach: tuple  # per chain (chain order): attachment point in the platform frame

    @property
    def dx(self):
        return 3 if self.type == "translation" else 6

    @property
    def nq(self):
        return 3 if self.type == "translation" else 7


@dataclass(frozen=True)
class Chain:
    name: str
    base_xyz: tuple
    base_rpy: tuple
    tip: tuple  # tip point in the last link frame
    tip_mass: float
    joints: tuple


@dataclass(frozen=True)
class Closure:
    type: str
    chains: tuple  # chain indices; the first is the reference chain
    plane: str = "xy"

    @property
    def dims(self):
        return PLANES[self.plane] if self.type == "point2d" else (0, 1, 2)


@dataclass(frozen=True)
class Sensors:
    """[sensors]: what the loop's plant and `scdd synth` measure, as a typical drive's sensors do
    (the defaults). Encoders: white noise of ``encoder_noise`` quanta, then quantized to 2 pi /
    2^``encoder_bits`` rad (revolute) or ``linear_encoder_resolution`` m (prismatic); the tip or
    platform centre with white noise ``tip_noise`` (m); each chain's strain gauge with white noise
    ``gauge_noise`` (N) and an offset ``gauge_offset`` (N, one per chain). Zero noise and offsets with
    a resolution that rounds nothing are ideal sensors (`scdd hil --ideal-sensors`)."""
    encoder_bits: int = 20
    linear_encoder_resolution: float = 1e-7
    encoder_noise: float = 1.0
    tip_noise: float = 1e-5
    gauge_noise: float = 0.5
    gauge_offset: tuple = ()  # per chain; () is 0 for every chain

    def encoder_quantum(self, desc) -> list:
        """The encoders' quantum per actuated joint (tree order): rad or m."""
        return [self.linear_encoder_resolution if desc.joints[g].type == "prismatic"
                else 2.0 * math.pi / 2.0 ** self.encoder_bits for g in desc.idx_a]

    def offsets(self, desc) -> list:
        return list(self.gauge_offset) if self.gauge_offset else [0.0] * len(desc.chains)

    def as_dict(self, desc) -> dict:
        return {"encoder_bits": self.encoder_bits, "linear_encoder_resolution": self.linear_encoder_resolution,
                "encoder_noise": self.encoder_noise, "tip_noise": self.tip_noise, "gauge_noise": self.gauge_noise,
                "gauge_offset": self.offsets(desc), "encoder_quantum": self.encoder_quantum(desc)}


@dataclass(frozen=True)
class Description:
    name: str
    source: str
    gravity: tuple
    chains: tuple
    closure: Closure
    home: tuple  # configuration used to start the closure Newton solve (n_q entries)
    summary: str = ""
    platform: Platform | None = None
    n_ek: int = 1  # elastic coordinates per chain asked for (1: as described)
    # [actuation]: applied input = gain x commanded input, per actuated joint (tree order), and
    # the delay between a command and its effect (s), a property of the signal path
    actuator_gain: tuple = ()
    torque_delay: float = 0.0
    # [calibration]: joint coordinate = encoder reading + offset, per actuated joint (tree order)
    encoder_offset: tuple = ()
    sensors: Sensors = Sensors()

    @property
    def has_ripple(self) -> bool:
        """Some joint has a torque ripple (the generated code then carries its parameters)."""
        return any(j.ripple is not None for j in self.joints)

    # ---- index bookkeeping (tree order: chain by chain, joints in chain order) ----
    @property
    def joints(self):
        return [j for c in self.chains for j in c.joints]

    @property
    def n_j(self):
        return len(self.joints)

    def chain_slices(self):
        out, k = [], 0
        for c in self.chains:
            out.append(slice(k, k + len(c.joints)))
            k += len(c.joints)
        return out

    def indices(self, *roles):
        return [k for k, j in enumerate(self.joints) if j.role in roles]

    @property
    def idx_a(self):
        return self.indices("active")

    @property
    def idx_e(self):
        return self.indices("elastic")

    @property
    def idx_p(self):
        return self.indices("passive")

    @property
    def idx_ae(self):
        return self.indices("active", "elastic")

    @property
    def dx(self):
        """Velocity coordinates of the platform (0: no platform)."""
        return self.platform.dx if self.platform else 0

    @property
    def n_v(self):
        """Tree velocity coordinates: joints, then the platform twist."""
        return self.n_j + self.dx

    @property
    def n_q(self):
        """Tree configuration coordinates: joints, then platform position (and quaternion w x y z)."""
        return self.n_j + (self.platform.nq if self.platform else 0)

    @property
    def idx_d(self):
        """Dependent velocity coordinates: passive joints, then the platform twist."""
        return self.idx_p + list(range(self.n_j, self.n_v))

    @property
    def n_c(self):
        if self.closure.type == "platform":
            return len(self.closure.chains) * 3
        return (len(self.closure.chains) - 1) * len(self.closure.dims)

    @property
    def n_x(self):
        """Closure directions per block (and per chain tip)."""
        return len(self.closure.dims)

    @property
    def n_ee(self):
        """End-effector coordinates (rows of G): the platform twist, or the meeting point."""
        return self.dx if self.platform else self.n_x

    def with_elastic_dof(self, n_ek: int) -> "Description":
        """``n_ek`` elastic coordinates per chain: the described ones plus ``n_ek - 1`` revolute
        bending springs that split the chain's rod (the link with a ``bending`` table) into
        ``n_ek`` equal segments. All inner springs have the stiffness
        ``k = k_tip l^2 sum_{m=1}^{n_ek-1} m^2`` (l the segment length), which keeps the rod's static
        lateral stiffness at its end, clamped at its joint, equal to ``k_tip`` for every n_ek:
        a lateral force F there deflects it by ``F sum_j (L - j l)^2 / k``. Mass is split evenly,
        segment inertias are those of uniform rods, so the rod's mass and inertia are unchanged."""
        if n_ek == 1:
            return self
        if not isinstance(n_ek, int) or n_ek < 1 or n_ek > 64:
            raise DescriptionError(f"{self.source}: n_ek: must be an integer from 1 to 64, got {plain(n_ek)!r}")
        chains, home, k0 = [], [], 0
        for ci, c in enumerate(self.chains):
            split = [k for k, j in enumerate(c.joints) if j.bending is not None]
            if len(split) != 1:
                raise DescriptionError(f"{self.source}: chain[{ci}].joint: n_ek = {n_ek} needs exactly one joint "
                                       f"with a bending table in chain {c.name!r}, found {len(split)}")
            ks = split[0]
            j = c.joints[ks]
            b = j.bending
            N = n_ek
            u = np.array(b.axis)
            l = b.length / N
            m = j.link.mass / N
            I = inertia_matrix(j.link.inertia)
            ax = float(u @ I @ u)
            Iseg = (I - ax * np.outer(u, u)) / N ** 3 + (ax / N) * np.outer(u, u)
            seg = Link(m, _floats(u * l / 2), _i6(Iseg))
            k_r = b.tip_stiffness * l * l * sum(mm * mm for mm in range(1, N))
            new = [replace(j, link=seg, bending=None)]
            for s_ in range(1, N):
                new.append(Joint(f"{j.name}_b{s_}", "revolute", "elastic", _floats(u * l), (0.0, 0.0, 0.0),
                                 b.bend_axis, seg, stiffness=k_r, damping=b.damping_per_stiffness * k_r))
            shift = u * l * (N - 1)
            rest = list(c.joints[ks + 1:])
            tip = c.tip
            if rest:
                rest[0] = replace(rest[0], xyz=_floats(np.array(rest[0].xyz) - shift))
            else:
                tip = _floats(np.array(c.tip) - shift)
            joints = tuple(c.joints[:ks]) + tuple(new) + tuple(rest)
            chains.append(replace(c, joints=joints, tip=tip))
            n = len(c.joints)
            hc = list(self.home[k0:k0 + n])
            home += hc[:ks + 1] + [0.0] * (N - 1) + hc[ks + 1:]
            k0 += n
        home += list(self.home[k0:])
        return replace(self, name=f"{self.name}_n{n_ek}", chains=tuple(chains), home=tuple(home), n_ek=n_ek)

    def rigid(self) -> "Description":
        """The same robot with every elastic joint locked at zero (the rigid model).

        A locked joint is the identity: its link merges into the link before it, and its placement
        is composed into the next joint's placement (or the tip, or the base).
        """
        chains = []
        for c in self.chains:
            final = []
            pend_p, pend_R = np.zeros(3), np.eye(3)
            base_p, base_R = np.array(c.base_xyz), rpy_matrix(c.base_rpy)
            for j in c.joints:
                p = pend_p + pend_R @ np.array(j.xyz)
                R = pend_R @ rpy_matrix(j.rpy)
                if j.role == "elastic":
                    if final:
                        final[-1] = replace(final[-1], link=_merge_links(final[-1].link, j.link, p, R))
                    pend_p, pend_R = p, R
                    continue
                if final:
                    j = replace(j, xyz=_floats(p), rpy=_floats(matrix_rpy(R)))
                else:
                    base_p, base_R = base_p + base_R @ p, base_R @ R
                    j = replace(j, xyz=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0))
                final.append(j)
                pend_p, pend_R = np.zeros(3), np.eye(3)
            tip = pend_p + pend_R @ np.array(c.tip)
            chains.append(replace(c, joints=tuple(final), tip=_floats(tip), base_xyz=_floats(base_p),
                                  base_rpy=_floats(matrix_rpy(base_R))))
        keep = [k for k, j in enumerate(self.joints) if j.role != "elastic"]
        keep += list(range(self.n_j, self.n_q))
        return replace(self, name=self.name + "_rigid", chains=tuple(chains),
                       home=tuple(self.home[k] for k in keep))


def inertia_matrix(i6):
    ixx, iyy, izz, ixy, ixz, iyz = i6
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


def _merge_links(a: Link | None, b: Link | None, p, R):
    """Link b, placed at (p, R) in a's frame, merged into a."""
    if b is None:
        return a
    cb = p + R @ np.array(b.com)
    Ib = R @ inertia_matrix(b.inertia) @ R.T
    if a is None:
        return Link(b.mass, _floats(cb), _i6(Ib))
    m = a.mass + b.mass
    ca = np.array(a.com)
    c = (a.mass * ca + b.mass * cb) / m

    def shift(mass, r):
        return mass * (r @ r * np.eye(3) - np.outer(r, r))

    I = inertia_matrix(a.inertia) + shift(a.mass, ca - c) + Ib + shift(b.mass, cb - c)
    return Link(m, _floats(c), _i6(I))


def _i6(I):
    return _floats((I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]))


def _floats(v):
    # exact zeros stay zeros (they are structural in the generated code)
    return tuple(0.0 if abs(float(x)) < 1e-15 else float(x) for x in v)


# ------------------------------------------------------------------------------------------
# loading and validation


class _Ctx:
    def __init__(self, source):
        self.source = source

    def fail(self, fld, msg):
        raise DescriptionError(f"{self.source}: {fld}: {msg}")

    def table(self, d, fld, allowed, required=()):
        if not isinstance(d, dict):
            self.fail(fld, f"must be a table, got {type(d).__name__}")
        for k in d:
            if k not in allowed:
                self.fail(f"{fld}.{k}" if fld else k,
                          f"unknown field; allowed: {', '.join(sorted(allowed))}")
        for k in required:
            if k not in d:
                self.fail(f"{fld}.{k}" if fld else k, "missing required field")
        return d

    def number(self, d, key, fld, default=None, minimum=None, strict=False):
        f = f"{fld}.{key}" if fld else key
        if key not in d:
            if default is None:
                self.fail(f, "missing required field (a number)")
            return float(default)
        v = d[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            self.fail(f, f"must be a number, got {type(v).__name__} {plain(v)!r}")
        v = float(v)
        if not math.isfinite(v):
            self.fail(f, f"must be finite, got {v}")
        if minimum is not None:
            if strict and not v > minimum:
                self.fail(f, f"must be > {minimum:g}, got {v:g}")
            if not strict and not v >= minimum:
                self.fail(f, f"must be >= {minimum:g}, got {v:g}")
        return v

    def vector(self, d, key, fld, n, default=None):
        f = f"{fld}.{key}" if fld else key
        if key not in d:
            if default is None:
                self.fail(f, f"missing required field (a list of {n} numbers)")
            return tuple(float(x) for x in default)
        v = d[key]
        if not isinstance(v, list) or len(v) != n:
            self.fail(f, f"must be a list of {n} numbers, got {plain(v)!r}")
        out = []
        for k, x in enumerate(v):
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
                self.fail(f"{f}[{k}]", f"must be a finite number, got {plain(x)!r}")
            out.append(float(x))
        return tuple(out)

    def string(self, d, key, fld, choices=None, default=None):
        f = f"{fld}.{key}" if fld else key
        if key not in d:
            if default is None:
                self.fail(f, "missing required field" + (f" (one of: {', '.join(choices)})" if choices else ""))
            return default
        v = d[key]
        if not isinstance(v, str):
            self.fail(f, f"must be a string, got {type(v).__name__} {v!r}")
        if choices is not None and v not in choices:
            self.fail(f, f"{v!r} is not allowed; allowed: {', '.join(choices)}")
        return v


_JOINT_KEYS = {"name", "type", "role", "xyz", "rpy", "axis", "link", "rotor_inertia", "stiffness",
               "damping", "coulomb", "viscous", "bending", "coulomb_asymmetry", "ripple"}


def _unit(ctx, d, key, fld):
    v = ctx.vector(d, key, fld, 3)
    nrm = math.sqrt(sum(a * a for a in v))
    if abs(nrm - 1.0) > 1e-9:
        ctx.fail(f"{fld}.{key}", f"must be a unit vector, got norm {nrm:.12g}")
    return v


def _bending(ctx, d, fld, link):
    ctx.table(d, fld, {"length", "axis", "bend_axis", "tip_stiffness", "damping_per_stiffness"},
              ("length", "axis", "bend_axis", "tip_stiffness"))
    length = ctx.number(d, "length", fld, None, 0.0, strict=True)
    axis = _unit(ctx, d, "axis", fld)
    bend = _unit(ctx, d, "bend_axis", fld)
    if abs(sum(a * b for a, b in zip(axis, bend))) > 1e-9:
        ctx.fail(f"{fld}.bend_axis", "must be perpendicular to the rod axis")
    k = ctx.number(d, "tip_stiffness", fld, None, 0.0, strict=True)
    dps = ctx.number(d, "damping_per_stiffness", fld, 0.0, 0.0)
    if link is None:
        ctx.fail(fld, "a bending rod needs the joint's link (mass, com, inertia)")
    if any(abs(c - length / 2 * a) > 1e-9 for c, a in zip(link.com, axis)):
        ctx.fail(fld, f"the link must be a uniform rod: its com must be at length/2 along the axis, "
                 f"{tuple(length / 2 * a for a in axis)}, got {link.com}")
    return Bending(length, axis, bend, k, dps)


def _ripple(ctx, d, fld):
    ctx.table(d, fld, {"amplitude", "periods", "phase"}, ("amplitude", "periods"))
    return Ripple(ctx.number(d, "amplitude", fld, None, 0.0), ctx.number(d, "periods", fld, None, 0.0, strict=True),
                  ctx.number(d, "phase", fld, 0.0))


def _calibration(ctx, data, desc):
    """[calibration] encoder_offset = { <actuated joint> = offset }: one offset per actuated joint
    (tree order), 0 for those not listed."""
    cal = data.get("calibration", {})
    ctx.table(cal, "calibration", {"encoder_offset"})
    off = cal.get("encoder_offset", {})
    fld = "calibration.encoder_offset"
    if not isinstance(off, dict):
        ctx.fail(fld, f"must be a table {{ <actuated joint name> = offset, ... }}, got {type(off).__name__}")
    active = [desc.joints[g].name for g in desc.idx_a]
    roles = {j.name: j.role for j in desc.joints}
    for k in off:
        if k not in roles:
            ctx.fail(f"{fld}.{k}", f"no joint named {k!r}; actuated joints: {', '.join(active)}")
        if roles[k] != "active":
            ctx.fail(f"{fld}.{k}", f"joint {k!r} is {roles[k]!r}: only actuated joints have encoders here "
                     f"({', '.join(active)})")
    return tuple(ctx.number(off, n, fld, 0.0) for n in active)


def _link(ctx, d, fld):
    ctx.table(d, fld, {"mass", "com", "inertia"}, ("mass", "com", "inertia"))
    mass = ctx.number(d, "mass", fld)
    if not mass > 0:
        ctx.fail(f"{fld}.mass", f"must be > 0, got {mass:g} (omit the link table for a massless connector)")
    com = ctx.vector(d, "com", fld, 3)
    inertia = ctx.vector(d, "inertia", fld, 6)
    I = inertia_matrix(inertia)
    ev = np.linalg.eigvalsh(I)
    scale = max(1e-300, float(np.max(np.abs(ev))))
    if ev[0] < -1e-9 * scale:
        ctx.fail(f"{fld}.inertia", "must be positive semi-definite ([ixx, iyy, izz, ixy, ixz, iyz] about the "
                 f"centre of mass); its eigenvalues are {', '.join(f'{e:.6g}' for e in ev)}")
    e = sorted(ev)
    if e[0] + e[1] < e[2] - 1e-9 * scale:
        ctx.fail(f"{fld}.inertia", "principal moments violate the triangle inequality "
                 f"({e[0]:.6g} + {e[1]:.6g} < {e[2]:.6g}): no real body has this inertia")
    return Link(mass, com, inertia)


def _joint(ctx, d, fld):
    ctx.table(d, fld, _JOINT_KEYS, ("name", "type", "role", "axis"))
    name = ctx.string(d, "name", fld)
    jtype = ctx.string(d, "type", fld, JOINT_TYPES)
    role = ctx.string(d, "role", fld, ROLES)
    xyz = ctx.vector(d, "xyz", fld, 3, (0, 0, 0))
    rpy = ctx.vector(d, "rpy", fld, 3, (0, 0, 0))
    axis = _unit(ctx, d, "axis", fld)
    link = _link(ctx, d["link"], f"{fld}.link") if "link" in d else None
    bending = _bending(ctx, d["bending"], f"{fld}.bending", link) if "bending" in d else None
    kw = dict(rotor_inertia=ctx.number(d, "rotor_inertia", fld, 0.0, 0.0),
              coulomb=ctx.number(d, "coulomb", fld, 0.0, 0.0),
              viscous=ctx.number(d, "viscous", fld, 0.0, 0.0),
              coulomb_asymmetry=ctx.number(d, "coulomb_asymmetry", fld, 0.0))
    if "ripple" in d:
        if role != "active":
            ctx.fail(f"{fld}.ripple", f"only an active joint has a torque ripple; joint {name!r} is {role!r}")
        kw["ripple"] = _ripple(ctx, d["ripple"], f"{fld}.ripple")
    if role == "elastic":
        kw["stiffness"] = ctx.number(d, "stiffness", fld, None, 0.0, strict=True)
        kw["damping"] = ctx.number(d, "damping", fld, 0.0, 0.0)
        for k in ("coulomb", "viscous", "coulomb_asymmetry"):
            if k in d:
                ctx.fail(f"{fld}.{k}", f"an elastic joint has no friction ({k}): it is a lumped spring of a "
                         "link, its losses are its damping; friction belongs to an active or passive joint")
    else:
        for k in ("stiffness", "damping"):
            if k in d:
                ctx.fail(f"{fld}.{k}", f"only an elastic joint has {k}; this joint's role is {role!r}")
    return Joint(name, jtype, role, xyz, rpy, axis, link, bending=bending, **kw)


def _chain(ctx, d, fld):
    ctx.table(d, fld, {"name", "base", "tip", "tip_mass", "joint"}, ("name", "joint"))
    name = ctx.string(d, "name", fld)
    base = d.get("base", {})
    ctx.table(base, f"{fld}.base", {"xyz", "rpy"})
    bxyz = ctx.vector(base, "xyz", f"{fld}.base", 3, (0, 0, 0))
    brpy = ctx.vector(base, "rpy", f"{fld}.base", 3, (0, 0, 0))
    tip = ctx.vector(d, "tip", fld, 3, (0, 0, 0))
    tip_mass = ctx.number(d, "tip_mass", fld, 0.0, 0.0)
    js = d["joint"]
    if not isinstance(js, list) or not js:
        ctx.fail(f"{fld}.joint", "must be a non-empty array of tables ([[chain.joint]])")
    joints = tuple(_joint(ctx, j, f"{fld}.joint[{k}]") for k, j in enumerate(js))
    names = [j.name for j in joints]
    if not any(j.role == "active" for j in joints):
        ctx.fail(f"{fld}.joint", f"chain {name!r} has no active joint (roles: {', '.join(j.role for j in joints)})")
    if joints[-1].link is None and tip_mass == 0:
        ctx.fail(f"{fld}.joint[{len(joints) - 1}].link", "the last joint of a chain must move a body")
    del names
    return Chain(name, bxyz, brpy, tip, tip_mass, joints)


C_KEYWORDS = frozenset("""auto break case char const continue default do double else enum extern float for goto if
inline int long register restrict return short signed sizeof static struct switch typedef union unsigned void
volatile while _Bool _Complex _Imaginary _Alignas _Alignof _Atomic _Generic _Noreturn _Static_assert
_Thread_local""".split())
MAX_FILE_BYTES = 1 << 20  # a description is text of a few kB; refused before any work above this
MAX_CHAINS = 64
MAX_JOINTS_PER_CHAIN = 64
NAME_MAX = 48  # a prefix and the longest generated suffix stay well inside C's 63 significant characters


def plain(v):
    """A value as Python shows it in a message: numpy scalars and arrays (whose repr would read
    ``np.float64(0.1)`` or ``array([...])``) become Python numbers and lists."""
    if hasattr(v, "tolist") and type(v).__module__ == "numpy":
        return v.tolist()
    if isinstance(v, (list, tuple)):
        return type(v)(plain(x) for x in v)
    return v


def c_name_problem(name) -> str | None:
    """Why ``name`` cannot be a prefix of generated C symbols and file names, or None."""
    if not isinstance(name, str) or not name.isascii() or not name.isidentifier():
        return f"must be a C identifier (ASCII letters, digits, '_', not starting with a digit), got {name!r}"
    if name in C_KEYWORDS:
        return f"{name!r} is a C keyword"
    if len(name) > NAME_MAX:
        return f"is {len(name)} characters long, at most {NAME_MAX} are allowed"
    if name.startswith("__") or (name.startswith("_") and name[1:2].isupper()):
        return f"{name!r} is reserved in C (leading double underscore or underscore and capital)"
    return None


def parse(data: dict, source: str = "<string>") -> Description:
    """Build a validated :class:`Description` from a parsed TOML document."""
    ctx = _Ctx(source)
    ctx.table(data, "", {"robot", "chain", "closure", "home", "platform", "actuation",
                           "calibration", "sensors"}, ("robot", "chain", "closure"))
    robot = ctx.table(data["robot"], "robot", {"name", "summary", "gravity"}, ("name",))
    name = ctx.string(robot, "name", "robot")
    problem = c_name_problem(name)
    if problem:
        ctx.fail("robot.name", problem)
    gravity = ctx.vector(robot, "gravity", "robot", 3, (0, 0, -9.81))
    summary = robot.get("summary", "")
    chains, seen = _parse_chains(ctx, data["chain"])
    closure = _parse_closure(ctx, data["closure"], chains, seen)
    platform = None
    if closure.type == "platform":
        if "platform" not in data:
            ctx.fail("platform", "missing: a closure of type 'platform' needs a [platform] table")
        platform = _platform(ctx, data["platform"], "platform", len(closure.chains))
    elif "platform" in data:
        ctx.fail("platform", f"a [platform] table needs closure.type = 'platform', got {closure.type!r}")
    desc = Description(name, source, gravity, chains, closure, (), summary, platform)
    _check_structure(ctx, desc)
    desc = _parse_actuation(ctx, data, desc)
    desc = replace(desc, home=_parse_home(ctx, data, desc))
    _check_closure_at_home(ctx, desc)
    return desc


def _parse_chains(ctx, chains_d):
    """([[chain]]: the chains, chain name -> index); names unique, joint names unique upper-cased."""
    if not isinstance(chains_d, list) or len(chains_d) < 2:
        ctx.fail("chain", "must be an array of at least two chains ([[chain]]): a parallel robot closes loops")
    if len(chains_d) > MAX_CHAINS:
        ctx.fail("chain", f"{len(chains_d)} chains: at most {MAX_CHAINS} are allowed")
    for k, c in enumerate(chains_d):
        js = c.get("joint") if isinstance(c, dict) else None
        if isinstance(js, list) and len(js) > MAX_JOINTS_PER_CHAIN:
            ctx.fail(f"chain[{k}].joint", f"{len(js)} joints: at most {MAX_JOINTS_PER_CHAIN} per chain are allowed")
    chains = tuple(_chain(ctx, c, f"chain[{k}]") for k, c in enumerate(chains_d))
    seen = {}
    for k, c in enumerate(chains):
        if c.name in seen:
            ctx.fail(f"chain[{k}].name", f"duplicate chain name {c.name!r} (also chain[{seen[c.name]}])")
        seen[c.name] = k
    jseen = {}
    for k, c in enumerate(chains):
        for m, j in enumerate(c.joints):
            # joint names become macros (<ROBOT>_J_<NAME>, <ROBOT>_IN_<NAME>): identifiers, unique
            # also after upper-casing
            problem = c_name_problem(j.name)
            if problem:
                ctx.fail(f"chain[{k}].joint[{m}].name", problem)
            if j.name.upper() in jseen:
                ctx.fail(f"chain[{k}].joint[{m}].name", f"duplicate joint name {j.name!r} (names are compared "
                         f"upper-cased: they become the macros <ROBOT>_J_{j.name.upper()})")
            jseen[j.name.upper()] = (k, m)
    return chains, seen


def _parse_closure(ctx, data_closure, chains, seen):
    """[closure]: its type, plane and the chains it joins (every chain, each once)."""
    cl = ctx.table(data_closure, "closure", {"type", "chains", "plane"}, ("type", "chains"))
    ctype = ctx.string(cl, "type", "closure", CLOSURE_TYPES)
    plane = ctx.string(cl, "plane", "closure", tuple(PLANES), "xy")
    names = cl["chains"]
    if not isinstance(names, list) or len(names) < 2 or not all(isinstance(n, str) for n in names):
        ctx.fail("closure.chains", f"must be a list of at least two chain names, got {names!r}")
    idx = []
    for k, n in enumerate(names):
        if n not in seen:
            ctx.fail(f"closure.chains[{k}]", f"no chain named {n!r}; chains: {', '.join(seen)}")
        if seen[n] in idx:
            ctx.fail(f"closure.chains[{k}]", f"chain {n!r} listed twice")
        idx.append(seen[n])
    if sorted(idx) != list(range(len(chains))):
        missing = [c.name for k, c in enumerate(chains) if k not in idx]
        ctx.fail("closure.chains", f"every chain must end in the closure; missing: {', '.join(missing)}")
    return Closure(ctype, tuple(idx), plane)


def _check_structure(ctx, desc):
    """The closure's equations match the passive joints (and platform coordinates), the statics
    matrix is square, every chain has as many active + passive joints as the closure needs."""
    chains, ctype = desc.chains, desc.closure.type
    n_d = len(desc.idx_d)
    if n_d != desc.n_c:
        what = f"{len(desc.idx_p)} passive joints" + (f" + {desc.dx} platform coordinates" if desc.platform else "")
        ctx.fail("closure", f"the closure has {desc.n_c} constraint equations but the chains have {what}; "
                 "they must be equal so that these follow from the actuated and elastic coordinates")
    if len(chains) != desc.n_ee:
        ctx.fail("closure.chains", f"{len(chains)} chains for {desc.n_ee} end-effector coordinates: the statics "
                 "matrix S of (27) must be square")
    for k, c in enumerate(chains):
        nap = sum(1 for j in c.joints if j.role in ("active", "passive"))
        if nap != desc.n_x:
            ctx.fail(f"chain[{k}].joint", f"chain {c.name!r} has {nap} active + passive joints; a {ctype} "
                     f"closure needs {desc.n_x} so that its tip Jacobian of them is square (39)")


def _parse_actuation(ctx, data, desc):
    """``desc`` with [actuation] (gain per actuated joint, delay) and [calibration]."""
    act = data.get("actuation", {})
    ctx.table(act, "actuation", {"gain", "delay"})
    n_a = len(desc.idx_a)
    g = act.get("gain", 1.0)
    if isinstance(g, (int, float)) and not isinstance(g, bool):
        g = [g] * n_a
    gain = ctx.vector({"gain": g}, "gain", "actuation", n_a)
    for k, v in enumerate(gain):
        if not v > 0:
            ctx.fail(f"actuation.gain[{k}]", f"must be > 0 (applied = gain x commanded), got {v}")
    delay = ctx.number(act, "delay", "actuation", 0.0, minimum=0.0)
    return replace(desc, actuator_gain=tuple(gain), torque_delay=float(delay),
                   encoder_offset=_calibration(ctx, data, desc), sensors=_sensors(ctx, data, desc))


def _sensors(ctx, data, desc) -> Sensors:
    """[sensors] (see Sensors; every field optional, the defaults a typical drive's)."""
    s = data.get("sensors", {})
    fld = "sensors"
    ctx.table(s, fld, {"encoder_bits", "linear_encoder_resolution", "encoder_noise", "tip_noise", "gauge_noise",
                       "gauge_offset"})
    d = Sensors()
    bits = s.get("encoder_bits", d.encoder_bits)
    if isinstance(bits, bool) or not isinstance(bits, int) or not 8 <= bits <= 32:
        ctx.fail(f"{fld}.encoder_bits", f"must be an integer from 8 to 32 (counts per turn 2^bits), got {bits!r}")
    res = ctx.number(s, "linear_encoder_resolution", fld, d.linear_encoder_resolution, minimum=0.0, strict=True)
    noise = {k: ctx.number(s, k, fld, getattr(d, k), minimum=0.0) for k in ("encoder_noise", "tip_noise", "gauge_noise")}
    off = s.get("gauge_offset", 0.0)
    if isinstance(off, (int, float)) and not isinstance(off, bool):
        off = [off] * len(desc.chains)
    off = ctx.vector({"gauge_offset": off}, "gauge_offset", fld, len(desc.chains))
    return Sensors(encoder_bits=int(bits), linear_encoder_resolution=res, gauge_offset=tuple(off), **noise)


def _parse_home(ctx, data, desc):
    """[home] q: the home pose (default zeros, a free platform's quaternion the identity)."""
    platform = desc.platform
    home = data.get("home", {})
    ctx.table(home, "home", {"q"})
    default = [0.0] * desc.n_q
    if platform is not None and platform.type == "free":
        default[desc.n_j + 3] = 1.0
    q = ctx.vector(home, "q", "home", desc.n_q, default)
    if platform is not None and platform.type == "free":
        quat = q[desc.n_j + 3:]
        if abs(math.sqrt(sum(x * x for x in quat)) - 1.0) > 1e-9:
            ctx.fail("home.q", f"the platform quaternion (w, x, y, z: the last 4 entries) must be unit, got {quat}")
    return q


def _check_closure_at_home(ctx, desc):
    """The loops must close near the home pose: Newton's method from it (the generated assemble
    starts there too) must reach a closed configuration, so that a description whose geometry was
    changed (an extended.toml of a diagnosis) is checked on load like any other."""
    g = Geometry(desc)
    try:
        with np.errstate(all="ignore"):
            Q = g.solve(np.array([desc.home], dtype=float), iters=30)
            c, _ = g.closure(Q, g._corr(None))
        err = float(np.max(np.abs(c))) if c.size else 0.0
    except np.linalg.LinAlgError:  # the closure's Jacobian is singular on the way
        err = float("nan")
    reach = max(1e-3, max(float(np.linalg.norm(ch.base_xyz)) + sum(
        float(np.linalg.norm(j.xyz)) for j in ch.joints) + float(np.linalg.norm(ch.tip)) for ch in desc.chains))
    if not err <= 1e-9 * reach:
        how = (f"Newton's method leaves the loops {err:.3g} m open" if math.isfinite(err) else
               "the closure's Jacobian is singular on the way")
        ctx.fail("home.q", f"the closure does not assemble from the home pose ({how}): the chains' geometry "
                 "cannot meet near it; check base, xyz and tip values and the home configuration")


def _platform(ctx, d, fld, n_chains):
    ctx.table(d, fld, {"type", "mass", "com", "inertia", "attach"}, ("type", "mass", "attach"))
    ptype = ctx.string(d, "type", fld, PLATFORM_TYPES)
    link = _link(ctx, {"mass": d["mass"], "com": d.get("com", [0.0, 0.0, 0.0]),
                       "inertia": d.get("inertia", [0.0] * 6)}, fld)
    if ptype == "free" and "inertia" not in d:
        ctx.fail(f"{fld}.inertia", "missing required field: a free platform rotates")
    att = d["attach"]
    if not isinstance(att, list) or len(att) != n_chains:
        ctx.fail(f"{fld}.attach", f"must be a list of {n_chains} points (one per closure chain, in its order)")
    pts = tuple(ctx.vector({f"attach[{k}]": a}, f"attach[{k}]", fld, 3) for k, a in enumerate(att))
    return Platform(ptype, link.mass, link.com, link.inertia, pts)


def resolve(robot) -> Path:
    """A robot name in ``robots/`` or a path to a ``.toml`` file."""
    p = Path(robot)
    if p.suffix == ".toml" or p.exists():
        if not p.is_file():
            raise DescriptionError(f"{p}: no such robot description file")
        return p
    cand = ROBOTS_DIR / f"{robot}.toml"
    if not cand.is_file():
        have = ", ".join(sorted(x.stem for x in ROBOTS_DIR.glob("*.toml")))
        raise DescriptionError(f"{robot}: no robot of that name in robots/ (have: {have}) and no such file")
    return cand


def load(robot) -> Description:
    """Load and validate a description by name or path."""
    path = resolve(robot)
    try:
        size = path.stat().st_size
    except OSError as e:
        raise DescriptionError(f"{path}: cannot read: {e.strerror}") from None
    if size > MAX_FILE_BYTES:
        raise DescriptionError(f"{path}: {size} bytes: a robot description is at most {MAX_FILE_BYTES} bytes")
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as e:
        raise DescriptionError(f"{path}: not valid TOML: not UTF-8 text at byte {e.start}") from None
    except OSError as e:
        raise DescriptionError(f"{path}: cannot read: {e.strerror}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise DescriptionError(f"{path}: not valid TOML: {e}") from None
    except RecursionError:
        raise DescriptionError(f"{path}: not valid TOML for a description: arrays or tables nested too deeply") from None
    try:
        return parse(data, str(path))
    except (OverflowError, RecursionError) as e:
        raise DescriptionError(f"{path}: a number or a nesting beyond what a description can hold ({e})") from None
