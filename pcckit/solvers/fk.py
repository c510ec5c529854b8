"""Forward kinematics: section configurations from the roll and pitch of every end disk.

Default solver ``exact``: each section's eqs. (4)-(7) solved in closed form from the disk below,
refined by Levenberg-Marquardt when the readings are inconsistent. Several readings of one
configuration are fitted jointly in the least-squares sense, which is the exact fit of every
disk's mean gravity direction. Baseline ``paper-gd``: the paper's Algorithm 1, gradient steps
with eps = 0.05.

``converged`` means the fitted disk tilts reproduce the (mean) readings within ``tol`` and every
section is within its ``max_bending``; a fit beyond the bounds is returned, flagged in
``beyond_max_bending`` and not converged.

Yaw is not observable; rotations about the gravity direction are not either, so a section
whose bending axis is parallel to gravity in the frame below is not determined by the data.
"""

from __future__ import annotations

import math

import numpy as np

from pcckit.model import RobotModel
from pcckit.model.limits import INPUT_LIMIT
from pcckit.symbolic.paper_constants import EPS as PAPER_EPS

from pcckit.geometry import (gravity_from_roll_pitch, mounting_matrices, paper_to_alpha_beta, to_alpha_beta,
                             to_bending, vector_angle)
from pcckit.solvers.lm import levenberg_marquardt, normal_equations
from pcckit.results import BOUND_SLACK, InputError, Solution, beyond_bounds_rows

FK_SOLVERS = ("exact", "paper-gd")





def _np(x) -> np.ndarray:
    return np.asarray(x, dtype=float)


def imu_disk_gravity(model: RobotModel, rp) -> np.ndarray:
    """Stacked gravity directions in the end-disk frames from one reading's (roll, pitch) pairs:
    the IMU's own (third rows of eq. (3)) turned by its mounting, g_disk = M g_imu."""
    g = gravity_from_roll_pitch(rp)
    if not model.has_imu_mounting:
        return g
    return np.einsum("nij,nj->ni", mounting_matrices(model), g.reshape(-1, 3)).ravel()


def check_imu(model: RobotModel, imu) -> np.ndarray:
    """Validate (roll, pitch) per disk, one or more readings; returns a (K, N, 2) array."""
    a = np.asarray(imu, dtype=float)
    check_imu_values(model, a.ravel().tolist())
    return a.reshape(-1, model.n_sections, 2)


def check_imu_values(model: RobotModel, values: list) -> int:
    """Validate flat (roll, pitch) values of one or more readings; returns the reading count.
    The one check every FK entry point (CLI lines, solve_fk, both backends) goes through."""
    n = 2 * model.n_sections
    if not values or len(values) % n:
        raise InputError(
            f"expected {n} IMU values (roll and pitch of {model.n_sections} disks) per reading, got {len(values)}"
        )
    check_finite_in_range(values, "IMU values", "IMU values")
    return len(values) // n


def check_finite_in_range(values: list, name: str, range_name: str) -> None:
    """Refuse NaN, infinities and magnitudes beyond INPUT_LIMIT (as the C runtime does) in a
    non-empty list of floats; ``name`` and ``range_name`` name them in the two messages."""
    if not all(map(math.isfinite, values)):
        raise InputError(f"{name} must be finite numbers (got NaN or infinity)")
    if max(map(abs, values)) > INPUT_LIMIT:
        raise InputError(f"{range_name} must be at most {INPUT_LIMIT:g} in magnitude")


def check_range(a, what: str) -> None:
    """Refuse magnitudes beyond INPUT_LIMIT (as the C runtime does)."""
    if np.any(np.abs(a) > INPUT_LIMIT):
        raise InputError(f"{what} must be at most {INPUT_LIMIT:g} in magnitude")


def beyond_bounds(model: RobotModel, u, slack: float = BOUND_SLACK) -> list[int]:
    """1-based indices of the sections whose alpha exceeds max_bending (relative ``slack``)."""
    return [int(i) + 1 for i in np.nonzero(beyond_bounds_rows(model, np.asarray(u, float)[None, :], slack)[0])[0]]





def mean_direction(samples: np.ndarray, n_sections: int) -> np.ndarray:
    """Each disk's mean measured gravity direction (unit), over the readings ``samples`` (K x 3N)."""
    if len(samples) == 1:
        return samples[0]
    g = np.mean(samples, axis=0).reshape(n_sections, 3)
    norm = np.linalg.norm(g, axis=1)
    if np.any(norm <= 1e-6):
        raise InputError(f"the readings of disk {int(np.argmax(norm <= 1e-6)) + 1} cancel out: no mean tilt")
    return (g / norm[:, None]).ravel()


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


