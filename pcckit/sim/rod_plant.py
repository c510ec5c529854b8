"""A realistic plant: the robot as a Cosserat rod (the ``disks`` or ``cosserat`` statics of
pcckit.symbolic.mechanics, in generated C) driven by tendon motors, with an optional model mismatch.

What it simulates, each control period:

- the tendon motors exactly as the PCC plant (pcckit.sim.plant): velocity commands clipped to
  the velocity limit, a first-order response limited to the acceleration limit; the encoder length
  L_c is what a motor has paid out;
- every ``divider`` periods (default 10: a 100 Hz plant) the shape: the static equilibrium of the
  rod with its tendons as springs, tension_j = k_t max(0, l_j - (L_c,j + iota)) with l_j the
  tendon's path through the disks (or along its continuous routing), solved together with the
  shape by Newton's method (pcc_statics_solve_stretch), warm-started and keeping the Jacobian's
  factorisation;
- between two solves, the shape is interpolated linearly (strains and tensions) from the previous
  solution to the latest one, so the robot lags its motors by one plant period: quasi-static
  mechanics with a first-order lag in place of the disk dynamics;
- the IMUs read the true end-disk frames times their mounting (the model's, turned further under mismatch).

The controllers keep the nominal PCC model: FK, IK and the QP's slack and stiffness are the model
file's, never the plant's. `mismatched` perturbs the plant's own model.
"""

from __future__ import annotations

import math

import dataclasses
from dataclasses import dataclass

import numpy as np

from pcckit.model import RobotModel
from pcckit.symbolic.mechanics import METHODS, end_disks
from pcckit.symbolic.statics import statics_model

from pcckit.geometry import euler_zyx, mounting_matrices
from pcckit.sim.plant import PlantState, StepInfo, TendonMotors
from pcckit.solvers.statics import c_statics, pcc_fit

PLANT_METHODS = ("pcc", *METHODS)


#: control periods per plant period by default: the shape follows the motors and the tip load one
#: plant period late (its response time, which a step test of the robot measures)
PLANT_DIVIDER = 10


@dataclass(frozen=True)
class Mismatch:
    """How far the plant's robot is from its model file (uniform draws within these bounds)."""

    length: float = 0.02           # relative, per section
    pitch_radius: float = 0.05     # relative, per section
    tendon_angle_deg: float = 2.0  # per tendon
    imu_mounting_deg: float = 1.0  # roll, pitch and yaw of every IMU on its disk
    tendon_stiffness: float = 0.1  # relative
    tendon_slack: float = 0.25     # relative
    payload: float = 0.02          # kg at the tip
    seed: int = 7


def mismatched(model: RobotModel, mismatch: Mismatch) -> tuple[RobotModel, np.ndarray]:
    """(the plant's own model, the IMU mounting rotations (N, 3, 3)) drawn from ``mismatch``: the
    model's mountings turned by up to ``imu_mounting_deg`` about each axis."""
    rng = np.random.default_rng(mismatch.seed)
    sections = []
    for s in model.sections:
        sections.append(dataclasses.replace(
            s, length=s.length * (1 + rng.uniform(-1, 1) * mismatch.length),
            pitch_radius=s.pitch_radius * (1 + rng.uniform(-1, 1) * mismatch.pitch_radius),
            tendon_angles_deg=tuple(a + rng.uniform(-1, 1) * mismatch.tendon_angle_deg for a in s.tendon_angles_deg)))
    plant = dataclasses.replace(
        model.plant, tendon_stiffness=model.plant.tendon_stiffness * (1 + rng.uniform(-1, 1) * mismatch.tendon_stiffness),
        tendon_slack=model.plant.tendon_slack * (1 + rng.uniform(-1, 1) * mismatch.tendon_slack))
    mech = dataclasses.replace(model.mechanics, tip_mass=model.mechanics.tip_mass + mismatch.payload)
    true = dataclasses.replace(model, name=model.name + "-mismatched", sections=tuple(sections), plant=plant,
                               mechanics=mech)
    mounts = []
    for M in mounting_matrices(model):
        r, p, y = np.radians(rng.uniform(-1, 1, 3) * mismatch.imu_mounting_deg)
        mounts.append(M @ euler_zyx(r, p, y))
    return true, np.array(mounts)


