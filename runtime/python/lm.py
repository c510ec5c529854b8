"""Projected Levenberg-Marquardt over stacked bending vectors, with per-section bending bounds."""

from __future__ import annotations

import math

from dataclasses import dataclass
from typing import Callable

import numpy as np

from pcckit.symbolic.lm_constants import (ABANDON_COST, ABANDON_ITER, DECREASE, FK_LAMBDA, INCREASE, LAMBDA_MAX,
                                          LAMBDA_MIN, SINGULAR)

LAMBDA_INIT = FK_LAMBDA  # the default: constant damping, as the FK


def project_to_bounds(u: np.ndarray, radii: np.ndarray | None) -> np.ndarray:
    """Scale each section's bending vector back onto the disk |u_i| <= max_bending_i."""
    if radii is None:
        return u
    uu = u.reshape(-1, 2)
    norms = np.hypot(uu[:, 0], uu[:, 1])
    scale = np.where(norms > radii, radii / np.maximum(norms, 1e-300), 1.0)
    return (uu * scale[:, None]).ravel()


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
) -> LMOutcome:
    """Minimise |r(u)|^2 / 2 from u0 until ``done(u, r)``, a stall, or ``max_iter`` trial steps.

    ``evaluate(u)`` returns (r, J^T J, J^T r) (see `normal_equations`). Each trial solves
    (J^T J + lambda I) du = -J^T r, projects u + du onto the bounds and is accepted when it lowers
    the cost (mu / DECREASE), else rejected (mu * INCREASE; pcckit.symbolic.lm_constants). The damping is lambda = mu, or with ``scaled``
    lambda = mu |r| (Fan and Yuan 2005), which vanishes with the residual at a zero-residual
    solution, so convergence stays fast where J^T J is singular (the straight pose). A stall is mu
    above 1e10 or a gradient below ``grad_tol``: a local minimum for the caller to restart from.
    With ``abandon``, an attempt still above ABANDON_COST after ABANDON_ITER steps ends as
    "max_iter".
    """
    u = project_to_bounds(np.asarray(u0, dtype=float).copy(), radii)
    r, A, g = evaluate(u)
    cost = 0.5 * float(r @ r)
    lam = lambda_init
    n = u.size
    it = 0
    while it < max_iter:
        if done(u, r):
            return LMOutcome(u, r, A, g, it, "done")
        if abandon and it == ABANDON_ITER and cost > ABANDON_COST:
            return LMOutcome(u, r, A, g, it, "max_iter")
        if float(np.max(np.abs(g))) < grad_tol:
            return LMOutcome(u, r, A, g, it, "stalled")
        damp = max(lam * math.sqrt(2.0 * cost), LAMBDA_MIN) if scaled else lam
        try:  # the C runtime's LDL^T: a matrix that is not positive definite raises the damping
            c = np.linalg.cholesky(A + damp * np.eye(n))
        except np.linalg.LinAlgError:
            lam *= SINGULAR
            if lam > LAMBDA_MAX:
                return LMOutcome(u, r, A, g, it, "stalled")
            continue
        du = -np.linalg.solve(c.T, np.linalg.solve(c, g))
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
                return LMOutcome(u, r, A, g, it, "stalled")
    return LMOutcome(u, r, A, g, it, "done" if done(u, r) else "max_iter")
