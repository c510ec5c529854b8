"""Solver results and their JSON form (schema in docs/json-schema.md)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .geometry import rotation_to_quaternion, to_alpha_beta


#: every solve's outcome and the exit code of `pcckit ik` / `pcckit fk` for it (docs/json-schema.md);
#: 2 is bad input, which has no outcome
EXIT_CODES = {"solved": 0, "failed": 1, "nearest": 3, "unstable": 4, "undetermined": 4,
              # statics' reasons for failing (pcckit.runtime.statics.RUN_STATUS, "eval_failed")
              "max_iter": 1, "step_failed": 1, "singular": 1, "eval_failed": 1}
_SEVERITY = {0: 0, 3: 1, 4: 2, 1: 3}


def worst_exit(*codes: int) -> int:
    """The exit code of several outcomes: any failure (1) before an unstable equilibrium (4), before
    a nearest reachable pose (3), before all solved (0)."""
    return max(codes, key=_SEVERITY.__getitem__)


def unreached_message(total_length: float, position, position_tol: float = 0.0) -> str:
    """Why an IK target was not reached and the result is no stationary point (outcome "failed"):
    out of reach when it lies farther from the base than the robot is long (by more than the
    position tolerance), else the general reason."""
    beyond = _beyond_reach(total_length, position, position_tol)
    if beyond:
        return f"target out of reach: {beyond}"
    return ("target not reached: the iteration budget ran out before a solution or a stationary point; "
            "it may lie outside the workspace or the bending bounds")


def nearest_message(position_error: float, orientation_error: float | None, stationarity: float,
                    total_length: float | None = None, position=None, position_tol: float = 0.0) -> str:
    """Outcome "nearest": the tolerances not met, at a stationary point of the pose error; with the
    target's distance when it lies beyond the robot's length."""
    what = f"{position_error:.3g} m" + ("" if orientation_error is None else f" and {orientation_error:.3g} rad")
    out = (f"nearest reachable pose found, {what} from the target: the configuration is a stationary point "
           f"of the pose error within the bending bounds (stationarity {stationarity:.1e}), so the target "
           f"itself is not reachable within the tolerances from here")
    beyond = None if total_length is None or position is None else _beyond_reach(total_length, position, position_tol)
    return out + (f"; the target is {beyond}" if beyond else "")


def _beyond_reach(total_length: float, position, position_tol: float) -> str | None:
    """"D m from the base, beyond the robot's length of L m" when the target is farther from the
    base than the robot is long (by more than the position tolerance), else None."""
    d = float(np.linalg.norm(np.asarray(position, float)))
    if d > total_length + position_tol:
        return f"{d:.6g} m from the base, beyond the robot's length of {total_length:.6g} m"
    return None


def _finite_or_none(x):
    x = float(x)
    return x if np.isfinite(x) else None


@dataclass
class Solution:
    """Outcome of one FK or IK solve.

    ``u`` is the stacked bending vector; ``sections`` the same as (alpha >= 0, beta) pairs.
    ``position_error`` (m) and ``orientation_error`` (rad) are measured against the target (IK);
    for FK ``orientation_error`` is the largest angle between a measured and the fitted disk tilt,
    and ``position_error`` is None (no position is measured).
    """

    kind: str  # "ik" or "fk"
    solver: str
    converged: bool
    iterations: int
    u: np.ndarray
    position_error: float | None
    orientation_error: float | None
    tendon_lengths: np.ndarray
    tip_position: np.ndarray
    tip_rotation: np.ndarray
    residual: float
    restarts: int = 0
    message: str = ""
    extra: dict = field(default_factory=dict)
    #: "solved" (converged), "nearest" (IK: not converged, at a stationary point: the nearest reachable
    #: pose found) or "failed"; derived from ``converged`` when not given
    status: str = ""
    #: IK: first-order stationarity of the pose error within the bounds (`pcckit.runtime.lm.stationarity`)
    #: when not converged, else None
    stationarity: float | None = None

    def __post_init__(self):
        if not self.status:
            self.status = "solved" if self.converged else "failed"
        if self.converged != (self.status == "solved"):
            raise ValueError(f"status {self.status!r} contradicts converged={self.converged}")

    @property
    def sections(self) -> np.ndarray:
        return to_alpha_beta(self.u)

    def to_json(self) -> dict:
        out = {
            "kind": self.kind,
            "solver": self.solver,
            "converged": bool(self.converged),
            "status": self.status,
            "iterations": int(self.iterations),
            "restarts": int(self.restarts),
            "position_error": None if self.position_error is None else _finite_or_none(self.position_error),
            "orientation_error": None if self.orientation_error is None else _finite_or_none(self.orientation_error),
            "sections": [{"alpha": float(a), "beta": float(b)} for a, b in self.sections],
            "tendon_lengths": [float(x) for x in self.tendon_lengths],
            "tip": {
                "position": [float(x) for x in self.tip_position],
                "quaternion": [float(x) for x in rotation_to_quaternion(self.tip_rotation)],
            },
            "residual": _finite_or_none(self.residual),
        }
        if self.kind == "ik":
            out["stationarity"] = None if self.stationarity is None else _finite_or_none(self.stationarity)
        if self.message:
            out["message"] = self.message
        out.update(self.extra)
        return out
