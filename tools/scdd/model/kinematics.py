"""Kinematics and dynamics of one serial chain, written once over a generic scalar.

Run with plain floats (``NumParams``) it evaluates; run with :class:`scdd.model.sym.Sym` inputs
(``SymParams``) it records the straight-line code the generator emits. World frame throughout.

Per chain (19, 33): ``M q'' + bias(q, q') = tau - J^T f`` with
``bias = C q' + eta + K q + D q' + friction``: K and D of the elastic joints, friction of the active
and passive ones, viscous q' + coulomb s + coulomb_asymmetry s^2 with the smoothed sign
s = q' / sqrt(q'^2 + eps^2).
"""
from __future__ import annotations

from . import sym
from .description import Chain, Description, rpy_matrix

# folded: a zero in the description is structural (not a runtime parameter)
FOLDED = ("joint_xyz", "com", "tip", "inertia_products")


class NumParams:
    """Parameter values straight from the description (floats)."""

    def __init__(self, desc: Description):
        self.desc = desc
        self.joints = desc.joints
        self.gravity = list(desc.gravity)

    def joint_xyz(self, g, c):
        return self.joints[g].xyz[c]

    def mass(self, g):
        return self.joints[g].link.mass

    def com(self, g, c):
        return self.joints[g].link.com[c]

    def inertia(self, g, c):
        return self.joints[g].link.inertia[c]

    def rotor(self, g):
        return self.joints[g].rotor_inertia

    def stiffness(self, g):
        return self.joints[g].stiffness

    def damping(self, g):
        return self.joints[g].damping

    def coulomb(self, g):
        return self.joints[g].coulomb

    def viscous(self, g):
        return self.joints[g].viscous

    def coulomb_asymmetry(self, g):
        return self.joints[g].coulomb_asymmetry

    def friction_eps(self):
        return 1e-3

    def tip(self, i, c):
        return self.desc.chains[i].tip[c]

    def tip_mass(self, i):
        return self.desc.chains[i].tip_mass

    def grav(self, c):
        return self.gravity[c]

    # platform
    def pf_mass(self):
        return self.desc.platform.mass

    def pf_com(self, c):
        return self.desc.platform.com[c]

    def pf_inertia(self, c):
        return self.desc.platform.inertia[c]

    def pf_attach(self, b, c):
        return self.desc.platform.attach[b][c]


class SymParams(NumParams):
    """Runtime parameters read from the ``params`` struct; structural zeros folded. How a joint
    ``g`` and a chain ``i`` index the struct's arrays, and where gravity comes from, are the hooks
    ``_j``, ``_ic`` and ``grav`` (ChainParams changes them for kernels shared by several chains)."""

    def __init__(self, desc: Description, tape: sym.Tape, ptr="p"):
        super().__init__(desc)
        self.t = tape
        self.ptr = ptr

    def _in(self, text):
        return self.t.input(f"{self.ptr}->{text}")

    def _j(self, g):
        return str(g)

    def _ic(self, i):
        return str(i)

    def joint_xyz(self, g, c):
        v = super().joint_xyz(g, c)
        return 0.0 if v == 0 else self._in(f"joint_xyz[{self._j(g)}][{c}]")

    def mass(self, g):
        return self._in(f"mass[{self._j(g)}]")

    def com(self, g, c):
        v = super().com(g, c)
        return 0.0 if v == 0 else self._in(f"com[{self._j(g)}][{c}]")

    def inertia(self, g, c):
        v = super().inertia(g, c)
        if c >= 3 and v == 0:
            return 0.0
        return self._in(f"inertia[{self._j(g)}][{c}]")

    def rotor(self, g):
        return self._in(f"rotor_inertia[{self._j(g)}]")

    def stiffness(self, g):
        return self._in(f"stiffness[{self._j(g)}]") if self.joints[g].role == "elastic" else 0.0

    def damping(self, g):
        return self._in(f"damping[{self._j(g)}]") if self.joints[g].role == "elastic" else 0.0

    def coulomb(self, g):
        return self._in(f"coulomb[{self._j(g)}]")

    def viscous(self, g):
        return self._in(f"viscous[{self._j(g)}]")

    def coulomb_asymmetry(self, g):
        return self._in(f"coulomb_asymmetry[{self._j(g)}]")

    def friction_eps(self):
        return self._in("friction_eps")

    def tip(self, i, c):
        v = super().tip(i, c)
        return 0.0 if v == 0 else self._in(f"tip[{self._ic(i)}][{c}]")

    def tip_mass(self, i):
        return self._in(f"tip_mass[{self._ic(i)}]")

    def grav(self, c):
        return self._in(f"gravity[{c}]")

    def pf_mass(self):
        return self._in("platform_mass")

    def pf_com(self, c):
        return 0.0 if super().pf_com(c) == 0 else self._in(f"platform_com[{c}]")

    def pf_inertia(self, c):
        if c >= 3 and super().pf_inertia(c) == 0:
            return 0.0
        return self._in(f"platform_inertia[{c}]")

    def pf_attach(self, b, c):
        return 0.0 if super().pf_attach(b, c) == 0 else self._in(f"platform_attach[{b}][{c}]")


