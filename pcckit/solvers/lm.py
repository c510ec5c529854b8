"""Projected Levenberg-Marquardt over stacked bending vectors, with per-section bending bounds."""

from __future__ import annotations

import math

from dataclasses import dataclass
from typing import Callable

import numpy as np

from pcckit.symbolic.lm_constants import (ABANDON_COST, ABANDON_ITER, DECREASE, FK_LAMBDA, INCREASE, LAMBDA_MAX,
                                          CLOSE_COST, GEODESIC_RATIO, HOLD_WEIGHT, LAMBDA_MIN, ON_BOUND_RTOL,
                                          PINNED_COST, PINNED_ITER, PINNED_SECTIONS, SINGULAR, STATIONARY_ROUNDING,
                                          STATIONARY_TOL)

EPS = float(np.finfo(float).eps)

LAMBDA_INIT = FK_LAMBDA  # the default: constant damping, as the FK


def project_to_bounds(u: np.ndarray, radii: np.ndarray | None) -> np.ndarray:
    """Scale each section's bending vector back onto the disk |u_i| <= max_bending_i."""
    if radii is None:
        return u
    uu = u.reshape(-1, 2)
    norms = np.hypot(uu[:, 0], uu[:, 1])
    scale = np.where(norms > radii, radii / np.maximum(norms, 1e-300), 1.0)
    return (uu * scale[:, None]).ravel()


