"""PCC maps against independent constructions: eq. (1) literally, Rodrigues, planar arcs."""

import math

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pcckit.geometry import euler_zyx, skew, to_bending
from pcckit.symbolic import kinematics as kin

from conftest import arr

U = ca.SX.sym("u", 2)
ROT = ca.Function("R", [U], [kin.section_rotation(U)])
TRANS = ca.Function("t", [U], [kin.section_translation(U, 0.12)])


def eq1(a, b):
    """eq. (1) as printed."""
    ca_, sa, cb, sb = math.cos(a), math.sin(a), math.cos(b), math.sin(b)
    g = 1 - ca_
    return np.array(
        [
            [cb * cb * g + ca_, -cb * sb * g, sa * sb],
            [-cb * sb * g, sb * sb * g + ca_, sa * cb],
            [-sa * sb, -sa * cb, ca_],
        ]
    )


def eq8(a, b, L=0.12):
    """eq. (8) as printed; its 0/0 at alpha -> 0 taken by the limit below 1e-4 (series to 1e-20)."""
    if a < 1e-4:
        v, s = a / 2 - a**3 / 24, 1 - a**2 / 6 + a**4 / 120
    else:
        v, s = (1 - math.cos(a)) / a, math.sin(a) / a
    return L * np.array([v * math.sin(b), v * math.cos(b), s])


def rodrigues(axis, angle):
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


angles = st.tuples(st.floats(0, math.pi), st.floats(-math.pi, math.pi))


@given(angles)
def test_rotation_is_eq1_and_rodrigues(ab):
    a, b = ab
    R = arr(ROT(to_bending([a, b])))
    np.testing.assert_allclose(R, eq1(a, b), atol=1e-14)
    # rotation about the in-plane axis perpendicular to the bending direction (sin b, cos b, 0)
    np.testing.assert_allclose(R, rodrigues([-math.cos(b), math.sin(b), 0], a), atol=1e-14)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
    assert abs(np.linalg.det(R) - 1) < 1e-14
    # the distal normal of Section II.A
    np.testing.assert_allclose(R[:, 2], [math.sin(a) * math.sin(b), math.sin(a) * math.cos(b), math.cos(a)], atol=1e-14)


@given(angles)
def test_translation_is_eq8(ab):
    a, b = ab
    if a < 1e-3:
        return  # eq. (8) as printed loses digits near alpha = 0; covered by the series test
    t = arr(TRANS(to_bending([a, b]))).ravel()
    L = 0.12
    expect = [L / a * (1 - math.cos(a)) * math.sin(b), L / a * (1 - math.cos(a)) * math.cos(b), L / a * math.sin(a)]
    np.testing.assert_allclose(t, expect, atol=1e-15)


@pytest.mark.parametrize("a", [0.0, 1e-300, 1e-12, 1e-6, 1e-3, 0.1999999, 0.2000001])
def test_exact_and_finite_near_straight(a):
    u = to_bending([a, 0.7])
    t = arr(TRANS(u)).ravel()
    # series of L(1-cos a)/a and L sin a / a to well beyond double precision at these sizes
    x = a
    versin_over_a = sum((-1) ** k * x ** (2 * k + 1) / math.factorial(2 * k + 2) for k in range(10))
    sinc = sum((-1) ** k * x ** (2 * k) / math.factorial(2 * k + 1) for k in range(10))
    np.testing.assert_allclose(t, 0.12 * np.array([versin_over_a * math.sin(0.7), versin_over_a * math.cos(0.7), sinc]),
                               rtol=1e-14, atol=1e-17)
    np.testing.assert_allclose(arr(ROT(u)), eq1(a, 0.7), atol=1e-15)
    J = ca.Function("J", [U], [ca.jacobian(kin.section_translation(U, 0.12), U), ca.jacobian(ca.vec(kin.section_rotation(U)), U)])
    for M in J(u):
        assert np.all(np.isfinite(arr(M)))


def test_straight_pose_and_jacobian(model, fns):
    p, R = fns.tip_pose(np.zeros(6))
    np.testing.assert_array_equal(arr(p).ravel(), [0, 0, 0.36])
    np.testing.assert_array_equal(arr(R), np.eye(3))
    # bending section k by a small u_x moves the tip by L_k/2 + (length beyond k) per rad
    J = arr(fns.ik_position_residual(np.zeros(6), [0, 0, 0.36])[1]) * 0.36
    np.testing.assert_allclose(J[0, 0::2], [0.30, 0.18, 0.06], atol=1e-15)
    np.testing.assert_allclose(J[1, 1::2], [0.30, 0.18, 0.06], atol=1e-15)
    np.testing.assert_allclose(J[2], 0, atol=1e-15)


@given(st.floats(0.01, math.pi / 2), st.floats(-math.pi, math.pi))
@settings(max_examples=50)
def test_planar_arcs(fns, a, b):
    """Three equal coplanar bends make one arc of length 3L bent by 3a (eqs. (8)-(9))."""
    u = to_bending([a, b, a, b, a, b])
    p, R = fns.tip_pose(u)
    L, A = 0.36, 3 * a
    d = np.array([math.sin(b), math.cos(b)])
    expect = np.r_[L / A * (1 - math.cos(A)) * d, L / A * math.sin(A)]
    np.testing.assert_allclose(arr(p).ravel(), expect, atol=1e-15)
    np.testing.assert_allclose(arr(R), eq1(A, b), atol=1e-14)


