"""Rod statics of the robot (pcckit.symbolic.mechanics): the shape under tendon tensions, a tip
force and moment, gravity, disk masses and a payload, by Newton's method with the exact Jacobian."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pcckit.symbolic import RobotModel
from pcckit.symbolic.mechanics import disks_statics

from .fk import InputError, check_finite_in_range
from .geometry import rotations_to_quaternions

STATICS_METHODS = ("disks",)


@dataclass
class StaticsResult:
    converged: bool
    iterations: int
    residual: float                # N and N m, the largest force or moment imbalance
    disk_positions: np.ndarray     # (D, 3) m, base frame; the last is the tip
    disk_rotations: np.ndarray     # (D, 3, 3)
    strains: np.ndarray            # the solution x (warm start of the next solve)

    @property
    def tip_position(self) -> np.ndarray:
        return self.disk_positions[-1]

    @property
    def tip_quaternion(self) -> np.ndarray:
        return rotations_to_quaternions(self.disk_rotations[-1:])[0]


def solve_statics(model: RobotModel, tensions, tip_force=(0.0, 0.0, 0.0), tip_moment=(0.0, 0.0, 0.0),
                  method: str = "disks", start=None, tol: float = 1e-9, max_iter: int = 50) -> StaticsResult:
    """The static shape for tendon ``tensions`` (N, model tendon order: section 1's first), from
    ``start`` (a previous result's ``strains``) or the straight rod. Converged when every force
    (N) and moment (N m) balance is within ``tol``."""
    if method not in STATICS_METHODS:
        raise InputError(f"unknown statics method {method!r} (expected one of: {', '.join(STATICS_METHODS)})")
    tensions = [float(t) for t in np.ravel(tensions)]
    if len(tensions) != model.n_tendons:
        raise InputError(f"expected {model.n_tendons} tensions (N), got {len(tensions)}")
    check_finite_in_range(tensions, "tensions", "tensions (N)")
    if min(tensions) < 0:
        raise InputError("tensions must be >= 0 (a tendon can only pull)")
    f, l = (np.asarray(v, float).ravel() for v in (tip_force, tip_moment))
    for name, v in (("tip force", f), ("tip moment", l)):
        if v.size != 3:
            raise InputError(f"expected 3 {name} values, got {v.size}")
        check_finite_in_range(list(v), name, f"{name} values")
    S = disks_statics(model)
    x = np.array(S.strain_start if start is None else start, float)
    if x.shape != (S.n_unknowns,):
        raise InputError(f"start must hold {S.n_unknowns} values, got {x.size}")
    it, norm = 0, np.inf
    for it in range(max_iter + 1):
        r, J = (np.asarray(a, float) for a in S.residual(x, tensions, f, l))
        r = r.ravel()
        norm = float(np.max(np.abs(r)))
        if norm <= tol or it == max_iter or not np.isfinite(norm):
            break
        try:
            dx = np.linalg.solve(J, -r)
        except np.linalg.LinAlgError:
            dx = np.linalg.lstsq(J, -r, rcond=None)[0]
        step = 1.0  # backtracking on the residual's norm
        while step > 1e-6:
            trial = x + step * dx
            r_trial = np.asarray(S.residual(trial, tensions, f, l)[0], float).ravel()
            if np.linalg.norm(r_trial) < np.linalg.norm(r):
                break
            step /= 2
        x = trial
    P, R = (np.asarray(a, float) for a in S.frames(x))
    D = S.n_disks
    rotations = R.reshape(3, D, 3).transpose(1, 0, 2)
    return StaticsResult(bool(norm <= tol), it, norm, P.T.copy(), rotations, x)
