"""What the solvers answer, on both backends: `Solution` (one FK or IK answer), `BatchResult` (a
batch's rows), the messages of unreached targets, `InputError` (input no solver can take) and the
bending bound FK flags (`beyond_bounds_rows`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from pcckit.geometry import rotation_to_quaternion, rotations_to_quaternions, to_alpha_beta
from pcckit.symbolic import lm_constants

BOUND_SLACK = lm_constants.BOUND_SLACK["double"]  # relative: alpha_i beyond max_bending_i (1 + slack) is out of bounds


class InputError(ValueError):
    """Input a solver cannot take (wrong count, NaN or infinity)."""


def beyond_bounds_rows(model, u: np.ndarray, slack: float = BOUND_SLACK) -> np.ndarray:
    """(N, n) bool: which sections of each row of u (N, 2n) bend beyond max_bending."""
    uu = u.reshape(len(u), model.n_sections, 2)
    return np.hypot(uu[..., 0], uu[..., 1]) > np.asarray(model.max_bending) * (1 + slack)


#: every solve's outcome and the exit code of `pcckit ik` / `pcckit fk` for it (docs/json-schema.md);
#: 2 is bad input, which has no outcome
EXIT_CODES = {"solved": 0, "failed": 1, "nearest": 3, "unstable": 4, "undetermined": 4,
              # statics' reasons for failing (pcckit.solvers.statics.RUN_STATUS, "eval_failed")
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
    #: IK: first-order stationarity of the pose error within the bounds (`pcckit.solvers.lm.stationarity`)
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


def _nullable(a: np.ndarray) -> list:
    """Floats, with None for NaN and infinities (JSON null)."""
    return [x if math.isfinite(x) else None for x in a.tolist()]


@dataclass
class BatchResult:
    """Results of a batch, one row per input row (N rows).

    ``position_error`` is NaN for FK; ``orientation_error`` is NaN for position-only IK targets.
    ``beyond_max_bending`` (FK) marks sections bent beyond their bound.
    """

    kind: str
    solver: str
    converged: np.ndarray          # bool (N,)
    status: np.ndarray             # int (N,): C status codes: 0 ok, 1 not converged, 2 nearest reachable
    iterations: np.ndarray         # int (N,)
    restarts: np.ndarray           # int (N,)
    u: np.ndarray                  # (N, 2n) bending vectors
    position_error: np.ndarray     # (N,) m
    orientation_error: np.ndarray  # (N,) rad
    residual: np.ndarray           # (N,)
    tendon_lengths: np.ndarray     # (N, M) m
    tip_position: np.ndarray       # (N, 3) m
    tip_rotation: np.ndarray       # (N, 3, 3)
    messages: list = field(default_factory=list)
    beyond_max_bending: np.ndarray | None = None  # bool (N, n), FK
    outcome: list = field(default_factory=list)  # str (N,): "solved", "nearest" (IK), "failed", "invalid"
    stationarity: np.ndarray | None = None  # (N,) IK: NaN where converged (pcckit.solvers.lm.stationarity)

    def __post_init__(self):
        if not self.outcome:
            self.outcome = ["solved" if c else "failed" for c in self.converged.tolist()]

    def __len__(self) -> int:
        return len(self.converged)

    @property
    def sections(self) -> np.ndarray:
        """(N, n, 2): (alpha >= 0, beta) of every section."""
        return to_alpha_beta(self.u).reshape(len(self), self.u.shape[1] // 2, 2)

    @property
    def tip_quaternion(self) -> np.ndarray:
        return rotations_to_quaternions(self.tip_rotation)

    def records(self, lines=None) -> list[dict]:
        """Every row as the JSON object of docs/json-schema.md (what Solution.to_json gives), with
        ``"line"`` added when ``lines`` are given."""
        n = len(self)
        sections = self.sections.tolist()
        quats = self.tip_quaternion.tolist()
        pos, lengths = self.tip_position.tolist(), self.tendon_lengths.tolist()
        perr, oerr, res = (_nullable(x) for x in (self.position_error, self.orientation_error, self.residual))
        conv, iters, rest = self.converged.tolist(), self.iterations.tolist(), self.restarts.tolist()
        kappa = None if self.stationarity is None else _nullable(self.stationarity)
        beyond = None if self.beyond_max_bending is None else [
            [k + 1 for k, b in enumerate(row) if b] for row in self.beyond_max_bending.tolist()]
        out = []
        for i in range(n):
            rec = {"kind": self.kind, "solver": self.solver, "converged": conv[i], "status": self.outcome[i],
                   "iterations": iters[i], "restarts": rest[i], "position_error": perr[i], "orientation_error": oerr[i],
                   "sections": [{"alpha": a, "beta": b} for a, b in sections[i]], "tendon_lengths": lengths[i],
                   "tip": {"position": pos[i], "quaternion": quats[i]}, "residual": res[i]}
            if self.kind == "ik":
                rec["stationarity"] = None if kappa is None else kappa[i]
            if self.messages[i]:
                rec["message"] = self.messages[i]
            if beyond is not None:
                rec["beyond_max_bending"] = beyond[i]
            if lines is not None:
                rec["line"] = lines[i]
            out.append(rec)
        return out

    def solution(self, i: int) -> Solution:
        """Row i as a Solution (the object solve_ik / solve_fk return)."""
        extra = {}
        if self.beyond_max_bending is not None:
            extra["beyond_max_bending"] = [int(k) + 1 for k in np.nonzero(self.beyond_max_bending[i])[0]]
        perr, oerr = float(self.position_error[i]), float(self.orientation_error[i])
        kappa = None if self.stationarity is None else float(self.stationarity[i])
        return Solution(kind=self.kind, solver=self.solver, converged=bool(self.converged[i]),
                        iterations=int(self.iterations[i]), u=self.u[i].copy(),
                        position_error=None if math.isnan(perr) else perr,
                        orientation_error=None if math.isnan(oerr) else oerr,
                        tendon_lengths=self.tendon_lengths[i].copy(), tip_position=self.tip_position[i].copy(),
                        tip_rotation=self.tip_rotation[i].copy(), residual=float(self.residual[i]),
                        restarts=int(self.restarts[i]), message=self.messages[i], extra=extra,
                        status=self.outcome[i], stationarity=None if kappa is None or math.isnan(kappa) else kappa)