class RodState(PlantState):
    """PlantState whose u is the PCC fit of the rod's current shape (computed when read)."""

    def __init__(self, plant: "RodPlant", encoder, motor_velocity):
        self._plant = plant
        self.encoder, self.motor_velocity, self.t = encoder, motor_velocity, 0.0
        self.du = np.zeros(plant.model.n_config)

    @property
    def u(self):
        return self._plant.pcc_configuration()


class RodPlant(TendonMotors):
    """The simulated robot as a Cosserat rod; same interface as `pcckit.sim.plant.Plant`."""

    def __init__(self, model: RobotModel, method: str = "disks", seed: int = 0, divider: int = PLANT_DIVIDER,
                 mismatch: Mismatch | None = None):
        if method not in METHODS:
            raise ValueError(f"unknown rod plant {method!r} (expected disks or cosserat)")
        if not model.has_mechanics:
            raise ValueError(f"model {model.name!r} has no [mechanics] table: the rod plant needs one")
        self.model, self.method, self.divider = model, method, int(divider)
        self.true, self.mounting = (model, mounting_matrices(model)) if mismatch is None \
            else mismatched(model, mismatch)
        self.p = self.true.plant
        self.dt = self.p.time_step
        self.cs = c_statics(self.true)
        self.work = self.cs.new_work()
        self.S = statics_model(self.true, method)
        self.ends = end_disks(self.true)
        self.zero3 = np.zeros(3)
        self.tip_force = np.zeros(3)  # N, base frame: an external load on the tip (`tip_load`), now
        self.rng = np.random.default_rng(seed)
        self.solves = {"count": 0, "iterations": 0, "jacobians": 0, "failures": 0}
        self.reset()

    # -- shape --
    def _solve(self, x, tau, encoder) -> tuple[np.ndarray, np.ndarray]:
        """The equilibrium for the encoder lengths from (x, tau); when it does not converge, the
        failure is counted (simulate reports it) and (x, tau) are kept: a failed iterate is never
        passed off as the robot's shape."""
        x0, tau0 = x, tau
        x, tau = x.copy(), tau.copy()
        info = self.cs.solve_stretch_raw(self.method, encoder + self.p.tendon_slack, self.p.tendon_stiffness,
                                         self.tip_force, self.zero3, x, tau, tol=1e-8, reuse_jacobian=True,
                                         work=self.work)
        self.solves["count"] += 1
        self.solves["iterations"] += info.iterations
        self.solves["jacobians"] += info.jacobians
        if info.status != 0:
            self.solves["failures"] += 1
            return x0.copy(), tau0.copy()
        return x, tau

    def reset(self, u0=None):
        if u0 is not None and np.any(np.asarray(u0) != 0):
            raise ValueError("the rod plant starts from its relaxed shape only")
        M = self.model.n_tendons
        pre = np.full(M, self.p.pretension)
        x = self.S.strain_start.copy()
        info = self.cs.solve_raw(self.method, pre, self.zero3, self.zero3, x, work=self.work)
        if info.status != 0:
            raise RuntimeError("the rod plant's pretensioned shape did not converge")
        lengths = self.cs.lengths(self.method, x, pre, work=self.work)[0]
        encoder = lengths - self.p.tendon_slack - self.p.pretension / self.p.tendon_stiffness
        self.x_prev, self.tau_prev = self._solve(x, pre, encoder)
        self.x_next, self.tau_next = self.x_prev.copy(), self.tau_prev.copy()
        self.state = RodState(self, encoder, np.zeros(M))
        self.last_command = np.zeros(M)
        self.k = 0
        self._frames_cache = None
        self._fit_cache = None

    def _current(self):
        """(strains, tensions) now: interpolated between the last two solves."""
        f = (self.k % self.divider) / self.divider if self.divider > 1 else 1.0
        return self.x_prev + f * (self.x_next - self.x_prev), self.tau_prev + f * (self.tau_next - self.tau_prev)

    def frames(self):
        """(disk positions (D, 3), rotations (D, 3, 3)) of the true robot now."""
        if self._frames_cache is None:
            x, tau = self._current()
            P, R = self.cs.frames(self.method, x, tau, work=self.work)
            D = self.S.n_disks
            self._frames_cache = (P.T.copy(), R.reshape(3, D, 3).transpose(1, 0, 2))
        return self._frames_cache

    def imu_rotations(self) -> np.ndarray:
        """Each IMU's rotation in the base frame: its end disk's, times its mounting."""
        _, R = self.frames()
        return np.einsum("nij,njk->nik", R[self.ends], self.mounting)

    def pcc_configuration(self) -> np.ndarray:
        """The PCC configuration that fits the true shape's section ends best (for logs and plots)."""
        if self._fit_cache is None:
            P, R = self.frames()
            self._fit_cache = pcc_fit(self.true, P[self.ends], R[self.ends])
        return self._fit_cache

    def tip_position(self, u=None) -> np.ndarray:
        return self.frames()[0][-1].copy()

    def tensions(self, u=None, encoder=None) -> np.ndarray:
        return self._current()[1]

    def hold(self, encoder) -> bool:
        """Stop the motors at the encoder lengths ``encoder`` and settle: the statics solved to
        equilibrium from the current shape (from the relaxed one if that fails). Returns whether it
        converged."""
        s = self.state
        s.encoder = np.asarray(encoder, float).copy()
        s.motor_velocity = np.zeros_like(s.encoder)
        self.last_command = np.zeros_like(s.encoder)
        failures = self.solves["failures"]
        x, tau = self._solve(self.x_next, self.tau_next, s.encoder)
        if self.solves["failures"] > failures:  # again from the relaxed shape
            failures = self.solves["failures"]
            x, tau = self._solve(self.S.strain_start.copy(), np.full(self.model.n_tendons, self.p.pretension),
                                 s.encoder)
        self.x_prev, self.tau_prev = x, tau
        self.x_next, self.tau_next = x.copy(), tau.copy()
        self._frames_cache = self._fit_cache = None
        return self.solves["failures"] == failures and bool(np.all(np.isfinite(x)))

    def step(self, command) -> StepInfo:
        s = self.state
        info, target = self._take_command(command)
        self._motors_period(target)
        self.k += 1
        if self.k % self.divider == 0:  # a new equilibrium; the shape moves towards it over the next period
            self.x_prev, self.tau_prev = self.x_next, self.tau_next
            self.x_next, self.tau_next = self._solve(self.x_next, self.tau_next, s.encoder)
        s.t += self.dt
        self._frames_cache = self._fit_cache = None
        info.tension = self.tensions()
        info.slack = int(np.count_nonzero(info.tension <= 0.0))
        return info


#: the tip loads of ``simulate --load``: steps of 0.3 N along x, then y, then both, each held 1 s;
#: a slow sine of 0.3 N along x (0.25 Hz); and the two added (at most 0.3 N in each axis)
LOADS = ("steps", "sine", "steps+sine")
LOAD_AMPLITUDE = 0.3  # N
LOAD_SINE_HZ = 0.25


def tip_load(name: str):
    """t (s) -> the external tip force (N, base frame) of the load scenario ``name`` (LOADS)."""
    if name not in LOADS:
        raise ValueError(f"unknown load {name!r} (expected one of: {', '.join(LOADS)})")
    a = LOAD_AMPLITUDE

    def steps(t):
        phase = int(t) % 4  # 0: none, 1: +x, 2: +y, 3: -x -y (half each)
        return a * np.array([(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (-0.5, -0.5)][phase] + (0.0,))

    def sine(t):
        return np.array([a * math.sin(2 * math.pi * LOAD_SINE_HZ * t), 0.0, 0.0])

    if name == "steps":
        return steps
    if name == "sine":
        return sine
    return lambda t: np.clip(steps(t) + sine(t), -a, a)
