"""Gravity seen by an IMU: the base frame's up direction in the disk frame from (roll, pitch), the
third row of eq. (3)."""

from __future__ import annotations

import numpy as np


def gravity_rows(imu: np.ndarray) -> np.ndarray:
    """(..., n, 2) roll, pitch -> (..., 3n): the third rows of eq. (3)."""
    r, p = imu[..., 0], imu[..., 1]
    g = np.stack([-np.sin(p), np.cos(p) * np.sin(r), np.cos(p) * np.cos(r)], axis=-1)
    return g.reshape(*g.shape[:-2], -1)


def gravity_from_roll_pitch(rp) -> np.ndarray:
    """Stacked base-z directions in the disk frames, third rows of eq. (3), from (roll, pitch) pairs."""
    return gravity_rows(np.asarray(rp, dtype=float).reshape(-1, 2))
