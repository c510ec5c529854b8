"""pcckit.geometry, the one home of the conventions, against scipy's Rotation: the Euler ZYX,
cross-product and rotation-vector builders on numbers, arrays and CasADi symbols alike, the
bending vector's (alpha, beta), and the model file's IMU mountings."""

import dataclasses

import casadi as ca
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pcckit.geometry import (euler_zyx, rotation_to_axis_angle_bending, rotation_vector_matrix, skew, to_alpha_beta,
                             to_bending)
from pcckit.model import load_model

RNG = np.random.default_rng(20261220)


def test_euler_zyx_is_scipys_intrinsic_zyx_on_numbers_arrays_and_symbols():
    rpy = RNG.uniform(-np.pi, np.pi, (50, 3))
    expected = Rotation.from_euler("ZYX", rpy[:, ::-1]).as_matrix()  # yaw, pitch, roll
    np.testing.assert_allclose(euler_zyx(rpy[:, 0], rpy[:, 1], rpy[:, 2]), expected, atol=1e-15)
    for k in range(5):
        np.testing.assert_allclose(euler_zyx(*rpy[k]), expected[k], atol=1e-15)
    s = ca.SX.sym("s", 3)
    f = ca.Function("f", [s], [euler_zyx(s[0], s[1], s[2])])
    for k in range(5):
        np.testing.assert_allclose(np.asarray(f(rpy[k])), expected[k], atol=1e-15)
    assert not np.signbit(euler_zyx(0.0, 0.0, 0.0)).any()  # exact identity, no negative zeros


def test_skew_is_the_cross_product():
    w, v = RNG.standard_normal((20, 3)), RNG.standard_normal((20, 3))
    np.testing.assert_allclose(np.einsum("kij,kj->ki", skew(w), v), np.cross(w, v), atol=1e-15)
    s = ca.SX.sym("s", 3)
    f = ca.Function("f", [s], [skew(s)])
    np.testing.assert_allclose(np.asarray(f(w[0])) @ v[0], np.cross(w[0], v[0]), atol=1e-15)


@pytest.mark.parametrize("scale", [0.0, 1e-9, 1e-6, 1e-3, 1.0, 3.0])
def test_rotation_vector_matrix_is_scipys_from_rotvec(scale):
    w = scale * RNG.standard_normal((10, 3))
    expected = Rotation.from_rotvec(w).as_matrix()
    np.testing.assert_allclose(rotation_vector_matrix(w), expected, atol=2e-15)
    s = ca.SX.sym("s", 3)
    f = ca.Function("f", [s], [rotation_vector_matrix(s)])
    for k in range(3):
        np.testing.assert_allclose(np.asarray(f(w[k])), expected[k], atol=2e-15)


def test_alpha_beta_of_a_bending_vector_is_its_rotation():
    """u = alpha (sin beta, cos beta) bends the disk normal to (sin a sin b, sin a cos b, cos a): the
    rotation by alpha about (-u_y, u_x, 0) / |u| (scipy), whose normal gives alpha and beta back."""
    u = RNG.uniform(-2, 2, (200, 2))
    ab = to_alpha_beta(u)
    R = Rotation.from_rotvec(np.column_stack([-u[:, 1], u[:, 0], np.zeros(len(u))])).as_matrix()
    normal = R[:, :, 2]
    np.testing.assert_allclose(ab[:, 0], np.arccos(normal[:, 2]), atol=1e-12)
    np.testing.assert_allclose(ab[:, 1], np.arctan2(normal[:, 0], normal[:, 1]), atol=1e-12)
    np.testing.assert_allclose(to_bending(ab), u.ravel(), atol=1e-14)
    for k in range(5):
        np.testing.assert_allclose(rotation_to_axis_angle_bending(R[k]), u[k], atol=1e-12)
    np.testing.assert_array_equal(to_alpha_beta(np.zeros(4)), np.zeros((2, 2)))  # straight: beta = 0


def test_imu_mountings_are_the_model_files_euler_angles():
    model = load_model("hku-triple")
    rpy = [(0.01, -0.02, 0.3), (0.0, 0.0, 0.0), (-0.2, 0.1, -1.0)]
    sections = tuple(dataclasses.replace(s, imu_mounting_rpy=m) for s, m in zip(model.sections, rpy))
    mounted = dataclasses.replace(model, sections=sections)
    for M, m in zip(mounted.imu_mountings, rpy):
        np.testing.assert_allclose(np.reshape(M, (3, 3)), Rotation.from_euler("ZYX", m[::-1]).as_matrix(), atol=1e-15)


def test_gravity_direction_is_the_third_row_of_scipys_rotation_and_inverts():
    """eq. (3): R = Rz(yaw) Ry(pitch) Rx(roll); the IMU sees the base up axis as R's third row,
    whatever the yaw; roll_pitch_of_gravity gives roll and pitch back (|pitch| < pi / 2)."""
    from pcckit.geometry import gravity_direction, gravity_rows, roll_pitch_of_gravity

    rpy = RNG.uniform([-np.pi, -1.5, -np.pi], [np.pi, 1.5, np.pi], (100, 3))
    R = Rotation.from_euler("ZYX", rpy[:, ::-1]).as_matrix()
    np.testing.assert_allclose(gravity_direction(rpy[:, 0], rpy[:, 1]), R[:, 2, :], atol=1e-15)
    np.testing.assert_allclose(roll_pitch_of_gravity(R[:, 2, :]), rpy[:, :2], atol=1e-12)
    np.testing.assert_allclose(gravity_rows(rpy[:4, :2].reshape(2, 2, 2)), R[:4, 2, :].reshape(2, 6), atol=1e-15)
    s = ca.SX.sym("s", 3)
    f = ca.Function("f", [s], [gravity_direction(s[0], s[1]), ca.vertcat(*roll_pitch_of_gravity(s))])
    g, rp = f(np.r_[rpy[0, :2], 0.0])
    np.testing.assert_allclose(np.asarray(g).ravel(), R[0, 2, :], atol=1e-15)
    np.testing.assert_allclose(np.asarray(f(R[0, 2, :])[1]).ravel(), rpy[0, :2], atol=1e-12)


