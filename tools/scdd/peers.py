"""The same robot in the peers' tools, for cross-checks: a Pinocchio model with its closure
constraints, built from the same description."""
from __future__ import annotations

import numpy as np

from .description import Description, inertia_matrix, rpy_matrix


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
