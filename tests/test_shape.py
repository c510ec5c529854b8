"""The drawn shape (`ShapeGeometry`, one CasADi function) against constant-curvature arcs and
frames built here with scipy's rotations from the paper's (alpha, beta) convention."""

import math

import numpy as np
from scipy.spatial.transform import Rotation

from pcckit.geometry import to_alpha_beta
from pcckit.symbolic.shape import ARC_POINTS, ShapeGeometry


def _reference(model, u, points=ARC_POINTS):
    """(disk positions, rotations, quaternions w >= 0, backbone points, tendon points per tendon):
    section i bends by alpha towards beta, its arc of radius L / alpha in the plane of its base z
    axis and (sin beta, cos beta, 0), its end frame the base frame turned by alpha about
    (-cos beta, sin beta, 0)."""
    p, R = np.zeros(3), Rotation.identity()
    disk_p, disk_R, spine = [], [], [np.zeros(3)]
    for (alpha, beta), sec in zip(np.asarray(to_alpha_beta(u)).reshape(-1, 2), model.sections):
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
    quats = np.array([np.roll(r.as_quat(), 1) for r in disk_R])
    quats *= np.where(quats[:, :1] < 0, -1.0, 1.0)
    tendons = []
    for i, sec in enumerate(model.sections):
        for deg in sec.tendon_angles_deg:
            hole = sec.pitch_radius * np.array([math.cos(math.radians(deg)), math.sin(math.radians(deg)), 0.0])
            tendons.append(np.array([hole] + [disk_p[j] + disk_R[j].apply(hole) for j in range(i + 1)]))
    return (np.array(disk_p), np.array([r.as_matrix() for r in disk_R]), quats, np.array(spine), tendons)


def test_shape_geometry_equals_constant_curvature_arcs(model):
    """Disk poses, quaternions, backbone and tendon segments, from straight to full bending."""
    geometry = ShapeGeometry(model)
    n = model.n_sections
    rng = np.random.default_rng(8)
    for scale in (0.0, 1e-9, 1e-4, 0.1, 1.0):
        for _ in range(20):
            u = rng.uniform(-1, 1, 2 * n) * scale * np.repeat(model.max_bending, 2) / math.sqrt(2)
            disk_p, disk_R, quats, spine, tendons = _reference(model, u)
            got = geometry(u)
            np.testing.assert_allclose(got[0], disk_p, atol=1e-12)
            np.testing.assert_allclose(got[1], disk_R, atol=1e-12)
            np.testing.assert_allclose(got[2], quats, atol=1e-12)
            np.testing.assert_allclose(got[3], np.stack([spine[:-1], spine[1:]], axis=1), atol=1e-12)
            strings = np.concatenate([np.stack([t[:-1], t[1:]], axis=1) for t in tendons])
            np.testing.assert_allclose(got[4], strings, atol=1e-12)


def test_geometry_is_cached_for_a_repeated_configuration_and_read_only(model):
    geometry = ShapeGeometry(model)
    u = np.full(2 * model.n_sections, 0.1)
    first = geometry(u)
    assert geometry(u.copy()) is first and not first[0].flags.writeable
