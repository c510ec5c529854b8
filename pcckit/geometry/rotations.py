"""Rotation matrices and unit quaternions (w, x, y, z), rotation and vector angles, IMU mountings:
numeric (numpy), vectorised."""

from __future__ import annotations

import math

import numpy as np


def quaternion_to_rotation(q) -> np.ndarray:
    """Rotation matrix of a quaternion (w, x, y, z); non-unit quaternions are normalised. The
    operations of `quaternions_to_rotations`, in their order, in scalar arithmetic (equal bit for
    bit, a tenth of the time for one quaternion)."""
    w, x, y, z = np.asarray(q, dtype=float).reshape(4).tolist()
    n = math.sqrt(((w * w + x * x) + y * y) + z * z)
    if not math.isfinite(n) or n < 1e-12:
        raise ValueError("quaternion has zero length")
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def quaternions_to_rotations(q: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotation matrices of (N, 4) quaternions (w, x, y, z), normalised. The C runtime's
    pcc_quaternions_to_rotations does these operations in this order (equal bit for bit)."""
    q = np.asarray(q, dtype=float)
    n = np.sqrt(((q[:, 0] * q[:, 0] + q[:, 1] * q[:, 1]) + q[:, 2] * q[:, 2]) + q[:, 3] * q[:, 3])
    w, x, y, z = (q / n[:, None]).T
    R = np.empty((len(q), 3, 3))
    R[:, 0, 0] = 1 - 2 * (y * y + z * z)
    R[:, 0, 1] = 2 * (x * y - w * z)
    R[:, 0, 2] = 2 * (x * z + w * y)
    R[:, 1, 0] = 2 * (x * y + w * z)
    R[:, 1, 1] = 1 - 2 * (x * x + z * z)
    R[:, 1, 2] = 2 * (y * z - w * x)
    R[:, 2, 0] = 2 * (x * z - w * y)
    R[:, 2, 1] = 2 * (y * z + w * x)
    R[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def rotation_to_quaternion(R) -> np.ndarray:
    """Unit quaternion (w, x, y, z) with w >= 0 of a rotation matrix (Shepperd's method, as
    `rotations_to_quaternions` takes it, in scalar arithmetic: a tenth of the vectorised form's
    time for one matrix)."""
    (a, b, c), (d, e, f), (g, h, i) = np.asarray(R, dtype=float).reshape(3, 3).tolist()
    tr = a + e + i
    k = max(range(4), key=(tr, a, e, i).__getitem__)  # the first of the largest, as argmax
    if k == 0:
        s = 2 * math.sqrt(max(1 + tr, 0.0))
        q = (s / 4, (h - f) / s, (c - g) / s, (d - b) / s)
    elif k == 1:
        s = 2 * math.sqrt(max(1 + a - e - i, 0.0))
        q = ((h - f) / s, s / 4, (b + d) / s, (c + g) / s)
    elif k == 2:
        s = 2 * math.sqrt(max(1 - a + e - i, 0.0))
        q = ((c - g) / s, (b + d) / s, s / 4, (f + h) / s)
    else:
        s = 2 * math.sqrt(max(1 - a - e + i, 0.0))
        q = ((d - b) / s, (c + g) / s, (f + h) / s, s / 4)
    norm = math.sqrt(sum(x * x for x in q))
    sign = 1.0 if q[0] / norm >= 0 else -1.0
    return np.array([sign * x / norm for x in q])


def rotations_to_quaternions(R: np.ndarray) -> np.ndarray:
    """(N, 4) unit quaternions (w >= 0) of (N, 3, 3) rotations, Shepperd's method (the largest of
    the trace and the diagonal picks the stable formula), vectorised."""
    R = np.asarray(R, dtype=float).reshape(-1, 3, 3)
    tr = R[:, 0, 0] + R[:, 1, 1] + R[:, 2, 2]
    k = np.argmax(np.stack([tr, R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]], axis=1), axis=1)
    d21, d02, d10 = R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]
    s01, s02, s12 = R[:, 0, 1] + R[:, 1, 0], R[:, 0, 2] + R[:, 2, 0], R[:, 1, 2] + R[:, 2, 1]
    with np.errstate(invalid="ignore", divide="ignore"):
        s = 2 * np.sqrt(np.maximum(np.select(
            [k == 0, k == 1, k == 2],
            [1 + tr, 1 + R[:, 0, 0] - R[:, 1, 1] - R[:, 2, 2], 1 - R[:, 0, 0] + R[:, 1, 1] - R[:, 2, 2]],
            1 - R[:, 0, 0] - R[:, 1, 1] + R[:, 2, 2]), 0.0))
        q = np.select([(k == 0)[:, None], (k == 1)[:, None], (k == 2)[:, None]], [
            np.stack([s / 4, d21 / s, d02 / s, d10 / s], axis=1),
            np.stack([d21 / s, s / 4, s01 / s, s02 / s], axis=1),
            np.stack([d02 / s, s01 / s, s / 4, s12 / s], axis=1)],
            np.stack([d10 / s, s02 / s, s12 / s, s / 4], axis=1))
    q = q / np.sqrt(np.sum(q * q, axis=1))[:, None]
    return np.where(q[:, :1] >= 0, q, -q)


def rotation_angle_between(Ra, Rb) -> float:
    """Angle (rad) of Ra^T Rb, accurate for small angles: |Ra - Rb|_F = 2 sqrt(2) sin(angle/2)."""
    return float(rotation_angles(np.asarray(Ra, float).reshape(1, 3, 3), np.asarray(Rb, float).reshape(1, 3, 3))[0])


def rotation_angles(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    """Angles of Ra_k^T Rb_k for (N, 3, 3) stacks (as rotation_angle_between)."""
    d = np.sqrt(np.sum((Ra - Rb).reshape(len(Ra), 9) ** 2, axis=1)) / (2 * math.sqrt(2))
    return 2 * np.arcsin(np.minimum(1.0, d))


def vector_angle(a, b) -> float:
    """Angle (rad) between two vectors, accurate for small angles."""
    a = np.asarray(a, float) / np.linalg.norm(a)
    b = np.asarray(b, float) / np.linalg.norm(b)
    return 2 * math.atan2(np.linalg.norm(a - b), np.linalg.norm(a + b))


def mounting_matrices(model) -> np.ndarray:
    """A model's IMU mounting rotations (N, 3, 3) (`RobotModel.imu_mountings`)."""
    return np.array(model.imu_mountings, float).reshape(-1, 3, 3)


