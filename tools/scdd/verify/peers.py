"""The same robot in the peers' tools, for cross-checks: a Pinocchio model with its closure
constraints, built from the same description."""
from __future__ import annotations

from xml.sax.saxutils import escape as xml_escape

import numpy as np

from ..model.description import Description, inertia_matrix
from ..model.rotations import quat_wxyz, rpy_matrix


def _xml(name: str) -> str:
    """A name as an XML attribute value (chain names are free text in a description)."""
    return xml_escape(str(name), {'"': "&quot;"})


def pinocchio_model(desc: Description):
    """(model, constraint models, constraint datas): the tree of chains (and the platform as a
    translation or free-flyer joint), rotor inertia as armature, tip masses as point bodies, and
    one CONTACT_3D constraint per closure block (a 2-D point closure gives a redundant third
    row, which Pinocchio's proximal solver handles)."""
    import pinocchio as pin

    model = pin.Model()
    last = []
    for c in desc.chains:
        parent = 0
        base = pin.SE3(rpy_matrix(c.base_rpy), np.array(c.base_xyz))
        for k, j in enumerate(c.joints):
            place = pin.SE3(rpy_matrix(j.rpy), np.array(j.xyz))
            if k == 0:
                place = base * place
            ax = np.array(j.axis)
            jm = pin.JointModelRevoluteUnaligned(ax) if j.type == "revolute" else pin.JointModelPrismaticUnaligned(ax)
            jid = model.addJoint(parent, jm, place, j.name)
            if j.link is not None:
                model.appendBodyToJoint(jid, pin.Inertia(j.link.mass, np.array(j.link.com),
                                                         inertia_matrix(j.link.inertia)), pin.SE3.Identity())
            model.armature[model.joints[jid].idx_v] = j.rotor_inertia
            parent = jid
        if c.tip_mass > 0:
            model.appendBodyToJoint(parent, pin.Inertia(c.tip_mass, np.array(c.tip), np.zeros((3, 3))),
                                    pin.SE3.Identity())
        last.append((parent, pin.SE3(np.eye(3), np.array(c.tip))))
    pf = desc.platform
    cms = pin.StdVec_RigidConstraintModel()
    cl = desc.closure.chains
    if pf is not None:
        jm = pin.JointModelTranslation() if pf.type == "translation" else pin.JointModelFreeFlyer()
        pid = model.addJoint(0, jm, pin.SE3.Identity(), "platform")
        model.appendBodyToJoint(pid, pin.Inertia(pf.mass, np.array(pf.com), inertia_matrix(pf.inertia)),
                                pin.SE3.Identity())
        for b, i in enumerate(cl):
            j1, p1 = last[i]
            cms.append(pin.RigidConstraintModel(pin.ContactType.CONTACT_3D, model, j1, p1, pid,
                                                pin.SE3(np.eye(3), np.array(pf.attach[b])), pin.ReferenceFrame.LOCAL))
    else:
        for b in range(1, len(cl)):
            (j1, p1), (j2, p2) = last[cl[0]], last[cl[b]]
            cms.append(pin.RigidConstraintModel(pin.ContactType.CONTACT_3D, model, j1, p1, j2, p2,
                                                pin.ReferenceFrame.LOCAL))
    model.gravity.linear = np.array(desc.gravity)
    cds = pin.StdVec_RigidConstraintData()
    for cm in cms:
        cds.append(cm.createData())
    return model, cms, cds


def _quat_R(w, x, y, z):
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def pinocchio_forward(robot, pin_model, q, qd, tau):
    """Constrained forward dynamics by Pinocchio (constraintDynamics) at scdd's state, returned in
    scdd's coordinates (tree accelerations, platform twist rate in the world frame)."""
    import pinocchio as pin

    model, cms, cds = pin_model
    desc, nj = robot.desc, robot.n_j
    data = model.createData()
    pin.initConstraintDynamics(model, data, cms, cds)
    pq, pv, tt, R = pinocchio_state(robot, model, q, qd, tau)
    prox = pin.ProximalSettings(1e-14, 1e-12, 200)
    ddq = np.array(pin.constraintDynamics(model, data, pq, pv, tt, cms, cds, prox))
    out = np.zeros(robot.n_v)
    out[:nj] = ddq[:nj]
    if desc.platform is not None:
        if desc.platform.type == "free":
            vw, ww = np.array(qd[nj:nj + 3]), np.array(qd[nj + 3:nj + 6])
            out[nj:nj + 3] = R @ ddq[nj:nj + 3] + np.cross(ww, vw)
            out[nj + 3:nj + 6] = R @ ddq[nj + 3:nj + 6]
        else:
            out[nj:] = ddq[nj:]
    return out