def test_tendon_holes_are_the_model_files_radii_and_angles():
    """The one home of the tendon holes against the model file read as plain TOML: each hole at its
    section's pitch radius and its angle in degrees, and on the straight robot each tendon's path
    through the end disks is as long as the sections up to its anchor."""
    import tomllib

    from pcckit.model import shipped_model_path
    from pcckit.symbolic.shape import tendon_paths

    raw = tomllib.loads(shipped_model_path("hku-triple").read_text())
    model = load_model("hku-triple")
    expected = [(s["pitch_radius"], a) for s in raw["sections"] for a in s["tendon_angles_deg"]]
    holes = np.array(model.tendon_holes)
    np.testing.assert_allclose(np.hypot(holes[:, 0], holes[:, 1]), [r for r, _ in expected], rtol=1e-15)
    np.testing.assert_allclose(np.degrees(np.arctan2(holes[:, 1], holes[:, 0])) % 360, [a % 360 for _, a in expected],
                               atol=1e-12)
    ends = np.cumsum([s["length"] for s in raw["sections"]])
    P = np.column_stack([np.zeros((3, 2)), ends])
    paths = tendon_paths(model, P, np.repeat(np.eye(3)[None], 3, axis=0))
    anchors = [i for i, s in enumerate(raw["sections"]) for _ in s["tendon_angles_deg"]]
    lengths = [np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)) for p in paths]
    np.testing.assert_allclose(lengths, [ends[i] for i in anchors], rtol=1e-15)


def test_rotation_to_quaternion_is_scipys_and_the_vectorised_forms_bit_for_bit():
    """The scalar form (one matrix) and the vectorised one agree bit for bit, and both are scipy's
    quaternion up to sign, with w >= 0, on random rotations and the half turns where w = 0."""
    from pcckit.geometry import rotation_to_quaternion, rotations_to_quaternions

    rots = Rotation.concatenate([Rotation.random(2000, random_state=11), Rotation.from_rotvec(np.pi * np.eye(3)),
                                 Rotation.from_rotvec([[np.pi - 1e-9, 0, 0], [0, 1e-12, 0]]), Rotation.identity()])
    R = rots.as_matrix()
    batch = rotations_to_quaternions(R)
    one = np.array([rotation_to_quaternion(r) for r in R])
    assert np.array_equal(one, batch)
    ref = np.roll(rots.as_quat(), 1, axis=1)
    ref *= np.where(ref[:, :1] < 0, -1.0, 1.0)
    assert np.all(np.minimum(np.abs(one - ref).max(axis=1), np.abs(one + ref).max(axis=1)) < 1e-12)
    assert np.all(one[:, 0] >= 0)


def test_quaternion_to_rotation_is_scipys_and_the_vectorised_forms_bit_for_bit():
    from pcckit.geometry import quaternion_to_rotation, quaternions_to_rotations

    q = np.random.default_rng(12).normal(size=(2000, 4))
    one = np.array([quaternion_to_rotation(x) for x in q])
    assert np.array_equal(one, quaternions_to_rotations(q))
    np.testing.assert_allclose(one, Rotation.from_quat(np.roll(q, -1, axis=1)).as_matrix(), atol=1e-14)
    with pytest.raises(ValueError):
        quaternion_to_rotation([0.0, 0.0, 0.0, 0.0])


def test_roll_pitch_of_one_gravity_vector_is_the_arrays():
    from pcckit.geometry import gravity_direction, roll_pitch_of_gravity

    rng = np.random.default_rng(13)
    rp = np.column_stack([rng.uniform(-np.pi, np.pi, 500), rng.uniform(-1.5, 1.5, 500)])
    g = gravity_direction(rp[:, 0], rp[:, 1])
    many = roll_pitch_of_gravity(g)
    one = np.array([roll_pitch_of_gravity(x) for x in g])
    np.testing.assert_allclose(one, many, rtol=0, atol=4e-16)
    np.testing.assert_allclose(one, rp, atol=1e-12)


def test_roll_pitch_rates_are_the_rates_of_scipys_euler_angles():
    """A body angular velocity w held for a short time h turns R into R exp(h w); scipy's ZYX Euler
    angles of the two give the roll and pitch rates by central differences."""
    import math

    from scipy.spatial.transform import Rotation

    from pcckit.geometry import roll_pitch_rates

    rng = np.random.default_rng(7)
    for _ in range(20):
        yaw, pitch, roll = rng.uniform(-3, 3), rng.uniform(-1.3, 1.3), rng.uniform(-3, 3)
        R = Rotation.from_euler("ZYX", [yaw, pitch, roll])
        w = rng.normal(0, 1, 3)
        h = 1e-6
        _, p1, r1 = (R * Rotation.from_rotvec(h * w)).as_euler("ZYX")
        _, p0, r0 = (R * Rotation.from_rotvec(-h * w)).as_euler("ZYX")
        dr = (r1 - r0 + math.pi) % (2 * math.pi) - math.pi
        np.testing.assert_allclose(roll_pitch_rates(roll, pitch, w), (dr / (2 * h), (p1 - p0) / (2 * h)), atol=1e-6)
