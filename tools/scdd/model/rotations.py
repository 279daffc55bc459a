"""Rotations: roll-pitch-yaw angles, matrices and quaternions (numpy), shared by the
description, its geometry, the importers and the peers' models."""
from __future__ import annotations

import math
import sys

import numpy as np


def _cos_sin(a):
    """cos and sin of an angle, exact (0 and +-1) at the doubles nearest a multiple of pi/2: a
    placement turned by pi then has the zeros the generated code folds away, where libm gives
    1.2e-16 for sin(pi) and every product with it would stay in the kernels."""
    k = round(a / (math.pi / 2))
    if abs(a - k * (math.pi / 2)) <= 4 * sys.float_info.epsilon * max(1.0, abs(a)):
        return ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))[k % 4]
    return math.cos(a), math.sin(a)


def rpy_matrix(rpy):
    """The rotation matrix of roll, pitch, yaw (x, then y, then z, fixed axes): Rz(y) Ry(p) Rx(r)."""
    r, p, y = rpy
    (cr, sr), (cp, sp), (cy, sy) = _cos_sin(r), _cos_sin(p), _cos_sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def matrix_rpy(R):
    """Roll, pitch, yaw of a rotation matrix (the inverse of rpy_matrix away from pitch +-pi/2)."""
    p = -math.asin(max(-1.0, min(1.0, R[2, 0])))
    r = math.atan2(R[2, 1], R[2, 2])
    y = math.atan2(R[1, 0], R[0, 0])
    return np.array([r, p, y])


def quat_wxyz(R):
    """The unit quaternion (w, x, y, z) of a rotation matrix."""
    w = np.sqrt(max(0.0, 1.0 + R[0, 0] + R[1, 1] + R[2, 2])) / 2
    x = np.sqrt(max(0.0, 1.0 + R[0, 0] - R[1, 1] - R[2, 2])) / 2
    y = np.sqrt(max(0.0, 1.0 - R[0, 0] + R[1, 1] - R[2, 2])) / 2
    z = np.sqrt(max(0.0, 1.0 - R[0, 0] - R[1, 1] + R[2, 2])) / 2
    x = np.copysign(x, R[2, 1] - R[1, 2])
    y = np.copysign(y, R[0, 2] - R[2, 0])
    z = np.copysign(z, R[1, 0] - R[0, 1])
    return np.array([w, x, y, z])
