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


class ShapeGeometry:
    """Everything the live view draws of a configuration, in a few vectorised steps: end-disk poses
    (eqs. (1), (8), (9)), their quaternions (each section a rotation by alpha about
    (-cos beta, sin beta, 0), composed), backbone and tendon segments. Equal to `backbone`,
    `tendon_paths` and the symbolic disk poses (tests/test_shape.py)."""

    def __init__(self, model: RobotModel, points: int = ARC_POINTS):
        self.model, self.n = model, model.n_sections
        self.lengths = np.array([s.length for s in model.sections])
        self.s = np.linspace(0, 1, points + 1)[1:]
        holes, anchor = [], []
        for i, sec in enumerate(model.sections):
            for theta in sec.tendon_angles:
                holes.append(sec.pitch_radius * np.array([math.cos(theta), math.sin(theta), 0.0]))
                anchor.append(i)
        self.holes = np.array(holes)
        T = len(holes)
        # tendon points: the base holes (0 .. T-1), then disk j's hole of tendon t at T + j T + t
        pairs = []
        for t, k in enumerate(anchor):
            chain = [t] + [T + j * T + t for j in range(k + 1)]
            pairs += list(zip(chain[:-1], chain[1:]))
        self.tendon_pairs = np.array(pairs)

    def __call__(self, u):
        """(disk positions (n, 3), rotations (n, 3, 3), quaternions (n, 4) w >= 0, backbone segments,
        tendon segments), segments as (k, 2, 3)."""
        n = self.n
        uu = np.asarray(u, float).reshape(n, 2)
        a = np.hypot(uu[:, 0], uu[:, 1])
        sinc, versc = np.sinc(a / np.pi), 0.5 * np.sinc(a / (2 * np.pi)) ** 2
        wx, wy = -uu[:, 1], uu[:, 0]  # axis times alpha
        K = np.zeros((n, 3, 3))
        K[:, 0, 2], K[:, 1, 2], K[:, 2, 0], K[:, 2, 1] = wy, -wx, -wy, wx
        Rs = np.eye(3) + sinc[:, None, None] * K + versc[:, None, None] * (K @ K)
        ts = self.lengths[:, None] * np.column_stack([versc * uu[:, 0], versc * uu[:, 1], sinc])
        half = 0.5 * np.sinc(a / (2 * np.pi))  # sin(a / 2) / a
        qs = np.column_stack([np.cos(a / 2), half * wx, half * wy, np.zeros(n)])
        # arcs in each section's base frame: eq. (8) at s in (0, 1]
        w = self.s[None, :, None] * uu[:, None, :]
        b = np.hypot(w[..., 0], w[..., 1])
        sb, vb = np.sinc(b / np.pi), 0.5 * np.sinc(b / (2 * np.pi)) ** 2
        arcs = (self.lengths[:, None] * self.s[None, :])[..., None] * np.stack([vb * w[..., 0], vb * w[..., 1], sb], -1)
        disk_p, disk_R, disk_q = np.zeros((n, 3)), np.zeros((n, 3, 3)), np.zeros((n, 4))
        p, R, q = np.zeros(3), np.eye(3), np.array([1.0, 0.0, 0.0, 0.0])
        spine = [np.zeros((1, 3))]
        for i in range(n):
            spine.append(p + arcs[i] @ R.T)
            p, R, q = p + R @ ts[i], R @ Rs[i], _quat_mul(q, qs[i])
            disk_p[i], disk_R[i], disk_q[i] = p, R, q
        disk_q /= np.linalg.norm(disk_q, axis=1)[:, None]
        disk_q *= np.where(disk_q[:, :1] >= 0, 1.0, -1.0)
        pts = np.vstack(spine)
        tendon_pts = np.vstack([self.holes, (disk_p[:, None, :] + self.holes[None] @ disk_R.transpose(0, 2, 1)).reshape(-1, 3)])
        return (disk_p, disk_R, disk_q, np.stack([pts[:-1], pts[1:]], axis=1), tendon_pts[self.tendon_pairs])


def _quat_mul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw])
