"""Solver results and their JSON form (schema in docs/json-schema.md)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .geometry import rotation_to_quaternion, to_alpha_beta


def unreached_message(total_length: float, position) -> str:
    """Why an IK target was not reached: out of reach when it lies farther from the base than the
    robot is long (a backbone of that length cannot reach it), else the general reason."""
    d = float(np.linalg.norm(np.asarray(position, float)))
    if d > total_length:
        return f"target out of reach: {d:.6g} m from the base, beyond the robot's length of {total_length:.6g} m"
    return "target not reached: it may lie outside the workspace or the bending bounds"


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

    @property
    def sections(self) -> np.ndarray:
        return to_alpha_beta(self.u)

    def to_json(self) -> dict:
        out = {
            "kind": self.kind,
            "solver": self.solver,
            "converged": bool(self.converged),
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
        if self.message:
            out["message"] = self.message
        out.update(self.extra)
        return out
