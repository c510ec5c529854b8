"""The recursive estimator's models in CasADi: its state, how the state moves, and what each sensor
reads from it, with their exact Jacobians (the estimator itself is `pcckit.solvers.estimate`).

State ``x = [u (2N), du (2N), b (3N), T (M)]``: the configuration (stacked bending vectors, as
everywhere), its rate, each IMU gyroscope's constant bias (rad/s, in the IMU's frame), and the
tendon tensions (N).

Process: a constant-rate model driven by white configuration acceleration (spectral density
``q``, (rad/s^2)^2/Hz), gyroscope biases that walk (``q_b``, (rad/s)^2/s) and tensions that walk
(``q_T``, N^2/s). Over a period dt,

    u+ = u + dt du,  du+ = du,  b+ = b,  T+ = T;
    Q = q [[dt^3/3, dt^2/2], [dt^2/2, dt]] (x) I,  q_b dt I,  q_T dt I.

Measurements ``z = [a_1, w_1, ..., a_N, w_N, e_1, ..., e_M, s_1, ..., s_2N]``:

- ``a_i`` (m/s^2): IMU i's accelerometer, the specific force of a disk at rest, |g| R_i^T up
  (R_i = R_disk_i M_i, the mounting of `RobotModel.imu_mountings`; the disks' own accelerations
  are neglected, as the simulated IMUs neglect them);
- ``w_i`` (rad/s): its gyroscope, the body angular velocity vee(R_i^T dR_i/dt) with
  dR_i/dt = sum_k dR_i/du_k du_k, plus the bias b_i;
- ``e_j`` (m): tendon j's encoder length, the path length l_j(u) less the encoder's zero ``c_j``
  (set when homing) less the tendon's stretch T_j / k (k: the [plant] table's tendon stiffness);
- ``s`` (N m, read as 0): the [plant] table's PCC statics, K u + D du + J^T T = 0 (K the
  sections' bending stiffness E I / L, D the backbone damping plus the tendon friction J^T f J,
  J = dl/du): what ties the tensions to the shape. The disks' inertia is its noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import lru_cache

import casadi as ca
import numpy as np

from pcckit.model.robot import RobotModel
from pcckit.symbolic import kinematics as kin

OPTIONS = {"cse": True}


#: an update step below this, in standard deviations of the prediction (each state entry its
#: own), ends the iterations as converged; float resolves a tension of some newtons to about
#: 1e-3 of its deviation, double to about 1e-11
STEP_TOL = {"double": 1e-8, "float": 1e-2}


@dataclass(frozen=True)
class EstimatorSettings:
    """The filter's noise model and its iteration limits. ``for_model`` takes the sensor noise from
    the model's [plant] table."""

    accel_noise: float = 0.02  # m/s^2, per axis
    gyro_noise: float = 5.0e-3  # rad/s, per axis
    encoder_noise: float = 1.0e-5  # m
    statics_noise: float = 1.0e-2  # N m: the disks' inertia times their angular acceleration, and the model's error
    acceleration_density: float = 20.0  # (rad/s^2)^2/Hz: white configuration acceleration
    bias_walk: float = 1.0e-6  # (rad/s)^2/s: the gyroscope biases' random walk
    tension_walk: float = 1.0e4  # N^2/s: the tensions' random walk
    initial_bias: float = 0.01  # rad/s: the biases' prior standard deviation
    initial_rate: float = 0.1  # rad/s: the rate's prior standard deviation
    initial_config: float = 0.05  # rad: the configuration's prior standard deviation
    initial_tension: float = 1.0  # N: the tensions' prior standard deviation, about the pretension
    use_tendons: bool = True  # the encoders and the statics (else the IMUs alone)
    max_iterations: int = 8
    step_tol: float = STEP_TOL["double"]

    @classmethod
    def for_model(cls, model: RobotModel, **overrides) -> EstimatorSettings:
        p = model.plant
        base = cls(accel_noise=p.accel_noise, gyro_noise=p.gyro_noise, encoder_noise=p.encoder_noise,
                   initial_bias=p.gyro_bias)
        return replace(base, **overrides)

    def check(self) -> EstimatorSettings:
        for name in ("accel_noise", "gyro_noise", "encoder_noise", "statics_noise", "acceleration_density",
                     "tension_walk", "initial_bias", "initial_rate", "initial_config", "initial_tension"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"estimator setting {name} must be a positive finite number, not {v!r}")
        if not (math.isfinite(self.bias_walk) and self.bias_walk >= 0):
            raise ValueError(f"estimator setting bias_walk must be finite and >= 0, not {self.bias_walk!r}")
        if not (isinstance(self.max_iterations, int) and 1 <= self.max_iterations <= 100):
            raise ValueError(f"estimator setting max_iterations must be an integer in 1..100, not {self.max_iterations!r}")
        return self


@dataclass(frozen=True)
class FKFilterSettings:
    """The FK filter's noise model (pcckit.solvers.fk_filter; pcc_fkf_* in C). ``for_model`` takes
    the attitude noise from the model's [plant] table (``imu_noise``; its constant biases,
    ``imu_bias``, are not modelled)."""

    attitude_noise: float = 1.0e-3  # rad: each roll and pitch reading's standard deviation
    acceleration_density: float = 20.0  # (rad/s^2)^2/Hz: white configuration acceleration
    initial_config: float = 0.05  # rad: the configuration's prior standard deviation
    initial_rate: float = 0.1  # rad/s: the rate's prior standard deviation

    @classmethod
    def for_model(cls, model: RobotModel, **overrides) -> FKFilterSettings:
        base = cls(attitude_noise=model.plant.imu_noise) if model.plant.imu_noise > 0 else cls()
        return replace(base, **overrides)

    def check(self) -> FKFilterSettings:
        for name in ("attitude_noise", "acceleration_density", "initial_config", "initial_rate"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"FK filter setting {name} must be a positive finite number, not {v!r}")
        return self


