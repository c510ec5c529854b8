"""Calibration of a robot's PCC model from static samples, as one CasADi NLP solved by IPOPT.

Conventions (issue "Calibration"):

- IMU mounting: R_imu = R_disk Rz(yaw) Ry(pitch) Rx(roll) for each section's (roll, pitch, yaw);
  the IMU reports the roll and pitch of R_imu in the base frame with the convention of eq. (3), so
  its reading fixes the third row of R_imu: (-sin p, cos p sin r, cos p cos r).
- Tracker: the base frame in the frame of an external tip tracker, p_tracker = R p_base + t.

Unknowns: the chosen parameters (section lengths, every IMU's mounting, the tracker transform as a
small rotation from its nominal one and a translation) and every sample's configuration u_k.
Residuals, weighted by the sensors' noise: each IMU's measured against predicted gravity row,
and each tracked tip position. The Jacobians and Hessian are CasADi's exact ones.

After the solve, the parameters' covariance is the Gauss-Newton one with the configurations
eliminated (a Schur complement), scaled by the residuals' variance; directions the data cannot
determine (tiny eigenvalues of that information matrix) are named, their parameters held at
their nominal values and the NLP solved again.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from . import kinematics as kin
from .model import RobotModel

PARAMETER_GROUPS = ("lengths", "imu_mounting", "tracker")
#: an information-matrix eigenvalue below this fraction of the largest (parameters scaled to
#: their natural size: lengths relative, angles in rad, the tracker translation per 0.1 m) marks a
#: direction the data cannot determine
IDENTIFIABILITY_RTOL = 1e-8


@dataclass
class Sample:
    imu: np.ndarray                      # (n, 2) raw roll, pitch of every end-disk IMU, base first
    tip_position: np.ndarray | None      # (3,) in the tracker frame


@dataclass
class CalibrationResult:
    names: list[str]                     # every parameter, in order
    nominal: np.ndarray
    estimate: np.ndarray
    std_error: np.ndarray                # NaN where held
    held: list[str]                      # parameters the data cannot determine, kept at nominal
    unidentifiable: list[str]            # the directions, as combinations of parameters
    configurations: np.ndarray           # (K, 2n) per-sample bending vectors
    residuals_before: dict = field(default_factory=dict)
    residuals_after: dict = field(default_factory=dict)
    iterations: int = 0
    success: bool = False


def rpy_matrix(r, p, y):
    """Rz(y) Ry(p) Rx(r) as CasADi or numbers."""
    cr, sr, cp, sp, cy, sy = ca.cos(r), ca.sin(r), ca.cos(p), ca.sin(p), ca.cos(y), ca.sin(y)
    return ca.vertcat(ca.horzcat(cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr),
                      ca.horzcat(sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr),
                      ca.horzcat(-sp, cp * sr, cp * cr))


def gravity_row(roll, pitch):
    """The third row of a rotation with this eq. (3) roll and pitch."""
    return np.array([-math.sin(pitch), math.cos(pitch) * math.sin(roll), math.cos(pitch) * math.cos(roll)])


def _rotvec(w):
    """Rotation matrix of the rotation vector w (Rodrigues), smooth at 0."""
    th2 = ca.dot(w, w) + 1e-300
    th = ca.sqrt(th2)
    K = ca.vertcat(ca.horzcat(0, -w[2], w[1]), ca.horzcat(w[2], 0, -w[0]), ca.horzcat(-w[1], w[0], 0))
    a = ca.if_else(th2 > 1e-16, ca.sin(th) / th, 1 - th2 / 6)
    b = ca.if_else(th2 > 1e-16, (1 - ca.cos(th)) / th2, 0.5 - th2 / 24)
    return ca.DM.eye(3) + a * K + b * ca.mtimes(K, K)


def _quat_matrix(q):
    w, x, y, z = (float(v) for v in q / np.linalg.norm(q))
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


class Calibration:
    """The NLP for one model, one set of parameter groups and one sample layout."""

    def __init__(self, model: RobotModel, groups=PARAMETER_GROUPS, imu_noise: float = 1e-3,
                 tracker_noise: float = 1e-4, tracker_position=(0.0, 0.0, 0.0), tracker_quaternion=(1, 0, 0, 0),
                 mounting_rpy=None):
        unknown = set(groups) - set(PARAMETER_GROUPS)
        if unknown:
            raise ValueError(f"unknown parameter groups {sorted(unknown)} (expected: {', '.join(PARAMETER_GROUPS)})")
        self.model, self.groups = model, tuple(g for g in PARAMETER_GROUPS if g in groups)
        self.n = model.n_sections
        self.imu_noise, self.tracker_noise = float(imu_noise), float(tracker_noise)
        self.t0 = np.asarray(tracker_position, float)
        self.R0 = _quat_matrix(np.asarray(tracker_quaternion, float))
        self.mount0 = np.zeros((self.n, 3)) if mounting_rpy is None else np.asarray(mounting_rpy, float)
        names, nominal, scale = [], [], []
        for i, s in enumerate(model.sections):
            names.append(f"length_{i + 1}")
            nominal.append(s.length)
            scale.append(s.length)
        for i in range(self.n):
            for k, axis in enumerate(("roll", "pitch", "yaw")):
                names.append(f"imu_{i + 1}_{axis}")
                nominal.append(self.mount0[i, k])
                scale.append(1.0)
        for axis in "xyz":
            names.append(f"tracker_rotation_{axis}")
            nominal.append(0.0)
            scale.append(1.0)
        for k, axis in enumerate("xyz"):
            names.append(f"tracker_{axis}")
            nominal.append(self.t0[k])
            scale.append(0.1)
        self.names, self.nominal, self.scale = names, np.array(nominal), np.array(scale)
        group_of = (["lengths"] * self.n + ["imu_mounting"] * 3 * self.n + ["tracker"] * 6)
        self.free = np.array([g in self.groups for g in group_of])

    # -- the model's predictions, symbolic in the parameters and one sample's configuration --
    def _predict(self, theta, u):
        n = self.n
        lengths = [theta[i] for i in range(n)]
        poses = kin.disk_poses(u, lengths)
        g = []
        for i, (R, _) in enumerate(poses):
            m = theta[n + 3 * i:n + 3 * i + 3]
            g.append(ca.mtimes(R, rpy_matrix(m[0], m[1], m[2]))[2, :].T)
        w, t = theta[4 * n:4 * n + 3], theta[4 * n + 3:4 * n + 6]
        tip = ca.mtimes(ca.mtimes(ca.DM(self.R0), _rotvec(w)), poses[-1][1]) + t
        return ca.vertcat(*g), tip

    def solve(self, samples: list[Sample], fixed=(), max_iter: int = 200, start_u=None) -> CalibrationResult:
        """Calibrate from ``samples``; ``fixed`` names parameters held at nominal; ``start_u``
        (2n x K): the configurations to start from (FK on the raw readings is a good one), default
        straight."""
        n, K = self.n, len(samples)
        nu = 2 * n
        has_tip = [s.tip_position is not None for s in samples]
        free = self.free & ~np.isin(self.names, list(fixed))
        P = len(self.names)
        nf = int(free.sum())
        # one sample's weighted residual in the scaled free parameters and its configuration (SX),
        # the measurements as inputs; mapped over the samples
        zt, u = ca.SX.sym("theta_free", nf), ca.SX.sym("u", nu)
        gm, tm, has = ca.SX.sym("g_meas", 3 * n), ca.SX.sym("tip_meas", 3), ca.SX.sym("has_tip")
        theta, j = [], 0
        for i in range(P):
            if free[i]:
                theta.append(self.nominal[i] + self.scale[i] * zt[j])
                j += 1
            else:
                theta.append(ca.SX(self.nominal[i]))
        g_pred, tip_pred = self._predict(ca.vertcat(*theta), u)
        r_k = ca.vertcat((g_pred - gm) / self.imu_noise, has * (tip_pred - tm) / self.tracker_noise)
        blocks = ca.Function("sample", [zt, u, gm, tm, has], [r_k, ca.jacobian(r_k, zt), ca.jacobian(r_k, u)])
        G_meas = np.array([np.concatenate([gravity_row(*rp) for rp in s.imu]) for s in samples]).T  # 3n x K
        T_meas = np.array([s.tip_position if s.tip_position is not None else np.zeros(3) for s in samples]).T
        mask = np.array(has_tip, float)[None, :]
        # the NLP: unknowns the free parameters (scaled) and every configuration
        z_th, U = ca.MX.sym("theta_free", nf), ca.MX.sym("U", nu, K)
        residual = ca.Function("r", [zt, u, gm, tm, has], [r_k]).map(K)
        R = residual(ca.repmat(z_th, 1, K), U, G_meas, T_meas, mask)
        z = ca.vertcat(z_th, ca.vec(U))
        nlp = {"x": z, "f": 0.5 * ca.sumsqr(R)}
        solver = ca.nlpsol("calibration", "ipopt", nlp, {"ipopt.print_level": 0, "print_time": False,
                                                         "ipopt.max_iter": max_iter, "ipopt.tol": 1e-12})
        if start_u is None:
            start_u = np.zeros((nu, K))
        z0 = np.concatenate([np.zeros(nf), np.asarray(start_u, float).ravel(order="F")])
        mapped = blocks.map(K)

        def evaluate(zv):
            out = mapped(np.repeat(zv[:nf, None], K, axis=1), zv[nf:].reshape(nu, K, order="F"), G_meas, T_meas, mask)
            return [np.asarray(o, float) for o in out]

        before = self._residual_stats(evaluate(z0)[0], has_tip)
        sol = solver(x0=z0)
        zs = np.asarray(sol["x"], float).ravel()
        stats = solver.stats()
        rr, Jt_all, Ju_all = evaluate(zs)
        after = self._residual_stats(rr, has_tip)
        # covariance of the free parameters with the configurations eliminated, sample by sample:
        # info = sum_k Jt_k' Jt_k - Jt_k' Ju_k (Ju_k' Ju_k)^-1 Ju_k' Jt_k
        info = np.zeros((nf, nf))
        for k in range(K):
            Jt = Jt_all[:, k * nf:(k + 1) * nf]
            Ju = Ju_all[:, k * nu:(k + 1) * nu]
            keep = np.any(Jt != 0, axis=1) | np.any(Ju != 0, axis=1)
            Jt, Ju = Jt[keep], Ju[keep]
            info += Jt.T @ Jt - Jt.T @ Ju @ np.linalg.solve(Ju.T @ Ju + 1e-12 * np.eye(nu), Ju.T @ Jt)
        n_res = 2 * n * K + 3 * int(mask.sum())  # a gravity row carries two of its three components
        dof = max(1, n_res - nf - nu * K)
        sigma2 = float(np.sum(rr ** 2)) / dof
        evals, evecs = np.linalg.eigh(info)
        names_free = [nm for nm, f in zip(self.names, free) if f]
        weak = evals < IDENTIFIABILITY_RTOL * max(evals.max(), 1e-300)
        directions, to_hold = [], set()
        for k in np.nonzero(weak)[0]:
            v = evecs[:, k]
            big = np.argsort(-np.abs(v))
            parts = [f"{v[b]:+.2f} {names_free[b]}" for b in big if abs(v[b]) > 0.2]
            directions.append(" ".join(parts))
            to_hold.add(names_free[big[0]])
        if to_hold and not set(fixed) >= to_hold:  # hold them at nominal and solve again
            again = self.solve(samples, tuple(fixed) + tuple(sorted(to_hold)), max_iter,
                               start_u=zs[nf:].reshape(nu, K, order="F"))
            again.unidentifiable = directions + again.unidentifiable
            again.residuals_before = before
            return again
        cov = sigma2 * np.linalg.inv(info)
        est = self.nominal.copy()
        se = np.full(P, np.nan)
        est[free] = self.nominal[free] + self.scale[free] * zs[:nf]
        se[free] = self.scale[free] * np.sqrt(np.maximum(np.diag(cov), 0))
        return CalibrationResult(self.names, self.nominal.copy(), est, se, [nm for nm in fixed], directions,
                                 zs[nf:].reshape(nu, K, order="F").T, before, after, int(stats["iter_count"]),
                                 bool(stats["success"]))

    def _residual_stats(self, rr, has_tip) -> dict:
        """RMS and max of the IMU gravity-row and the tracked tip residuals (unweighted) from the
        per-sample residual columns rr (3n + 3, K)."""
        n = self.n
        ri = rr[:3 * n].ravel() * self.imu_noise
        rt = rr[3 * n:].T * self.tracker_noise
        tip = np.linalg.norm(rt, axis=1)[np.asarray(has_tip)]
        return {"imu_rms": float(np.sqrt(np.mean(ri ** 2))), "imu_max": float(np.abs(ri).max()),
                "tip_rms": float(np.sqrt(np.mean(tip ** 2))) if tip.size else None,
                "tip_max": float(tip.max()) if tip.size else None}
