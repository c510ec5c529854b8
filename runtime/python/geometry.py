"""Numeric helpers: configuration conversions, quaternions, attitude and pose errors."""

from __future__ import annotations

import math

import numpy as np

from pcckit.symbolic.calibration import gravity_rows
from pcckit.symbolic.rotations import (quaternion_to_rotation, quaternions_to_rotations,  # noqa: F401 (re-exported)
                                       rotation_to_quaternion, rotations_to_quaternions)


def to_bending(sections_ab) -> np.ndarray:
    """Stacked bending vectors u from (alpha, beta) pairs (any alpha sign)."""
    ab = np.asarray(sections_ab, dtype=float).reshape(-1, 2)
    return np.column_stack([ab[:, 0] * np.sin(ab[:, 1]), ab[:, 0] * np.cos(ab[:, 1])]).ravel()


def to_alpha_beta(u) -> np.ndarray:
    """(alpha, beta) pairs with alpha >= 0 and beta in (-pi, pi]; beta = 0 when straight."""
    uu = np.asarray(u, dtype=float).reshape(-1, 2)
    alpha = np.hypot(uu[:, 0], uu[:, 1])
    beta = np.where(alpha > 0, np.arctan2(uu[:, 0], uu[:, 1]), 0.0)
    return np.column_stack([alpha, beta])


def paper_to_alpha_beta(xi) -> np.ndarray:
    """Normalise the paper's (alpha, beta) pairs, which may carry alpha < 0, to alpha >= 0."""
    return to_alpha_beta(to_bending(xi))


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


def gravity_from_roll_pitch(rp) -> np.ndarray:
    """Stacked base-z directions in the disk frames, third rows of eq. (3), from (roll, pitch) pairs."""
    return gravity_rows(np.asarray(rp, dtype=float).reshape(-1, 2))


def rotation_to_axis_angle_bending(R) -> np.ndarray:
    """The bending vector u = alpha (sin beta, cos beta) of the PCC rotation that turns the disk
    normal as R does (R's twist about the normal is dropped): R e3 = (sin a sin b, sin a cos b, cos a)."""
    z = np.asarray(R, float)[:, 2]
    lateral = math.hypot(z[0], z[1])
    alpha = math.atan2(lateral, z[2])
    return np.zeros(2) if lateral == 0.0 else alpha * np.array([z[0], z[1]]) / lateral
