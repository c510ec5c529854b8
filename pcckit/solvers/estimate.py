"""Recursive estimation of the shape from the raw IMUs and the encoders: an iterated extended
Kalman filter on the models of `pcckit.symbolic.estimation` (state: the configuration, its rate,
the gyroscope biases), with their exact CasADi Jacobians.

Each period: the constant-rate prediction, then an iterated update. The update is Gauss-Newton on
the maximum a posteriori state (Bell and Cathey's iterated EKF): it relinearises the measurement
model at each iterate, and stops once a step is below ``step_tol`` (``converged``) or after
``max_iterations`` (not converged: the estimate is the last iterate, and says so). For a linear
measurement model its first iterate is the Kalman filter's update, exactly.

The covariance is updated in Joseph form at the last iterate. The tip's covariance is the
configuration block mapped through the tip's Jacobian (first order).

``Estimator.step(accel, gyro, encoders)`` runs one period; `estimate_samples` a whole recording.
Bad input (a NaN, wrong counts) raises `InputError` with one line, and leaves the state as it was.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from pcckit.model import RobotModel
from pcckit.results import InputError
from pcckit.symbolic.estimation import (layout_of, measurement_function, measurement_groups, process_matrices,
                                        tip_function)
from pcckit.symbolic.evaluator import Evaluator

#: the longest gap between two readings the process model is asked to bridge (s)
MAX_DT = 1.0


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
    step_tol: float = 1e-10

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
                raise InputError(f"estimator setting {name} must be a positive finite number, not {v!r}")
        if not (math.isfinite(self.bias_walk) and self.bias_walk >= 0):
            raise InputError(f"estimator setting bias_walk must be finite and >= 0, not {self.bias_walk!r}")
        if not (isinstance(self.max_iterations, int) and 1 <= self.max_iterations <= 100):
            raise InputError(f"estimator setting max_iterations must be an integer in 1..100, not {self.max_iterations!r}")
        return self


@dataclass
class Estimate:
    """One period's estimate: the configuration and its rate, the gyroscope biases, the tendon
    tensions, the full state covariance, the tip and its covariance, and how the update went."""

    u: np.ndarray
    du: np.ndarray
    gyro_bias: np.ndarray
    tensions: np.ndarray
    covariance: np.ndarray
    tip_position: np.ndarray
    tip_covariance: np.ndarray  # 3 x 3, m^2
    tip_pose_covariance: np.ndarray  # 6 x 6: position (m), then rotation about the base axes (rad), as ROS's
    iterations: int
    converged: bool
    status: str = field(default="solved")  # solved | not converged


class Estimator:
    """The iterated EKF of one model (module docstring). ``encoder_zero`` (M) turns encoder readings
    into the model's tendon lengths (l = e + zero); `home` sets it at a known configuration."""

    def __init__(self, model: RobotModel, settings: EstimatorSettings | None = None, u0=None,
                 encoder_zero=None):
        self.model = model
        self.settings = s = (settings or EstimatorSettings.for_model(model)).check()
        if not float(np.linalg.norm(model.gravity)) > 0:
            raise InputError(f"estimator: model {model.name!r} has zero gravity: its accelerometers give no attitude")
        self.layout = lay = layout_of(model)
        self.dt = model.plant.time_step
        self._h = Evaluator(measurement_function(model))
        self._tip = Evaluator(tip_function(model))
        groups = measurement_groups(model)
        self.groups = groups
        rows = [groups["accelerometers"], groups["gyroscopes"]]
        rows += [groups["encoders"], groups["statics"]] if s.use_tendons else []
        self.rows = np.sort(np.concatenate(rows))
        sigma = np.empty(8 * model.n_sections + model.n_tendons)
        sigma[groups["accelerometers"]] = s.accel_noise
        sigma[groups["gyroscopes"]] = s.gyro_noise
        sigma[groups["encoders"]] = s.encoder_noise
        sigma[groups["statics"]] = s.statics_noise
        self.R = np.diag(sigma[self.rows] ** 2)
        self.F, self.Q = process_matrices(lay, self.dt, s.acceleration_density, s.bias_walk, s.tension_walk)
        self.pretension = model.plant.pretension
        self.encoder_zero = np.zeros(model.n_tendons) if encoder_zero is None else np.asarray(encoder_zero, float)
        self.x = np.zeros(lay.nx)
        self.x[lay.tension] = self.pretension
        if u0 is not None:
            self.x[lay.u] = np.asarray(u0, float)
        self.P = np.diag(np.concatenate([np.full(lay.nu, s.initial_config**2), np.full(lay.nu, s.initial_rate**2),
                                         np.full(3 * model.n_sections, s.initial_bias**2),
                                         np.full(model.n_tendons, s.initial_tension**2)]))

    def home(self, u, encoders) -> None:
        """The encoders' zero from readings taken at rest at the known configuration u with every
        tendon at the pretension (the straight start): the model's tendon lengths there, less the
        stretch, less the readings."""
        x = np.zeros(self.layout.nx)
        x[self.layout.u] = np.asarray(u, float)
        x[self.layout.tension] = self.pretension
        z, _ = self._h(x, np.zeros(self.model.n_tendons))
        self.encoder_zero = z.ravel()[self.groups["encoders"]] - np.asarray(encoders, float)

    def measure(self, x=None) -> tuple[np.ndarray, np.ndarray]:
        """(z, H) of the used sensors at x (the current state by default)."""
        z, H = self._h(self.x if x is None else x, self.encoder_zero)
        return z.ravel()[self.rows], H[self.rows]

    def _measurement(self, accel, gyro, encoders) -> np.ndarray:
        n, M = self.model.n_sections, self.model.n_tendons
        a, w = np.asarray(accel, float), np.asarray(gyro, float)
        if a.size != 3 * n or w.size != 3 * n:
            raise InputError(f"estimator: expected {n} accelerometer and {n} gyroscope readings of 3 values each, "
                             f"got {a.size} and {w.size} values")
        z = np.zeros(8 * n + M)  # the statics read 0
        z[self.groups["accelerometers"]] = a.ravel()
        z[self.groups["gyroscopes"]] = w.ravel()
        if self.settings.use_tendons:
            e = np.asarray(encoders if encoders is not None else [], float)
            if e.size != M:
                raise InputError(f"estimator: expected {M} encoder lengths, got {e.size}")
            z[self.groups["encoders"]] = e.ravel()
        z = z[self.rows]
        if not np.all(np.isfinite(z)):
            raise InputError("estimator: a reading is not finite")
        return z

    def predict(self, dt: float | None = None) -> None:
        """The process model over dt (s; the model's control period by default)."""
        if dt is None or dt == self.dt:
            F, Q = self.F, self.Q
        else:
            s = self.settings
            F, Q = process_matrices(self.layout, dt, s.acceleration_density, s.bias_walk, s.tension_walk)
        self.x = F @ self.x
        self.P = F @ self.P @ F.T + Q

    def update(self, z) -> tuple[int, bool]:
        """The iterated update with measurement z (the used rows); (iterations, converged)."""
        x_prior, P = self.x, self.P
        x = x_prior.copy()
        converged, it = False, 0
        for it in range(1, self.settings.max_iterations + 1):
            h, H = self.measure(x)
            S = H @ P @ H.T + self.R
            K = np.linalg.solve(S, H @ P).T  # P H^T S^-1 (S and P symmetric)
            x_new = x_prior + K @ (z - h - H @ (x_prior - x))
            step = float(np.max(np.abs(x_new - x)))
            x = x_new
            if step <= self.settings.step_tol:
                converged = True
                break
        h, H = self.measure(x)
        S = H @ P @ H.T + self.R
        K = np.linalg.solve(S, H @ P).T
        IKH = np.eye(len(x)) - K @ H
        self.P = IKH @ P @ IKH.T + K @ self.R @ K.T
        self.x = x
        return it, converged

    def step(self, accel, gyro, encoders=None, dt: float | None = None) -> Estimate:
        """One period: predict over dt (the control period by default), then update with the
        readings (accelerometers and gyroscopes (N, 3) in their IMUs' frames, encoder lengths (M)).
        A bad reading raises InputError and leaves the state unchanged."""
        if dt is not None and not (isinstance(dt, (int, float)) and math.isfinite(dt) and 0 < dt <= MAX_DT):
            raise InputError(f"estimator: the time since the last reading must be in (0, {MAX_DT:g}] s, not {dt!r}")
        z = self._measurement(accel, gyro, encoders)
        x, P = self.x.copy(), self.P.copy()
        self.predict(dt)
        try:
            it, ok = self.update(z)
        except np.linalg.LinAlgError:
            self.x, self.P = x, P
            raise InputError("estimator: the update's innovation covariance is singular") from None
        return self.estimate(it, ok)

    def estimate(self, iterations: int = 0, converged: bool = True) -> Estimate:
        lay = self.layout
        u = self.x[lay.u].copy()
        p, J, Jtheta = self._tip(u)
        G = np.vstack([J, Jtheta])
        pose_cov = G @ self.P[lay.u, lay.u] @ G.T
        return Estimate(u, self.x[lay.du].copy(), self.x[lay.bias].copy(), self.x[lay.tension].copy(), self.P.copy(),
                        p.ravel(), pose_cov[:3, :3].copy(), pose_cov, iterations, converged,
                        "solved" if converged else "not converged")


def nees(error, covariance) -> float:
    """The normalised estimation error squared e^T P^-1 e."""
    e = np.asarray(error, float)
    return float(e @ np.linalg.solve(np.asarray(covariance, float), e))
