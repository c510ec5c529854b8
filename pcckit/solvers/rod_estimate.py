"""The rod-model estimator (PC, double): an iterated EKF of the external tip force, whose shape and
tendon tensions are the ``disks`` statics' equilibrium under it.

A PCC estimator reads the IMUs through arcs; under a tip load the rod's sections are not arcs,
and no arcs reproduce both the IMUs' attitudes and the tip (docs/estimation.md). Here the shape
is the rod model's, with the tendons as springs on the motors' encoders, as the robot is built:

- the state theta is the tip force f (N, base frame) and, when the tensions are measured, every
  tendon's free-length offset d (m; what the nominal model gets wrong about its routing, slack
  and stretch); with a response time (``response_time`` > 0), also the force's rate (N/s): the
  shape is then the equilibrium under f less response_time times its rate, and under the
  encoders of response_time ago (the robot's dynamics lag it behind its motors and its load);
- tendon j's free length is its encoder's reading plus its zero (set when homing) plus d_j, and
  the strains x and tensions T solve the stretch balance G(x, T; f, d) = 0: the disks model's
  F(x, T, f) = 0 with T_j = k max(0, l_j(x) - free length_j) (pcc_statics_solve_stretch, the
  generated C, warm-started from the last period's shape and keeping its Jacobian);
- the readings are the accelerometers on the rod's end disks (pcckit.symbolic.rod_estimation),
  with ``measure_tensions`` the tensions T, and with ``measure_tip`` a tip tracker's position;
- with a tracker and a length tolerance (``length_error`` > 0), each section's relative length
  error is a state too (constant, its prior the tolerance): it moves the tip along its end disk's
  axis by that error times the section's length, to first order, and nothing else (the
  accelerometers' change with it is left out, as without a tracker).

Jacobians: the readings' with respect to x are CasADi's (rod_measurement_function); (x, T)'s with
respect to theta follow from the implicit function theorem on G, d(x, T)/dtheta =
-G_(x,T)^-1 G_theta, with F_x the C statics' exact Jacobian, dl/dx CasADi's, and dF/dT, dF/df the
balance's change under a unit step of each (exact up to rounding: the balance is affine in the
tensions and the tip force).

Process: random walks (``force_walk``, ``offset_walk``, ``force_rate_walk``), the force moved by
its rate. The update is Gauss-Newton on the maximum
a posteriori theta (the iterated EKF), each iterate at its own equilibrium; it stops when a step is
below ``step_tol`` prior standard deviations (converged) or after ``max_iterations`` (not converged,
and the estimate says so). A period whose equilibrium cannot be found keeps the prediction and
says "failed".

Two implementations: `RodEstimator` (Python on the C statics, exact Jacobians at every iterate:
the reference) and `CRodEstimator` (the whole update in C, runtime/src/pcc_rod_est.c: the
factorisation and the readings' Jacobian kept between refreshes, pcc_rod_est.h), which `simulate`
and `pcckit estimate --rod` use; `rod_estimator` makes either.

Observability: from the IMUs and the encoders alone the offsets are not estimated (they would
trade against the force); the force along the robot's own axis moves the attitudes little and is
the least determined (its covariance says so). Not modelled: the gyroscopes (the model is
quasi-static) and the disks' dynamics beyond a response time.
"""

from __future__ import annotations

import ctypes
import math
import threading
import time
from dataclasses import dataclass

import numpy as np

from pcckit.model import RobotModel
from pcckit.model.limits import INPUT_LIMIT
from pcckit.results import InputError
from pcckit.solvers.statics import c_statics
from pcckit.symbolic.evaluator import Evaluator
from pcckit.symbolic.mechanics import end_disks
from pcckit.symbolic.rod_estimation import MAX_DT, RodEstimatorSettings, rod_measurement_function
from pcckit.symbolic.statics import disks_statics

#: every equilibrium is solved to this balance (N, N m)
NEWTON_TOL = 1e-9
NEWTON_MAX_ITER = 50


#: the measured tensions' model error (N): the nominal rod's stiffness and routing make its
#: tensions this far off a mismatched robot's (the load cells' own noise is far below it)
ROD_TENSION_ERROR = 0.5


