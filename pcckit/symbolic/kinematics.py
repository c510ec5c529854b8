"""Piecewise-constant-curvature kinematics as CasADi expressions.

Configuration of section i: bending angle alpha_i >= 0 and bending direction beta_i. The
distal disk normal of a section is (sin a sin b, sin a cos b, cos a) in the proximal frame.

Solvers work in the *bending vector* u_i = alpha_i * (sin beta_i, cos beta_i), which is smooth
at the straight configuration where (alpha, beta) is singular. Every map here is written
through the even functions sinc(alpha) = sin(alpha)/alpha and
versc(alpha) = (1 - cos(alpha))/alpha**2 of theta = alpha**2, evaluated by a Taylor series near
alpha = 0, so values and all derivatives are exact and finite at and near the straight pose.

Functions take CasADi SX expressions and return SX expressions; `pcckit.symbolic.functions`
wraps them into numeric `casadi.Function` objects.
"""

from __future__ import annotations

import math

import casadi as ca

from pcckit.geometry.rotations import skew

# Below alpha**2 = _THETA_SWITCH the Taylor series are used. At the switch the series
# truncation errors are < 1e-20 and the closed forms' derivative cancellation errors < 3e-14.
_THETA_SWITCH = 0.04
_SINC_TAYLOR = (1.0, -1 / 6, 1 / 120, -1 / 5040, 1 / 362880, -1 / 39916800, 1 / 6227020800)
_COS_TAYLOR = (1.0, -1 / 2, 1 / 24, -1 / 720, 1 / 40320, -1 / 3628800, 1 / 479001600)
_LEFT_JACOBIAN_TAYLOR = tuple((-1) ** k / math.factorial(2 * k + 3) for k in range(8))

# Within the IK's bending bounds (alpha <= max_bending <= pi, `RobotModel` validation; the solvers
# project onto them before every evaluation) the same Taylor series serve the whole range: at
# alpha = 1.1 pi their truncation errors are below 1e-17, relative. Functions built ``bounded``
# are polynomials in u: no sine, cosine, square root, division or branch, so the C compiler can
# evaluate several targets in the lanes of one vector register (pcckit.codegen.lanes).
BOUNDED_ALPHA = 1.1 * math.pi
_SINC_BOUNDED = tuple((-1) ** k / math.factorial(2 * k + 1) for k in range(11))
_COS_BOUNDED = tuple((-1) ** k / math.factorial(2 * k) for k in range(12))
_LEFT_JACOBIAN_BOUNDED = tuple((-1) ** k / math.factorial(2 * k + 3) for k in range(14))


def _series(coefficients, x):
    out = 0
    for c in reversed(coefficients):
        out = out * x + c
    return out


def half_angle_terms(theta, bounded=False):
    """(sin(h)/h, cos(h)) with h = a/2, as smooth functions of theta = a**2.

    Every PCC map needs only these two, so each section costs one sine/cosine pair; ``bounded``:
    their Taylor polynomials, exact to rounding for a <= BOUNDED_ALPHA.
    """
    if bounded:
        q = theta * 0.25  # exact, and no division in the generated code
        return _series(_SINC_BOUNDED, q), _series(_COS_BOUNDED, q)
    small = theta < _THETA_SWITCH
    h = ca.sqrt(ca.if_else(small, _THETA_SWITCH, theta)) / 2
    q = theta * 0.25  # h**2
    s = ca.if_else(small, _series(_SINC_TAYLOR, q), ca.sin(h) / h)
    c = ca.if_else(small, _series(_COS_TAYLOR, q), ca.cos(h))
    return s, c


def sinc_of_sq(theta, bounded=False):
    """sin(a)/a as a function of theta = a**2 (smooth, exact at theta = 0): sinc(a/2) cos(a/2)."""
    s, c = half_angle_terms(theta, bounded)
    return s * c


def versc_of_sq(theta, bounded=False):
    """(1 - cos a)/a**2 as a function of theta = a**2; equals sinc(a/2)**2 / 2 (no cancellation)."""
    s, _ = half_angle_terms(theta, bounded)
    return 0.5 * s * s


