"""Rotation matrices and unit quaternions (w, x, y, z), rotation and vector angles, IMU mountings:
numeric (numpy), vectorised."""

from __future__ import annotations

import math

import numpy as np


def quaternion_to_rotation(q) -> np.ndarray:
    """Rotation matrix of a quaternion (w, x, y, z); non-unit quaternions are normalised."""
    q = np.asarray(q, dtype=float).reshape(1, 4)
    n = float(np.sqrt(np.sum(q * q)))
    if not np.isfinite(n) or n < 1e-12:
        raise ValueError("quaternion has zero length")
    return quaternions_to_rotations(q)[0]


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
    """Unit quaternion (w, x, y, z) with w >= 0 of a rotation matrix (Shepperd's method)."""
    return rotations_to_quaternions(np.asarray(R, dtype=float).reshape(1, 3, 3))[0]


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
