"""Rod statics of the robot (pcckit.symbolic.mechanics): the shape under tendon tensions, a tip
force and moment, gravity, disk masses and a payload, by Newton's method with the exact Jacobian."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pcckit.symbolic import RobotModel, model_functions
from pcckit.symbolic.mechanics import METHODS as STATICS_METHODS, statics_model

from .fk import InputError, check_finite_in_range
from .geometry import rotations_to_quaternions



@dataclass
class StaticsResult:
    converged: bool
    iterations: int
    residual: float                # N and N m, the largest force or moment imbalance
    disk_positions: np.ndarray     # (D, 3) m, base frame; the last is the tip
    disk_rotations: np.ndarray     # (D, 3, 3)
    strains: np.ndarray            # the solution x (warm start of the next solve)
    u_fit: np.ndarray              # the PCC configuration that fits the section ends best (bending vectors)
    tendon_lengths: np.ndarray     # m, each tendon's path: straight segments from its base hole to its anchor
    method: str = "disks"

    @property
    def tip_position(self) -> np.ndarray:
        return self.disk_positions[-1]

    @property
    def tip_quaternion(self) -> np.ndarray:
        return rotations_to_quaternions(self.disk_rotations[-1:])[0]

    def to_json(self) -> dict:
        """The JSON object `pcckit statics --json` prints (docs/json-schema.md)."""
        uu = self.u_fit.reshape(-1, 2)
        alpha = np.hypot(uu[:, 0], uu[:, 1])
        beta = np.where(alpha > 0, np.arctan2(uu[:, 0], uu[:, 1]), 0.0)
        quats = rotations_to_quaternions(self.disk_rotations)
        return {"kind": "statics", "method": self.method, "converged": self.converged, "iterations": self.iterations,
                "residual": self.residual,
                "tip": {"position": self.tip_position.tolist(), "quaternion": quats[-1].tolist()},
                "disks": [{"position": p.tolist(), "quaternion": q.tolist()} for p, q in zip(self.disk_positions, quats)],
                "sections": [{"alpha": float(a), "beta": float(b)} for a, b in zip(alpha, beta)],
                "tendon_lengths": self.tendon_lengths.tolist()}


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
    S = statics_model(model, method)
    x = np.array(S.strain_start if start is None else start, float)
    if x.shape != (S.n_unknowns,):
        raise InputError(f"start must hold {S.n_unknowns} values, got {x.size}")
    x, it, norm = _newton(S, x, tensions, f, l, tol, max_iter)
    if norm > tol and start is not None:  # a warm start far from the answer: from straight
        x2, it2, norm2 = _newton(S, S.strain_start.copy(), tensions, f, l, tol, max_iter)
        it += it2
        if norm2 <= tol or norm2 < norm:
            x, norm = x2, norm2
    P, R = (np.asarray(a, float) for a in S.frames(x, tensions))
    D = S.n_disks
    positions, rotations = P.T.copy(), R.reshape(3, D, 3).transpose(1, 0, 2)
    ends = np.cumsum(model.mechanics.disks_per_section) - 1
    return StaticsResult(bool(norm <= tol), it, norm, positions, rotations, x,
                         pcc_fit(model, positions[ends], rotations[ends]),
                         tendon_path_lengths(model, positions, rotations), method)


def _newton(S, x, tensions, f, l, tol, max_iter) -> tuple[np.ndarray, int, float]:
    """(x, Newton steps, largest imbalance) from x; a diverging run ends as not converged."""
    it, norm = 0, np.inf
    with np.errstate(all="ignore"):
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
    return x, it, norm


def tendon_path_lengths(model: RobotModel, positions, rotations) -> np.ndarray:
    """Each tendon's length along straight segments between consecutive disk holes (base hole
    first) up to its anchor disk, for disk frames (D, 3) and (D, 3, 3)."""
    counts = np.cumsum(model.mechanics.disks_per_section)
    P = np.vstack([np.zeros((1, 3)), positions])
    R = np.concatenate([np.eye(3)[None], rotations])
    out = []
    for i, sec in enumerate(model.sections):
        for theta in sec.tendon_angles:
            hole = sec.pitch_radius * np.array([np.cos(theta), np.sin(theta), 0.0])
            pts = P[: counts[i] + 1] + R[: counts[i] + 1] @ hole
            out.append(float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1))))
    return np.array(out)


def pcc_fit(model: RobotModel, end_positions, end_rotations, iterations: int = 30) -> np.ndarray:
    """The bending vectors u whose PCC end-disk poses fit the given ones (each section's end, base
    frame) in least squares: the eq. (10)-weighted pose residual of every section end, by
    Gauss-Newton from each section's own relative rotation."""
    from .geometry import rotation_to_axis_angle_bending

    fns = model_functions(model)
    n = model.n_sections
    R_prev, u = np.eye(3), np.zeros(2 * n)
    for i in range(n):  # the start: each section's relative rotation as a PCC bend (torsion dropped)
        u[2 * i:2 * i + 2] = rotation_to_axis_angle_bending(R_prev.T @ end_rotations[i])
        R_prev = end_rotations[i]
    target_p = np.asarray(end_positions, float).T
    target_R = np.hstack(list(end_rotations))
    for _ in range(iterations):
        r, J = (np.asarray(a, float) for a in fns.disk_pose_residual(u, target_p, target_R))
        r = r.ravel()
        step = np.linalg.lstsq(J, -r, rcond=None)[0]
        u = u + step
        if np.max(np.abs(step)) < 1e-13:
            break
    return u
