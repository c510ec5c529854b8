"""The rod-model estimator's measurement model in CasADi (the estimator itself is
`pcckit.solvers.rod_estimate`).

The shape is the ``disks`` statics' equilibrium (x, T) (pcckit.symbolic.statics) with its
tendons as springs, under an external tip force f: what the estimator estimates is f (and, with
measured tensions, each tendon's free-length offset), and the strains x and tensions T follow.
What each sensor reads, as a function of x and T:

- ``a_i`` (m/s^2): IMU i's accelerometer, the specific force of a disk at rest, |g| R_i^T up, with
  R_i = R_end_i M_i (the rod's disk that ends section i, times the IMU's mounting of
  `RobotModel.imu_mountings`): the same reading the EKF of `pcckit.symbolic.estimation` models on
  the PCC arcs, here on the rod's own frames;
- ``e_j`` (m): tendon j's encoder, its path through the disks' holes l_j(x) less the tendon's
  stretch T_j / k (k: the [plant] table's tendon stiffness) less the encoder's zero ``c_j`` (set
  when homing);
- the tip (m): the last disk's position, for the tip's covariance.

`rod_measurement_function` gives them with their exact Jacobians with respect to x and T.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import lru_cache

import casadi as ca
import numpy as np

from pcckit.geometry import mounting_matrices
from pcckit.model.robot import RobotModel
from pcckit.symbolic.mechanics import end_disks
from pcckit.symbolic.statics import disks_statics


#: s: the longest time between two updates, and the longest response time (PCC_RE_MAX_DT in C)
MAX_DT = 1.0


@dataclass(frozen=True)
class RodEstimatorSettings:
    """The rod estimator's noise model and limits. ``for_model`` takes the sensors' noise from the
    model's [plant] table. ``attitude_error`` is the part of an IMU's attitude that the nominal rod
    model cannot explain (its geometry and the IMUs' mountings are the model file's, not the
    robot's); it is added to the accelerometers' own noise so that the covariance covers it.
    ``length_error`` is the sections' length tolerance: no reading reveals it, so it enters the
    tip's covariance directly, each section's error moving the tip along its end disk's axis.
    ``response_time`` is how long the robot's shape takes to follow its motors and its load (a
    step test measures it); with it the filter estimates the force now, not the force the lagging
    shape still shows."""

    accel_noise: float = 0.02  # m/s^2, per axis: the accelerometers' own noise
    attitude_error: float = 0.0  # rad: the model's error in each IMU's attitude (mounting, geometry)
    length_error: float = 0.0  # relative: each section's length error (standard deviation), in the tip's covariance
    tension_noise: float = 0.05  # N: a measured tension's noise (load cells or motor current), and the model's error
    force_walk: float = 0.5  # N^2/s: the tip force's random walk
    offset_walk: float = 1.0e-8  # m^2/s: the tendons' free-length offsets' random walk (with tensions)
    initial_force: float = 0.1  # N: the tip force's prior standard deviation, about zero
    initial_offset: float = 1.0e-4  # m: the free-length offsets' prior standard deviation, about zero
    max_iterations: int = 8
    step_tol: float = 1.0e-2  # an update step below this many prior standard deviations has converged
    tracker_noise: float = 5.0e-4  # m, per axis: a tip tracker's noise (measure_tip)
    #: s: the robot's shape lags its motors and its tip load by this much (its dynamics, which the
    #: quasi-static model leaves out); > 0 makes the tip force's rate a state, and the readings show
    #: the equilibrium under the force and the encoders of this long ago (at most MAX_DT)
    response_time: float = 0.0
    force_rate_walk: float = 1.0  # N^2/s^3: the force rate's random walk; its prior sd is initial_force per second
    #: the C estimator's (pcc_rod_est.h): its kept factorisation of the balance is refreshed at the
    #: equilibrium after this many updates (0: only when its solve refactors); Python's is exact
    refactor_every: int = 5

    @classmethod
    def for_model(cls, model: RobotModel, **overrides) -> "RodEstimatorSettings":
        p = model.plant
        base = cls(accel_noise=p.accel_noise if p.accel_noise > 0 else cls.accel_noise,
                   tension_noise=p.tension_noise if p.tension_noise > 0 else cls.tension_noise,
                   tracker_noise=p.tracker_noise if p.tracker_noise > 0 else cls.tracker_noise)
        return replace(base, **overrides)

    def check(self) -> "RodEstimatorSettings":
        for name in ("accel_noise", "tension_noise", "force_walk", "offset_walk", "initial_force", "initial_offset",
                     "step_tol", "tracker_noise", "force_rate_walk"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"rod estimator setting {name} must be a positive finite number, not {v!r}")
        for name in ("attitude_error", "length_error"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"rod estimator setting {name} must be a finite number >= 0, not {v!r}")
        if not (isinstance(self.response_time, (int, float)) and 0 <= self.response_time <= MAX_DT):
            raise ValueError(f"rod estimator setting response_time must be a number of seconds in [0, {MAX_DT:g}], "
                             f"not {self.response_time!r}")
        if not (isinstance(self.refactor_every, int) and 0 <= self.refactor_every <= 1_000_000):
            raise ValueError(f"rod estimator setting refactor_every must be an integer in 0..1000000, "
                             f"not {self.refactor_every!r}")
        if not (isinstance(self.max_iterations, int) and 1 <= self.max_iterations <= 50):
            raise ValueError(f"rod estimator setting max_iterations must be an integer in 1..50, "
                             f"not {self.max_iterations!r}")
        return self


@lru_cache(maxsize=None)
def rod_measurement_function(model: RobotModel) -> ca.Function:
    """(x, T, c) -> (h = [a_1 .. a_N, e_1 .. e_M], dh/dx, dh/dT, tip position, d tip / dx): the
    readings of the module docstring at the ``disks`` strains x, tensions T and encoder zeros c,
    with their exact Jacobians, expanded to SX."""
    S = disks_statics(model)
    NX, M = S.n_unknowns, model.n_tendons
    x, tau, c = ca.MX.sym("x", NX), ca.MX.sym("tensions", M), ca.MX.sym("encoder_zero", M)
    P, R = S.frames(x, tau)
    lengths = S.balance(x, tau, ca.DM.zeros(3), ca.DM.zeros(3))[1]
    g, up = float(np.linalg.norm(model.gravity)), ca.DM(model.up)
    accel = [g * ca.mtimes(ca.mtimes(R[:, 3 * int(i):3 * int(i) + 3], ca.DM(Mi)).T, up)
             for i, Mi in zip(end_disks(model), mounting_matrices(model))]
    enc = lengths - tau / model.plant.tendon_stiffness - c
    h = ca.vertcat(*accel, enc)
    tip = P[:, -1]
    fn = ca.Function("rod_measurement", [x, tau, c],
                     [h, ca.densify(ca.jacobian(h, x)), ca.densify(ca.jacobian(h, tau)), tip,
                      ca.densify(ca.jacobian(tip, x))],
                     ["x", "tensions", "encoder_zero"], ["h", "dh_dx", "dh_dtensions", "tip", "dtip_dx"])
    return fn.expand()


def rod_state_size(model: RobotModel) -> int:
    """The rod estimator's largest state: the tip force, one free-length offset per tendon, the
    force's rate (with a response time) and one relative length error per section (with a tip
    tracker)."""
    return 3 + model.n_tendons + 3 + model.n_sections


@lru_cache(maxsize=None)
def rod_readings_function(model: RobotModel) -> ca.Function:
    """What the C rod estimator (runtime/src/pcc_rod_est.c) reads of an equilibrium, in the loop
    forms that generate compact C: (x, T) -> (a, tip, axes), with a (3N) the accelerometers of the
    module docstring, tip (3) the last disk's position and axes (3 x N) each section's end-disk
    axis times the section's length (the tip's move per unit relative length error)."""
    S = disks_statics(model)
    x, tau = ca.MX.sym("x", S.n_unknowns), ca.MX.sym("tensions", model.n_tendons)
    P, R = S.frames(x, tau)
    accel, axes = _accelerometers(model, R)
    return ca.Function("rod_readings", [x, tau], [accel, P[:, -1], axes], ["x", "tensions"], ["accel", "tip", "axes"])


@lru_cache(maxsize=None)
def rod_readings_forward_function(model: RobotModel) -> ca.Function:
    """(x, T, dx, dT) -> (da, dtip): the change of `rod_readings_function`'s accelerometers and tip
    along one direction (dx, dT), the frames' forward derivative (CasADi's). The C estimator calls
    it once per state column of the equilibrium's sensitivity: one direction generates C that
    compiles in seconds, where twelve at once took clang minutes."""
    S = disks_statics(model)
    x, tau = ca.MX.sym("x", S.n_unknowns), ca.MX.sym("tensions", model.n_tendons)
    dx, dtau = ca.MX.sym("dx", S.n_unknowns), ca.MX.sym("dtensions", model.n_tendons)
    P, R = S.frames(x, tau)
    dP, dR = S.frames.forward(1)(x, tau, P, R, dx, dtau)
    return ca.Function("rod_readings_forward", [x, tau, dx, dtau], [_accelerometers(model, dR)[0], dP[:, -1]],
                       ["x", "tensions", "dx", "dtensions"], ["daccel", "dtip"])


def _accelerometers(model: RobotModel, R):
    """(g (R_i M_i)^T up stacked over the end disks, [R_i's axis times section i's length]): linear
    in the disks' rotations R (3 x 3D), so their change is this of the rotations' change."""
    g, up = float(np.linalg.norm(model.gravity)), ca.DM(model.up)
    accel, axes = [], []
    for i, Mi, sec in zip(end_disks(model), mounting_matrices(model), model.sections):
        i = int(i)
        accel.append(g * ca.mtimes(ca.mtimes(R[:, 3 * i:3 * i + 3], ca.DM(Mi)).T, up))
        axes.append(R[:, 3 * i + 2] * sec.length)
    return ca.vertcat(*accel), ca.horzcat(*axes)


@lru_cache(maxsize=None)
def rod_force_jacobian_function(model: RobotModel) -> ca.Function:
    """(x, T) -> dF/df (NX x 3): the ``disks`` balance's change with the tip force (the balance is
    affine in it, so this holds for any force), for the equilibrium's sensitivity to it."""
    S = disks_statics(model)
    x, tau, f = ca.MX.sym("x", S.n_unknowns), ca.MX.sym("tensions", model.n_tendons), ca.MX.sym("f", 3)
    F = S.balance(x, tau, f, ca.DM.zeros(3))[0]
    J = ca.Function("J", [x, tau, f], [ca.densify(ca.jacobian(F, f))])
    return ca.Function("rod_force_jacobian", [x, tau], [J(x, tau, ca.DM.zeros(3))], ["x", "tensions"], ["dF_df"])
