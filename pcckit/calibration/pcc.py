"""Calibration of a robot's PCC model from static samples, as one CasADi NLP solved by IPOPT.

Conventions (the model-file keys of `pcckit.model.robot`):

- IMU mounting: R_imu = R_disk Rz(yaw) Ry(pitch) Rx(roll) for each section's (roll, pitch, yaw);
  the IMU reports the roll and pitch of R_imu in the base frame with the convention of eq. (3), so
  its reading fixes the third row of R_imu: (-sin p, cos p sin r, cos p cos r).
- Tracker: the base frame in the frame of an external tip tracker, p_tracker = R p_base + t.
- Encoders: every tendon's length under PCC (`kinematics.tendon_lengths`), in the model's tendon
  order, with each section's pitch radius and a turn of all its tendon angles (an offset) free,
  plus a constant per tendon (``encoder_offset_j``: the encoder's zero, the slack, the
  pretension's stretch), so that the encoders say nothing of the section lengths. An encoder reads its motor, so it sees the tendon's path minus its
  stretch tension / stiffness: samples that log ``tensions`` are corrected by + tension /
  ``[plant] tendon_stiffness`` (the stretch the plants and a linear tendon have); without them
  the pose-dependent stretch is left in the residuals, which the noise check then reports.

Unknowns: the chosen parameters (section lengths, every IMU's mounting, the tracker transform as a
small rotation after its nominal one and a translation, each section's pitch radius and tendon
angle offset) and every sample's configuration u_k. Residuals, each divided by its sensor's noise:
each IMU's predicted gravity direction against the measured one, whitened into its roll and pitch
errors (imu_rows), each tracked tip position and each encoder length; the loss is their squares or Huber's function of them. The gradient and the Hessian are
exact: CasADi differentiates one sample's loss (SX) in its parameters and configuration, and the
NLP's Hessian is assembled from those blocks (the configurations couple only through the
parameters).

After the solve the parameters' covariance is the Gauss-Newton one with the configurations
eliminated (a Schur complement per sample), scaled by the residuals' variance. Its eigenvalues are
the squared singular values of that reduced parameter Jacobian: directions whose value is tiny
beside the largest are named as unidentifiable, their largest parameter held at its nominal value
and the NLP solved again (the held parameters are fixed by bounds: one solver serves every solve).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from pcckit.symbolic import kinematics as kin
from pcckit.model.robot import RobotModel
from pcckit.geometry import (euler_zyx, gravity_rows, quaternion_to_rotation, rotation_to_quaternion,
                             rotation_vector_matrix)

#: ``mechanics`` is the rod calibration's only (a PCC shape has no mechanics): the tendons'
#: stiffness ([plant] tendon_stiffness, N/m) and the tip mass ([mechanics] tip_mass, kg)
PARAMETER_GROUPS = ("lengths", "imu_mounting", "tracker", "tendons", "mechanics")
LOSSES = ("l2", "huber")
#: Huber's threshold, in units of each residual's noise (95 % efficiency is 1.345)
HUBER_DELTA = 1.345
#: an information-matrix eigenvalue below this fraction of the largest (parameters scaled to
#: their natural size: lengths and pitch radii relative, angles in rad, the tracker translation
#: per 0.1 m) marks a direction the data cannot determine
IDENTIFIABILITY_RTOL = 1e-8
MAX_ITER = 200
#: how the per-sample functions are mapped over the samples: CasADi's thread map, one per core
MAP = ("thread", max(1, min(8, os.cpu_count() or 1)))
IPOPT_EXTRA = {}
#: a logged tension at or below this (N) marks its tendon slack: its encoder reading is left out
SLACK_TENSION = 0.05


@dataclass
class Sample:
    """One static sample: the raw readings of every end-disk IMU (n, 2) base first, and optionally
    the tracked tip position (3,) in the tracker frame and the encoder lengths of every tendon."""

    imu: np.ndarray
    tip_position: np.ndarray | None = None
    tendon_lengths: np.ndarray | None = None
    tensions: np.ndarray | None = None  # N, each tendon's: the encoders read the path minus the stretch


@dataclass
class CalibrationResult:
    names: list[str]                     # every parameter, in order
    groups: list[str]                    # the group of each
    nominal: np.ndarray
    estimate: np.ndarray
    std_error: np.ndarray                # NaN where held or not calibrated
    free: list[str]                      # the parameters calibrated
    held: list[str]                      # parameters the data cannot determine, kept at nominal
    unidentifiable: list[str]            # the directions, as combinations of parameters
    singular_values: np.ndarray          # of the reduced, noise-weighted parameter Jacobian, largest first
    configurations: np.ndarray           # (K, 2n) per-sample bending vectors
    residuals_before: dict = field(default_factory=dict)
    residuals_after: dict = field(default_factory=dict)
    iterations: int = 0
    success: bool = False
    status: str = ""
    noise_ratio: float = math.nan        # RMS noise-weighted residual per degree of freedom at the solution
    notes: list[str] = field(default_factory=list)  # what else the solver has to say (why it stopped)

    def value(self, name: str) -> float:
        return float(self.estimate[self.names.index(name)])


#: cos(pitch) below which an IMU's roll row keeps this weight (at +-90 deg pitch roll is undefined)
ROLL_ROW_MIN_COS = 1e-3


def imu_rows(g, g_meas, n: int):
    """Each IMU's gravity error g - g_meas whitened by its noise model: the noise is on roll and
    pitch (sigma each), which move the measured direction along dg/droll (length cos pitch) and
    dg/dpitch (length 1), orthogonal to each other. The first two rows of each IMU are the error's
    components along them, divided by their lengths: to first order, the roll and pitch errors in
    rad. The third, along g_meas, is of second order near the reading (it carries no information
    there: the rank stays 2 per IMU) but keeps the opposite direction, where the other two vanish
    too, from passing for a match."""
    rows = []
    for i in range(n):
        d = g[3 * i:3 * i + 3] - g_meas[3 * i:3 * i + 3]
        gx, gy, gz = g_meas[3 * i], g_meas[3 * i + 1], g_meas[3 * i + 2]
        c2 = ca.fmax(gy * gy + gz * gz, ROLL_ROW_MIN_COS ** 2)  # cos^2 pitch
        c = ca.sqrt(c2)
        rows.append((gz * d[1] - gy * d[2]) / c2)                  # along dg/droll = (0, g_z, -g_y)
        rows.append(-c * d[0] + gx * (gy * d[1] + gz * d[2]) / c)  # along dg/dpitch (unit)
        rows.append(gx * d[0] + gy * d[1] + gz * d[2])              # along g_meas: -(1 - cos angle)
    return ca.vertcat(*rows)


def hold_weak_directions(info: np.ndarray, free: np.ndarray, names_z: list[str], held: list[str],
                         directions: list[str]) -> bool:
    """Name every direction the data cannot determine (an eigenvalue of ``info``, the information
    of the free parameters, below IDENTIFIABILITY_RTOL of the largest) in ``directions`` and hold
    one parameter of each (appended to ``held``): the first, in model order, among the direction's
    largest that is not held yet (two weak directions may share their largest parameter). Returns
    whether there was any."""
    evals, evecs = np.linalg.eigh(info) if free.any() else (np.zeros(0), np.zeros((0, 0)))
    weak = evals < IDENTIFIABILITY_RTOL * max(evals.max(initial=0.0), 1e-300)
    fidx = np.nonzero(free)[0]
    for k in np.nonzero(weak)[0]:
        v = evecs[:, k]
        big = np.argsort(-np.abs(v), kind="stable")
        directions.append(" ".join(f"{v[b]:+.2f} {names_z[fidx[b]]}" for b in big if abs(v[b]) > 0.2))
        order = [int(i) for i in np.nonzero(np.abs(v) >= 0.9 * np.abs(v).max())[0]] + [int(b) for b in big]
        pick = next((names_z[fidx[i]] for i in order if names_z[fidx[i]] not in held), None)
        if pick is not None:
            held.append(pick)
    return bool(weak.any())


def rms_max(v: np.ndarray) -> tuple:
    """(RMS, largest magnitude) of the values v, (None, None) when there are none."""
    return (float(np.sqrt(np.mean(v ** 2))), float(np.abs(v).max())) if v.size else (None, None)


class Calibration:
    """The NLP for one model and one choice of parameter groups and loss; solvers are built once per
    sample count and reused."""

    solver_name = "IPOPT"
    shape = "pcc"  # every sample's shape: a PCC configuration

    def __init__(self, model: RobotModel, groups=PARAMETER_GROUPS[:3], loss: str = "l2", imu_noise: float | None = None,
                 tracker_noise: float | None = None, encoder_noise: float | None = None):
        unknown = set(groups) - set(PARAMETER_GROUPS)
        if unknown:
            raise ValueError(f"unknown parameter groups {sorted(unknown)} (expected: {', '.join(PARAMETER_GROUPS)})")
        if loss not in LOSSES:
            raise ValueError(f"unknown loss {loss!r} (expected: {', '.join(LOSSES)})")
        self.model, self.groups, self.loss = model, tuple(g for g in PARAMETER_GROUPS if g in groups), loss
        self.n = n = model.n_sections
        self.nu, self.m = 2 * n, model.n_tendons
        p = model.plant
        self.imu_noise = float(p.imu_noise if imu_noise is None else imu_noise) or 1e-3
        self.tracker_noise = float(p.tracker_noise if tracker_noise is None else tracker_noise) or 1e-4
        self.encoder_noise = float(p.encoder_noise if encoder_noise is None else encoder_noise) or 1e-5
        self.R0 = quaternion_to_rotation(model.tracker.quaternion)
        names, nominal, scale, group_of = [], [], [], []

        def add(name, value, s, group):
            names.append(name)
            nominal.append(value)
            scale.append(s)
            group_of.append(group)

        for i, s in enumerate(model.sections):
            add(f"length_{i + 1}", s.length, s.length, "lengths")
        for i, s in enumerate(model.sections):
            for k, axis in enumerate(("roll", "pitch", "yaw")):
                add(f"imu_{i + 1}_{axis}", s.imu_mounting_rpy[k], 1.0, "imu_mounting")
        for axis in "xyz":
            add(f"tracker_rotation_{axis}", 0.0, 1.0, "tracker")
        for k, axis in enumerate("xyz"):
            add(f"tracker_{axis}", model.tracker.position[k], 0.1, "tracker")
        for i, s in enumerate(model.sections):
            add(f"pitch_radius_{i + 1}", s.pitch_radius, s.pitch_radius, "tendons")
        for i in range(n):
            add(f"tendon_offset_{i + 1}", 0.0, 1.0, "tendons")
        for j in range(model.n_tendons):
            add(f"encoder_offset_{j + 1}", self._nominal_encoder_zero(), 1e-3, "tendons")
        self._extra_parameters(add)  # a shape's own, appended: the others keep their places
        self.compliance = 1.0 / model.plant.tendon_stiffness  # m/N: tension / stiffness is the stretch
        self.names, self.group_of = names, group_of
        self.nominal, self.scale = np.array(nominal), np.array(scale)
        self.free = np.array([g in self.groups for g in group_of])
        self.zidx = np.nonzero(self.free)[0]       # the calibrated groups' parameters: the NLP's z
        self.zset = set(int(i) for i in self.zidx)
        self.P = len(names)
        self._sample_functions: dict = {}
        self._solvers: dict = {}
        self._maps: dict = {}

    def _nominal_encoder_zero(self) -> float:
        """An encoder's zero (m) where the data leaves it: 0, the data's encoders reading the PCC
        model's tendon lengths at the straight, pretensioned start."""
        return 0.0

    def _extra_parameters(self, add) -> None:
        """Parameters of this shape's own, after the shared ones (none for PCC shapes)."""
        if "mechanics" in self.groups:
            raise ValueError("the mechanics group (tendon stiffness, tip mass) needs the rod's statics: "
                             "calibrate it with the disks shape, on a model with a [mechanics] table")

    # -- one sample, symbolic ------------------------------------------------------------------
    def parameters(self, z):
        """The whole parameter vector from the scaled deviations z of the calibrated groups' ones
        (numbers, or CasADi symbols)."""
        if isinstance(z, np.ndarray):
            theta = self.nominal.copy()
            theta[self.zidx] += self.scale[self.zidx] * z
            return theta
        parts, j = [], 0
        for i in range(self.P):
            if i in self.zset:
                parts.append(self.nominal[i] + self.scale[i] * z[j])
                j += 1
            else:
                parts.append(ca.SX(self.nominal[i]) if isinstance(z, ca.SX) else ca.MX(self.nominal[i]))
        return ca.vertcat(*parts)

    def predict(self, theta, u, parts=("imu", "tip", "encoder")):
        """(gravity rows of every IMU [3n], tracked tip [3], encoder lengths [M]) for parameters theta
        and configuration u; the parts not asked for are empty."""
        n = self.n
        lengths = [theta[i] for i in range(n)]
        poses = kin.disk_poses(u, lengths)
        g, tip, tendon = [], [], []
        for i, (R, _) in enumerate(poses):
            m = theta[n + 3 * i:n + 3 * i + 3]
            g.append(ca.mtimes(ca.mtimes(R, euler_zyx(m[0], m[1], m[2])).T, ca.DM(self.model.up)))
        if "tip" in parts:
            w, t = theta[4 * n:4 * n + 3], theta[4 * n + 3:4 * n + 6]
            tip = [ca.mtimes(ca.mtimes(ca.DM(self.R0), rotation_vector_matrix(w)), poses[-1][1]) + t]
        if "encoder" in parts:
            radii, offsets = theta[4 * n + 6:5 * n + 6], theta[5 * n + 6:6 * n + 6]
            zero = theta[6 * n + 6:6 * n + 6 + self.m]
            us = kin.split_config(u, n)
            j = 0
            for i, sec in enumerate(self.model.sections):
                # the straight length is the nominal one: an encoder's zero (its free offset) is
                # unknown, so the encoders carry nothing of the section lengths, only the tracker does
                straight = sum(s.length for s in self.model.sections[: i + 1])
                for a in sec.tendon_angles:
                    c, s = ca.cos(a + offsets[i]), ca.sin(a + offsets[i])
                    tendon.append(straight - radii[i] * sum(c * us[k][0] + s * us[k][1] for k in range(i + 1))
                                  + zero[j])
                    j += 1
        return ca.vertcat(*g), ca.vertcat(*tip), ca.vertcat(*tendon)

    def _functions(self, layout: tuple[bool, bool]):
        """(loss, Hessian blocks, residual and Jacobians) of one sample, for samples that carry
        (tracker, encoder) data as ``layout`` says (the others' rows are left out)."""
        if layout in self._sample_functions:
            return self._sample_functions[layout]
        n, nu, m = self.n, self.nu, self.m
        nz = self.zidx.size
        z, u = ca.SX.sym("z", nz), ca.SX.sym("u", nu)
        gm, tm, lm = ca.SX.sym("g_meas", 3 * n), ca.SX.sym("tip_meas", 3), ca.SX.sym("lengths_meas", m)
        ht, hl = ca.SX.sym("has_tip"), ca.SX.sym("has_lengths", m)  # per tendon: a slack one reads nothing
        parts = ("imu",) + (("tip",) if layout[0] else ()) + (("encoder",) if layout[1] else ())
        g, tip, lengths = self.predict(self.parameters(z), u, parts)
        r = [imu_rows(g, gm, n) / self.imu_noise]
        if layout[0]:
            r.append(ht * (tip - tm) / self.tracker_noise)
        if layout[1]:
            r.append(hl * (lengths - lm) / self.encoder_noise)  # elementwise
        r = ca.vertcat(*r)
        if self.loss == "huber":
            d = HUBER_DELTA
            a = ca.fabs(r)
            loss = ca.sum1(ca.if_else(a <= d, 0.5 * r * r, d * (a - 0.5 * d)))
        else:
            loss = 0.5 * ca.sumsqr(r)
        H = ca.hessian(loss, ca.vertcat(z, u))[0]
        ins, names = [z, u, gm, tm, lm, ht, hl], ["z", "u", "g", "tip", "lengths", "has_tip", "has_lengths"]
        out = (ca.Function("sample_loss", ins, [loss], names, ["loss"]),
               ca.Function("sample_hessian", ins, [H[:nz, :nz], H[:nz, nz:], H[nz:, nz:]], names,
                           ["Hzz", "Hzu", "Huu"]),
               ca.Function("sample_jacobian", ins, [r, ca.jacobian(r, z), ca.jacobian(r, u)], names, ["r", "Jz", "Ju"]),
               ca.Function("sample_residual", ins, [r], names, ["r"]))
        self._sample_functions[layout] = out
        return out

    def _solver(self, K: int, layout) -> ca.Function:
        """IPOPT over x = (z, vec(U) [2n K]) with the measurements as parameters."""
        key = (K, layout)
        if key in self._solvers:
            return self._solvers[key]
        loss_fn, hess_fn = self._functions(layout)[:2]
        n, nu, m, nz = self.n, self.nu, self.m, self.zidx.size
        z, U = ca.MX.sym("z", nz), ca.MX.sym("U", nu, K)
        G, T, L = ca.MX.sym("G", 3 * n, K), ca.MX.sym("T", 3, K), ca.MX.sym("L", m, K)
        HT, HL = ca.MX.sym("HT", 1, K), ca.MX.sym("HL", m, K)
        x = ca.vertcat(z, ca.vec(U))
        p = ca.vertcat(ca.vec(G), ca.vec(T), ca.vec(L), HT.T, ca.vec(HL))
        args = [ca.repmat(z, 1, K), U, G, T, L, HT, HL]
        f = ca.sum2(loss_fn.map(K, *MAP)(*args))
        Hzz, Hzu, Huu = hess_fn.map(K, *MAP)(*args)
        Hzz = ca.mtimes(Hzz, ca.DM(np.tile(np.eye(nz), (K, 1))))   # the sum of the K blocks
        block = ca.diagcat(*[ca.DM.ones(nu, nu)] * K).sparsity()
        H = ca.vertcat(ca.horzcat(Hzz, Hzu), ca.horzcat(Hzu.T, ca.MX(block, ca.vec(Huu))))
        sigma, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", 0, 1)
        hess_lag = ca.Function("nlp_hess_l", [x, p, sigma, lam_g], [ca.triu(sigma * H)])
        opts = {"hess_lag": hess_lag, "print_time": False,
                "ipopt": {"print_level": 0, "sb": "yes", "max_iter": MAX_ITER, "tol": 1e-10, **IPOPT_EXTRA}}
        self._solvers[key] = ca.nlpsol("calibration", "ipopt", {"x": x, "p": p, "f": f}, opts)
        return self._solvers[key]

    # -- data ----------------------------------------------------------------------------------
    def _measurements(self, samples: list[Sample]):
        K, n, m = len(samples), self.n, self.m
        G = gravity_rows(np.array([np.asarray(s.imu, float).reshape(n, 2) for s in samples])).T
        T = np.zeros((3, K))
        L = np.zeros((m, K))
        HT, HL = np.zeros((1, K)), np.zeros((m, K))
        for k, s in enumerate(samples):
            if s.tip_position is not None:
                T[:, k], HT[0, k] = s.tip_position, 1.0
            if s.tendon_lengths is not None:
                L[:, k], HL[:, k] = s.tendon_lengths, 1.0
                if s.tensions is not None:  # the encoders read the path minus the stretch: add it back
                    tau = np.asarray(s.tensions, float)
                    L[:, k] += self.compliance * tau
                    HL[:, k] = tau > SLACK_TENSION  # a slack tendon's encoder says nothing of its path
        return G, T, L, HT, HL

    def _layout(self, meas) -> tuple[bool, bool]:
        """(tracker rows, encoder rows) in the residual: encoder lengths count only when the tendon
        routing is calibrated too (an encoder reads the motor, and so carries the tendon's stretch)."""
        return bool(meas[3].any()), bool(meas[4].any()) and "tendons" in self.groups

    def _mapped(self, layout, K: int, which: int = 2) -> ca.Function:
        key = (layout, K, which)
        if key not in self._maps:
            self._maps[key] = self._functions(layout)[which].map(K, *MAP)
        return self._maps[key]

    def _evaluate(self, z, U, meas, layout=None, which: int = 2):
        K = U.shape[1]
        fn = self._mapped(self._layout(meas) if layout is None else layout, K, which)
        out = fn(np.repeat(z[:, None], K, axis=1), U, *meas)
        return [np.asarray(o, float) for o in out] if isinstance(out, (list, tuple)) else np.asarray(out, float)

    def _within_bounds(self, U: np.ndarray) -> np.ndarray:
        """Configurations (2n x K) with each section's bending vector scaled back onto |u_i| <=
        max_bending_i (as the FK and IK solvers keep them): the aliases beyond pi are no answers."""
        radii = np.asarray(self.model.max_bending, float)[:, None]
        uu = U.reshape(self.n, 2, -1)
        norms = np.hypot(uu[:, 0], uu[:, 1])
        scale = np.where(norms > radii, radii / np.maximum(norms, 1e-300), 1.0)
        return (uu * scale[:, None, :]).reshape(U.shape)

    def fk(self, z: np.ndarray, samples: list[Sample], start: np.ndarray, iterations: int = 25) -> np.ndarray:
        """Every sample's configuration (2n x K) from its IMU readings alone, under the parameters
        z (scaled deviations of the calibrated ones): projected Levenberg-Marquardt within the
        bending bounds, batched over the samples (each with its own damping), from ``start``."""
        G, T, L, HT, HL = self._measurements(samples)
        meas = (G, T, L, 0 * HT, 0 * HL)
        U = np.array(start, float)
        K, nu = U.shape[1], self.nu
        layout = (False, False)
        r, _, Ju = self._evaluate(z, U, meas, layout)
        cost = np.sum(r ** 2, axis=0)
        mu = np.full(K, 1e-6)
        active = np.ones(K, bool)
        for _ in range(iterations):
            J = Ju.reshape(-1, K, nu).transpose(1, 0, 2)                        # K x rows x nu
            A = np.einsum("kri,krj->kij", J, J)
            A = A + (mu[:, None, None] * np.einsum("kii->ki", A)[:, :, None] + 1e-14) * np.eye(nu)
            b = np.einsum("kri,rk->ki", J, r)
            step = np.where(active, -np.linalg.solve(A, b[..., None])[..., 0].T, 0.0)
            trial = self._within_bounds(U + step)
            ct = np.sum(self._evaluate(z, trial, meas, layout, which=3) ** 2, axis=0)
            better = (ct <= cost) & active
            U = np.where(better, trial, U)
            gain = cost - np.where(better, ct, cost)
            mu = np.where(better, np.maximum(mu / 3, 1e-9), mu * 8)
            active &= ~(better & (gain <= 1e-12 * (1 + cost))) & (mu < 1e6) & (np.abs(step).max(axis=0) > 1e-13)
            cost = np.where(better, ct, cost)
            if not active.any():
                break
            r, _, Ju = self._evaluate(z, U, meas, layout)
        return U

    def residual_stats(self, z: np.ndarray, U: np.ndarray, samples: list[Sample]) -> dict:
        """RMS and max (unweighted) of the IMU rows (roll and pitch, rad), the tracked tip (m) and the encoder
        lengths (m) at parameters z and configurations U."""
        meas = self._measurements(samples)
        HT, HL = meas[3], meas[4]
        r = self._evaluate(z, U, meas, (True, True))[0]
        HL = HL * (self._layout(meas)[1])
        n = self.n
        imu = r[:3 * n] * self.imu_noise
        tip = np.linalg.norm(r[3 * n:3 * n + 3], axis=0)[HT[0] > 0] * self.tracker_noise
        enc = (r[3 * n + 3:] * self.encoder_noise)[HL > 0].ravel()

        out = {}
        for key, v in (("imu", np.linalg.norm(imu.reshape(n, 3, -1)[:, :2], axis=1).ravel()), ("tip", tip),
                       ("encoder", enc)):
            out[f"{key}_rms"], out[f"{key}_max"] = rms_max(v)
        return out

    # -- the solve -----------------------------------------------------------------------------
    def solve(self, samples: list[Sample], fixed=(), start_u=None) -> CalibrationResult:
        """Calibrate from ``samples``; ``fixed`` names parameters held at nominal; ``start_u``
        (2n x K): the configurations to start from; default FK of the nominal model from the IMU
        readings (Levenberg-Marquardt from straight; `pcckit calibrate` starts from the closed form)."""
        K, nu, P, nz = len(samples), self.nu, self.P, self.zidx.size
        unknown = set(fixed) - set(self.names)
        if unknown:
            raise ValueError(f"unknown parameters {sorted(unknown)}")
        meas = self._measurements(samples)
        layout = self._layout(meas)
        p = np.concatenate([m.ravel(order="F") for m in meas[:3]] + [meas[3].ravel(), meas[4].ravel(order="F")])
        z = np.zeros(nz)
        # the identifiability check runs at the start too: from the straight pose every IMU yaw would
        # look undetermined, so the default start is FK of the nominal model
        U = self.fk(z, samples, np.zeros((nu, K))) if start_u is None else np.asarray(start_u, float).reshape(nu, K)
        before = self.residual_stats(z, U, samples)
        solver = self._solver(K, layout)
        names_z = [self.names[i] for i in self.zidx]
        held = [nm for nm in fixed if nm in names_z]
        directions: list[str] = []
        stats = {"iter_count": 0, "success": True, "return_status": "no free parameters"}
        iterations, solved = 0, False
        for _ in range(nz + 2):
            free = ~np.isin(names_z, held)
            info, sigma2 = self._information(z, U, meas, free)
            weak = hold_weak_directions(info, free, names_z, held, directions)  # held at nominal, (re)solved
            if solved and not weak:
                break  # info and sigma2 are the solution's, for the final free set
            free = ~np.isin(names_z, held)
            z[~free] = 0.0
            bound = np.where(free, np.inf, 0.0)
            lbx = np.concatenate([-bound, np.full(nu * K, -np.inf)])
            ubx = np.concatenate([bound, np.full(nu * K, np.inf)])
            if free.any() or not solved:
                sol = solver(x0=np.concatenate([z, U.ravel(order="F")]), p=p, lbx=lbx, ubx=ubx)
                x = np.asarray(sol["x"], float).ravel()
                stats = solver.stats()
                iterations += int(stats["iter_count"])
                z, U = x[:nz], x[nz:].reshape(nu, K, order="F")
            solved = True
        else:
            free = ~np.isin(names_z, held)
            info, sigma2 = self._information(z, U, meas, free)
        fidx, se, sv = self._standard_errors(info, sigma2, free)
        return CalibrationResult(
            list(self.names), list(self.group_of), self.nominal.copy(), self.parameters(z), se,
            [self.names[i] for i in fidx], list(fixed) + [h for h in held if h not in fixed], directions, sv,
            U.T.copy(), before, self.residual_stats(z, U, samples), iterations, bool(stats["success"]),
            str(stats["return_status"]), math.sqrt(sigma2))

    def _standard_errors(self, info, sigma2: float, free):
        """(indices of the free parameters, standard errors of every parameter (NaN where not free),
        singular values of the reduced Jacobian) from the information matrix of the free scaled
        parameters and the residual variance."""
        fidx = self.zidx[free]
        se = np.full(self.P, np.nan)
        sv = np.zeros(0)
        if fidx.size:
            cov = sigma2 * np.linalg.inv(info)
            se[fidx] = self.scale[fidx] * np.sqrt(np.maximum(np.diag(cov), 0))
            sv = np.sqrt(np.maximum(np.linalg.eigvalsh(info)[::-1], 0))
        return fidx, se, sv

    def _information(self, z, U, meas, free):
        """(information matrix of the free scaled parameters with the configurations eliminated,
        residual variance) at (z, U); with the Huber loss, its weights."""
        K, nu = U.shape[1], self.nu
        r, Jz, Ju = self._evaluate(z, U, meas)
        nz = self.zidx.size
        Jz = Jz.reshape(-1, K, nz).transpose(1, 0, 2)[:, :, free]    # K x rows x nf
        Ju = Ju.reshape(-1, K, nu).transpose(1, 0, 2)               # K x rows x nu
        rk = r.T                                                    # K x rows
        if self.loss == "huber":
            w = np.sqrt(np.minimum(1.0, HUBER_DELTA / np.maximum(np.abs(rk), 1e-300)))
            Jz, Ju, rk = Jz * w[..., None], Ju * w[..., None], rk * w
        A = np.einsum("kri,krj->kij", Ju, Ju) + 1e-12 * np.eye(nu)
        B = np.einsum("kri,krj->kij", Ju, Jz)
        info = np.einsum("kri,krj->ij", Jz, Jz) - np.einsum("kji,kjl->il", B, np.linalg.solve(A, B))
        HT, HL = meas[3], meas[4]
        n_res = 2 * self.n * K + 3 * int(HT.sum()) + int(HL.sum()) * self._layout(meas)[1]  # an IMU carries 2 (roll, pitch) of its 3 rows
        dof = max(1, n_res - int(free.sum()) - nu * K)
        return 0.5 * (info + info.T), float(np.sum(rk ** 2)) / dof

    def tracker_quaternion(self, result: CalibrationResult) -> np.ndarray:
        """The calibrated tracker rotation as a unit quaternion (w, x, y, z)."""
        k = self.names.index("tracker_rotation_x")
        return rotation_to_quaternion(self.R0 @ rotation_vector_matrix(result.estimate[k:k + 3]))
