"""The kinematic channel of measured data: the measured tip (or platform centre) against the
forward kinematics of the measured joints through the closure, and the geometric parameters that
explain a disagreement.

Numeric kinematics of a description, vectorized over samples (numpy), with geometric corrections
``theta`` on top of the nominal values:

- ``encoder_offset`` of an actuated joint: joint coordinate = encoder reading + offset (rad or m);
- ``base_position`` of a chain: its base moved by (dx, dy[, dz]) in the world frame (in the
  closure's plane for a planar robot), m;
- ``link_length`` of a link: the vector from its joint to the next joint (or to the chain's tip)
  longer by delta along itself, m.

The passive joints (and the platform pose) follow from the closure by Newton's method. The
kinematic residual's sensitivity to theta is the implicit derivative through the closure,
``d ee / d theta = E_theta - E_d C_d^+ C_theta`` (C the closure equations, E the end effector, d the
dependent coordinates), each partial by a forward difference of these kinematics.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .rotations import rpy_matrix

if TYPE_CHECKING:
    from .description import Description

H = 1e-7  # forward-difference step of the partial derivatives (rad or m)


@dataclass(frozen=True)
class GeoParam:
    kind: str  # encoder_offset, base_position, link_length
    group: str  # the effect instance it belongs to, e.g. "base_position[left]"
    name: str  # e.g. "base_position[left].x"
    chain: int
    joint: int = -1  # global joint index (encoder_offset); for link_length the joint whose link it is
    vec: tuple = (0.0, 0.0, 0.0)  # unit direction (base_position: world axis; link_length: the link's vector)
    slot: int = -1  # link_length: index of the next joint in the chain, or -1 for the tip
    unit: str = "m"


def _rot(axis, q):
    """Rotation matrices (N, 3, 3) about a constant unit axis by angles q (N,)."""
    a = np.asarray(axis, float)
    c, s = np.cos(q), np.sin(q)
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return (np.eye(3)[None] * c[:, None, None] + np.outer(a, a)[None] * (1 - c)[:, None, None]
            + K[None] * s[:, None, None])


def _quat_matrix(qw):
    w, x, y, z = qw.T
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                     np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
                     np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], -2)


def _quat_turn(qw, rv):
    """Quaternions (N, 4) turned by world-frame rotation vectors rv (N, 3): exp(rv/2) (x) q."""
    th = np.linalg.norm(rv, axis=1)
    c = np.cos(0.5 * th)
    sh = np.where(th > 1e-12, np.sin(0.5 * th) / np.where(th > 1e-12, th, 1.0), 0.5)
    d = np.column_stack([c, sh[:, None] * rv])
    w0, x0, y0, z0 = qw.T
    dw, dx, dy, dz = d.T
    out = np.column_stack([dw * w0 - dx * x0 - dy * y0 - dz * z0, dw * x0 + dx * w0 + dy * z0 - dz * y0,
                           dw * y0 - dx * z0 + dy * w0 + dz * x0, dw * z0 + dx * y0 - dy * x0 + dz * w0])
    return out / np.linalg.norm(out, axis=1, keepdims=True)


class Geometry:
    """Kinematics of ``desc`` with geometric corrections; ``params`` lists every correction."""

    def __init__(self, desc: Description):
        self.desc = desc
        self.slices = desc.chain_slices()
        self.n_j = desc.n_j
        self.idx_d = list(desc.idx_p)  # dependent joint coordinates (the platform pose follows)
        pf = desc.platform
        self.pf_dof = pf.dx if pf else 0
        self.free = bool(pf and pf.type == "free")
        self.n_d = len(self.idx_d) + self.pf_dof
        self.ee_dims = 3 if pf is not None or desc.closure.type != "point2d" else 2
        params = []
        for g in desc.idx_a:
            j = desc.joints[g]
            ci = next(i for i, s in enumerate(self.slices) if s.start <= g < s.stop)
            params.append(GeoParam("encoder_offset", f"encoder_offset[{j.name}]", f"encoder_offset[{j.name}]", ci,
                                   joint=g, unit="rad" if j.type == "revolute" else "m"))
        dims = desc.closure.dims if desc.closure.type == "point2d" else (0, 1, 2)
        for ci, ch in enumerate(desc.chains):
            for c in dims:
                params.append(GeoParam("base_position", f"base_position[{ch.name}]",
                                       f"base_position[{ch.name}].{'xyz'[c]}", ci, vec=tuple(np.eye(3)[c])))
        for ci, ch in enumerate(desc.chains):
            g0 = self.slices[ci].start
            for k, j in enumerate(ch.joints):
                v = np.array(ch.joints[k + 1].xyz if k + 1 < len(ch.joints) else ch.tip, float)
                if np.linalg.norm(v) > 1e-9:
                    params.append(GeoParam("link_length", f"link_length[{j.name}]", f"link_length[{j.name}]", ci,
                                           joint=g0 + k, vec=tuple(v / np.linalg.norm(v)),
                                           slot=k + 1 if k + 1 < len(ch.joints) else -1))
        self.params = params
        self.groups = list(dict.fromkeys(p.group for p in params))

    def link_lengths(self):
        """Nominal length of each link_length parameter's vector, m."""
        out = {}
        for p in self.params:
            if p.kind == "link_length":
                ch = self.desc.chains[p.chain]
                v = ch.joints[p.slot].xyz if p.slot >= 0 else ch.tip
                out[p.name] = float(np.linalg.norm(v))
        return out

    # ---- kinematics -----------------------------------------------------------------------------
    def _corr(self, theta):
        """Per chain: base offset (3,), joint-origin offsets {k: (3,)}, tip offset (3,); encoder offsets."""
        nch = len(self.desc.chains)
        base = np.zeros((nch, 3))
        xyz = [dict() for _ in range(nch)]
        tip = np.zeros((nch, 3))
        enc = np.zeros(self.n_j)
        if theta is None:
            return base, xyz, tip, enc
        for p, v in zip(self.params, theta):
            if v == 0.0:
                continue
            if p.kind == "encoder_offset":
                enc[p.joint] += v
            elif p.kind == "base_position":
                base[p.chain] += v * np.asarray(p.vec)
            elif p.slot >= 0:
                xyz[p.chain][p.slot] = xyz[p.chain].get(p.slot, 0.0) + v * np.asarray(p.vec)
            else:
                tip[p.chain] += v * np.asarray(p.vec)
        return base, xyz, tip, enc

    def chain_tip(self, i, Qc, corr, frames=None):
        """Tip (N, 3) of chain i for its joint coordinates Qc (N, n_i); ``frames``: chain_frames(i, Qc)
        if known (the rotations do not depend on the corrections, which move origins only)."""
        base, xyz, tip, _ = corr
        ch = self.desc.chains[i]
        N = Qc.shape[0]
        Rs, axes, R = self.chain_frames(i, Qc) if frames is None else frames
        ol = np.broadcast_to(np.asarray(ch.base_xyz, float) + base[i], (N, 3))
        for k, j in enumerate(ch.joints):
            x = np.asarray(j.xyz, float) + xyz[i].get(k, 0.0)
            o = ol + Rs[k] @ x
            ol = o if j.type == "revolute" else o + axes[k] * Qc[:, k:k + 1]
        return ol + R @ (np.asarray(ch.tip, float) + tip[i])

    def chain_frames(self, i, Qc, prefix=None):
        """The rotations along chain i at joint coordinates Qc (N, n_i): each joint's parent frame
        (N, 3, 3), each prismatic joint's axis in the world (N, 3) (None for a revolute one), and the
        last link's frame. ``prefix``: (frames, k), the chain's frames at coordinates equal to Qc in
        its first k joints: those are taken from it (a joint's parent frame depends on the joints
        before it only)."""
        ch = self.desc.chains[i]
        N = Qc.shape[0]
        if prefix is None:
            R = np.broadcast_to(rpy_matrix(ch.base_rpy), (N, 3, 3))
            Rs, axes, k0 = [], [], 0
        else:
            (Rs0, axes0, _), k0 = prefix
            R, Rs, axes = Rs0[k0], list(Rs0[:k0]), list(axes0[:k0])
        for k in range(k0, len(ch.joints)):
            j = ch.joints[k]
            Rs.append(R)
            Rj = R @ rpy_matrix(j.rpy) if any(j.rpy) else R
            if j.type == "revolute":
                R = Rj @ _rot(j.axis, Qc[:, k])
                axes.append(None)
            else:
                axes.append(Rj @ np.asarray(j.axis, float))
                R = Rj
        return Rs, axes, R

    def _tips(self, Q, corr, only=None):
        enc = corr[3]
        Qj = Q[:, :self.n_j] + enc
        return {i: self.chain_tip(i, Qj[:, s], corr) for i, s in enumerate(self.slices)
                if only is None or i in only}

    def closure(self, Q, corr, tips=None, attach=None):
        """Closure equations (N, n_c) and end effector (N, ee_dims); ``attach``:
        attachment_points(Q) if known (they do not depend on the corrections)."""
        d = self.desc
        tips = tips or self._tips(Q, corr)
        cl = d.closure
        if cl.type == "platform":
            p = Q[:, self.n_j:self.n_j + 3]
            ws = self.attachment_points(Q) if attach is None else attach
            rows = [tips[ci] - w for ci, w in zip(cl.chains, ws)]
            return np.concatenate(rows, axis=1), p[:, :self.ee_dims]
        dims = list(cl.dims)
        ref = tips[cl.chains[0]]
        rows = [ref[:, dims] - tips[ci][:, dims] for ci in cl.chains[1:]]
        return np.concatenate(rows, axis=1), ref[:, :self.ee_dims]

    def attachment_points(self, Q):
        """The platform's attachment points in the world (N, 3) at Q, in the closure's chain order."""
        d = self.desc
        p = Q[:, self.n_j:self.n_j + 3]
        R = _quat_matrix(Q[:, self.n_j + 3:self.n_j + 7]) if self.free else None
        ws = []
        for b, ci in enumerate(d.closure.chains):
            att = np.asarray(d.platform.attach[b], float)
            ws.append(p + (R @ att if R is not None else att))
        return ws

    def _move(self, Q, dv):
        """Q with the dependent coordinates moved by dv (N, n_d)."""
        Q = Q.copy()
        npas = len(self.idx_d)
        Q[:, self.idx_d] += dv[:, :npas]
        if self.pf_dof:
            Q[:, self.n_j:self.n_j + 3] += dv[:, npas:npas + 3]
            if self.free:
                Q[:, self.n_j + 3:self.n_j + 7] = _quat_turn(Q[:, self.n_j + 3:self.n_j + 7], dv[:, npas + 3:npas + 6])
        return Q

    def _chains_of_dep(self):
        """For each dependent coordinate the chains whose tips it moves (None: the platform)."""
        out = []
        for g in self.idx_d:
            out.append({next(i for i, s in enumerate(self.slices) if s.start <= g < s.stop)})
        out += [set()] * self.pf_dof
        return out

    def _frames_tips(self, Q, corr):
        """Every chain's frames (chain_frames) and tip at Q: ({i: frames}, {i: tip}), the tips as _tips."""
        Qj = Q[:, :self.n_j] + corr[3]
        frames = {i: self.chain_frames(i, Qj[:, s]) for i, s in enumerate(self.slices)}
        return frames, {i: self.chain_tip(i, Qj[:, s], corr, frames[i]) for i, s in enumerate(self.slices)}

    def jac_dep(self, Q, corr, tips, frames=None):
        """d(closure, ee)/d(dependent) by forward differences: (N, n_c, n_d), (N, ee, n_d). ``frames``:
        the chains' frames at Q (_frames_tips) if known: a passive joint's step then recomputes its
        chain from that joint on."""
        c0, e0 = self.closure(Q, corr, tips)
        Cd = np.zeros(c0.shape + (self.n_d,))
        Ed = np.zeros(e0.shape + (self.n_d,))
        for k, chains in enumerate(self._chains_of_dep()):
            dv = np.zeros((Q.shape[0], self.n_d))
            dv[:, k] = H
            Qp = self._move(Q, dv)
            t2 = dict(tips)
            if frames is not None and k < len(self.idx_d):
                (i,) = chains
                s = self.slices[i]
                Qc = (Qp[:, :self.n_j] + corr[3])[:, s]
                t2[i] = self.chain_tip(i, Qc, corr, self.chain_frames(i, Qc, (frames[i], self.idx_d[k] - s.start)))
            else:
                t2.update(self._tips(Qp, corr, only=chains))
            c1, e1 = self.closure(Qp, corr, t2)
            Cd[..., k] = (c1 - c0) / H
            Ed[..., k] = (e1 - e0) / H
        return c0, e0, Cd, Ed

    def solve(self, Q, theta=None, iters=8, tol=1e-12):
        """Q (N, n_q) with its dependent coordinates closing the loops for the corrections theta."""
        corr = self._corr(theta)
        for _ in range(iters):
            frames, tips = self._frames_tips(Q, corr)
            c0, _, Cd, _ = self.jac_dep(Q, corr, tips, frames)
            if np.max(np.abs(c0)) < tol:
                break
            dv = -_batched_lstsq(Cd, c0)
            Q = self._move(Q, dv)
        return Q

    def end_effector(self, Q, theta=None):
        corr = self._corr(theta)
        return self.closure(Q, corr)[1]

    def sensitivity(self, Q, theta=None):
        """d ee / d theta (N, ee_dims, n_theta) at closed configurations Q, through the closure."""
        corr = self._corr(theta)
        # the chains' rotations and the platform's attachment points at Q, computed once: only the
        # encoder offsets change the joint coordinates, the other corrections move origins
        Qj = Q[:, :self.n_j] + corr[3]
        frames, tips = self._frames_tips(Q, corr)
        attach = self.attachment_points(Q) if self.desc.closure.type == "platform" else None
        c0, e0, Cd, Ed = self.jac_dep(Q, corr, tips, frames)
        nth = len(self.params)
        Ct = np.zeros(c0.shape + (nth,))
        Et = np.zeros(e0.shape + (nth,))
        th0 = np.zeros(nth) if theta is None else np.asarray(theta, float)
        for k, p in enumerate(self.params):
            th = th0.copy()
            th[k] += H
            c2 = self._corr(th)
            t2 = dict(tips)
            if p.kind == "encoder_offset":
                t2.update(self._tips(Q, c2, only={p.chain}))
            else:
                t2[p.chain] = self.chain_tip(p.chain, Qj[:, self.slices[p.chain]], c2, frames[p.chain])
            c1, e1 = self.closure(Q, c2, t2, attach)
            Ct[..., k] = (c1 - c0) / H
            Et[..., k] = (e1 - e0) / H
        # C_d dd + C_t dt = 0  ->  dd = -C_d^+ C_t dt
        X = _batched_lstsq(Cd, Ct)
        return Et - Ed @ X


def _batched_lstsq(A, B):
    """Least-squares solutions of A_k x = B_k for stacks (N, m, n) and (N, m[, p])."""
    vec = B.ndim == A.ndim - 1
    Bm = B[..., None] if vec else B
    At = np.swapaxes(A, -1, -2)
    X = np.linalg.solve(At @ A, At @ Bm)
    return X[..., 0] if vec else X
