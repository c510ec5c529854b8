"""The drawn shape (`ShapeGeometry`, one CasADi function) against constant-curvature arcs and
frames built with scipy's rotations (tests/pcc_reference.py)."""

import math

import numpy as np

from pcckit.geometry import to_alpha_beta
from pcckit.symbolic.shape import ARC_POINTS, ShapeGeometry
from pcc_reference import arcs


def _reference(model, u, points=ARC_POINTS):
    """(disk positions, rotations, quaternions w >= 0, backbone points, tendon points per tendon)."""
    disk_p, disk_R, spine = arcs(model, to_alpha_beta(u), points)
    quats = np.array([np.roll(r.as_quat(), 1) for r in disk_R])
    quats *= np.where(quats[:, :1] < 0, -1.0, 1.0)
    tendons = []
    for i, sec in enumerate(model.sections):
        for deg in sec.tendon_angles_deg:
            hole = sec.pitch_radius * np.array([math.cos(math.radians(deg)), math.sin(math.radians(deg)), 0.0])
            tendons.append(np.array([hole] + [disk_p[j] + disk_R[j].apply(hole) for j in range(i + 1)]))
    return disk_p, np.array([r.as_matrix() for r in disk_R]), quats, spine, tendons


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