def left_jacobian_coefficient_of_sq(theta, bounded=False):
    """(a - sin a)/a**3 = (1 - sinc a)/a**2 as a function of theta = a**2 (SO(3) left Jacobian)."""
    if bounded:
        return _series(_LEFT_JACOBIAN_BOUNDED, theta)
    small = theta < _THETA_SWITCH
    safe = ca.if_else(small, 1.0, theta)
    series = _series(_LEFT_JACOBIAN_TAYLOR, theta)
    return ca.if_else(small, series, (1 - sinc_of_sq(theta)) / safe)


def bending_vector(alpha, beta):
    """u = alpha * (sin beta, cos beta)."""
    return ca.vertcat(alpha * ca.sin(beta), alpha * ca.cos(beta))


def section_rotation(u, bounded=False):
    """Rotation R_{i-1}^i of one section from its bending vector u (eq. (1)).

    Rodrigues' formula about the in-plane axis (-cos beta, sin beta, 0) by alpha; identical to
    eq. (1) entry by entry. ``bounded``: see `half_angle_terms`.
    """
    ux, uy = u[0], u[1]
    theta = ux * ux + uy * uy
    w = ca.vertcat(-uy, ux, 0)
    K = skew(w)
    return ca.SX.eye(3) + sinc_of_sq(theta, bounded) * K + versc_of_sq(theta, bounded) * (K @ K)


def section_translation(u, length, bounded=False):
    """Translation t_{i-1}^i of one section from its bending vector u (eq. (8)).

    (L/a (1 - cos a) sin b, L/a (1 - cos a) cos b, L/a sin a) = L (versc * u, sinc).
    """
    theta = u[0] * u[0] + u[1] * u[1]
    v = versc_of_sq(theta, bounded)
    return length * ca.vertcat(v * u[0], v * u[1], sinc_of_sq(theta, bounded))


def split_config(u, n_sections: int):
    """Per-section 2-vectors of a stacked configuration vector."""
    return [u[2 * i : 2 * i + 2] for i in range(n_sections)]


def disk_poses(u, lengths, bounded=False):
    """Base-frame poses (R_b^i, p_b^i) of every end disk, i = 1..N (eq. (9) applied per disk)."""
    R = ca.SX.eye(3)
    p = ca.vertcat(0, 0, 0)
    poses = []
    for ui, L in zip(split_config(u, len(lengths)), lengths):
        p = p + R @ section_translation(ui, L, bounded)
        R = R @ section_rotation(ui, bounded)
        poses.append((R, p))
    return poses


def tip_pose(u, lengths):
    """Tip pose (R_ee, t_ee) (eq. (9))."""
    return disk_poses(u, lengths)[-1]


def section_angular_jacobian(u, bounded=False):
    """Body-frame angular velocity of R(u) per unit change of u_x and of u_y (3x2).

    R(u) = exp([phi]x) with phi = (-u_y, u_x, 0) (eq. (1)); d R = [J_l(phi) d phi]x R with the
    SO(3) left Jacobian J_l = I + versc [phi]x + ((a - sin a)/a^3) [phi]x^2.
    """
    theta = u[0] * u[0] + u[1] * u[1]
    K = skew(ca.vertcat(-u[1], u[0], 0))
    Jl = ca.SX.eye(3) + versc_of_sq(theta, bounded) * K + left_jacobian_coefficient_of_sq(theta, bounded) * (K @ K)
    return ca.horzcat(Jl[:, 1], -Jl[:, 0])


