"""Recursive estimation of the shape from the raw IMUs and the encoders: an iterated extended
Kalman filter on the models of `pcckit.symbolic.estimation` (state: the configuration, its rate,
the gyroscope biases), with their exact CasADi Jacobians.

Each period: the constant-rate prediction, then an iterated update. The update is Gauss-Newton on
the maximum a posteriori state (Bell and Cathey's iterated EKF): it relinearises the measurement
model at each iterate, and stops once a step is below ``step_tol`` standard deviations of the
prediction (``converged``) or after ``max_iterations`` (not converged: the estimate is the last
iterate, and says so). For a linear measurement model its first iterate is the Kalman filter's
update, exactly. `CEstimator` runs the same steps in the C runtime (pcc_est_step).

The covariance is updated in Joseph form with the last linearisation (after a converged step,
the one the step was taken with: the iterate moved by less than ``step_tol`` deviations). The tip's covariance is the
configuration block mapped through the tip's Jacobian (first order).

``Estimator.step(accel, gyro, encoders)`` runs one period; `estimate_samples` a whole recording.
Bad input (a NaN, wrong counts) raises `InputError` with one line, and leaves the state as it was.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field

import numpy as np

from pcckit.model import RobotModel
from pcckit.results import InputError
from pcckit.symbolic.estimation import (STEP_TOL, EstimatorSettings, layout_of, measurement_function, measurement_groups,
                                        process_matrices, tip_function)
from pcckit.symbolic.evaluator import Evaluator

#: the longest gap between two readings the process model is asked to bridge (s)
MAX_DT = 1.0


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
        try:
            self.settings = s = (settings or EstimatorSettings.for_model(model)).check()
        except ValueError as exc:
            raise InputError(str(exc)) from None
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
        self._lock = threading.RLock()  # one period at a time, whichever threads call

    def home(self, u, encoders) -> None:
        """The encoders' zero from readings taken at rest at the known configuration u with every
        tendon at the pretension (the straight start): the model's tendon lengths there, less the
        stretch, less the readings."""
        x = np.zeros(self.layout.nx)
        x[self.layout.u] = np.asarray(u, float)
        x[self.layout.tension] = self.pretension
        z, _ = self._h(x, np.zeros(self.model.n_tendons))
        with self._lock:
            self.encoder_zero = z.ravel()[self.groups["encoders"]] - np.asarray(encoders, float)

    def measure(self, x=None) -> tuple[np.ndarray, np.ndarray]:
        """(z, H) of the used sensors at x (the current state by default)."""
        z, H = self._h(self.x if x is None else x, self.encoder_zero)
        return z.ravel()[self.rows], H[self.rows]

    def _measurement(self, accel, gyro, encoders) -> np.ndarray:
        n, M = self.model.n_sections, self.model.n_tendons
        a, w, e = _readings(self.model, self.settings, accel, gyro, encoders)
        z = np.zeros(8 * n + M)  # the statics read 0
        z[self.groups["accelerometers"]] = a.ravel()
        z[self.groups["gyroscopes"]] = w.ravel()
        if e is not None:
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
        scale = 1.0 / np.sqrt(np.diag(P))  # steps are judged in the prediction's standard deviations
        converged, it = False, 0
        for it in range(1, self.settings.max_iterations + 1):
            h, H = self.measure(x)
            S = H @ P @ H.T + self.R
            K = np.linalg.solve(S, H @ P).T  # P H^T S^-1 (S and P symmetric)
            x_new = x_prior + K @ (z - h - H @ (x_prior - x))
            step = float(np.max(np.abs(x_new - x) * scale))
            x = x_new
            if step <= self.settings.step_tol:
                converged = True
                break
        if not converged:  # the gain at the last iterate (a converged step changed x by < step_tol)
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
        with self._lock:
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


def _readings(model: RobotModel, settings: EstimatorSettings, accel, gyro, encoders):
    """One period's readings as arrays, their counts checked (the encoders only when the filter
    uses them, else None): both filters' one check."""
    n, M = model.n_sections, model.n_tendons
    a, w = np.asarray(accel, float), np.asarray(gyro, float)
    if a.size != 3 * n or w.size != 3 * n:
        raise InputError(f"estimator: expected {n} accelerometer and {n} gyroscope readings of 3 values each, "
                         f"got {a.size} and {w.size} values")
    if not settings.use_tendons:
        return a, w, None
    e = np.asarray(encoders if encoders is not None else [], float)
    if e.size != M:
        raise InputError(f"estimator: expected {M} encoder lengths, got {e.size}")
    return a, w, e


def nees(error, covariance) -> float:
    """The normalised estimation error squared e^T P^-1 e."""
    e = np.asarray(error, float)
    return float(e @ np.linalg.solve(np.asarray(covariance, float), e))