def rod_tolerances(mismatch) -> dict:
    """The rod estimator's model errors for a robot built within ``mismatch``'s tolerances
    (pcckit.sim.rod_plant.Mismatch: uniform draws within its bounds), as standard deviations:
    ``attitude_error`` twice the mountings' (for the geometry's share of the attitudes), and
    ``length_error`` the sections' lengths'."""
    mounting = math.radians(mismatch.imu_mounting_deg) / math.sqrt(3.0)
    return {"attitude_error": 2.0 * mounting, "length_error": mismatch.length / math.sqrt(3.0),
            "tension_noise": ROD_TENSION_ERROR}


@dataclass
class RodEstimate:
    """One period's estimate: the tip force, the tendons' offsets and tensions, the shape's tip,
    their covariances, and how the update went."""

    tip_force: np.ndarray          # N, base frame
    offsets: np.ndarray            # m: the tendons' free-length offsets (zeros unless estimated)
    covariance: np.ndarray         # of theta: the tip force, then the offsets, the force's rate and
                                   # the sections' length errors, each when estimated
    tensions: np.ndarray           # N
    tension_covariance: np.ndarray
    tip_position: np.ndarray       # m, base frame
    tip_covariance: np.ndarray     # 3 x 3, m^2
    strains: np.ndarray            # the disks model's x at the estimate
    iterations: int
    converged: bool
    status: str                    # solved | not converged | failed
    length_errors: np.ndarray | None = None  # relative, per section (zeros unless estimated)
    force_rate: np.ndarray | None = None     # N/s, base frame (zeros unless estimated: response_time > 0)

    @property
    def force_covariance(self) -> np.ndarray:
        return self.covariance[:3, :3].copy()


class _RodEstimatorBase:
    """What both implementations check and hold: the model, the settings, the state's layout."""

    def _setup(self, model, settings, measure_tensions, estimate_offsets, measure_tip=False) -> RodEstimatorSettings:
        if not model.has_mechanics:
            raise InputError(f"rod estimator: model {model.name!r} has no [mechanics] table")
        if not float(np.linalg.norm(model.gravity)) > 0:
            raise InputError(f"rod estimator: model {model.name!r} has zero gravity: its accelerometers give no attitude")
        try:
            self.settings = s = (settings or RodEstimatorSettings.for_model(model)).check()
        except ValueError as exc:
            raise InputError(str(exc)) from None
        self.model, self.measure_tensions = model, bool(measure_tensions)
        self.n, self.M = model.n_sections, model.n_tendons
        self.offsets = self.measure_tensions if estimate_offsets is None else bool(estimate_offsets)
        self.measure_tip = bool(measure_tip)
        self.ne = 3 + (self.M if self.offsets else 0)  # the force and the offsets
        self.nr = 3 if s.response_time > 0 else 0  # the force's rate
        self.nq = self.ne + self.nr  # the states the equilibrium depends on
        self.nl = self.n if self.measure_tip and s.length_error > 0 else 0  # the sections' length errors
        self.nt = self.nq + self.nl
        self.dt = model.plant.time_step
        return s

    def _split(self, theta):
        """(offsets (M), length errors (N), force rate (3)) of theta, each zeros unless estimated."""
        return (theta[3:self.ne].copy() if self.offsets else np.zeros(self.M),
                theta[self.nq:].copy() if self.nl else np.zeros(self.n),
                theta[self.ne:self.nq].copy() if self.nr else np.zeros(3))


    def _checked(self, accel, encoders, tensions, dt, tip=None):
        """(accelerometers (3N), encoders (M), tensions (M) or None, tip (3) or None), checked;
        InputError otherwise."""
        if dt is not None and not (isinstance(dt, (int, float)) and math.isfinite(dt) and 0 < dt <= MAX_DT):
            raise InputError(f"rod estimator: the time since the last reading must be in (0, {MAX_DT:g}] s, not {dt!r}")
        a, e = np.ascontiguousarray(accel, float).ravel(), np.ascontiguousarray(encoders, float).ravel()
        if a.size != 3 * self.n:
            raise InputError(f"rod estimator: expected {self.n} accelerometer readings of 3 values, got {a.size} values")
        if e.size != self.M:
            raise InputError(f"rod estimator: expected {self.M} encoder lengths, got {e.size}")
        t = None
        if self.measure_tensions:
            t = np.ascontiguousarray(tensions if tensions is not None else [], float).ravel()
            if t.size != self.M:
                raise InputError(f"rod estimator: expected {self.M} tensions, got {t.size}")
        elif tensions is not None:
            raise InputError("rod estimator: tensions given, but it was made without measure_tensions")
        p = None
        if self.measure_tip:
            p = np.ascontiguousarray(tip if tip is not None else [], float).ravel()
            if p.size != 3:
                raise InputError(f"rod estimator: expected the tracker's tip position (3 values), got {p.size}")
        elif tip is not None:
            raise InputError("rod estimator: a tip position given, but it was made without measure_tip")
        if not all(v is None or np.all(np.isfinite(v)) for v in (a, e, t, p)):
            raise InputError("rod estimator: a reading is not finite")
        return a, e, t, p

    def _home_encoders(self, encoders):
        if encoders is None:
            return None
        e = np.ascontiguousarray(encoders, float).ravel()
        if e.size != self.M or not np.all(np.isfinite(e)):
            raise InputError(f"rod estimator: expected {self.M} finite encoder lengths to home, got {e.size} values")
        return e