def tip_pose_jacobian(u, lengths, position_scale=1.0, rotation_scale=1.0, angular=False, bounded=False):
    """Tip pose (R, p) and the exact derivatives of p / position_scale and of
    R * rotation_scale: lists dR[j] (3x3) and dp[j] (3), one per entry of u; with ``angular``
    also the spatial angular velocities w[j] (3, times rotation_scale), dR[j] = [w[j]]x R.

    Geometric form of the derivative of eq. (9): a change of u_ij turns everything distal of the
    base of section i by the spatial angular velocity w = P_{i-1} w_body, so
    dR = [w]x R and dp = P_{i-1} dt_i + w x (p_tip - p_i). Equal to automatic differentiation of
    `tip_pose`, in fewer operations (the scales are folded into w and the lever arms).
    ``bounded``: see `half_angle_terms`.
    """
    us = split_config(u, len(lengths))
    poses = disk_poses(u, lengths, bounded)
    R, p = poses[-1]
    dR, dp, ws = [], [], []
    prev_R = ca.SX.eye(3)
    for i, (ui, L) in enumerate(zip(us, lengths)):
        W = prev_R @ section_angular_jacobian(ui, bounded)
        DT = prev_R @ ca.jacobian(section_translation(ui, L / position_scale, bounded), ui)
        lever = (p - poses[i][1]) * (1.0 / position_scale)  # a product: no division in the generated code
        for j in range(2):
            w = W[:, j]
            ws.append(rotation_scale * w)
            dR.append(skew(ws[-1]) @ R)
            dp.append(DT[:, j] + ca.cross(w, lever))
        prev_R = poses[i][0]
    return (R, p, dR, dp, ws) if angular else (R, p, dR, dp)


def _against(R, up):
    """R^T up: the unit vector against gravity (base frame) in the frame R; row 3 of R when upright."""
    up = tuple(float(x) for x in up)
    if up == (0.0, 0.0, 1.0):
        return R[2, :].T
    if up == (0.0, 0.0, -1.0):
        return -R[2, :].T
    return R.T @ ca.DM(up)


def disk_gravity_directions(u, lengths, up=(0.0, 0.0, 1.0)):
    """(R_b^i)^T up for every end disk: what an accelerometer-only IMU observes (eqs. (4)-(6)), the
    specific force's direction; ``up`` is `RobotModel.up` (the base z axis for an upright robot)."""
    return [_against(R, up) for R, _ in disk_poses(u, lengths)]


def imu_gravity_directions(u, lengths, mountings, up=(0.0, 0.0, 1.0)):
    """R_imu^T up for every IMU, R_imu = R_disk M (M row-major 9-tuples, `RobotModel.imu_mountings`):
    the direction a mounted IMU's accelerometer senses, M^T times its disk's."""
    out = []
    for g, m in zip(disk_gravity_directions(u, lengths, up), mountings):
        if tuple(m) == (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0):
            out.append(g)
        else:
            out.append(ca.DM(ca.reshape(ca.DM(m), 3, 3)) @ g)  # reshape is column-major: M^T
    return out


def tendon_length_changes(u, sections):
    """Length of every tendon minus its straight length, section by section.

    Under PCC a tendon at angle t and pitch radius r in a section with bending vector u is
    shortened by r * (cos t * u_x + sin t * u_y) (the arc offset r * alpha * cos(t - bend
    direction)); tendon j of section i runs through sections 1..i at its own (t, r).
    """
    us = split_config(u, len(sections))
    out = []
    for i, sec in enumerate(sections):
        for t in sec.tendon_angles:
            c, s = _cos_sin(t)
            dl = 0
            for k in range(i + 1):
                dl = dl - sec.pitch_radius * (c * us[k][0] + s * us[k][1])
            out.append(dl)
    return ca.vertcat(*out)


def tendon_lengths(u, sections):
    """Absolute tendon lengths: sum of proximal arc lengths plus the bending change."""
    straight = []
    for i, sec in enumerate(sections):
        base = sum(s.length for s in sections[: i + 1])
        straight += [base] * len(sec.tendon_angles)
    return ca.vertcat(*straight) + tendon_length_changes(u, sections)


def _cos_sin(t: float):
    c, s = math.cos(t), math.sin(t)
    # exact zeros for the common multiples of 90 degrees keep generated code tidy
    c = 0.0 if abs(c) < 1e-15 else c
    s = 0.0 if abs(s) < 1e-15 else s
    return c, s
