"""The drawn shape: the viewer's vectorised geometry against the symbolic kinematics."""

import numpy as np

from pcckit.geometry import rotations_to_quaternions
from pcckit.symbolic.shape import ShapeGeometry, backbone, polyline_segments, tendon_paths
from pcckit.symbolic import model_functions


def test_shape_geometry_equals_the_symbolic_maps(model):
    """Disk poses against the CasADi eq. (9) chain, quaternions against the rotation matrices, and
    backbone and tendon segments against the per-point functions, from straight to full bending."""
    fns, geometry = model_functions(model), ShapeGeometry(model)
    n = model.n_sections
    rng = np.random.default_rng(8)
    for scale in (0.0, 1e-9, 1e-4, 0.1, 1.0):
        for _ in range(20):
            u = rng.uniform(-1, 1, 2 * n) * scale * np.repeat(model.max_bending, 2)
            P, R = (np.asarray(x, float) for x in fns.disk_poses(u))
            disk_p, disk_R = np.ascontiguousarray(P.T), R.reshape(3, n, 3).transpose(1, 0, 2)
            got = geometry(u)
            np.testing.assert_allclose(got[0], disk_p, atol=1e-14)
            np.testing.assert_allclose(got[1], disk_R, atol=1e-14)
            np.testing.assert_allclose(got[2], rotations_to_quaternions(disk_R), atol=1e-12)
            np.testing.assert_allclose(got[3], polyline_segments(backbone(model, u, disk_p, disk_R)), atol=1e-14)
            strings = np.concatenate([polyline_segments(t) for t in tendon_paths(model, disk_p, disk_R)])
            np.testing.assert_allclose(got[4], strings, atol=1e-14)