# --- 3-vectors and 3x3 matrices as lists -------------------------------------------------

def vadd(a, b):
    return [a[0] + b[0], a[1] + b[1], a[2] + b[2]]


def vsub(a, b):
    return [a[0] - b[0], a[1] - b[1], a[2] - b[2]]


def vscale(a, s):
    return [a[0] * s, a[1] * s, a[2] * s]


def dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def cross(a, b):
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def mv(R, v):
    return [R[r][0] * v[0] + R[r][1] * v[1] + R[r][2] * v[2] for r in range(3)]


def mm(A, B):
    return [[A[r][0] * B[0][c] + A[r][1] * B[1][c] + A[r][2] * B[2][c] for c in range(3)] for r in range(3)]


def mmT(A, B):
    """A B^T"""
    return [[A[r][0] * B[c][0] + A[r][1] * B[c][1] + A[r][2] * B[c][2] for c in range(3)] for r in range(3)]


def rot_axis(axis, q):
    """Rotation by angle q about a constant unit axis (Rodrigues), folded for coordinate axes."""
    c, s = sym.cos(q), sym.sin(q)
    ax = [float(a) for a in axis]
    for i in range(3):
        if abs(abs(ax[i]) - 1.0) < 1e-15:
            sg = 1.0 if ax[i] > 0 else -1.0
            j, k = (i + 1) % 3, (i + 2) % 3
            R = [[0.0] * 3 for _ in range(3)]
            R[i][i] = 1.0
            R[j][j] = c
            R[k][k] = c
            R[k][j] = s * sg
            R[j][k] = -(s * sg)
            return R
    x, y, z = ax
    C = 1 - c
    return [[c + x * x * C, x * y * C - z * s, x * z * C + y * s],
            [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
            [z * x * C - y * s, z * y * C + x * s, c + z * z * C]]


def _const_mat(R):
    return [[float(R[r][c]) for c in range(3)] for r in range(3)]


class ChainParams(SymParams):
    """The parameters of a kernel shared by chains of the same structure: joint ``g`` of chain ``i``
    is read at the runtime joint offset ``o`` (``p->mass[o + 1]``), the chain's own entries at
    ``ic``, and gravity in the chain's base frame from the argument ``gb``. Structural zeros are
    those of chain ``i``, which a class shares with every member (``chain_classes``)."""

    def __init__(self, desc: Description, tape: sym.Tape, i: int, ptr="p"):
        super().__init__(desc, tape, ptr)
        self.g0 = desc.chain_slices()[i].start

    def _j(self, g):
        return "o" if g == self.g0 else f"o + {g - self.g0}"

    def _ic(self, i):
        return "ic"

    def grav(self, c):
        return self.t.input(f"gb[{c}]")


def structure_key(desc: Description, i: int):
    """What a chain's generated kernels depend on besides its base placement and parameter
    values: joint types, roles, axes and orientations, the structural zeros of the folded
    parameters, link presence. Chains with equal keys can share one kernel."""
    ch = desc.chains[i]
    z = lambda v: tuple(x == 0 for x in v)  # noqa: E731
    joints = tuple((j.type, j.role, tuple(j.axis), tuple(j.rpy), z(j.xyz), j.link is not None,
                    z(j.link.com) if j.link else (), z(j.link.inertia[3:]) if j.link else ()) for j in ch.joints)
    return joints, z(ch.tip)


def chain_classes(desc: Description) -> list:
    """Chains grouped by structure_key, in order of their first member: [[i, ...], ...]."""
    classes: dict = {}
    for i in range(len(desc.chains)):
        classes.setdefault(structure_key(desc, i), []).append(i)
    return list(classes.values())


class ChainModel:
    """Chain ``i`` of a description; ``g0`` its first global joint index. ``base_frame``: positions
    and axes in the chain's base frame (the kernels shared by a class of chains) instead of the
    world frame."""

    def __init__(self, desc: Description, i: int, P, base_frame: bool = False):
        self.desc = desc
        self.i = i
        self.chain: Chain = desc.chains[i]
        self.n = len(self.chain.joints)
        self.g0 = desc.chain_slices()[i].start
        self.P = P
        self.base_frame = base_frame

    # --- positions ---
    def fk(self, q):
        """Joint origins o, axes a (world), link rotations R, link origins ol, coms c, tip."""
        ch, P = self.chain, self.P
        if self.base_frame:
            R = _const_mat(rpy_matrix((0.0, 0.0, 0.0)))
            ol = [0.0, 0.0, 0.0]
        else:
            R = _const_mat(rpy_matrix(ch.base_rpy))
            ol = [float(x) for x in ch.base_xyz]
        out = dict(o=[], a=[], R=[], ol=[], c=[])
        for k, j in enumerate(ch.joints):
            g = self.g0 + k
            xyz = [P.joint_xyz(g, c) for c in range(3)]
            o = vadd(ol, mv(R, xyz))
            Rj = mm(R, _const_mat(rpy_matrix(j.rpy))) if any(j.rpy) else R
            a = mv(Rj, list(j.axis))
            if j.type == "revolute":
                R = mm(Rj, rot_axis(j.axis, q[k]))
                ol = o
            else:
                R = Rj
                ol = vadd(o, vscale(a, q[k]))
            out["o"].append(o)
            out["a"].append(a)
            out["R"].append(R)
            out["ol"].append(ol)
            if j.link is not None:
                out["c"].append(vadd(ol, mv(R, [P.com(g, c) for c in range(3)])))
            else:
                out["c"].append(None)
        out["tip"] = vadd(ol, mv(R, [P.tip(self.i, c) for c in range(3)]))
        return out

    def jac_point(self, fk, point, upto):
        """Jv (3 x n) and Jw (3 x n) of a point fixed to link ``upto``."""
        Jv = [[0.0] * self.n for _ in range(3)]
        Jw = [[0.0] * self.n for _ in range(3)]
        for k in range(upto + 1):
            a = fk["a"][k]
            if self.chain.joints[k].type == "revolute":
                col = cross(a, vsub(point, fk["o"][k]))
                for r in range(3):
                    Jv[r][k] = col[r]
                    Jw[r][k] = a[r]
            else:
                for r in range(3):
                    Jv[r][k] = a[r]
        return Jv, Jw

    def inertia_world(self, fk, k):
        g, P = self.g0 + k, self.P
        ixx, iyy, izz, ixy, ixz, iyz = (P.inertia(g, c) for c in range(6))
        I = [[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]]
        R = fk["R"][k]
        return mmT(mm(R, I), R)

    # --- mass matrix: composite rigid bodies (CRBA) in world coordinates, O(n^2) ---
    def mass_matrix(self, q, fk=None):
        """M by the composite-rigid-body algorithm: spatial inertias about the world origin
        (angular part first), summed from the tip to the base; M_ij = S_j . (I^c_i S_i), j <= i."""
        fk = fk or self.fk(q)
        n, P = self.n, self.P

        def body(m, c, Ic):
            # I_O = [[Ic - m [c]x^2, m [c]x], [-m [c]x, m 1]]
            S = skew(c)
            SS = mm(S, S)
            I6 = [[0.0] * 6 for _ in range(6)]
            for r in range(3):
                for k in range(3):
                    I6[r][k] = (Ic[r][k] if Ic is not None else 0.0) - m * SS[r][k]
                    I6[r][3 + k] = m * S[r][k]
                    I6[3 + r][k] = -m * S[r][k]
                I6[3 + r][3 + r] = m
            return I6

        def add6(A, B):
            return [[A[r][k] + B[r][k] for k in range(6)] for r in range(6)]

        def axis6(k):
            a, o = fk["a"][k], fk["o"][k]
            if self.chain.joints[k].type == "revolute":
                return a + cross(o, a)
            return [0.0, 0.0, 0.0] + a

        comp = body(P.tip_mass(self.i), fk["tip"], None)
        M = [[0.0] * n for _ in range(n)]
        S6 = [axis6(k) for k in range(n)]
        for k in range(n - 1, -1, -1):
            if self.chain.joints[k].link is not None:
                comp = add6(comp, body(P.mass(self.g0 + k), fk["c"][k], self.inertia_world(fk, k)))
            F = [sum(comp[r][c] * S6[k][c] for c in range(6)) for r in range(6)]
            for j in range(k + 1):
                v = sum(S6[j][r] * F[r] for r in range(6))
                M[k][j] = v
                M[j][k] = v
            M[k][k] = M[k][k] + P.rotor(self.g0 + k)
        return M

    # --- articulated-body sweeps (ABA without velocities): M^-1 in O(n), M never formed ---
    def _axis6(self, fk, k):
        a, o = fk["a"][k], fk["o"][k]
        if self.chain.joints[k].type == "revolute":
            return a + cross(o, a)
        return [0.0, 0.0, 0.0] + a

    def _body6_upper(self, m, c, Ic):
        """The spatial inertia of a body about the world origin (angular part first), as the
        mass_matrix's body(), built from its upper triangle (entries [r][k], r <= k; the lower ones
        are the same values): I_O = [[Ic - m [c]x^2, m [c]x], [m [c]x^T, m 1]]."""
        S = skew(c)
        SS = mm(S, S)
        I6 = [[0.0] * 6 for _ in range(6)]
        for r in range(3):
            for k in range(r, 3):
                I6[r][k] = (Ic[r][k] if Ic is not None else 0.0) - m * SS[r][k]
            for k in range(3):
                I6[r][3 + k] = m * S[r][k]
            I6[3 + r][3 + r] = m
        for r in range(6):
            for k in range(r):
                I6[r][k] = I6[k][r]
        return I6

    def articulated(self, fk, rhs, wrenches=()):
        """The articulated-body factorization of M (Featherstone's ABA with zero velocity and
        gravity, in world Plucker coordinates about the origin, so that no spatial transforms
        appear): from the tip to the base, I^A_k (the articulated inertia of bodies k..n-1),
        U_k = I^A_k S_k, D_k = S_k^T U_k + rotor_k, I^A_{k-1} = I_{k-1} + I^A_k - U_k U_k^T / D_k.
        This is M = F D F^T with F unit upper triangular; every column b of ``rhs`` (length n
        each) is swept, u_k = b_k - S_k^T p_k, p_{k-1} = p_k + U_k u_k / D_k: u = F^-1 b. Then
        b^T M^-1 c = sum_k u_k(b) u_k(c) / D_k, and M^-1 b is the base-to-tip sweep of
        articulated_forward. A column given as a wrench W on the last link (6 entries about the
        origin, moment first: b = J_W^T W, e.g. a unit tip force) is swept as P_k = W - p_k,
        u_k = S_k^T P_k, P_{k-1} = P_k - U_k u_k / D_k: the same u without forming b, one
        operation per joint fewer. Returns (S, U, 1/D, [u per column of rhs, then per wrench])."""
        n, P = self.n, self.P
        S6 = [self._axis6(fk, k) for k in range(n)]
        IA = self._body6_upper(P.tip_mass(self.i), fk["tip"], None)
        rhs = list(rhs)
        nr = len(rhs)
        pk = [[0.0] * 6 for _ in rhs] + [list(w) for w in wrenches]
        rhs += [None] * len(wrenches)
        U, iD = [None] * n, [None] * n
        us = [[None] * n for _ in rhs]
        for k in range(n - 1, -1, -1):
            if self.chain.joints[k].link is not None:
                B = self._body6_upper(P.mass(self.g0 + k), fk["c"][k], self.inertia_world(fk, k))
                IA = [[IA[r][c] + B[r][c] if c >= r else None for c in range(6)] for r in range(6)]
                for r in range(6):
                    for c in range(r):
                        IA[r][c] = IA[c][r]
            S = S6[k]
            Uk = [sum(IA[r][c] * S[c] for c in range(6)) for r in range(6)]
            D = sum(S[r] * Uk[r] for r in range(6)) + P.rotor(self.g0 + k)
            invD = 1.0 / D
            U[k], iD[k] = Uk, invD
            for j, b in enumerate(rhs):
                if j < nr:
                    u = b[k] - sum(S[r] * pk[j][r] for r in range(6))
                else:
                    u = sum(S[r] * pk[j][r] for r in range(6))
                us[j][k] = u
                if k > 0:
                    w = u * invD
                    pk[j] = [pk[j][r] + Uk[r] * w if j < nr else pk[j][r] - Uk[r] * w for r in range(6)]
            if k > 0:
                W = [Uk[r] * invD for r in range(6)]
                IA = [[IA[r][c] - Uk[r] * W[c] if c >= r else None for c in range(6)] for r in range(6)]
                for r in range(6):
                    for c in range(r):
                        IA[r][c] = IA[c][r]
        return S6, U, iD, us

    @staticmethod
    def articulated_forward(S6, U, iD, u):
        """M^-1 b from the sweep u = F^-1 b of ``articulated``: from the base to the tip,
        qdd_k = (u_k - U_k^T a) / D_k, a += S_k qdd_k (a the spatial acceleration of link k)."""
        n = len(u)
        a = [0.0] * 6
        qdd = [None] * n
        for k in range(n):
            x = (u[k] - sum(U[k][r] * a[r] for r in range(6))) * iD[k]
            qdd[k] = x
            if k < n - 1:
                a = [a[r] + S6[k][r] * x for r in range(6)]
        return qdd

    # --- mass matrix (Jacobian form), kept as an independent check of the CRBA ---
    def mass_matrix_jacobian(self, q, fk=None):
        fk = fk or self.fk(q)
        n, P = self.n, self.P
        M = [[0.0] * n for _ in range(n)]

        def add_body(m, Jv, Jw, Iw):
            for r in range(n):
                for c in range(r + 1):
                    v = 0.0
                    for x in range(3):
                        v = v + Jv[x][r] * Jv[x][c]
                    v = v * m
                    if Iw is not None:
                        for x in range(3):
                            for y in range(3):
                                v = v + Jw[x][r] * Iw[x][y] * Jw[y][c]
                    M[r][c] = M[r][c] + v

        for k, j in enumerate(self.chain.joints):
            if j.link is None:
                continue
            Jv, Jw = self.jac_point(fk, fk["c"][k], k)
            add_body(P.mass(self.g0 + k), Jv, Jw, self.inertia_world(fk, k))
        Jv, _ = self.jac_point(fk, fk["tip"], n - 1)
        add_body(P.tip_mass(self.i), Jv, None, None)
        for k in range(n):
            M[k][k] = M[k][k] + P.rotor(self.g0 + k)
        for r in range(n):
            for c in range(r + 1, n):
                M[r][c] = M[c][r]
        return M

    # --- recursive Newton-Euler: accelerations forward, forces backward ---
    def rnea(self, q, qd, qdd, gravity=True, fk=None, elastic=True):
        """Joint forces for (q, q', q''): M q'' + bias. Also the tip acceleration."""
        fk = fk or self.fk(q)
        P, ch, n = self.P, self.chain, self.n
        w = [0.0, 0.0, 0.0]
        al = [0.0, 0.0, 0.0]
        acc_o = [0.0, 0.0, 0.0]  # acceleration of the current link origin
        prev_ol = fk["o"][0]
        g = [P.grav(c) for c in range(3)] if gravity else [0.0, 0.0, 0.0]
        F, N, ws = [], [], []
        for k, j in enumerate(ch.joints):
            a = fk["a"][k]
            r = vsub(fk["o"][k], prev_ol)
            # joint origin k moves with the previous link
            acc_j = vadd(vadd(acc_o, cross(al, r)), cross(w, cross(w, r)))
            if j.type == "revolute":
                w_new = vadd(w, vscale(a, qd[k]))
                al = vadd(vadd(al, cross(w, vscale(a, qd[k]))), vscale(a, qdd[k]))
                w = w_new
                acc_o = acc_j
            else:
                # the offset a q turns with the previous link and changes length at the rate qd
                rel_v = vscale(a, qd[k])
                acc_o = vadd(vadd(vadd(acc_j, vscale(a, qdd[k])), vscale(cross(w, rel_v), 2.0)),
                             vadd(cross(al, vscale(a, q[k])), cross(w, cross(w, vscale(a, q[k])))))
            prev_ol = fk["ol"][k]
            ws.append(w)
            if j.link is None:
                F.append(None)
                N.append(None)
                continue
            rc = vsub(fk["c"][k], fk["ol"][k])
            acc_c = vadd(vadd(acc_o, cross(al, rc)), cross(w, cross(w, rc)))
            m = P.mass(self.g0 + k)
            F.append(vscale(vsub(acc_c, g), m))
            Iw = self.inertia_world(fk, k)
            N.append(vadd(mv(Iw, al), cross(w, mv(Iw, w))))
        rt = vsub(fk["tip"], fk["ol"][n - 1])
        acc_tip = vadd(vadd(acc_o, cross(al, rt)), cross(w, cross(w, rt)))
        mt = P.tip_mass(self.i)
        Ft = vscale(vsub(acc_tip, g), mt)
        # backward: resultant force and moment about joint origin k of everything beyond joint k
        Fs = Ft
        Ms = cross(vsub(fk["tip"], fk["o"][n - 1]), Ft)
        tau = [0.0] * n
        for k in range(n - 1, -1, -1):
            if k < n - 1:
                Ms = vadd(Ms, cross(vsub(fk["o"][k + 1], fk["o"][k]), Fs))
            if F[k] is not None:
                Fs = vadd(Fs, F[k])
                Ms = vadd(Ms, vadd(N[k], cross(vsub(fk["c"][k], fk["o"][k]), F[k])))
            j = ch.joints[k]
            if j.type == "revolute":
                t = dot(fk["a"][k], Ms)
            else:
                t = dot(fk["a"][k], Fs)
            gk = self.g0 + k
            t = t + P.rotor(gk) * qdd[k]
            if elastic:
                t = t + P.stiffness(gk) * q[k] + P.damping(gk) * qd[k]
            # friction of an active or passive joint (a bearing, a drive): viscous qd + coulomb s +
            # coulomb_asymmetry s^2, s = qd / sqrt(qd^2 + eps^2) the smoothed sign (the Coulomb level is
            # coulomb + asymmetry forward, coulomb - asymmetry back); written s (coulomb + asymmetry s):
            # one multiplication and one addition per joint more than the symmetric term coulomb s.
            # An elastic joint is a lumped spring of a link, not a bearing: its losses are its damping
            # (the description rejects friction on it), and its deflection costs no square root
            if j.role != "elastic":
                s = qd[k] / sym.sqrt(qd[k] * qd[k] + P.friction_eps() * P.friction_eps())
                t = t + P.viscous(gk) * qd[k] + s * (P.coulomb(gk) + P.coulomb_asymmetry(gk) * s)
            tau[k] = t
        return tau, acc_tip

    def bias(self, q, qd, fk=None):
        tau, acc_tip = self.rnea(q, qd, [0.0] * self.n, fk=fk)
        return tau, acc_tip  # acc_tip with q''=0 is Jdot q'

    # --- Coriolis matrix with M' - 2C skew-symmetric (for the property check) ---
    def coriolis(self, q, qd):
        fk = self.fk(q)
        n, P = self.n, self.P
        vel = self._velocities(fk, qd)
        C = [[0.0] * n for _ in range(n)]

        def jdot(point, pvel, upto):
            Jv = [[0.0] * n for _ in range(3)]
            Jw = [[0.0] * n for _ in range(3)]
            for k in range(upto + 1):
                a = fk["a"][k]
                adot = cross(vel["w_frame"][k], a)
                if self.chain.joints[k].type == "revolute":
                    col = vadd(cross(adot, vsub(point, fk["o"][k])), cross(a, vsub(pvel, vel["v_o"][k])))
                    for r in range(3):
                        Jv[r][k] = col[r]
                        Jw[r][k] = adot[r]
                else:
                    for r in range(3):
                        Jv[r][k] = adot[r]
            return Jv, Jw

        def add(m, Jv, Jw, Jvd, Jwd, Iw, w):
            for r in range(n):
                for c in range(n):
                    v = 0.0
                    for x in range(3):
                        v = v + Jv[x][r] * Jvd[x][c]
                    v = v * m
                    if Iw is not None:
                        wx = [[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]]
                        SI = mm(wx, Iw)
                        for x in range(3):
                            for y in range(3):
                                v = v + Jw[x][r] * Iw[x][y] * Jwd[y][c] + Jw[x][r] * SI[x][y] * Jw[y][c]
                    C[r][c] = C[r][c] + v

        for k, j in enumerate(self.chain.joints):
            if j.link is None:
                continue
            Jv, Jw = self.jac_point(fk, fk["c"][k], k)
            pv = [sum(Jv[r][c] * qd[c] for c in range(n)) for r in range(3)]
            Jvd, Jwd = jdot(fk["c"][k], pv, k)
            add(P.mass(self.g0 + k), Jv, Jw, Jvd, Jwd, self.inertia_world(fk, k), vel["w"][k])
        Jv, _ = self.jac_point(fk, fk["tip"], n - 1)
        pv = [sum(Jv[r][c] * qd[c] for c in range(n)) for r in range(3)]
        Jvd, _ = jdot(fk["tip"], pv, n - 1)
        add(P.tip_mass(self.i), Jv, None, Jvd, None, None, None)
        return C

    def _velocities(self, fk, qd):
        """Angular velocity of each link, of the frame carrying each joint axis, and the velocity
        of each joint origin."""
        n = self.n
        w = [0.0, 0.0, 0.0]
        out = dict(w=[], w_frame=[], v_o=[])
        for k in range(n):
            J, Jw = self.jac_point(fk, fk["o"][k], k - 1) if k > 0 else ([[0.0] * n] * 3, None)
            out["v_o"].append([sum(J[r][c] * qd[c] for c in range(n)) for r in range(3)])
            out["w_frame"].append(w)
            if self.chain.joints[k].type == "revolute":
                w = vadd(w, vscale(fk["a"][k], qd[k]))
            out["w"].append(w)
        return out

    # --- energy ---
    def energy(self, q, qd):
        """Kinetic and potential (gravity + springs) energy of the chain."""
        fk = self.fk(q)
        n, P = self.n, self.P
        vel = self._velocities(fk, qd)
        T, V = 0.0, 0.0
        g = [P.grav(c) for c in range(3)]
        for k, j in enumerate(self.chain.joints):
            gk = self.g0 + k
            T = T + 0.5 * P.rotor(gk) * qd[k] * qd[k]
            V = V + 0.5 * P.stiffness(gk) * q[k] * q[k]
            if j.link is None:
                continue
            Jv, _ = self.jac_point(fk, fk["c"][k], k)
            v = [sum(Jv[r][c] * qd[c] for c in range(n)) for r in range(3)]
            m = P.mass(gk)
            w = vel["w"][k]
            T = T + 0.5 * m * dot(v, v) + 0.5 * dot(w, mv(self.inertia_world(fk, k), w))
            V = V - m * dot(g, fk["c"][k])
        Jv, _ = self.jac_point(fk, fk["tip"], n - 1)
        v = [sum(Jv[r][c] * qd[c] for c in range(n)) for r in range(3)]
        mt = P.tip_mass(self.i)
        T = T + 0.5 * mt * dot(v, v)
        V = V - mt * dot(g, fk["tip"])
        return T, V


def skew(r):
    return [[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]]


def quat_matrix(w, x, y, z):
    """Rotation matrix of the quaternion (w, x, y, z), normalized on the fly (so that RK4 stages,
    which leave the unit sphere by O(h^5), still give a rotation)."""
    n = w * w + x * x + y * y + z * z
    s = 2.0 / n
    return [[1.0 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y)],
            [s * (x * y + w * z), 1.0 - s * (x * x + z * z), s * (y * z - w * x)],
            [s * (x * z - w * y), s * (y * z + w * x), 1.0 - s * (x * x + y * y)]]