def pinocchio_state(robot, model, q, qd, tau):
    """(q, v, tau) in Pinocchio's coordinates for an scdd state and inputs (springs and dampers
    as generalized forces), and the platform's rotation."""
    desc, nj = robot.desc, robot.n_j
    K = np.array([robot.params.stiffness[k] for k in range(nj)])
    Dm = np.array([robot.params.damping[k] for k in range(nj)])
    pq, pv = np.array(q[:nj], float), np.array(qd[:nj], float)
    tt = np.zeros(model.nv)
    full = np.zeros(robot.n_v)
    full[robot.idx_ae] = tau
    tt[:nj] = full[:nj] - K * pq - Dm * pv  # springs and dampers as generalized forces
    R = np.eye(3)
    if desc.platform is not None:
        x = np.array(q[nj:], float)
        v = np.array(qd[nj:], float)
        if desc.platform.type == "free":
            w, qx, qy, qz = x[3:7]
            R = _quat_R(w, qx, qy, qz)
            pq = np.concatenate([pq, x[:3], [qx, qy, qz, w]])
            pv = np.concatenate([pv, R.T @ v[:3], R.T @ v[3:]])  # free flyer: body-frame twist
        else:
            pq = np.concatenate([pq, x])
            pv = np.concatenate([pv, v])
    return pq, pv, tt, R


def pinocchio_spec(pin_model) -> str:
    """The model as the text spec the C++ benchmark harness reads (see bench/pinocchio_harness.cpp)."""
    model, cms, _ = pin_model
    f = lambda v: " ".join(repr(float(x)) for x in np.ravel(v))  # noqa: E731
    L = []
    for i in range(1, model.njoints):
        jm = model.joints[i]
        name = jm.shortname()
        t = {"JointModelRevoluteUnaligned": "R", "JointModelPrismaticUnaligned": "P",
             "JointModelTranslation": "T", "JointModelFreeFlyer": "F"}[name]
        ax = jm.extract().axis if t in "RP" else np.zeros(3)
        M = model.jointPlacements[i]
        L.append(f"J {model.parents[i]} {t} {f(ax)} {f(M.translation)} {f(M.rotation)}")
        I = model.inertias[i]
        L.append(f"B {i} {I.mass!r} {f(I.lever)} {f(I.inertia)}")
    for k, a in enumerate(model.armature):
        L.append(f"A {k} {float(a)!r}")
    L.append(f"G {f(model.gravity.linear)}")
    for cm in cms:
        L.append(f"C {cm.joint1_id} {f(cm.joint1_placement.translation)} {f(cm.joint1_placement.rotation)} "
                 f"{cm.joint2_id} {f(cm.joint2_placement.translation)} {f(cm.joint2_placement.rotation)}")
    return "\n".join(L) + "\n"


# --------------------------------------------------------------------------------------------
# MuJoCo

# MuJoCo refuses moving bodies without mass or with a zero principal moment: such bodies get
# these (a thin rod's axial moment, a massless connector, a point mass); the effect on the
# dynamics is far below the soft-constraint error the comparison allows
MJ_MIN_MASS = 1e-9
MJ_MIN_INERTIA = 1e-12
# stiff soft constraints: impedance as close to 1 as MuJoCo accepts, time constant of a few steps
MJ_SOLIMP = "0.9999 0.9999 0.001 0.5 2"
MJ_SOLREF = "0.00002 1"


def _fmt(v):
    return " ".join(repr(float(x)) for x in v)


def _inertial(mass, com, i6):
    I = inertia_matrix(i6)
    I = I + np.eye(3) * MJ_MIN_INERTIA
    return (f'<inertial pos="{_fmt(com)}" mass="{max(mass, MJ_MIN_MASS)!r}" '
            f'fullinertia="{_fmt([I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]])}"/>')


