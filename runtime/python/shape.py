"""The drawn shape of a configuration: backbone arcs, end disks and tendon paths (metres, base frame),
for the live viewer and the recorded shape markers."""

from __future__ import annotations

import math

import numpy as np

from pcckit.symbolic import RobotModel

ARC_POINTS = 12  # backbone points per section


def section_arc(u2, length: float, points: int = ARC_POINTS) -> np.ndarray:
    """Points (points, 3) along one section bent by u2, in its base frame (eq. (8) for s in (0, 1])."""
    s = np.linspace(0, 1, points + 1)[1:]
    w = np.outer(s, np.asarray(u2, float))
    a = np.hypot(w[:, 0], w[:, 1])
    sinc, versc = np.sinc(a / np.pi), 0.5 * np.sinc(a / (2 * np.pi)) ** 2  # sin a / a, (1 - cos a) / a^2
    return length * s[:, None] * np.column_stack([versc * w[:, 0], versc * w[:, 1], sinc])


def backbone(model: RobotModel, u, disk_p: np.ndarray, disk_R: np.ndarray, points: int = ARC_POINTS) -> np.ndarray:
    """The backbone (1 + n points, 3) from the base through every section's arc; disk_p (n, 3) and
    disk_R (n, 3, 3) are the end-disk poses of u."""
    out = [np.zeros((1, 3))]
    p, R = np.zeros(3), np.eye(3)
    for i, sec in enumerate(model.sections):
        out.append(p + section_arc(u[2 * i: 2 * i + 2], sec.length, points) @ R.T)
        p, R = disk_p[i], disk_R[i]
    return np.vstack(out)


def tendon_paths(model: RobotModel, disk_p: np.ndarray, disk_R: np.ndarray) -> list[np.ndarray]:
    """Each tendon's path (k + 1 points, 3): its hole in the base, then in every end disk up to its
    anchor disk (section k), at its angle and pitch radius."""
    paths = []
    for i, sec in enumerate(model.sections):
        for theta in sec.tendon_angles:
            hole = sec.pitch_radius * np.array([math.cos(theta), math.sin(theta), 0.0])
            pts = [hole] + [disk_p[j] + disk_R[j] @ hole for j in range(i + 1)]
            paths.append(np.array(pts))
    return paths


def polyline_segments(points: np.ndarray) -> np.ndarray:
    """(N - 1, 2, 3) segments joining consecutive points."""
    return np.stack([points[:-1], points[1:]], axis=1)