class PlatformModel:
    """The moving platform: pose (position, and quaternion w x y z for a free platform), twist
    nu = (v, w) of its frame origin in world coordinates. Chain b's tip is joined to the
    attachment point r_b = R a_b: its velocity is A_b nu with A_b = [I, -[r_b]x]."""

    def __init__(self, desc: Description, P):
        self.desc = desc
        self.pf = desc.platform
        self.P = P
        self.dx = self.pf.dx
        self.free = self.pf.type == "free"

    def rotation(self, x):
        if self.free:
            return quat_matrix(*x[3:7])
        return [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]

    def attachments(self, x):
        """World attachment points and their lever arms r_b (world), one per closure block."""
        R = self.rotation(x)
        p = list(x[:3])
        out = []
        for b in range(len(self.pf.attach)):
            r = mv(R, [self.P.pf_attach(b, c) for c in range(3)])
            out.append((vadd(p, r), r))
        return out

    def A(self, r):
        """3 x dx map from the twist to the attachment velocity."""
        rows = [[1.0 if c == k else 0.0 for c in range(3)] for k in range(3)]
        if self.free:
            S = skew(r)
            for k in range(3):
                rows[k] += [-S[k][0], -S[k][1], -S[k][2]]
        return rows

    def adot_nu(self, r, nu):
        """Adot nu: the attachment acceleration when the twist rate is zero, w x (w x r)."""
        if not self.free:
            return [0.0, 0.0, 0.0]
        w = list(nu[3:6])
        return cross(w, cross(w, r))

    def dynamics(self, x, nu):
        """M_x (dx x dx) and bias b_x with M_x nudot + b_x = sum_b A_b^T f_b (chain forces)."""
        P = self.P
        m = P.pf_mass()
        g = [P.grav(c) for c in range(3)]
        R = self.rotation(x)
        rc = mv(R, [P.pf_com(c) for c in range(3)])
        if not self.free:
            M = [[m if r == c else 0.0 for c in range(3)] for r in range(3)]
            return M, [-m * g[c] for c in range(3)]
        ixx, iyy, izz, ixy, ixz, iyz = (P.pf_inertia(c) for c in range(6))
        Iw = mmT(mm(R, [[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]]), R)
        S = skew(rc)
        SS = mm(S, S)
        M = [[0.0] * 6 for _ in range(6)]
        for r in range(3):
            M[r][r] = m
            for c in range(3):
                M[r][3 + c] = -m * S[r][c]
                M[3 + r][c] = m * S[r][c]
                M[3 + r][3 + c] = Iw[r][c] - m * SS[r][c]
        w = list(nu[3:6])
        cen = vscale(cross(w, cross(w, rc)), m)  # m w x (w x r_c)
        lin = vsub(cen, vscale(g, m))
        ang = vadd(cross(rc, lin), cross(w, mv(Iw, w)))
        return M, lin + ang

    def energy(self, x, nu):
        P = self.P
        m = P.pf_mass()
        g = [P.grav(c) for c in range(3)]
        R = self.rotation(x)
        rc = mv(R, [P.pf_com(c) for c in range(3)])
        v = list(nu[:3])
        T = 0.0
        if self.free:
            w = list(nu[3:6])
            vc = vadd(v, cross(w, rc))
            ixx, iyy, izz, ixy, ixz, iyz = (P.pf_inertia(c) for c in range(6))
            Iw = mmT(mm(R, [[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]]), R)
            T = 0.5 * m * dot(vc, vc) + 0.5 * dot(w, mv(Iw, w))
        else:
            T = 0.5 * m * dot(v, v)
        V = -m * dot(g, vadd(list(x[:3]), rc))
        return T, V