class CEstimator:
    """The same filter in the C runtime (pcc_est_step, pcckit.h): ``step`` as `Estimator.step`,
    on the generated measurement model of the model's C library (``precision`` double or float)."""

    SETTINGS = ("accel_noise", "gyro_noise", "encoder_noise", "statics_noise", "acceleration_density", "bias_walk",
                "tension_walk", "initial_bias", "initial_rate", "initial_config", "initial_tension")

    def __init__(self, model: RobotModel, settings: EstimatorSettings | None = None, u0=None,
                 precision: str = "double"):
        import ctypes

        from pcckit.native.clib import load

        self.model = model
        try:
            self.settings = s = (settings or EstimatorSettings.for_model(model)).check()
        except ValueError as exc:
            raise InputError(str(exc)) from None
        self.lib = L = load(model, precision, estimator=True)
        real, lay = L.real, layout_of(model)
        NX, NZ, M = lay.nx, 8 * model.n_sections + model.n_tendons, model.n_tendons

        class Settings(ctypes.Structure):
            _fields_ = [(name, real) for name in CEstimator.SETTINGS] + [
                ("use_tendons", ctypes.c_int), ("max_iterations", ctypes.c_int), ("step_tol", real)]

        class State(ctypes.Structure):
            _fields_ = [("x", real * NX), ("P", real * (NX * NX)), ("encoder_zero", real * M),
                        ("iterations", ctypes.c_int), ("status", ctypes.c_int),
                        ("scratch", real * (2 * NX + NX * NX + 2 * NZ + 2 * NZ * NX + NZ * NZ + 2 * NX * NZ
                                             + 2 * NX * NX + 2 * NZ)),
                        ("rows", ctypes.c_int * NZ)]

        L.check_struct(7, Settings)
        L.check_struct(8, State)
        self.c_settings, self.state = Settings(), State()
        for name in CEstimator.SETTINGS + ("use_tendons", "max_iterations", "step_tol"):
            setattr(self.c_settings, name, getattr(s, name))
        # a float build cannot resolve the double tolerance: its own, unless the settings ask for more
        self.c_settings.step_tol = max(s.step_tol, STEP_TOL[precision])
        self.work = L.new_work()
        self.layout, self.n, self.M = lay, model.n_sections, M
        self._pose_jacobians = Evaluator(tip_function(model))  # for the 6 x 6 pose covariance
        self._tip, self._tip_cov = np.zeros(3, L.dtype), np.zeros(9, L.dtype)
        u = None if u0 is None else L._arr(u0, lay.nu)
        st = L.lib.pcc_est_init(ctypes.byref(self.c_settings), ctypes.byref(self.state), L._ptr(u))
        if st:
            raise InputError(f"estimator: pcc_est_init: status {st}")
        self._lock = threading.Lock()  # the state, the work memory and the tip buffers: one period at a time

    def home(self, u, encoders) -> None:
        import ctypes

        L = self.lib
        u, e = L._arr(u, self.layout.nu), L._arr(encoders, self.M)
        with self._lock:
            st = L.lib.pcc_est_home(self.work, ctypes.byref(self.state), L._ptr(u), L._ptr(e))
        if st:
            raise InputError(f"estimator: pcc_est_home: status {st}")

    @property
    def x(self) -> np.ndarray:
        return np.ctypeslib.as_array(self.state.x).astype(float)

    @property
    def P(self) -> np.ndarray:
        nx = self.layout.nx
        return np.ctypeslib.as_array(self.state.P).astype(float).reshape(nx, nx).T

    def step(self, accel, gyro, encoders=None, dt: float | None = None) -> Estimate:
        import ctypes

        L = self.lib
        a, w, e = _readings(self.model, self.settings, accel, gyro, encoders)
        a, w, e = L._arr(a), L._arr(w), (None if e is None else L._arr(e))
        with self._lock:
            st = L.lib.pcc_est_step(ctypes.byref(self.c_settings), ctypes.byref(self.state), self.work,
                                    L._ptr(a), L._ptr(w), L._ptr(e), L.real(0.0 if dt is None else dt),
                                    L._ptr(self._tip), L._ptr(self._tip_cov))
            if st == -1:
                raise InputError("estimator: a reading is not finite (or dt is outside (0, 1] s)")
            if st < 0:
                raise InputError(f"estimator: pcc_est_step: status {st}")
            x, P, iterations = self.x, self.P, self.state.iterations
            tip, tip_cov = self._tip.astype(float), self._tip_cov.astype(float).reshape(3, 3).T
        lay = self.layout
        _, J, Jtheta = self._pose_jacobians(x[lay.u])
        G = np.vstack([J, Jtheta])
        return Estimate(x[lay.u], x[lay.du], x[lay.bias], x[lay.tension], P, tip, tip_cov, G @ P[lay.u, lay.u] @ G.T,
                        iterations, st == 0, "solved" if st == 0 else "not converged")
