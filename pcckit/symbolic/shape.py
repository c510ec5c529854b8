"""The drawn shape of a configuration: backbone arcs, end disks and tendon paths (metres, base frame),
for the live viewer and the recorded shape markers."""

from __future__ import annotations

import threading

import casadi as ca
import numpy as np

from pcckit.model import RobotModel
from pcckit.symbolic import kinematics as kin

from pcckit.symbolic.evaluator import Evaluator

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


def tendon_paths(model: RobotModel, disk_p: np.ndarray, disk_R: np.ndarray, disks_per_section=None) -> list[np.ndarray]:
    """Each tendon's path (points, 3): its hole in the base, then in every disk up to its anchor
    disk (its section's end), in the model's tendon order. The frames disk_p (D, 3), disk_R (D, 3, 3)
    are of ``disks_per_section`` disks per section, the last at each section's end (default one:
    the end disks alone)."""
    counts = np.cumsum([1] * model.n_sections if disks_per_section is None else disks_per_section)
    P = np.vstack([np.zeros((1, 3)), np.asarray(disk_p, float)])
    R = np.concatenate([np.eye(3)[None], np.asarray(disk_R, float)])
    anchor = [i for i, sec in enumerate(model.sections) for _ in sec.tendon_angles]
    return [P[: counts[i] + 1] + R[: counts[i] + 1] @ np.array(hole) for i, hole in zip(anchor, model.tendon_holes)]


def polyline_segments(points: np.ndarray) -> np.ndarray:
    """(N - 1, 2, 3) segments joining consecutive points."""
    return np.stack([points[:-1], points[1:]], axis=1)


class ShapeGeometry:
    """Everything the live view draws of a configuration, from one CasADi function of the
    symbolic kinematics (evaluated through preallocated buffers): end-disk poses (eqs. (1), (8),
    (9)), their quaternions (each section a rotation by alpha about (-cos beta, sin beta, 0),
    composed), backbone and tendon segments. Equal to `backbone`, `tendon_paths` and the
    symbolic disk poses (tests/test_shape.py)."""

    def __init__(self, model: RobotModel, points: int = ARC_POINTS):
        self.model, self.n = model, model.n_sections
        anchor = [i for i, sec in enumerate(model.sections) for _ in sec.tendon_angles]
        self.holes = np.array(model.tendon_holes)
        T = len(self.holes)
        # tendon points: the base holes (0 .. T-1), then disk j's hole of tendon t at T + j T + t
        pairs = []
        for t, k in enumerate(anchor):
            chain = [t] + [T + j * T + t for j in range(k + 1)]
            pairs += list(zip(chain[:-1], chain[1:]))
        self.tendon_pairs = np.array(pairs)
        self._eval = Evaluator(shape_function(model, points, self.holes))
        self._lock = threading.Lock()  # the evaluator's buffers
        self._last = (None, None)  # the last configuration and its geometry (one reference: thread-safe)

    def __call__(self, u):
        """(disk positions (n, 3), rotations (n, 3, 3), quaternions (n, 4) w >= 0, backbone segments,
        tendon segments), segments as (k, 2, 3). Read-only arrays: the last call's are reused when
        u repeats (an IK result is checked, then drawn)."""
        uu = np.asarray(u, float).reshape(2 * self.n)
        key = uu.tobytes()
        last_key, last = self._last
        if key == last_key:
            return last
        n = self.n
        with self._lock:
            P, R, Q, spine, strings = self._eval(uu)
        pts = spine.T
        out = (P.T, R.reshape(3, n, 3).transpose(1, 0, 2), Q.T, np.stack([pts[:-1], pts[1:]], axis=1),
               strings.T[self.tendon_pairs])
        for a in out:
            a.flags.writeable = False
        self._last = (key, out)
        return out


def shape_function(model: RobotModel, points: int, holes: np.ndarray) -> ca.Function:
    """u -> (disk positions 3 x n, rotations 3 x 3n, quaternions 4 x n with w >= 0, backbone points
    3 x (1 + n points), tendon points 3 x (T + n T): the base holes, then every disk's holes)."""
    n = model.n_sections
    u = ca.SX.sym("u", 2 * n)
    p, R, q = ca.SX.zeros(3, 1), ca.SX.eye(3), ca.vertcat(1, 0, 0, 0)
    P, Rs, Q, spine, strings = [], [], [], [ca.SX.zeros(3, 1)], [ca.DM(holes.T)]
    for i, (ui, sec) in enumerate(zip(kin.split_config(u, n), model.sections)):
        for s in np.linspace(0, 1, points + 1)[1:]:  # eq. (8) at arc length s L
            spine.append(p + R @ kin.section_translation(s * ui, s * sec.length))
        sinc_half, cos_half = kin.half_angle_terms(ui[0] ** 2 + ui[1] ** 2)
        qi = ca.vertcat(cos_half, -0.5 * sinc_half * ui[1], 0.5 * sinc_half * ui[0], 0)  # sin(a/2)/a times the axis
        p, R, q = p + R @ kin.section_translation(ui, sec.length), R @ kin.section_rotation(ui), _quat_mul(q, qi)
        P.append(p)
        Rs.append(R)
        strings.append(ca.repmat(p, 1, len(holes)) + R @ ca.DM(holes.T))
        qn = q / ca.norm_2(q)
        Q.append(ca.if_else(qn[0] >= 0, 1, -1) * qn)
    return ca.Function("shape", [u], [ca.horzcat(*P), ca.horzcat(*Rs), ca.horzcat(*Q), ca.horzcat(*spine),
                                      ca.horzcat(*strings)])


def _quat_mul(a, b):
    aw, ax, ay, az = (a[k] for k in range(4))
    bw, bx, by, bz = (b[k] for k in range(4))
    return ca.vertcat(*[aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw])