def on_bounds(u: np.ndarray, radii: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Which sections of u are on their bending bound, as `project_to_bounds` leaves them (to
    rounding; ON_BOUND_RTOL), and every section's |u_i|^2."""
    uu = u.reshape(-1, 2)
    r = np.asarray(radii, dtype=float) * (1.0 - ON_BOUND_RTOL)
    sq = uu[:, 0] * uu[:, 0] + uu[:, 1] * uu[:, 1]
    return sq >= r * r, sq


def bound_normals(u: np.ndarray, radii: np.ndarray) -> list[tuple[int, float, float]]:
    """(i, n0, n1) for every section i of u on its bending bound, (n0, n1) = u_i / |u_i| its
    outward unit normal (the C runtime's bound_normal, its operations in its order)."""
    uu = u.reshape(-1, 2)
    held, sqs = on_bounds(u, radii)
    out = []
    for i in np.flatnonzero(held):
        nrm = math.sqrt(float(sqs[i]))
        out.append((int(i), float(uu[i, 0]) / nrm, float(uu[i, 1]) / nrm))
    return out


def sections_on_bound(u: np.ndarray, radii: np.ndarray) -> int:
    """How many sections of u are on their bending bound (`on_bounds`)."""
    return int(np.sum(on_bounds(u, radii)[0]))


def hold_bounds(u: np.ndarray, du: np.ndarray, A: np.ndarray, g: np.ndarray, damp: float,
                radii: np.ndarray) -> np.ndarray:
    """The step du (u + du the trial) solved again when it would leave a section's bound outwards
    from a point on it: HOLD_WEIGHT x (trace A + damp) added in that section's radial direction
    (the C runtime's hold_bounds, its operations in its order)."""
    dd = du.reshape(-1, 2)
    A2, weight = None, 0.0
    for i, n0, n1 in bound_normals(u, radii):
        if not n0 * float(dd[i, 0]) + n1 * float(dd[i, 1]) > 0.0:
            continue
        if A2 is None:
            A2 = np.array(A, dtype=float)
            for k in range(len(A2)):
                weight += A2[k, k]
            weight = HOLD_WEIGHT * (weight + damp)
        a, b = 2 * i, 2 * i + 1
        A2[a, a] += weight * n0 * n0
        A2[b, a] += weight * n1 * n0
        A2[a, b] += weight * n0 * n1
        A2[b, b] += weight * n1 * n1
    if A2 is None:
        return du
    try:
        c = np.linalg.cholesky(A2 + damp * np.eye(len(A2)))
    except np.linalg.LinAlgError:
        return du
    return -np.linalg.solve(c.T, np.linalg.solve(c, g))


def stationarity(u: np.ndarray, r: np.ndarray, A: np.ndarray, g: np.ndarray, radii: np.ndarray) -> tuple[float, bool]:
    """First-order stationarity of |r|^2 / 2 at u within the bending bounds: (kappa, stationary).

    kappa = |P g| / (sqrt(trace A) |r|) with g = J^T r and A = J^T J, P g being g without its
    outward radial part on a section at its bound whose descent direction -g points outwards (the
    bound's multiplier takes it): 0 at a stationary point of the bounded problem, at most 1; 1 when
    r or A is zero or not finite. ``stationary``: |P g| <= sqrt(trace A) (STATIONARY_TOL |r| +
    STATIONARY_ROUNDING eps). The C runtime's `stationary`, its operations in its order."""
    pg = np.array(g, dtype=float).ravel()
    for i, n0, n1 in bound_normals(np.asarray(u, float), radii):
        gn = n0 * pg[2 * i] + n1 * pg[2 * i + 1]
        if gn < 0.0:
            pg[2 * i] -= gn * n0
            pg[2 * i + 1] -= gn * n1
    tr = 0.0
    for k in range(len(pg)):
        tr += float(A[k, k])
    tr = math.sqrt(tr)
    rn = math.sqrt(float(r @ r))
    pgn = math.sqrt(float(pg @ pg))
    den = tr * rn
    if not (den > 0.0) or not math.isfinite(den) or not math.isfinite(pgn):
        return 1.0, False
    return pgn / den, pgn <= tr * (STATIONARY_TOL * rn + STATIONARY_ROUNDING * EPS)


def normal_equations(r: np.ndarray, J: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(r, J^T J, J^T r): what `levenberg_marquardt` needs from a residual and its Jacobian."""
    return r, J.T @ J, J.T @ r


@dataclass
class LMOutcome:
    u: np.ndarray
    r: np.ndarray
    A: np.ndarray  # J^T J at u
    g: np.ndarray  # J^T r at u
    iterations: int  # residual evaluations after the first, i.e. trial steps
    status: str  # "done", "stalled", "max_iter"
    extended: bool = False  # took the extra, accelerated steps of ``extend``


def levenberg_marquardt(
    evaluate: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]],
    u0: np.ndarray,
    done: Callable[[np.ndarray, np.ndarray], bool],
    max_iter: int,
    radii: np.ndarray | None = None,
    grad_tol: float = 1e-15,
    lambda_init: float = LAMBDA_INIT,
    scaled: bool = False,
    abandon: bool = False,
    extend: tuple[int, Callable[[np.ndarray, np.ndarray], np.ndarray]] | None = None,
    hold: bool = False,
) -> LMOutcome:
    """Minimise |r(u)|^2 / 2 from u0 until ``done(u, r)``, a stall, or ``max_iter`` trial steps.

    ``evaluate(u)`` returns (r, J^T J, J^T r) (see `normal_equations`). Each trial solves
    (J^T J + lambda I) du = -J^T r, projects u + du onto the bounds and is accepted when it lowers
    the cost (mu / DECREASE), else rejected (mu * INCREASE; pcckit.symbolic.lm_constants). The damping is lambda = mu, or with ``scaled``
    lambda = mu |r| (Fan and Yuan 2005), which vanishes with the residual at a zero-residual
    solution, so convergence stays fast where J^T J is singular (the straight pose). A stall is mu
    above 1e10 or a gradient below ``grad_tol``: a local minimum for the caller to restart from.
    With ``abandon``, an attempt still above ABANDON_COST after ABANDON_ITER steps ends as
    "max_iter", and so does one above PINNED_COST after PINNED_ITER steps with PINNED_SECTIONS
    sections (all, with fewer) on their bounds. With ``extend = (steps, accel)``, a run at
    ``max_iter`` with a cost below CLOSE_COST takes up to ``steps`` more, and to each of them adds
    half its geodesic acceleration -(J^T J + lambda I)^-1 accel(u, du) (Transtrum and Sethna 2012)
    when that is at most GEODESIC_RATIO / 2 of the step. With ``hold``, a step that would leave a
    bound outwards from a point on it is solved again with that direction held (`hold_bounds`).
    """
    u = project_to_bounds(np.asarray(u0, dtype=float).copy(), radii)
    r, A, g = evaluate(u)
    cost = 0.5 * float(r @ r)
    lam = lambda_init
    n = u.size
    it = 0
    extended = False
    while True:
        if done(u, r):
            return LMOutcome(u, r, A, g, it, "done", extended)
        if it >= max_iter:
            if extend is None or extended or not cost < CLOSE_COST or extend[0] < 1:
                return LMOutcome(u, r, A, g, it, "max_iter", extended)
            max_iter += extend[0]
            extended = True
        if abandon and it == ABANDON_ITER and cost > ABANDON_COST:
            return LMOutcome(u, r, A, g, it, "max_iter", extended)
        if (abandon and radii is not None and it == PINNED_ITER and cost > PINNED_COST
                and sections_on_bound(u, radii) >= min(PINNED_SECTIONS, len(radii))):
            return LMOutcome(u, r, A, g, it, "max_iter", extended)
        if float(np.max(np.abs(g))) < grad_tol:
            return LMOutcome(u, r, A, g, it, "stalled", extended)
        damp = max(lam * math.sqrt(2.0 * cost), LAMBDA_MIN) if scaled else lam
        try:  # the C runtime's LDL^T: a matrix that is not positive definite raises the damping
            c = np.linalg.cholesky(A + damp * np.eye(n))
        except np.linalg.LinAlgError:
            lam *= SINGULAR
            if lam > LAMBDA_MAX:
                return LMOutcome(u, r, A, g, it, "stalled", extended)
            continue
        du = -np.linalg.solve(c.T, np.linalg.solve(c, g))
        if extended:
            h = np.asarray(extend[1](u, du), dtype=float).ravel()
            if np.all(np.isfinite(h)):
                x = np.linalg.solve(c.T, np.linalg.solve(c, h))
                if 4.0 * float(x @ x) <= GEODESIC_RATIO * GEODESIC_RATIO * float(du @ du):
                    du = du - 0.5 * x
        if hold and radii is not None:
            du = hold_bounds(u, du, A, g, damp, radii)
        un = project_to_bounds(u + du, radii)
        rn, An, gn = evaluate(un)
        it += 1
        cn = 0.5 * float(rn @ rn)
        if cn < cost:
            u, r, A, g, cost = un, rn, An, gn, cn
            lam = max(lam / DECREASE, LAMBDA_MIN)
        else:
            lam *= INCREASE
            if lam > LAMBDA_MAX:
                return LMOutcome(u, r, A, g, it, "stalled", extended)