def _finish(model, fns, u, g_mean, samples, solver, fit_tol, iterations) -> Solution:
    g_fit = _np(fns.imu_gravity(u)).ravel()
    fit_error = float(np.linalg.norm(g_fit - g_mean))
    worst = max(vector_angle(g_fit[3 * i : 3 * i + 3], g_mean[3 * i : 3 * i + 3]) for i in range(model.n_sections))
    p, R = fns.tip_pose(u)
    beyond = beyond_bounds(model, u)
    fitted = fit_error <= fit_tol
    message = "" if fitted else "the readings are not fit within the tolerance"
    if beyond:
        message = f"sections {', '.join(map(str, beyond))} bend beyond max_bending"
    return Solution(
        kind="fk",
        solver=solver,
        converged=bool(fitted and not beyond),
        iterations=iterations,
        u=u,
        position_error=None,
        orientation_error=worst,
        tendon_lengths=_np(fns.tendon_lengths(u)[0]).ravel(),
        tip_position=_np(p).ravel(),
        tip_rotation=_np(R),
        residual=float(np.linalg.norm(samples - g_fit[None, :])),
        message=message,
        extra={"beyond_max_bending": beyond},
    )


def solve_fk(
    model: RobotModel,
    imu,
    solver: str = "exact",
    tol: float = 1e-12,
    max_iter: int | None = None,
    start=None,
    backend: str = "python",
) -> Solution:
    """Configuration from end-disk (roll, pitch) pairs in rad, base disk first.

    ``imu`` holds one reading (2N values) or K readings (K x 2N) of one configuration, fitted
    jointly in the least-squares sense. ``start`` is a stacked u (paper-gd, Python backend only).
    ``backend`` is ``"python"`` (CasADi) or ``"c"`` (the generated C runtime, double precision);
    both give the same answer and are safe to call from any number of threads.
    """
    rp = check_imu(model, imu)
    samples = np.array([imu_disk_gravity(model, r) for r in rp])
    g_mean = mean_direction(samples, model.n_sections)  # refuses readings that cancel out, on both backends
    if solver not in FK_SOLVERS:
        raise InputError(f"unknown FK solver '{solver}' (expected one of: {', '.join(FK_SOLVERS)})")
    if max_iter is not None and (isinstance(max_iter, bool) or not isinstance(max_iter, int) or max_iter < 0):
        raise InputError(f"max_iter must be a non-negative integer, got {max_iter!r}")
    if not (isinstance(tol, (int, float)) and math.isfinite(tol) and tol > 0):
        raise InputError(f"tol must be a positive number, got {tol!r}")
    if backend == "c":
        from pcckit.native.clib import load

        if start is not None:
            raise InputError("start is not supported by the C backend's FK")
        budget = {"paper_max_iter": max_iter} if solver == "paper-gd" else {"fk_max_iter": max_iter}
        settings = {k: v for k, v in budget.items() if v is not None}
        return load(model, "double").fk(rp.reshape(len(rp), -1), solver, fk_tol=tol, **settings)
    if backend != "python":
        raise InputError(f"unknown backend '{backend}' (expected python or c)")
    from pcckit.symbolic import model_functions  # CasADi: the Python backend's alone

    fns = model_functions(model)
    n = model.n_sections
    if solver == "exact":
        u = np.zeros(2 * n)
        g_prev = np.array(model.up)
        for i in range(n):
            u[2 * i : 2 * i + 2] = closed_form_section(g_prev, g_mean[3 * i : 3 * i + 3])
            g_prev = _np(fns.imu_gravity(u)).ravel()[3 * i : 3 * i + 3]
        iterations = 0
        if float(np.linalg.norm(_np(fns.imu_gravity(u)).ravel() - g_mean)) > tol:

            def evaluate(x):
                r, J = fns.fk_residual(x, g_mean)
                return normal_equations(_np(r).ravel(), _np(J))

            out = levenberg_marquardt(evaluate, u, lambda x, r: float(np.linalg.norm(r)) <= tol,
                                      50 if max_iter is None else max_iter)
            u, iterations = out.u, out.iterations
        return _finish(model, fns, u, g_mean, samples, solver, tol, iterations)
    return _paper_gd(model, fns, g_mean, samples, tol, 5000 if max_iter is None else max_iter, start)


def _paper_gd(model, fns, g_meas, samples, tol, max_iter, start) -> Solution:
    """Algorithm 1: zeta_k += eps J_k^T (g_meas_k - R_k^T g_{k-1}), section by section."""
    n = model.n_sections
    zeta = np.zeros((n, 2)) if start is None else to_alpha_beta(start)
    f = fns.fk_section_paper
    it = 0
    for it in range(1, max_iter + 1):
        g_prev = np.array(model.up)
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
    return _finish(model, fns, u, g_meas, samples, "paper-gd", 10 * tol, it)
