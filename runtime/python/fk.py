"""Forward kinematics: section configurations from the roll and pitch of every end disk.

Default solver ``exact``: each section's eqs. (4)-(7) solved in closed form from the disk below,
then Gauss-Newton/Levenberg-Marquardt on the stacked residual (which also fits noisy data).
Baseline ``paper-gd``: the paper's Algorithm 1, gradient steps with eps = 0.05.

Yaw is not observable; rotations about the gravity direction are not either, so a section
whose bending axis is parallel to gravity in the frame below is not determined by the data.
"""

from __future__ import annotations

import math

import numpy as np

from pcckit.symbolic import RobotModel, model_functions

from .geometry import gravity_from_roll_pitch, paper_to_alpha_beta, to_alpha_beta, to_bending, vector_angle
from .lm import levenberg_marquardt, normal_equations
from .results import Solution

FK_SOLVERS = ("exact", "paper-gd")
PAPER_EPS = 0.05


class InputError(ValueError):
    """Input a solver cannot take (wrong count, NaN or infinity)."""


def _np(x) -> np.ndarray:
    return np.asarray(x, dtype=float)


def check_imu(model: RobotModel, imu) -> np.ndarray:
    """Validate (roll, pitch) per disk, one or more readings; returns a (K, N, 2) array."""
    a = np.asarray(imu, dtype=float)
    n = 2 * model.n_sections
    if a.size == 0 or a.size % n:
        raise InputError(
            f"expected {n} IMU values (roll and pitch of {model.n_sections} disks) per reading, got {a.size}"
        )
    if not np.all(np.isfinite(a)):
        raise InputError("IMU values must be finite numbers (got NaN or infinity)")
    return a.reshape(-1, model.n_sections, 2)


def closed_form_section(g_prev: np.ndarray, g_meas: np.ndarray) -> np.ndarray:
    """Bending vector u with R(u)^T g_prev = g_meas, eq. (6) solved exactly (unit inputs).

    Writing R = Rz(c) Ry(alpha) Rz(-c): R leaves the component along (-sin c, cos c, 0) alone,
    which fixes c from g_meas - g_prev; alpha is then the angle between the rotated remainders.
    """
    a = g_prev / np.linalg.norm(g_prev)
    b = g_meas / np.linalg.norm(g_meas)
    wx, wy = b[0] - a[0], b[1] - a[1]
    if math.hypot(wx, wy) < 1e-300:
        return np.zeros(2)
    c = math.atan2(wy, wx)
    cc, sc = math.cos(c), math.sin(c)
    ax, bx = cc * a[0] + sc * a[1], cc * b[0] + sc * b[1]
    alpha = math.atan2(b[2] * ax - bx * a[2], b[2] * a[2] + bx * ax)
    return np.array([alpha * cc, alpha * sc])


def _finish(model, fns, u, g_meas, solver, converged, iterations, message="") -> Solution:
    g_fit = _np(fns.imu_gravity(u)).ravel()
    r = g_fit - g_meas
    worst = max(vector_angle(g_fit[3 * i : 3 * i + 3], g_meas[3 * i : 3 * i + 3]) for i in range(model.n_sections))
    p, R = fns.tip_pose(u)
    return Solution(
        kind="fk",
        solver=solver,
        converged=converged,
        iterations=iterations,
        u=u,
        position_error=None,
        orientation_error=worst,
        tendon_lengths=_np(fns.tendon_lengths(u)[0]).ravel(),
        tip_position=_np(p).ravel(),
        tip_rotation=_np(R),
        residual=float(np.linalg.norm(r)),
        message=message,
    )


def solve_fk(
    model: RobotModel,
    imu,
    solver: str = "exact",
    tol: float = 1e-12,
    max_iter: int | None = None,
    start=None,
) -> Solution:
    """Configuration from end-disk (roll, pitch) pairs in rad, base disk first.

    ``imu`` holds one reading (2N values) or K readings (K x 2N) fitted together in the least
    squares sense. ``start`` is a stacked u (paper-gd only).
    """
    rp = check_imu(model, imu)
    fns = model_functions(model)
    samples = [gravity_from_roll_pitch(r) for r in rp]
    g_meas = np.mean(samples, axis=0)
    n = model.n_sections
    if solver == "exact":
        u = np.zeros(2 * n)
        g_prev = np.array([0.0, 0.0, 1.0])
        for i in range(n):
            u[2 * i : 2 * i + 2] = closed_form_section(g_prev, g_meas[3 * i : 3 * i + 3])
            g_prev = _np(fns.imu_gravity(u)).ravel()[3 * i : 3 * i + 3]

        def evaluate(x):
            rs, Js = zip(*(fns.fk_residual(x, g) for g in samples))
            return normal_equations(np.concatenate([_np(r).ravel() for r in rs]), np.vstack([_np(J) for J in Js]))

        def stationary(x, r):
            return float(np.linalg.norm(r)) <= tol

        out = levenberg_marquardt(evaluate, u, stationary, max_iter or 50)
        # noisy or over-determined data leaves a residual: converged means a stationary point
        grad = float(np.max(np.abs(out.g)))
        converged = out.status == "done" or grad <= 1e-10
        sol = _finish(model, fns, out.u, g_meas, solver, converged, out.iterations)
        sol.residual = float(np.linalg.norm(out.r))
        return sol
    if solver == "paper-gd":
        g_meas = np.concatenate([g / np.linalg.norm(g) for g in g_meas.reshape(-1, 3)])
        return _paper_gd(model, fns, g_meas, tol, max_iter or 5000, start)
    raise InputError(f"unknown FK solver '{solver}' (expected one of: {', '.join(FK_SOLVERS)})")


def _paper_gd(model, fns, g_meas, tol, max_iter, start) -> Solution:
    """Algorithm 1: zeta_k += eps J_k^T (g_meas_k - R_k^T g_{k-1}), section by section."""
    n = model.n_sections
    zeta = np.zeros((n, 2)) if start is None else to_alpha_beta(start)
    f = fns.fk_section_paper
    it = 0
    for it in range(1, max_iter + 1):
        g_prev = np.array([0.0, 0.0, 1.0])
        worst = 0.0
        for i in range(n):
            r, J = f(zeta[i], g_prev, g_meas[3 * i : 3 * i + 3])
            r, J = _np(r).ravel(), _np(J)
            zeta[i] -= PAPER_EPS * (J.T @ r)
            worst = max(worst, float(np.linalg.norm(r)))
            g_prev = _np(fns.imu_gravity(to_bending(zeta))).ravel()[3 * i : 3 * i + 3]
        if worst <= tol:
            break
    u = to_bending(paper_to_alpha_beta(zeta))
    g_fit = _np(fns.imu_gravity(u)).ravel()
    return _finish(model, fns, u, g_meas, "paper-gd", bool(np.linalg.norm(g_fit - g_meas) <= 10 * tol), it)
