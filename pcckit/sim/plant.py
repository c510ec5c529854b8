"""Plant simulator: a tendon-driven PCC robot with tendon motors and end-disk IMUs.

Dynamics after eq. (11), written in the bending vectors u_i of every section:

    I_i u_i'' = -(J_l^T T)_i - (E I / L_i) u_i - c u_i' - (J_l^T f_mu J_l u')_i

with I_i = m L_i^2 (the end disk's mass at the section's length), the backbone's elastic torque
E I / L_i * alpha (eq. (11)'s E_rod / L_i alpha), structural damping c, tendon friction f_mu,
and tendon tensions T_j = k_t max(0, l_j(u) - (L_c,j + iota)): the tendon is a spring between its
path length l_j(u) through the disks and the free length the motor has paid out (the encoder
length L_c plus the slack iota; eq. (16) reads L_c = l - sigma - iota with the stretch sigma).

Motors take velocity commands (m/s of tendon length, + pays out), clipped to the velocity limit,
and follow them with a first-order response limited to the acceleration limit. Commands beyond
either limit are counted as violations. The IMU on each end disk reports roll and pitch with
noise and a constant bias (yaw is not observable), or, as an option, raw accelerometer and
gyroscope samples fused by a complementary filter, as the paper's IMUs do.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from pcckit.model import RobotModel
from pcckit.symbolic import model_functions
from pcckit.symbolic.control import tendon_jacobian

from pcckit.symbolic.evaluator import Evaluator
from pcckit.geometry import mounting_matrices, roll_pitch_of_gravity, roll_pitch_rates



@dataclass
class PlantState:
    u: np.ndarray                 # bending vectors
    du: np.ndarray                # their rates
    encoder: np.ndarray           # tendon lengths the motors have paid out (L_c), m
    motor_velocity: np.ndarray    # m/s
    t: float = 0.0


@dataclass
class StepInfo:
    violations: int = 0           # motors whose command broke a velocity or acceleration limit
    slack: int = 0                # tendons without tension after the step
    tension: np.ndarray = field(default_factory=lambda: np.zeros(0))


class TendonMotors:
    """The tendon motors every plant shares: velocity commands clipped to the velocity limit,
    followed with a first-order response limited to the acceleration limit; commands beyond
    either limit counted. Needs ``p`` (PlantParams), ``dt``, ``state`` and ``last_command``."""

    def count_violations(self, command) -> int:
        p = self.p
        over_v = np.abs(command) > p.motor_max_velocity * (1 + 1e-9) + 1e-12
        over_a = np.abs(command - self.last_command) > p.motor_max_acceleration * self.dt * (1 + 1e-6) + 1e-12
        return int(np.count_nonzero(over_v | over_a))

    def _take_command(self, command) -> tuple[StepInfo, np.ndarray]:
        """(this period's StepInfo with its violations, the clipped velocity target)."""
        p = self.p
        command = np.asarray(command, float)
        info = StepInfo(violations=self.count_violations(command))
        self.last_command = command.copy()
        return info, np.clip(command, -p.motor_max_velocity, p.motor_max_velocity)

    def _motors_period(self, target) -> None:
        """The motors over one period (p.substeps substeps) towards the velocity target."""
        if getattr(self, "_motors", None) is None:
            v, enc, tgt = (ca.SX.sym(n, self.model.n_tendons) for n in ("v", "encoder", "target"))
            v1, enc1 = v, enc
            for _ in range(self.p.substeps):
                v1, enc1 = motor_substep(self.p, v1, enc1, tgt, self.dt / self.p.substeps)
            self._motors = Evaluator(ca.Function("motors_period", [v, enc, tgt], [v1, enc1]))
        s = self.state
        v, enc = self._motors(s.motor_velocity, s.encoder, target)
        s.motor_velocity, s.encoder = v.ravel(), enc.ravel()


def motor_substep(p, v, encoder, target, h):
    """One motor substep (CasADi expressions): the velocity follows the target with a first-order
    response limited to the acceleration limit; the encoder integrates the velocity."""
    accel = ca.fmin(ca.fmax((target - v) / p.motor_time_constant, -p.motor_max_acceleration), p.motor_max_acceleration)
    v = v + h * accel
    return v, encoder + h * v


class Plant(TendonMotors):
    """The simulated robot; `step(command)` advances one control period."""

    def __init__(self, model: RobotModel, seed: int = 0):
        self.model = model
        self.p = model.plant
        self.fns = model_functions(model)
        self.J = tendon_jacobian(model)
        self.l0 = np.asarray(self.fns.tendon_lengths(np.zeros(model.n_config))[0], float).ravel()
        lengths = np.repeat([s.length for s in model.sections], 2)
        self.inertia = self.p.disk_mass * lengths**2
        self.stiffness = self.p.bending_stiffness / lengths
        self.friction = self.p.tendon_friction * self.J.T @ self.J
        self.dt = self.p.time_step
        self._period = Evaluator(self._period_function())
        self._tip = Evaluator(self.fns.tip_pose)
        self.rng = np.random.default_rng(seed)
        self.reset()

    def reset(self, u0=None):
        nu, M = self.model.n_config, self.model.n_tendons
        u = np.zeros(nu) if u0 is None else np.asarray(u0, float).copy()
        encoder = self.tendon_lengths(u) - self.p.tendon_slack - self.p.pretension / self.p.tendon_stiffness
        self.state = PlantState(u, np.zeros(nu), encoder, np.zeros(M))
        self.last_command = np.zeros(M)

    def tendon_lengths(self, u):
        """Path lengths through the disks (linear in u for PCC routing); numpy or CasADi u."""
        if isinstance(u, (ca.SX, ca.MX)):
            return ca.DM(self.l0) + ca.DM(self.J) @ u
        return self.l0 + self.J @ u

    def stretch(self, u, encoder):
        """How far each tendon is stretched: path length less the free length the motor has paid
        out (encoder length plus slack); numpy or CasADi."""
        return self.tendon_lengths(u) - encoder - self.p.tendon_slack

    def tensions(self, u=None, encoder=None):
        """Tendon tensions k max(0, stretch) at u and the encoder lengths (the state's by default);
        numpy or CasADi."""
        u = self.state.u if u is None else u
        encoder = self.state.encoder if encoder is None else encoder
        stretch = self.stretch(u, encoder)
        if isinstance(stretch, (ca.SX, ca.MX)):
            return self.p.tendon_stiffness * ca.fmax(stretch, 0.0)
        return self.p.tendon_stiffness * np.maximum(stretch, 0.0)

    def _period_function(self) -> ca.Function:
        """One control period (p.substeps semi-implicit Euler substeps of the motors and the
        dynamics above) as a CasADi function: (u, du, encoder, motor velocity, velocity target) ->
        the same after the period, and the tensions at its end."""
        p, nu, M = self.p, self.model.n_config, self.model.n_tendons
        u, du = ca.SX.sym("u", nu), ca.SX.sym("du", nu)
        enc, v, target = ca.SX.sym("encoder", M), ca.SX.sym("v", M), ca.SX.sym("target", M)
        J, h = ca.DM(self.J), self.dt / p.substeps
        x = (u, du, enc, v)
        for _ in range(p.substeps):
            u1, du1, enc1, v1 = x
            v1, enc1 = motor_substep(p, v1, enc1, target, h)
            force = (-J.T @ self.tensions(u1, enc1) - ca.DM(self.stiffness) * u1 - p.backbone_damping * du1
                     - ca.DM(self.friction) @ du1)
            du1 = du1 + h * force / ca.DM(self.inertia)
            x = (u1 + h * du1, du1, enc1, v1)
        return ca.Function("plant_period", [u, du, enc, v, target], [*x, self.tensions(x[0], x[2])])

    def step(self, command) -> StepInfo:
        s = self.state
        info, target = self._take_command(command)
        u, du, enc, v, T = self._period(s.u, s.du, s.encoder, s.motor_velocity, target)
        s.u, s.du, s.encoder, s.motor_velocity = u.ravel(), du.ravel(), enc.ravel(), v.ravel()
        s.t += self.dt
        info.tension = T.ravel()
        info.slack = int(np.count_nonzero(info.tension <= 0.0))
        return info

    def tip_position(self, u=None) -> np.ndarray:
        return self._tip(self.state.u if u is None else u)[0].ravel()

    def hold(self, encoder) -> bool:
        """Stop the motors at the encoder lengths ``encoder`` and settle: the static equilibrium
        K u + J^T tau(u) = 0, tau = k max(0, stretch), the minimum of a convex energy (Newton on its
        active set of taut tendons). Returns whether it converged."""
        p, s = self.p, self.state
        s.encoder = np.asarray(encoder, float).copy()
        s.motor_velocity = np.zeros_like(s.encoder)
        self.last_command = np.zeros_like(s.encoder)
        u = s.u.copy()
        K = np.diag(self.stiffness)
        for _ in range(50):
            stretch = self.stretch(u, s.encoder)
            taut = stretch > 0
            grad = self.stiffness * u + p.tendon_stiffness * self.J.T @ np.where(taut, stretch, 0.0)
            H = K + p.tendon_stiffness * self.J[taut].T @ self.J[taut]
            step = np.linalg.solve(H, grad)
            u = u - step
            if np.abs(step).max() < 1e-13:
                s.u, s.du = u, np.zeros_like(u)
                return True
        s.u, s.du = u, np.zeros_like(u)
        return False


class IMUs:
    """Roll and pitch of every end disk as the IMUs report them, and their rates.

    ``mode="attitude"``: the IMUs' own attitude output, with noise and a constant bias per axis, and
    roll/pitch rates from their gyroscopes (angular velocity with noise and bias).
    ``mode="raw"``: accelerometer (gravity in the disk frame) and gyroscope (disk angular
    velocity, with bias) samples fused by a complementary filter, as the paper's IMUs do.
    """

    def __init__(self, model: RobotModel, dt: float, mode: str = "attitude", seed: int = 1):
        if mode not in ("attitude", "raw"):
            raise ValueError(f"unknown IMU mode '{mode}' (expected attitude or raw)")
        self.model, self.dt, self.mode = model, dt, mode
        self.p = model.plant
        self.fns = model_functions(model)
        self._disk_poses, self._roll_pitch = Evaluator(self.fns.disk_poses), Evaluator(self.fns.imu_roll_pitch)
        self.mountings = mounting_matrices(model)
        self._rates = Evaluator(self._rates_function())
        self.rng = np.random.default_rng(seed)
        # the accelerometers' noise in attitude mode, a stream of its own (the attitudes' stay as they were)
        self.accel_rng = np.random.default_rng((seed, 1))
        n = model.n_sections
        self.bias = self.rng.uniform(-self.p.imu_bias, self.p.imu_bias, 2 * n)
        self.gyro_bias = self.rng.uniform(-self.p.gyro_bias, self.p.gyro_bias, (n, 3))
        self.estimate = None
        self.rate = np.zeros(2 * n)
        self.gyro = np.zeros((n, 3))  # the gyroscopes' last readings (body angular velocity, rad/s)
        self.accel = np.zeros((n, 3))  # the accelerometers' (specific force, m/s^2)
        self.prev_R = None
        self.up = np.array(model.up)
        self.g_norm = float(np.linalg.norm(model.gravity))

    def _rotations(self, u) -> np.ndarray:
        """Each IMU's rotation in the base frame (N, 3, 3): its end disk's times its mounting."""
        R = self._disk_poses(u)[1].reshape(3, -1, 3).transpose(1, 0, 2)
        return R @ self.mountings

    def read(self, u=None, rotations=None) -> tuple[np.ndarray, np.ndarray]:
        """(roll_pitch[2N], roll_pitch_rate[2N]) for the PCC configuration u, or for the IMUs' own
        rotations in the base frame (N, 3, 3) when a plant gives them (the rod plant)."""
        if self.mode == "attitude":
            Rs = self._rotations(u) if rotations is None else np.asarray(rotations, float)
            ideal = (self._roll_pitch(u)[0].ravel() if rotations is None
                     else roll_pitch_of_rotations(rotations, self.model.up))
            rp = ideal + self.bias
            rp = rp + self.rng.normal(0.0, self.p.imu_noise, rp.size) if self.p.imu_noise > 0 else rp
            rp[0::2] = _wrap(rp[0::2])  # roll in [-pi, pi), as an IMU reports it (a hanging robot's is near pi)
            self.rate = self._gyro_rates(Rs, rp)
            self.accel = self.g_norm * np.einsum("nji,j->ni", Rs, self.up) + self.accel_rng.normal(
                0.0, self.p.accel_noise, (len(Rs), 3))
            self.estimate = rp
            return rp.copy(), self.rate.copy()
        return self._read_raw(u, rotations)

    def _gyro_rates(self, Rs, rp) -> np.ndarray:
        """Roll and pitch rates from the gyroscopes (body angular velocity over the last period, with
        bias and noise), at the attitudes rp; zero at the first reading."""
        n = self.model.n_sections
        rate, self.gyro = np.zeros(2 * n), np.zeros((n, 3))
        if self.prev_R is not None:
            noise = self.rng.normal(0.0, self.p.gyro_noise, (n, 3))
            rate, gyro = self._rates(self.prev_R.reshape(n, 9), Rs.reshape(n, 9), rp, self.gyro_bias + noise)
            rate, self.gyro = rate.ravel(), gyro.reshape(n, 3)
        self.prev_R = Rs
        return rate

    def _rates_function(self) -> ca.Function:
        """(previous rotations, rotations (N x 9 each, row-major), attitudes rp, gyroscope offsets
        (N x 3)) -> (roll and pitch rates, the gyroscopes' readings (3N)): the body angular
        velocity over the period, from the rotation between the readings, plus the offsets, and
        that turned into Euler-angle rates at rp (`roll_pitch_rates`)."""
        n = self.model.n_sections
        Rp, R, rp, off = ca.SX.sym("R_prev", n, 9), ca.SX.sym("R", n, 9), ca.SX.sym("rp", 2 * n), ca.SX.sym("off", n, 3)
        out, gyro = [], []
        for i in range(n):
            dR = ca.reshape(Rp[i, :], 3, 3) @ ca.reshape(R[i, :], 3, 3).T  # row-major rows: Rp^T R
            w = ca.vertcat(dR[2, 1] - dR[1, 2], dR[0, 2] - dR[2, 0], dR[1, 0] - dR[0, 1]) / (2 * self.dt) + off[i, :].T
            out += list(roll_pitch_rates(rp[2 * i], rp[2 * i + 1], w))
            gyro.append(w)
        return ca.Function("gyro_rates", [Rp, R, rp, off], [ca.vertcat(*out), ca.vertcat(*gyro)])

    def raw(self, u=None, rotations=None) -> tuple[np.ndarray, np.ndarray]:
        """The raw samples of every IMU, in its own frame, for the PCC configuration u or the IMUs'
        rotations (N, 3, 3): accelerometers (N, 3; m/s^2, the specific force of a disk at rest,
        |g| R^T up, with noise) and gyroscopes (N, 3; rad/s, the body angular velocity over the
        last period, with the constant bias and noise; zero motion at the first sample). The
        noise is drawn as `read` draws it in raw mode."""
        Rs = self._rotations(u) if rotations is None else np.asarray(rotations, float)
        n = self.model.n_sections
        if self.prev_R is None:
            self.prev_R = Rs
        gyro_noise, accel_noise = np.zeros((n, 3)), np.zeros((n, 3))
        for i in range(n):
            gyro_noise[i] = self.rng.normal(0.0, self.p.gyro_noise, 3)
            accel_noise[i] = self.rng.normal(0.0, self.p.accel_noise, 3)
        _, gyro = self._rates(self.prev_R.reshape(n, 9), Rs.reshape(n, 9), np.zeros(2 * n), self.gyro_bias + gyro_noise)
        self.gyro = gyro = gyro.reshape(n, 3)
        self.accel = accel = self.g_norm * np.einsum("nji,j->ni", Rs, self.up) + accel_noise
        self.prev_R = Rs
        return accel, gyro

    def _read_raw(self, u, rotations=None):
        Rs = self._rotations(u) if rotations is None else np.asarray(rotations, float)
        n = self.model.n_sections
        if self.prev_R is None:
            self.prev_R = Rs
        if self.estimate is None:
            self.estimate = (self._roll_pitch(u)[0].ravel() if rotations is None
                             else roll_pitch_of_rotations(rotations, self.model.up))
        gyro_noise, accel_noise = np.zeros((n, 3)), np.zeros((n, 3))
        for i in range(n):  # each IMU's gyroscope, then accelerometer noise, in turn
            gyro_noise[i] = self.rng.normal(0.0, self.p.gyro_noise, 3)
            accel_noise[i] = self.rng.normal(0.0, self.p.accel_noise, 3)
        # gyroscope: body angular velocity from the rotation over the last period, as Euler-angle
        # rates at the filter's attitudes
        rate, gyro = self._rates(self.prev_R.reshape(n, 9), Rs.reshape(n, 9), self.estimate, self.gyro_bias + gyro_noise)
        rate, self.gyro = rate.ravel(), gyro.reshape(n, 3)
        # accelerometer: the specific force -g in the IMU frame, R^T up |g| (quasi-static: disk
        # accelerations neglected)
        self.accel = a = self.g_norm * np.einsum("nji,j->ni", Rs, self.up) + accel_noise
        roll_a, pitch_a = np.arctan2(a[:, 1], a[:, 2]), np.arctan2(-a[:, 0], np.hypot(a[:, 1], a[:, 2]))
        k = self.p.filter_gain
        out = np.empty(2 * n)
        # the gyroscope's prediction corrected towards the accelerometer's angles, the roll difference
        # taken on the circle (a hanging robot's roll is near pi, where atan2 wraps)
        roll_pred = self.estimate[0::2] + rate[0::2] * self.dt
        out[0::2] = _wrap(roll_pred + k * _wrap(roll_a - roll_pred))
        out[1::2] = (1 - k) * (self.estimate[1::2] + rate[1::2] * self.dt) + k * pitch_a
        self.prev_R = Rs
        self.estimate = out
        return out.copy(), rate


def _wrap(a):
    """Angles into [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def roll_pitch_of_rotations(rotations, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """(roll_1, pitch_1, ...) an ideal IMU reads for each rotation (N, 3, 3) in the base frame: the
    roll and pitch whose eq. (3) third row is R^T up, the sensed specific force's direction
    (`RobotModel.up`; as imu_roll_pitch)."""
    g = np.einsum("nji,j->ni", np.asarray(rotations, float), np.asarray(up, float))
    return roll_pitch_of_gravity(g).ravel()
