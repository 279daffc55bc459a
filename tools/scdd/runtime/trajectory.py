"""Reference moves and rigid-model feedforward (the chapter's verification, 5.3)."""
from __future__ import annotations

import numpy as np

from .robot import Robot

# straight lines of the end effector (FIVE-BAR: the tip; TRIGLIDE, HEXA: the platform centre),
# and the RK4 step: FIVE-BAR's arm modes near 620 Hz (w = 3.9e3 rad/s) give w h = 0.04 at 1e-5 s,
# TRIGLIDE's highest (2.2e3 rad/s) 0.02, HEXA's (6.7e3 rad/s) 0.033 at 5e-6 s
MOVES = {"five_bar": dict(pA=(-0.08, 0.38), pE=(0.10, 0.42), T=0.3, t_end=0.5, h=1e-5),
         "triglide": dict(pA=(-0.05, -0.03, -0.42), pE=(0.06, 0.05, -0.37), T=0.3, t_end=0.5, h=1e-5),
         "hexa": dict(pA=(-0.03, 0.02, -0.36), pE=(0.04, -0.03, -0.33), T=0.3, t_end=0.5, h=5e-6)}


def quintic(t, T):
    """Smooth time law s(t) in [0, 1] with zero velocity and acceleration at both ends; (s, s', s'')."""
    tau = np.clip(np.asarray(t, dtype=float) / T, 0.0, 1.0)
    inside = (np.asarray(t) >= 0) & (np.asarray(t) <= T)
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    sd = np.where(inside, (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / T, 0.0)
    sdd = np.where(inside, (60 * tau - 180 * tau**2 + 120 * tau**3) / T**2, 0.0)
    return s, sd, sdd


def line(pA, pE, T, t):
    """Straight line pA -> pE in time T: positions, velocities, accelerations (len(t) x d)."""
    pA, pE = np.asarray(pA, float), np.asarray(pE, float)
    s, sd, sdd = quintic(t, T)
    d = pE - pA
    return pA + np.outer(s, d), np.outer(sd, d), np.outer(sdd, d)


def _targets(robot: Robot, x):
    """Tip target of every chain for an end-effector position x: the meeting point itself, or
    the attachment point of a platform translated to x (its orientation kept at home)."""
    desc = robot.desc
    if desc.platform is None:
        return [x] * len(desc.chains)
    out = [None] * len(desc.chains)
    for b, i in enumerate(desc.closure.chains):
        out[i] = x + np.array([robot.params.platform_attach[b][c] for c in range(3)])
    return out


def chain_ik(robot: Robot, x, xd, xdd, q_guess, tol=1e-15, max_iter=50):
    """Tree state of a robot whose chains' active+passive Jacobians are square, elastic
    coordinates held at zero, end effector at x with velocity xd and acceleration xdd (a platform
    translates): positions by Newton per chain from ``q_guess``, then velocities and accelerations
    from J q' = x' and J q'' = x'' - Jdot q'. Returns (q, qd, qdd) of the tree."""
    desc = robot.desc
    dims = list(desc.closure.dims)
    q = np.array(q_guess, dtype=float)
    qd = np.zeros(robot.n_v)
    qdd = np.zeros(robot.n_v)
    targets = _targets(robot, np.asarray(x, float))
    for i, sl in enumerate(robot.slices):
        loc = [k for k, j in enumerate(desc.chains[i].joints) if j.role in ("active", "passive")]
        for k, j in enumerate(desc.chains[i].joints):
            if j.role == "elastic":
                q[sl.start + k] = 0.0
        qi = q[sl].copy()
        best = np.inf
        for _ in range(max_iter):
            kin = robot.chain(i, "kinematics", qi)
            err = kin["tip"][dims] - targets[i]
            e = np.max(np.abs(err))
            # converged: at the tolerance, or round-off stops the residual from shrinking
            if e < tol or (e < 1e-12 and e >= 0.5 * best):
                break
            best = min(best, e)
            qi[loc] -= np.linalg.solve(kin["J"][:, loc], err)
        else:
            raise RuntimeError(f"inverse kinematics of chain {i} did not converge at x = {x}")
        q[sl] = qi
        J = robot.chain(i, "kinematics", qi)["J"][:, loc]
        vi = np.zeros(len(qi))
        vi[loc] = np.linalg.solve(J, xd)
        jd = robot.chain(i, "dynamics", qi, vi)["jdqd"]
        ai = np.zeros(len(qi))
        ai[loc] = np.linalg.solve(J, xdd - jd)
        qd[sl] = vi
        qdd[sl] = ai
    if desc.platform is not None:
        nj = robot.n_j
        q[nj:nj + 3] = x
        qd[nj:nj + 3] = xd
        qdd[nj:nj + 3] = xdd
    return q, qd, qdd


def rigid_feedforward(rigid: Robot, X, Xd, Xdd, q_guess, form=17):
    """Actuator inputs of the rigid model along an end-effector path (one row per sample)."""
    q = np.array(q_guess, dtype=float)
    taus, states = [], []
    for x, xd, xdd in zip(X, Xd, Xdd):
        q, qd, qdd = chain_ik(rigid, x, xd, xdd, q)
        taus.append(rigid.inverse(q, qd, qdd[rigid.idx_ae], form=form))
        states.append((q.copy(), qd.copy()))
    return np.array(taus), states


def elastic_state_from_rigid(elastic: Robot, rigid_q):
    """The elastic robot's tree configuration with the springs undeflected, from a rigid one."""
    q = np.zeros(elastic.n_q)
    keep = [k for k, j in enumerate(elastic.desc.joints) if j.role != "elastic"]
    nrj = len(keep)
    q[keep] = rigid_q[:nrj]
    q[elastic.n_j:] = rigid_q[nrj:]
    return q


def static_equilibrium(robot: Robot, q, tau, tol=1e-12, max_iter=20):
    """The configuration near q where the inputs tau (n_ae; none on the springs) hold the robot at
    rest: inverse dynamics at zero velocity and acceleration equals tau, by Newton on q_ae with a
    central-difference Jacobian. Under gravity the springs of a spatial robot carry the load, so
    this is where a move starts at rest."""
    q = np.array(q, dtype=float)
    tau = np.asarray(tau, dtype=float)
    if tau.size != robot.n_ae:  # actuated inputs only: none on the springs
        full = np.zeros(robot.n_ae)
        full[[list(robot.idx_ae).index(g) for g in robot.idx_a]] = tau
        tau = full
    zero_v, zero_a = np.zeros(robot.n_v), np.zeros(robot.n_ae)
    y = q[robot.idx_ae].copy()
    scale = np.where([robot.desc.joints[g].role == "elastic" for g in robot.idx_ae], 1e-9, 1e-7)
    for _ in range(max_iter):
        q, _ = robot.assemble(y, guess=q)
        r = robot.inverse(q, zero_v, zero_a) - tau
        if np.max(np.abs(r)) < tol * max(1.0, np.max(np.abs(tau))):
            return q
        J = np.zeros((robot.n_ae, robot.n_ae))
        for k in range(robot.n_ae):
            d = np.zeros(robot.n_ae)
            d[k] = scale[k]
            qp, _ = robot.assemble(y + d, guess=q)
            qm, _ = robot.assemble(y - d, guess=q)
            J[:, k] = (robot.inverse(qp, zero_v, zero_a) - robot.inverse(qm, zero_v, zero_a)) / (2 * scale[k])
        y = y - np.linalg.solve(J, r)
    raise RuntimeError("static equilibrium: Newton did not converge")
