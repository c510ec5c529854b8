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


class ShapeGeometry:
    """Everything the live view draws of a configuration, from one CasADi function of the
    symbolic kinematics (evaluated through preallocated buffers): end-disk poses (eqs. (1), (8),
    (9)), their quaternions (each section a rotation by alpha about (-cos beta, sin beta, 0),
    composed), backbone segments; the tendon segments from `tendon_paths` (tests/test_shape.py checks them against
    constant-curvature arcs and frames built with scipy)."""

    def __init__(self, model: RobotModel, points: int = ARC_POINTS):
        self.model, self.n = model, model.n_sections
        self._eval = Evaluator(shape_function(model, points))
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
        disk_p, disk_R, Q, pts = self.frames(uu)
        strings = np.concatenate([np.stack([t[:-1], t[1:]], axis=1) for t in tendon_paths(self.model, disk_p, disk_R)])
        out = (disk_p, disk_R, Q, np.stack([pts[:-1], pts[1:]], axis=1), strings)
        for a in out:
            a.flags.writeable = False
        self._last = (key, out)
        return out

    def frames(self, u):
        """The end disks' positions (n, 3), rotations (n, 3, 3) and quaternions (n, 4), and the
        backbone's points (1 + n points, 3): the CasADi function alone, without the tendons and
        segments the view draws (what the shape markers take: a tenth of the time)."""
        uu = np.asarray(u, float).reshape(2 * self.n)
        with self._lock:
            P, R, Q, spine = self._eval(uu)
        return P.T, R.reshape(3, self.n, 3).transpose(1, 0, 2), Q.T, spine.T


def shape_function(model: RobotModel, points: int) -> ca.Function:
    """u -> (disk positions 3 x n, rotations 3 x 3n, quaternions 4 x n with w >= 0, backbone points
    3 x (1 + n points)); the tendons run through the disks' frames (`tendon_paths`)."""
    n = model.n_sections
    u = ca.SX.sym("u", 2 * n)
    p, R, q = ca.SX.zeros(3, 1), ca.SX.eye(3), ca.vertcat(1, 0, 0, 0)
    P, Rs, Q, spine = [], [], [], [ca.SX.zeros(3, 1)]
    for i, (ui, sec) in enumerate(zip(kin.split_config(u, n), model.sections)):
        for s in np.linspace(0, 1, points + 1)[1:]:  # eq. (8) at arc length s L
            spine.append(p + R @ kin.section_translation(s * ui, s * sec.length))
        sinc_half, cos_half = kin.half_angle_terms(ui[0] ** 2 + ui[1] ** 2)
        qi = ca.vertcat(cos_half, -0.5 * sinc_half * ui[1], 0.5 * sinc_half * ui[0], 0)  # sin(a/2)/a times the axis
        p, R, q = p + R @ kin.section_translation(ui, sec.length), R @ kin.section_rotation(ui), _quat_mul(q, qi)
        P.append(p)
        Rs.append(R)
        qn = q / ca.norm_2(q)
        Q.append(ca.if_else(qn[0] >= 0, 1, -1) * qn)
    return ca.Function("shape", [u], [ca.horzcat(*P), ca.horzcat(*Rs), ca.horzcat(*Q), ca.horzcat(*spine)])


def _quat_mul(a, b):
    aw, ax, ay, az = (a[k] for k in range(4))
    bw, bx, by, bz = (b[k] for k in range(4))
    return ca.vertcat(*[aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw])