# ---- builders shared by the numeric and the symbolic code -----------------------------------------
# Each takes numbers (floats or numpy arrays, any leading shape: results (..., 3, 3)) or CasADi
# symbols (results 3 x 3 CasADi matrices), and writes the same entries in the same order for both,
# so that a numeric model constant and a generated expression cannot disagree.


def _symbolic(*xs) -> bool:
    return any(type(x).__module__.split(".")[0] == "casadi" for x in xs)


def _trig(*xs):
    """(cos, sin) for these inputs: CasADi's for symbols, math's for plain numbers (as the model
    file's constants always were), numpy's for arrays."""
    if _symbolic(*xs):
        import casadi as ca

        return ca.cos, ca.sin
    if all(np.ndim(x) == 0 for x in xs):
        return math.cos, math.sin
    return np.cos, np.sin


def _matrix(rows, symbolic: bool):
    if symbolic:
        import casadi as ca

        return ca.vertcat(*[ca.horzcat(*row) for row in rows])
    entries = np.broadcast_arrays(*[np.asarray(x, float) for row in rows for x in row])
    m = np.stack(entries, axis=-1)
    return m.reshape(*m.shape[:-1], 3, 3) + 0.0  # + 0.0: no negative zeros


def euler_zyx(roll, pitch, yaw):
    """R = Rz(yaw) Ry(pitch) Rx(roll), the eq. (3) convention of the IMUs' attitude and of the
    model file's ``imu_mounting_rpy``."""
    cos, sin = _trig(roll, pitch, yaw)
    cr, sr, cp, sp, cy, sy = cos(roll), sin(roll), cos(pitch), sin(pitch), cos(yaw), sin(yaw)
    return _matrix(((cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr),
                    (sy * cp, cy * cr + sy * sp * sr, sy * sp * cr - cy * sr),
                    (-sp, cp * sr, cp * cr)), _symbolic(roll, pitch, yaw))


def skew(w):
    """The cross-product matrix [w]x: skew(w) v = w x v."""
    if _symbolic(w):
        return _matrix(((0, -w[2], w[1]), (w[2], 0, -w[0]), (-w[1], w[0], 0)), True)
    x, y, z = np.moveaxis(np.asarray(w, float), -1, 0)
    zero = np.zeros_like(x)
    return _matrix(((zero, -z, y), (z, zero, -x), (-y, x, zero)), False)


#: below this squared angle (rad^2) the rotation vector's coefficients are their Taylor series
ROTVEC_SERIES_BELOW = 1e-12


def rotation_vector_matrix(w):
    """The rotation of the rotation vector w (Rodrigues' formula, axis w / |w|, angle |w|), smooth
    at w = 0 (the coefficients' series below ROTVEC_SERIES_BELOW)."""
    if _symbolic(w):
        import casadi as ca

        th2 = ca.dot(w, w)
        th = ca.sqrt(ca.fmax(th2, 1e-300))
        K = skew(w)
        a = ca.if_else(th2 > ROTVEC_SERIES_BELOW, ca.sin(th) / th, 1 - th2 / 6)
        b = ca.if_else(th2 > ROTVEC_SERIES_BELOW, (1 - ca.cos(th)) / th2, 0.5 - th2 / 24)
        return ca.DM.eye(3) + a * K + b * ca.mtimes(K, K)
    w = np.asarray(w, float)
    th2 = np.sum(w * w, axis=-1)[..., None, None]
    th = np.sqrt(np.maximum(th2, 1e-300))
    big = th2 > ROTVEC_SERIES_BELOW
    with np.errstate(invalid="ignore", divide="ignore"):
        a = np.where(big, np.sin(th) / th, 1 - th2 / 6)
        b = np.where(big, (1 - np.cos(th)) / th2, 0.5 - th2 / 24)
    K = skew(w)
    return np.eye(3) + a * K + b * (K @ K)