def mjcf(desc: Description, timestep=1e-5) -> str:
    """The robot as MuJoCo XML: bodies and joints (stiffness, damping, armature), tip masses, the
    platform (slide joints or a free joint), the closures as equality/connect between sites, and
    motors on the actuated joints (gear: the actuation gain); the home pose as a keyframe, and in
    custom text what ``scdd import`` needs to read the file back losslessly."""
    L = [f'<mujoco model="{_xml(desc.name)}">', '  <compiler angle="radian" autolimits="true"/>',
         f'  <option gravity="{_fmt(desc.gravity)}" timestep="{timestep!r}" integrator="RK4"/>',
         "  <worldbody>"]
    for ci, c in enumerate(desc.chains):
        depth = 0
        Rb, pb = rpy_matrix(c.base_rpy), np.array(c.base_xyz)
        for k, j in enumerate(c.joints):
            R, p = rpy_matrix(j.rpy), np.array(j.xyz)
            if k == 0:
                R, p = Rb @ R, pb + Rb @ p
            ind = "    " + "  " * depth
            L.append(f'{ind}<body name="{_xml(j.name)}_body" pos="{_fmt(p)}" quat="{_fmt(quat_wxyz(R))}">')
            jt = "hinge" if j.type == "revolute" else "slide"
            L.append(f'{ind}  <joint name="{_xml(j.name)}" type="{jt}" axis="{_fmt(j.axis)}" armature="{j.rotor_inertia!r}" '
                     f'stiffness="{j.stiffness!r}" damping="{j.damping + j.viscous!r}" '
                     f'frictionloss="{j.coulomb!r}" limited="false"/>')
            lk = j.link
            L.append(ind + "  " + (_inertial(lk.mass, lk.com, lk.inertia) if lk else _inertial(0.0, (0, 0, 0), (0,) * 6)))
            depth += 1
        ind = "    " + "  " * depth
        if c.tip_mass > 0:
            L.append(f'{ind}<body name="{_xml(c.name)}_tool" pos="{_fmt(c.tip)}">')
            L.append(ind + "  " + _inertial(c.tip_mass, (0, 0, 0), (0,) * 6))
            L.append(f"{ind}</body>")
        L.append(f'{ind}<site name="{_xml(c.name)}_tip" pos="{_fmt(c.tip)}"/>')
        for d_ in range(depth - 1, -1, -1):
            L.append("    " + "  " * d_ + "</body>")
    pf = desc.platform
    if pf is not None:
        L.append('    <body name="platform">')
        if pf.type == "free":
            L.append('      <freejoint name="platform"/>')
        else:
            for ax, name in (("1 0 0", "x"), ("0 1 0", "y"), ("0 0 1", "z")):
                L.append(f'      <joint name="platform_{name}" type="slide" axis="{ax}" limited="false"/>')
        L.append("      " + _inertial(pf.mass, pf.com, pf.inertia))
        for b, a in enumerate(pf.attach):
            L.append(f'      <site name="attach{b}" pos="{_fmt(a)}"/>')
        L.append("    </body>")
    L.append("  </worldbody>")
    L.append("  <equality>")
    cl = desc.closure.chains
    if pf is not None:
        for b, i in enumerate(cl):
            L.append(f'    <connect site1="{_xml(desc.chains[i].name)}_tip" site2="attach{b}" solimp="{MJ_SOLIMP}" solref="{MJ_SOLREF}"/>')
    else:
        for b in range(1, len(cl)):
            L.append(f'    <connect site1="{_xml(desc.chains[cl[0]].name)}_tip" site2="{_xml(desc.chains[cl[b]].name)}_tip" '
                     f'solimp="{MJ_SOLIMP}" solref="{MJ_SOLREF}"/>')
    L.append("  </equality>")
    L.append("  <actuator>")
    gains = iter(desc.actuator_gain or [1.0] * len(desc.idx_a))
    for j in desc.joints:
        if j.role == "active":
            L.append(f'    <motor name="{_xml(j.name)}_motor" joint="{_xml(j.name)}" gear="{float(next(gains))!r}"/>')
    L.append("  </actuator>")
    # what MuJoCo XML cannot say, for scdd import: the padding above (removed again) and the bending tables
    L.append("  <custom>")
    L.append(f'    <text name="scdd_inertial_padding" data="mass {MJ_MIN_MASS!r} inertia {MJ_MIN_INERTIA!r}"/>')
    for j in desc.joints:
        b = j.bending
        if b is not None:
            L.append(f'    <text name="scdd_bending:{_xml(j.name)}" data="length {b.length!r} axis {_fmt(b.axis)} '
                     f'bend_axis {_fmt(b.bend_axis)} tip_stiffness {b.tip_stiffness!r} '
                     f'damping_per_stiffness {b.damping_per_stiffness!r}"/>')
    L.append("  </custom>")
    L.append(f'  <keyframe><key name="home" qpos="{_fmt(desc.home)}"/></keyframe>')
    L.append("</mujoco>")
    return "\n".join(L) + "\n"


def mujoco_forward(robot, mj_model, q, qd, tau):
    """mj_forward at scdd's state; qacc returned in scdd's coordinates."""
    import mujoco

    desc, nj = robot.desc, robot.n_j
    d = mujoco.MjData(mj_model)
    qpos = np.array(q[:nj], float)
    qvel = np.array(qd[:nj], float)
    R = np.eye(3)
    if desc.platform is not None:
        x, v = np.array(q[nj:], float), np.array(qd[nj:], float)
        if desc.platform.type == "free":
            R = _quat_R(*x[3:7])
            qpos = np.concatenate([qpos, x])  # MuJoCo free joint: position, quaternion w x y z
            qvel = np.concatenate([qvel, v[:3], R.T @ v[3:]])  # linear world, angular local
        else:
            qpos = np.concatenate([qpos, x])
            qvel = np.concatenate([qvel, v])
    d.qpos[:] = qpos
    d.qvel[:] = qvel
    d.ctrl[:] = [tau[list(robot.idx_ae).index(g)] for g in robot.idx_a]
    mujoco.mj_forward(mj_model, d)
    a = np.array(d.qacc)
    out = np.zeros(robot.n_v)
    out[:nj] = a[:nj]
    if desc.platform is not None:
        out[nj:nj + 3] = a[nj:nj + 3]
        if desc.platform.type == "free":
            out[nj + 3:nj + 6] = R @ a[nj + 3:nj + 6]
    return out