class RodEstimator(_RodEstimatorBase):
    """The rod-model iterated EKF of one model with a [mechanics] table (module docstring).
    ``measure_tensions``: the robot reports every tendon's tension (load cells or motor current).
    ``estimate_offsets``: the tendons' free-length offsets are states (by default when the
    tensions are measured; without them the offsets trade against the force, held by their prior).
    ``measure_tip``: a tip tracker reports the tip's position (base frame), with noise
    ``settings.tracker_noise``; with ``settings.length_error`` > 0 the sections' length errors are
    states then."""

    def __init__(self, model: RobotModel, settings: RodEstimatorSettings | None = None,
                 measure_tensions: bool = False, estimate_offsets: bool | None = None, measure_tip: bool = False):
        s = self._setup(model, settings, measure_tensions, estimate_offsets, measure_tip)
        self.k = model.plant.tendon_stiffness
        self.pretension = model.plant.pretension
        self.cs = c_statics(model)
        self.work = self.cs.new_work()  # this estimator's own: its Jacobian factorisation is kept
        self._h = Evaluator(rod_measurement_function(model))
        self.NX = disks_statics(model).n_unknowns
        g = float(np.linalg.norm(model.gravity))
        sigma = [np.full(3 * self.n, math.hypot(s.accel_noise, g * s.attitude_error))]
        if self.measure_tensions:
            sigma.append(np.full(self.M, s.tension_noise))
        if self.measure_tip:
            sigma.append(np.full(3, s.tracker_noise))
        self.R = np.diag(np.concatenate(sigma) ** 2)
        self.Qrate = np.concatenate([np.full(3, s.force_walk), np.full(self.ne - 3, s.offset_walk),
                                     np.full(self.nr, s.force_rate_walk), np.zeros(self.nl)])
        self._lock = threading.RLock()
        self.encoder_zero = None
        self.home(None)

    # -- the model -----------------------------------------------------------------------------
    def _rest(self):
        """(x, T, path lengths) of the straight rod at the pretension, unloaded (the model's)."""
        x = disks_statics(self.model).strain_start.copy()
        T = np.full(self.M, self.pretension)
        info = self.cs.solve_raw("disks", T, np.zeros(3), np.zeros(3), x, tol=NEWTON_TOL, work=self.work)
        if info.status != 0:
            raise InputError("rod estimator: the pretensioned rod has no equilibrium in the model's statics")
        return x, T, self.cs.lengths("disks", x, T, work=self.work)[0]

    def home(self, encoders) -> None:
        """The encoders' zero from readings taken at rest, straight and pretensioned, with no tip
        load (as `simulate` starts the robot): each tendon's free length there (its path less the
        stretch) less its reading. ``None``: the model's free lengths, encoders read from zero."""
        x, T, lengths = self._rest()
        free = lengths - T / self.k
        e = self._home_encoders(encoders)
        e = free if e is None else e
        s = self.settings
        with self._lock:
            self.encoder_zero = free - e
            self.last_encoders = e.copy()  # at rest: the reading of the last period
            self.theta = np.zeros(self.nt)
            self.P = np.diag(np.concatenate([np.full(3, s.initial_force ** 2), np.full(self.ne - 3, s.initial_offset ** 2),
                                             np.full(self.nr, s.initial_force ** 2),  # N/s: initial_force per second
                                             np.full(self.nl, s.length_error ** 2)]))
            self.x, self.T = x, T

    def _free_lengths(self, theta, e) -> np.ndarray:
        free = e + self.encoder_zero
        return free + theta[3:self.ne] if self.offsets else free

    def _lagged(self, e, dt):
        """The encoders the shape shows (response_time ago, between the last reading and e, never
        beyond the last), and e kept as the last reading."""
        lag = min(self.settings.response_time / dt, 1.0) if self.nr else 0.0
        out = e - lag * (e - self.last_encoders)
        self.last_encoders = e.copy()
        return out

    def _force(self, theta) -> np.ndarray:
        """The force the shape shows: response_time ago, by the force's rate."""
        f = theta[:3] - self.settings.response_time * theta[self.ne:self.nq] if self.nr else theta[:3]
        return np.ascontiguousarray(f, float)

    def _predict(self, dt):
        """(theta, P) predicted over dt: the force moved by its rate, the random walks added."""
        A = np.eye(self.nt)
        A[:self.nr, self.ne:self.nq] = dt * np.eye(self.nr)
        return A @ self.theta, A @ self.P @ A.T + np.diag(self.Qrate * dt)

    def _equilibrium(self, theta, e, x, T):
        """(x, T) of the equilibrium under theta with encoder readings e, from (x, T), or None."""
        x, T = np.array(x, float), np.array(T, float)
        free, f = self._free_lengths(theta, e), self._force(theta)
        info = self.cs.solve_stretch_raw("disks", free, self.k, f, np.zeros(3), x, T, tol=NEWTON_TOL,
                                         max_iter=NEWTON_MAX_ITER, reuse_jacobian=True, work=self.work)
        ok = info.status == 0 and np.all(np.isfinite(x)) and np.all(np.isfinite(T))
        return (x, T) if ok else None

    def sensitivity(self, x, T, theta, dl_dx) -> np.ndarray:
        """d(x, T)/dtheta ((NX + M) x nt) at the equilibrium (x, T): -G_(x,T)^-1 G_theta."""
        NX, M = self.NX, self.M
        f, zero = self._force(theta), np.zeros(3)
        r0, Fx = self.cs.residual("disks", x, T, f, zero, jacobian=True, work=self.work)
        Fl = np.empty((NX, M + 3))  # dF/dT, dF/df: affine in both, so a unit step gives each column exactly
        for j in range(M + 3):
            t, ff = T.copy(), f.copy()
            if j < M:
                t[j] += 1.0
            else:
                ff[j - M] += 1.0
            Fl[:, j] = self.cs.residual("disks", x, t, ff, zero, work=self.work)[0] - r0
        taut = (T > 0.0).astype(float)
        A = np.block([[Fx, Fl[:, :M]], [-self.k * taut[:, None] * dl_dx, np.eye(M)]])
        B = np.zeros((NX + M, self.nt))  # the length errors' columns stay zero: they move no equilibrium
        B[:NX, :3] = Fl[:, M:]
        if self.offsets:
            B[NX:, 3:self.ne] = np.diag(self.k * taut)
        if self.nr:  # the force's rate moves the equilibrium as -response_time times the force
            B[:NX, self.ne:self.nq] = -self.settings.response_time * Fl[:, M:]
        return -np.linalg.solve(A, B)

    def _axes(self, x, T) -> np.ndarray:
        """(3 x N) each section's end-disk axis times its length at (x, T): the tip's move per unit
        relative length error of that section."""
        R = self.cs.frames("disks", x, T, work=self.work)[1].reshape(3, -1, 3).transpose(1, 0, 2)
        return np.column_stack([R[i][:, 2] * sec.length for sec, i in zip(self.model.sections, end_disks(self.model))])

    def measure(self, x, T, theta):
        """(h, H = dh/dtheta, tip, dtip/dtheta, dT/dtheta) of the used sensors at the equilibrium (x, T)
        and the length errors of theta (the tip moved along the end disks' axes by them)."""
        n3 = 3 * self.n
        h, Hx, _, tip, Tx = self._h(x, T, np.zeros(self.M))
        Y = self.sensitivity(x, T, theta, Hx[n3:])  # the encoder rows' dx part is dl/dx
        dx, dT = Y[:self.NX], Y[self.NX:]
        tip, G = tip.ravel(), Tx @ dx
        if self.nl:
            axes = self._axes(x, T)
            tip, G = tip + axes @ theta[self.nq:], np.hstack([G[:, :self.nq], axes])
        hv, H = h.ravel()[:n3], Hx[:n3] @ dx
        if self.measure_tensions:
            hv, H = np.concatenate([hv, T]), np.vstack([H, dT])
        if self.measure_tip:
            hv, H = np.concatenate([hv, tip]), np.vstack([H, G])
        return hv, H, tip, G, dT

    # -- one period ----------------------------------------------------------------------------
    def step(self, accel, encoders, tensions=None, dt: float | None = None, tip=None) -> RodEstimate:
        """One period: the random walks over dt (the control period by default), then the iterated
        update with the accelerometers (N, 3; their IMUs' frames), the encoders (M), with
        ``measure_tensions`` the tensions (M) and with ``measure_tip`` the tracker's tip position
        (3, m, base frame). Bad input raises InputError and leaves the state."""
        a, e, t, p = self._checked(accel, encoders, tensions, dt, tip)
        z = np.concatenate([v for v in (a, t, p) if v is not None])
        dt = self.dt if dt is None else dt
        with self._lock:
            e = self._lagged(e, dt)
            try:
                return self._update(z, e, dt)
            except (np.linalg.LinAlgError, RuntimeError):  # a singular balance, or a generated function failed
                self.theta, self.P = self._predict(dt)
                return self._estimate(self.x, self.T, self.theta, None, 0, False, "failed")

    def _update(self, z, e, dt) -> RodEstimate:
        s = self.settings
        prior, P = self._predict(dt)
        scale = 1.0 / np.sqrt(np.diag(P))
        theta, x, T = prior.copy(), self.x, self.T
        converged, it, lin = False, 0, None
        for it in range(1, s.max_iterations + 1):
            eq = self._equilibrium(theta, e, x, T)
            if eq is None:
                break
            x, T = eq
            lin = self.measure(x, T, theta)
            h, H = lin[0], lin[1]
            K = np.linalg.solve(H @ P @ H.T + self.R, H @ P).T
            new = prior + K @ (z - h - H @ (prior - theta))
            step = float(np.max(np.abs(new - theta) * scale))
            theta = new
            if step <= s.step_tol:
                converged = True
                break
        eq = None if lin is None else self._equilibrium(theta, e, x, T)
        if eq is None:  # no equilibrium: the prediction stands, and the estimate says so
            self.theta, self.P = prior, P
            lin = self.measure(self.x, self.T, self.theta)
            return self._estimate(self.x, self.T, self.theta, lin, it, False, "failed")
        x, T = eq
        if not converged:  # the gain at the last iterate (a converged step moved theta by < step_tol)
            lin = self.measure(x, T, theta)
        H = lin[1]
        K = np.linalg.solve(H @ P @ H.T + self.R, H @ P).T
        IKH = np.eye(self.nt) - K @ H
        self.P = IKH @ P @ IKH.T + K @ self.R @ K.T
        self.theta, self.x, self.T = theta, x, T
        return self._estimate(x, T, theta, lin, it, converged, "solved" if converged else "not converged")

    def _estimate(self, x, T, theta, lin, iterations, converged, status) -> RodEstimate:
        offsets, lengths, rate = self._split(theta)
        if lin is None:  # no linearisation to be had: the tip and the tensions without their covariances
            positions = self.cs.frames("disks", x, T, work=self.work)[0]
            tip = np.asarray(positions[:, -1]).copy()
            if self.nl:
                tip = tip + self._axes(x, T) @ lengths
            return RodEstimate(theta[:3].copy(), offsets, self.P.copy(), T.copy(), np.full((self.M, self.M), np.nan), tip,
                               np.full((3, 3), np.nan), x.copy(), iterations, converged, status, lengths, rate)
        _, _, tip, G, dT = lin
        tip_cov = G @ self.P @ G.T
        if self.settings.length_error > 0 and not self.nl:  # each section's length error moves the tip along its end disk's axis
            R = self.cs.frames("disks", x, T, work=self.work)[1].reshape(3, -1, 3).transpose(1, 0, 2)
            for sec, i in zip(self.model.sections, end_disks(self.model)):
                axis = R[i][:, 2] * (self.settings.length_error * sec.length)
                tip_cov = tip_cov + np.outer(axis, axis)
        return RodEstimate(theta[:3].copy(), offsets, self.P.copy(), T.copy(), dT @ self.P @ dT.T, np.asarray(tip).copy(),
                           tip_cov, x.copy(), iterations, converged, status, lengths, rate)


