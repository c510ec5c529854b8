"""Bending vectors u = alpha (sin beta, cos beta) and the (alpha, beta) pairs of eq. (1) (numeric)."""

from __future__ import annotations

import math

import numpy as np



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


def rotation_to_axis_angle_bending(R) -> np.ndarray:
    """The bending vector u = alpha (sin beta, cos beta) of the PCC rotation that turns the disk
    normal as R does (R's twist about the normal is dropped): R e3 = (sin a sin b, sin a cos b, cos a)."""
    z = np.asarray(R, float)[:, 2]
    lateral = math.hypot(z[0], z[1])
    alpha = math.atan2(lateral, z[2])
    return np.zeros(2) if lateral == 0.0 else alpha * np.array([z[0], z[1]]) / lateral
