"""An independent PCC reference for tests: constant-curvature arcs and frames built with scipy's
rotations from the paper's (alpha, beta) convention (section i bends by alpha_i towards beta_i:
its distal normal is (sin a sin b, sin a cos b, cos a) in its base frame), and what an IMU on
each end disk reports, using only the model file's numbers."""

import math

import numpy as np
from scipy.spatial.transform import Rotation


def arcs(model, alpha_beta, points=12):
    """(disk positions (n, 3), disk rotations (n scipy Rotations), backbone points (1 + n points, 3))."""
    p, R = np.zeros(3), Rotation.identity()
    disk_p, disk_R, spine = [], [], [np.zeros(3)]
    for (alpha, beta), sec in zip(np.asarray(alpha_beta, float).reshape(-1, 2), model.sections):
        d, z = np.array([math.sin(beta), math.cos(beta), 0.0]), np.array([0.0, 0.0, 1.0])
        for s in np.linspace(0, 1, points + 1)[1:]:
            a = s * alpha
            # (1 - cos a) as 2 sin^2(a / 2): no cancellation for the smallest bends
            local = sec.length * (s * z if alpha == 0 else (2 * math.sin(a / 2) ** 2 * d + math.sin(a) * z) / alpha)
            spine.append(p + R.apply(local))
        p = spine[-1]
        R = R * Rotation.from_rotvec(alpha * np.array([-math.cos(beta), math.sin(beta), 0.0]))
        disk_p.append(p)
        disk_R.append(R)
    return np.array(disk_p), disk_R, np.array(spine)


def imu_orientations(model, disk_R):
    """Each end disk's IMU orientation as a gravity-aligned sensor reports it: the rotation from
    the IMU frame to a frame whose z axis points away from gravity (yaw arbitrary), for IMUs
    mounted as the model file says (roll, pitch, yaw in degrees: Rz Ry Rx)."""
    up = -np.asarray(model.gravity, float) / np.linalg.norm(model.gravity)  # in the base frame
    # a rotation taking the base frame's `up` to +z
    axis = np.cross(up, [0.0, 0.0, 1.0])
    s, c = np.linalg.norm(axis), float(np.dot(up, [0.0, 0.0, 1.0]))
    world_from_base = (Rotation.from_rotvec(axis / s * math.atan2(s, c)) if s > 1e-12 else
                       Rotation.identity() if c > 0 else Rotation.from_euler("x", math.pi))
    out = []
    for R, sec in zip(disk_R, model.sections):
        roll, pitch, yaw = sec.imu_mounting_rpy
        mount = Rotation.from_euler("ZYX", [yaw, pitch, roll])
        out.append(world_from_base * R * mount)
    return out