@dataclass(frozen=True)
class StateLayout:
    """Where each part of the estimator's state sits (slices of x)."""

    n_sections: int
    n_tendons: int

    @property
    def nu(self) -> int:
        return 2 * self.n_sections

    @property
    def nx(self) -> int:
        return 7 * self.n_sections + self.n_tendons

    @property
    def u(self) -> slice:
        return slice(0, self.nu)

    @property
    def du(self) -> slice:
        return slice(self.nu, 2 * self.nu)

    @property
    def bias(self) -> slice:
        return slice(2 * self.nu, 7 * self.n_sections)

    @property
    def tension(self) -> slice:
        return slice(7 * self.n_sections, self.nx)


def layout_of(model: RobotModel) -> StateLayout:
    return StateLayout(model.n_sections, model.n_tendons)


def _vee(S):
    """The vector of a skew-symmetric 3x3 matrix, averaged over its two halves."""
    return 0.5 * ca.vertcat(S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1])


def imu_rotations(u, model: RobotModel) -> list:
    """Each IMU's rotation in the base frame, R_disk M (CasADi)."""
    out = []
    for (R, _), m in zip(kin.disk_poses(u, [s.length for s in model.sections]), model.imu_mountings):
        out.append(R @ ca.DM(np.asarray(m, float).reshape(3, 3)))
    return out


@lru_cache(maxsize=16)
def measurement_function(model: RobotModel) -> ca.Function:
    """(x, c) -> (z, H = dz/dx): what the IMUs, the encoders (zeros c) and the statics read in state x
    (module docstring)."""
    lay = layout_of(model)
    p = model.plant
    x = ca.SX.sym("x", lay.nx)
    c = ca.SX.sym("c", model.n_tendons)
    u, du, b, T = x[lay.u], x[lay.du], x[lay.bias], x[lay.tension]
    g = float(np.linalg.norm(model.gravity))  # as the simulated IMUs sense it
    up = ca.DM(np.asarray(model.up, float))
    z = []
    for i, R in enumerate(imu_rotations(u, model)):
        dR = ca.reshape(ca.jtimes(ca.vec(R), u, du), 3, 3)
        z += [g * (R.T @ up), _vee(R.T @ dR) + b[3 * i:3 * i + 3]]
    lengths = kin.tendon_lengths(u, model.sections)
    z.append(lengths - c - T / p.tendon_stiffness)
    J = ca.jacobian(lengths, u)
    K = ca.DM(np.repeat([p.bending_stiffness / s.length for s in model.sections], 2))
    D = p.backbone_damping * ca.DM.eye(lay.nu) + p.tendon_friction * (J.T @ J)
    z.append(K * u + D @ du + J.T @ T)
    z = ca.vertcat(*z)
    return ca.Function("estimator_measurement", [x, c], [z, ca.densify(ca.jacobian(z, x))], ["x", "c"], ["z", "H"], OPTIONS)


def measurement_groups(model: RobotModel) -> dict[str, np.ndarray]:
    """The rows of z each sensor gives: accelerometers, gyroscopes (3 per IMU, in turn), encoders,
    and the statics."""
    n, M = model.n_sections, model.n_tendons
    acc = np.concatenate([np.arange(6 * i, 6 * i + 3) for i in range(n)])
    return {"accelerometers": acc, "gyroscopes": acc + 3, "encoders": np.arange(6 * n, 6 * n + M),
            "statics": np.arange(6 * n + M, 8 * n + M)}


@lru_cache(maxsize=16)
def tip_function(model: RobotModel) -> ca.Function:
    """u -> (tip position p, dp/du, dtheta/du): the tip, and the maps of the configuration's
    covariance to its position's and to its orientation's (theta: a small rotation about the base
    frame's axes, dR R^T = theta^, as ROS's pose covariance takes it)."""
    u = ca.SX.sym("u", 2 * model.n_sections)
    R, p = kin.tip_pose(u, [s.length for s in model.sections])
    Jtheta = ca.horzcat(*[_vee(ca.jacobian(ca.vec(R), u)[:, k].reshape((3, 3)) @ R.T) for k in range(u.numel())])
    return ca.Function("estimator_tip", [u], [p, ca.densify(ca.jacobian(p, u)), ca.densify(Jtheta)], ["u"],
                       ["p", "J", "J_theta"], OPTIONS)


def process_matrices(layout: StateLayout, dt: float, q: float, q_bias: float, q_tension: float
                     ) -> tuple[np.ndarray, np.ndarray]:
    """F and Q of one period dt (module docstring)."""
    nu, nx = layout.nu, layout.nx
    F = np.eye(nx)
    F[layout.u, layout.du] = dt * np.eye(nu)
    Q = np.zeros((nx, nx))
    Q[layout.u, layout.u] = q * dt**3 / 3 * np.eye(nu)
    Q[layout.u, layout.du] = Q[layout.du, layout.u] = q * dt**2 / 2 * np.eye(nu)
    Q[layout.du, layout.du] = q * dt * np.eye(nu)
    Q[layout.bias, layout.bias] = q_bias * dt * np.eye(3 * layout.n_sections)
    Q[layout.tension, layout.tension] = q_tension * dt * np.eye(layout.n_tendons)
    return F, Q