@given(st.lists(st.floats(0, math.pi / 2), min_size=3, max_size=3), st.lists(st.floats(-math.pi, math.pi), min_size=3, max_size=3))
@settings(max_examples=50)
def test_tip_pose_is_chain_of_eq1_eq8(fns, alphas, betas):
    R = np.eye(3)
    p = np.zeros(3)
    for a, b in zip(alphas, betas):
        p = p + R @ eq8(a, b)
        R = R @ eq1(a, b)
    pt, Rt = fns.tip_pose(to_bending(np.column_stack([alphas, betas])))
    np.testing.assert_allclose(arr(pt).ravel(), p, atol=1e-13)
    np.testing.assert_allclose(arr(Rt), R, atol=1e-13)


def test_euler_zyx_eq3():
    r, p, y = ca.SX.sym("r"), ca.SX.sym("p"), ca.SX.sym("y")
    f = ca.Function("E", [r, p, y], [euler_zyx(r, p, y)])
    Rx = rodrigues([1, 0, 0], 0.3)
    Ry = rodrigues([0, 1, 0], -0.4)
    Rz = rodrigues([0, 0, 1], 1.1)
    np.testing.assert_allclose(arr(f(0.3, -0.4, 1.1)), Rz @ Ry @ Rx, atol=1e-15)


@given(st.lists(st.floats(0, math.pi / 2), min_size=3, max_size=3), st.lists(st.floats(-math.pi, math.pi), min_size=3, max_size=3))
@settings(max_examples=30)
def test_tendon_lengths_against_discretised_arc(model, fns, alphas, betas):
    """Each tendon's length by summing chords of its path through 400 sub-disks per section."""
    u = to_bending(np.column_stack([alphas, betas]))
    lengths = arr(fns.tendon_lengths(u)[0]).ravel()
    steps = 400
    k = 0
    for i, sec in enumerate(model.sections):
        for th in sec.tendon_angles:
            off = sec.pitch_radius * np.array([math.cos(th), math.sin(th), 0])
            R, p = np.eye(3), np.zeros(3)
            total, prev = 0.0, off.copy()
            for j in range(i + 1):
                a, b = alphas[j], betas[j]
                for s in range(1, steps + 1):
                    f = s / steps
                    aa = a * f
                    q = p + R @ (eq8(aa, b, 0.12 * f) + eq1(aa, b) @ off)
                    total += np.linalg.norm(q - prev)
                    prev = q
                p = p + R @ eq8(a, b)
                R = R @ eq1(a, b)
            assert abs(total - lengths[k]) < 2e-6
            k += 1


def _configs(rng, n):
    """Random, near-straight and exactly straight configurations of three sections."""
    out = [np.zeros(6)]
    for k in range(n):
        scale = (1.0, 1e-3, 1e-9)[k % 3]
        out.append(rng.uniform(-1.1, 1.1, 6) * scale)
    return out


def test_geometric_tip_jacobian_equals_automatic_differentiation(model):
    lengths = [s.length for s in model.sections]
    u = ca.SX.sym("u", 6)
    R, p, dR, dp, w = kin.tip_pose_jacobian(u, lengths, 0.36, 0.5, angular=True)
    R_ad, p_ad = kin.tip_pose(u, lengths)
    geometric = ca.Function("g", [u], [ca.horzcat(*dp), ca.horzcat(*[ca.vec(d) for d in dR]), ca.horzcat(*w)])
    ad = ca.Function("a", [u], [ca.jacobian(p_ad / 0.36, u), ca.jacobian(0.5 * ca.vec(R_ad), u), R_ad])
    for x in _configs(np.random.default_rng(3), 60):
        Jp, JR, W = (arr(v) for v in geometric(x))
        Jp_ad, JR_ad, Rx = (arr(v) for v in ad(x))
        np.testing.assert_allclose(Jp, Jp_ad, atol=1e-14)
        np.testing.assert_allclose(JR, JR_ad, atol=1e-14)
        for j in range(6):  # dR = [w]x R
            np.testing.assert_allclose(arr(skew(W[:, j])) @ Rx, JR[:, j].reshape(3, 3, order="F"), atol=1e-14)


def test_normal_equations_equal_those_of_the_residual(fns):
    from pcckit.geometry import quaternion_to_rotation

    rng = np.random.default_rng(4)
    for x in _configs(rng, 60):
        pd, Rd = rng.normal(size=3) * 0.2, quaternion_to_rotation(rng.normal(size=4))
        r, J = (arr(v) for v in fns.ik_pose_residual(x, pd, Rd))
        r2, A, g = (arr(v) for v in fns.ik_pose_normal(x, pd, Rd))
        np.testing.assert_array_equal(r2, r)
        np.testing.assert_allclose(A, J.T @ J, atol=1e-13)
        np.testing.assert_allclose(g.ravel(), J.T @ r.ravel(), atol=1e-13)