class _RodSettings(ctypes.Structure):  # pcc_rod_est_settings
    _fields_ = [(f, ctypes.c_double) for f in ("accel_noise", "attitude_error", "length_error", "tension_noise",
                                               "force_walk", "offset_walk", "initial_force", "initial_offset",
                                               "step_tol", "tracker_noise", "response_time", "force_rate_walk")] + \
               [(f, ctypes.c_int) for f in ("max_iterations", "measure_tensions", "estimate_offsets", "refactor_every",
                                            "measure_tip")]


class _RodInfo(ctypes.Structure):  # pcc_rod_est_info
    _fields_ = [("status", ctypes.c_int), ("iterations", ctypes.c_int), ("jacobians", ctypes.c_int)]


class CRodEstimator(_RodEstimatorBase):
    """The rod-model estimator in C (runtime/src/pcc_rod_est.c, in the model's statics library):
    `RodEstimator`'s filter, with the equilibrium's sensitivity solved on the factorisation the
    warm-started statics solve keeps (refreshed every ``settings.refactor_every`` updates) and the
    posterior's shape to first order from the last linearisation (pcc_rod_est.h). Same interface:
    ``home`` and ``step``; tests/test_rod_estimate.py checks it against `RodEstimator`."""

    STATUS = {0: "solved", 1: "not converged", 2: "failed"}

    def __init__(self, model: RobotModel, settings: RodEstimatorSettings | None = None,
                 measure_tensions: bool = False, estimate_offsets: bool | None = None, measure_tip: bool = False):
        s = self._setup(model, settings, measure_tensions, estimate_offsets, measure_tip)
        self.NX = disks_statics(model).n_unknowns
        L = self.lib = c_statics(model).lib

        L.pcc_rod_est_size.restype = L.pcc_rod_est_struct_size.restype = ctypes.c_size_t
        L.pcc_rod_est_struct_size.argtypes = [ctypes.c_int]
        for index, struct in ((0, _RodSettings), (1, _RodInfo)):
            if L.pcc_rod_est_struct_size(index) != ctypes.sizeof(struct):
                raise RuntimeError(f"pcc_rod_est: {struct.__name__} is {L.pcc_rod_est_struct_size(index)} bytes in C, "
                                   f"{ctypes.sizeof(struct)} here")
        dp, vp = ctypes.POINTER(ctypes.c_double), ctypes.c_void_p
        L.pcc_rod_est_init.argtypes = [vp, ctypes.POINTER(_RodSettings)]
        L.pcc_rod_est_home.argtypes = [vp, dp]
        L.pcc_rod_est_step.argtypes = [vp, dp, dp, dp, dp, ctypes.c_double, ctypes.POINTER(_RodInfo)]
        L.pcc_rod_est_estimate.argtypes = [vp, ctypes.POINTER(ctypes.c_int), dp, dp, dp, dp, dp, dp, dp]
        self.c_settings = _RodSettings(*(float(getattr(s, f)) for f, _ in _RodSettings._fields_[:12]),
                                       int(s.max_iterations), int(self.measure_tensions), int(self.offsets),
                                       int(s.refactor_every), int(self.measure_tip))
        self.state = ctypes.create_string_buffer(int(L.pcc_rod_est_size()))
        self._lock = threading.Lock()
        rc = L.pcc_rod_est_init(self.state, ctypes.byref(self.c_settings))
        if rc != 0:
            raise InputError(f"rod estimator: pcc_rod_est_init refused the settings or found no rest equilibrium "
                             f"(status {rc})")

    @staticmethod
    def _ptr(a):
        return None if a is None else a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))

    def home(self, encoders) -> None:
        """As `RodEstimator.home`."""
        e = self._home_encoders(encoders)
        with self._lock:
            rc = self.lib.pcc_rod_est_home(self.state, self._ptr(e))
        if rc != 0:
            raise InputError(f"rod estimator: homing failed (status {rc})")

    def step(self, accel, encoders, tensions=None, dt: float | None = None, tip=None) -> RodEstimate:
        """As `RodEstimator.step`."""
        a, e, t, p = self._checked(accel, encoders, tensions, dt, tip)
        info = _RodInfo()
        with self._lock:
            t0 = time.perf_counter()
            rc = self.lib.pcc_rod_est_step(self.state, self._ptr(a), self._ptr(e), self._ptr(t), self._ptr(p),
                                           float(self.dt if dt is None else dt), ctypes.byref(info))
            self.update_seconds = time.perf_counter() - t0  # the C update's wall time (and one ctypes call)
            self.update_jacobians = int(info.jacobians)  # exact statics Jacobians it evaluated
            if rc < 0:
                raise InputError(f"rod estimator: the C update refused its input (status {rc}: beyond "
                                 f"+-{INPUT_LIMIT:g} or not finite)")
            return self._estimate(info)

    @property
    def theta(self) -> np.ndarray:
        """The state: the tip force, then the offsets, the force's rate and the length errors, each
        when estimated."""
        out = np.zeros(self.nt)
        with self._lock:
            self.lib.pcc_rod_est_estimate(self.state, None, self._ptr(out), *([None] * 6))
        return out

    @property
    def P(self) -> np.ndarray:
        """The state's covariance."""
        out = np.zeros((self.nt, self.nt))
        with self._lock:
            self.lib.pcc_rod_est_estimate(self.state, None, None, self._ptr(out), *([None] * 5))
        return out.T.copy()

    def _estimate(self, info) -> RodEstimate:
        nt, M = self.nt, self.M
        theta, P = np.zeros(nt), np.zeros((nt, nt))
        tip, tip_cov, T, T_cov, x = np.zeros(3), np.zeros((3, 3)), np.zeros(M), np.zeros((M, M)), np.zeros(self.NX)
        self.lib.pcc_rod_est_estimate(self.state, None, *map(self._ptr, (theta, P, tip, tip_cov, T, T_cov, x)))
        status = self.STATUS[info.status]  # column-major matrices, symmetric
        offsets, lengths, rate = self._split(theta)
        return RodEstimate(theta[:3].copy(), offsets, P.T.copy(), T, T_cov.T.copy(), tip, tip_cov.T.copy(), x,
                           int(info.iterations), status == "solved", status, lengths, rate)


#: the rod estimator's implementations: the C update (the default) and the Python reference
ROD_BACKENDS = ("c", "python")


def rod_estimator(model: RobotModel, settings: RodEstimatorSettings | None = None, measure_tensions: bool = False,
                  estimate_offsets: bool | None = None, backend: str = "c", measure_tip: bool = False):
    """The rod-model estimator of ``backend``: `CRodEstimator` ("c") or `RodEstimator` ("python")."""
    if backend not in ROD_BACKENDS:
        raise InputError(f"rod estimator: backend {backend!r} is not one of {', '.join(ROD_BACKENDS)}")
    cls = CRodEstimator if backend == "c" else RodEstimator
    return cls(model, settings, measure_tensions=measure_tensions, estimate_offsets=estimate_offsets,
               measure_tip=measure_tip)
