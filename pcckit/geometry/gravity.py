"""Gravity seen by an IMU: the base frame's up direction in the IMU frame and its roll and pitch,
the third row of eq. (3), for numbers, numpy arrays (any leading shape) and CasADi symbols alike."""

from __future__ import annotations

import math

import numpy as np

from pcckit.geometry.rotations import _symbolic


def gravity_direction(roll, pitch):
    """The third row of eq. (3), (-sin p, cos p sin r, cos p cos r): a CasADi column for symbols,
    else an array (..., 3)."""
    if _symbolic(roll, pitch):
        import casadi as ca

        return ca.vertcat(-ca.sin(pitch), ca.cos(pitch) * ca.sin(roll), ca.cos(pitch) * ca.cos(roll))
    r, p = np.asarray(roll, float), np.asarray(pitch, float)
    return np.stack([-np.sin(p), np.cos(p) * np.sin(r), np.cos(p) * np.cos(r)], axis=-1)


def roll_pitch_of_gravity(g):
    """(roll, pitch) whose eq. (3) third row is the unit vector g: a pair of CasADi expressions for
    symbols, else an array (..., 2) for g (..., 3)."""
    if _symbolic(g):
        import casadi as ca

        return ca.atan2(g[1], g[2]), ca.atan2(-g[0], ca.sqrt(g[1] * g[1] + g[2] * g[2]))
    g = np.asarray(g, float)
    if g.shape == (3,):  # one vector: scalar arithmetic, a tenth of the time
        x, y, z = g.tolist()
        return np.array([math.atan2(y, z), math.atan2(-x, math.sqrt(y * y + z * z))])
    x, y, z = g[..., 0], g[..., 1], g[..., 2]
    return np.stack([np.arctan2(y, z), np.arctan2(-x, np.sqrt(y * y + z * z))], axis=-1)


def gravity_rows(imu: np.ndarray) -> np.ndarray:
    """(..., n, 2) roll, pitch -> (..., 3n): the third rows of eq. (3), stacked."""
    imu = np.asarray(imu, float)
    g = gravity_direction(imu[..., 0], imu[..., 1])
    return g.reshape(*g.shape[:-2], -1)


def gravity_from_roll_pitch(rp) -> np.ndarray:
    """Stacked base-z directions in the disk frames, third rows of eq. (3), from (roll, pitch) pairs."""
    return gravity_rows(np.asarray(rp, dtype=float).reshape(-1, 2))


def roll_pitch_rates(roll, pitch, w):
    """(roll rate, pitch rate) of an IMU at roll, pitch whose gyroscope reads the body angular
    velocity w (x, y, z in its own frame): the ZYX Euler-angle kinematics,
    roll' = w_x + tan(pitch) (sin(roll) w_y + cos(roll) w_z), pitch' = cos(roll) w_y - sin(roll) w_z.
    CasADi expressions for symbols, else floats."""
    if _symbolic(roll) or _symbolic(w):
        import casadi as ca

        sin, cos, tan = ca.sin, ca.cos, ca.tan
    else:
        sin, cos, tan = math.sin, math.cos, math.tan
        roll, pitch, w = float(roll), float(pitch), [float(x) for x in w]
    return (w[0] + tan(pitch) * (sin(roll) * w[1] + cos(roll) * w[2]), cos(roll) * w[1] - sin(roll) * w[2])
