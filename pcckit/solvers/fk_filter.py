"""The FK filter: a Kalman filter of the configuration and its rate on FK's solutions, small
enough for the firmware's 1 kHz tick (pcc_fkf_* in the C runtime, `CFKFilter` here).

State x = [u, du] with its covariance P; the process is a constant rate driven by white
configuration acceleration. Each tick's measurement is FK's solution u_fk of the IMUs' roll and
pitch. To first order u_fk = u + e with e of covariance

    R = attitude_noise^2 (A^T A)^-1,   A = d(roll, pitch)/du at u_fk (eqs. (3)-(6)),

since FK inverts the attitude map: a reading error d gives A e = d. The update is the Kalman
filter's for H = [I 0]: exact for this linear measurement, with no iterations. The covariance is
P - K S K^T. A tick whose FK failed predicts only.

What it leaves out, and the shape's EKF (`pcckit.solvers.estimate`) has: the raw accelerometers
and gyroscopes, their biases, the encoders and the tensions. It costs about 10,000 instructions a
tick on a Cortex-M4F (scripts/firmware-test).

    f = FKFilter(model)
    est = f.step(imu)            # imu: roll, pitch of every IMU (2N); runs FK, then the update
    est = f.update_fk(u_fk)      # or with a FK solution already at hand
    est.u, est.du, est.covariance, est.fk_status
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

from pcckit.model import RobotModel
from pcckit.results import InputError
from pcckit.symbolic.estimation import FKFilterSettings

#: the longest gap between two ticks the process model is asked to bridge (s)
MAX_DT = 1.0


@dataclass
class FKFilterEstimate:
    """One tick's estimate: the configuration, its rate, their covariance (2 NU x 2 NU), and what
    the measurement was: "measured" (an FK solution was used) or "predicted" (none: FK failed)."""

    u: np.ndarray
    du: np.ndarray
    covariance: np.ndarray
    fk_status: str


def _attitude_jacobian(model: RobotModel):
    from pcckit.symbolic import model_functions
    from pcckit.symbolic.evaluator import Evaluator

    att = Evaluator(model_functions(model).imu_attitude)
    return lambda u: np.asarray(att(u)[1], float)


class FKFilter:
    """The FK filter of one model (module docstring), in double precision."""

    def __init__(self, model: RobotModel, settings: FKFilterSettings | None = None, u0=None):
        try:
            self.settings = (settings or FKFilterSettings.for_model(model)).check()
        except ValueError as exc:
            raise InputError(str(exc)) from None
        self.model, n = model, model.n_config
        self.n = n
        self.x = np.zeros(2 * n)
        if u0 is not None:
            self.x[:n] = _vector(u0, n, "u0")
        s = self.settings
        self.P = np.diag(np.r_[np.full(n, s.initial_config ** 2), np.full(n, s.initial_rate ** 2)])
        self._jacobian = _attitude_jacobian(model)
        self._lib = None
        self._lock = threading.RLock()  # one tick at a time

    def predict(self, dt: float) -> None:
        n, q = self.n, self.settings.acceleration_density
        I, Z = np.eye(n), np.zeros((n, n))
        F = np.block([[I, dt * I], [Z, I]])
        Q = q * np.block([[dt ** 3 / 3 * I, dt ** 2 / 2 * I], [dt ** 2 / 2 * I, dt * I]])
        self.x = F @ self.x
        self.P = F @ self.P @ F.T + Q

    def measurement_covariance(self, u_fk) -> np.ndarray:
        """R = attitude_noise^2 (A^T A)^-1 at u_fk."""
        A = self._jacobian(u_fk)
        return self.settings.attitude_noise ** 2 * np.linalg.inv(A.T @ A)

    def _update(self, u_fk) -> None:
        n = self.n
        R = self.measurement_covariance(u_fk)
        S = self.P[:n, :n] + R
        K = np.linalg.solve(S, self.P[:n, :]).T  # P[:, :n] S^-1 (S and P symmetric)
        self.x = self.x + K @ (u_fk - self.x[:n])
        P = self.P - K @ self.P[:n, :]
        self.P = 0.5 * (P + P.T)

    def update_fk(self, u_fk, dt: float | None = None) -> FKFilterEstimate:
        """One tick on an FK solution u_fk (None: FK failed, predict only)."""
        dt = _dt(self.model, dt)
        u = None if u_fk is None else _vector(u_fk, self.n, "u_fk")
        with self._lock:
            x, P = self.x.copy(), self.P.copy()
            try:
                self.predict(dt)
                if u is not None:
                    self._update(u)
            except np.linalg.LinAlgError:
                self.x, self.P = x, P
                raise InputError("FK filter: a covariance is not positive definite; the state is kept") from None
            return self.estimate("predicted" if u is None else "measured")

    def step(self, imu, dt: float | None = None) -> FKFilterEstimate:
        """One tick on the IMUs' roll and pitch (2N, rad): FK (the C library, double), then
        `update_fk` with its solution, or without one when FK failed."""
        if self._lib is None:
            from pcckit.native.clib import load

            self._lib = load(self.model, "double")
        rp = _vector(imu, 2 * self.model.n_sections, "imu")
        st, u = self._lib.fk_raw(rp)
        return self.update_fk(u if st >= 0 else None, dt)

    def estimate(self, fk_status: str = "measured") -> FKFilterEstimate:
        n = self.n
        return FKFilterEstimate(self.x[:n].copy(), self.x[n:].copy(), self.P.copy(), fk_status)


class CFKFilter:
    """The same filter in the C runtime (pcc_fkf_step), double or float: ``update_fk`` as
    `FKFilter.update_fk`."""

    FIELDS = ("attitude_noise", "acceleration_density", "initial_config", "initial_rate")

    def __init__(self, model: RobotModel, settings: FKFilterSettings | None = None, u0=None,
                 precision: str = "double"):
        import ctypes

        from pcckit.native.clib import load

        try:
            self.settings = s = (settings or FKFilterSettings.for_model(model)).check()
        except ValueError as exc:
            raise InputError(str(exc)) from None
        self.model, self.n = model, model.n_config
        self.lib = L = load(model, precision)
        real, n = L.real, self.n

        class Settings(ctypes.Structure):
            _fields_ = [(name, real) for name in CFKFilter.FIELDS]

        class State(ctypes.Structure):
            _fields_ = [("x", real * (2 * n)), ("P", real * (4 * n * n)), ("status", ctypes.c_int),
                        ("scratch", real * (n + 3 * n * n + 2 * n * n + 2 * n + 4 * n * n))]

        L.check_struct(9, Settings)
        L.check_struct(10, State)
        self.c_settings, self.state = Settings(*(getattr(s, f) for f in CFKFilter.FIELDS)), State()
        self.work = L.new_work()
        u = None if u0 is None else L._arr(_vector(u0, n, "u0"), n)
        st = L.lib.pcc_fkf_init(ctypes.byref(self.c_settings), ctypes.byref(self.state), L._ptr(u))
        if st:
            raise InputError(f"FK filter: pcc_fkf_init: status {st}")
        self._lock = threading.Lock()

    def update_fk(self, u_fk, dt: float | None = None) -> FKFilterEstimate:
        import ctypes

        L, n = self.lib, self.n
        dt = _dt(self.model, dt)
        u = None if u_fk is None else L._arr(_vector(u_fk, n, "u_fk"), n)
        with self._lock:
            st = L.lib.pcc_fkf_step(ctypes.byref(self.c_settings), ctypes.byref(self.state), self.work, L._ptr(u),
                                    L.real(dt))
            if st:
                raise InputError(f"FK filter: pcc_fkf_step: status {st}; the state is kept")
            x = np.ctypeslib.as_array(self.state.x).astype(float)
            P = np.ctypeslib.as_array(self.state.P).astype(float).reshape(2 * n, 2 * n).T
        return FKFilterEstimate(x[:n], x[n:], P, "predicted" if u_fk is None else "measured")


def _vector(v, size: int, what: str) -> np.ndarray:
    a = np.asarray(v, float).ravel()
    if a.size != size:
        raise InputError(f"FK filter: {what} must have {size} values, got {a.size}")
    if not np.all(np.isfinite(a)):
        raise InputError(f"FK filter: {what} is not finite")
    return a


def _dt(model: RobotModel, dt) -> float:
    dt = model.plant.time_step if dt is None or dt <= 0 else float(dt)
    if not (np.isfinite(dt) and dt <= MAX_DT):
        raise InputError(f"FK filter: dt must lie in (0, {MAX_DT:g}] s, got {dt!r}")
    return dt
