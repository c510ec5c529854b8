"""Closed-loop simulation: IK (desired configuration), FK on the IMUs (current one), a C
controller, and the plant, at the model's control rate; the scenarios of the paper's Figs. 8 and 9.

Each period: IMU roll/pitch -> FK (C) -> tip target -> IK (C, warm-started from the last desired
configuration) -> controller (C: the paper's cascade or the velocity-level QP, exact or by OSQP) -> motor commands -> plant.
Errors are measured on the simulated robot's true tip (not the FK estimate).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from pcckit.model import RobotModel
from pcckit.symbolic import model_functions

from pcckit.native.clib import load
from pcckit.sim.control import CONTROLLERS, LoopController

#: how the loop estimates the configuration: FK of the IMUs' attitudes (eqs. (4)-(7)), the FK
#: filter on FK's solutions (pcckit.solvers.fk_filter, the firmware's), the iterated EKF of the
#: raw IMUs and the encoders (pcckit.solvers.estimate), or FK corrected by the rod-model estimator
#: (pcckit.solvers.rod_estimate) of the tip and its force
ESTIMATORS = ("fk", "fkf", "ekf", "rod")
#: the rod-model estimator's rate in the loop (Hz): one update in five refreshes its kept
#: factorisation, at about 3.5 ms (docs/bench/rod_estimation.json)
ROD_RATE = 50.0
from pcckit.symbolic.evaluator import Evaluator
from pcckit.sim.plant import IMUs, Plant
from pcckit.sim.rod_plant import PLANT_DIVIDER, PLANT_METHODS, Mismatch, RodPlant, tip_load

SETTLE_TOLERANCE = 2e-3  # m: settled once the tip error stays below this
APPROACH_TIME = 1.5      # s: from the straight pose to the start of the path, not scored


class SimulationError(ValueError):
    """Bad simulation input (unknown scenario or controller, bad speed)."""


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    path: Callable[[float], np.ndarray]   # tip position at time t (s) of the scored phase
    duration: float                       # s, scored phase


def _polyline(points, speed: float, closed: bool = True):
    pts = np.asarray(points, float)
    if closed:
        pts = np.vstack([pts, pts[:1]])
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    total = cum[-1]

    def at(t):
        s = min(max(t * speed, 0.0), total)
        i = min(int(np.searchsorted(cum, s, side="right") - 1), len(seg) - 1)
        f = (s - cum[i]) / seg[i] if seg[i] > 0 else 0.0
        return pts[i] + f * (pts[i + 1] - pts[i])

    return at, total / speed


def _plane(points2d, centre, plane: str):
    c = np.asarray(centre, float)
    out = []
    for a, b in points2d:
        out.append(c + (np.array([a, b, 0.0]) if plane == "horizontal" else np.array([a, 0.0, b])))
    return out


def _letters_hku():
    """One continuous stroke: H, K, then U, joined along the baseline (the U's left bar is
    drawn up and back down)."""
    h, w = 0.025, 0.0125
    return [(-0.06, -h), (-0.06, h), (-0.06, 0), (-0.035, 0), (-0.035, h), (-0.035, -h),  # H
            (-w, -h), (-w, h), (-w, 0), (w, h), (-w, 0), (w, -h),                        # K
            (0.035, -h), (0.035, h), (0.035, -h), (0.06, -h), (0.06, h)]                  # U


PATH_SPEED = 0.02  # m/s along the Fig. 8 shapes
HORIZONTAL = (0.0, 0.0, 0.33)
VERTICAL = (0.05, 0.0, 0.31)


def scenarios(speed: float | None = None) -> dict[str, Scenario]:
    """Fig. 8's six shapes (horizontal and vertical plane) and Fig. 9's 3D circle."""
    v = PATH_SPEED
    shapes = {
        "triangle": ("triangle, horizontal plane (Fig. 8a)", "horizontal",
                     [(0.04, 0.0), (-0.02, 0.035), (-0.02, -0.035)], True),
        "rectangle": ("rectangle, horizontal plane (Fig. 8b)", "horizontal",
                      [(0.04, 0.025), (-0.04, 0.025), (-0.04, -0.025), (0.04, -0.025)], True),
        "hku": ("the letters HKU, horizontal plane (Fig. 8c)", "horizontal", _letters_hku(), False),
        "irregular-block": ("irregular block, vertical plane (Fig. 8d)", "vertical",
                            [(-0.03, -0.02), (0.01, -0.03), (0.03, -0.01), (0.02, 0.03), (-0.01, 0.02), (-0.03, 0.01)],
                            True),
        "double-triangle": ("double triangle, vertical plane (Fig. 8e)", "vertical",
                            [(-0.03, -0.025), (0.03, 0.025), (0.03, -0.025), (-0.03, 0.025)], True),
    }
    out = {}
    for name, (desc, plane, pts, closed) in shapes.items():
        centre = HORIZONTAL if plane == "horizontal" else VERTICAL
        f, duration = _polyline(_plane(pts, centre, plane), v, closed)
        out[name] = Scenario(name, desc, f, duration)
    r = 0.025
    c = np.asarray(VERTICAL)
    out["circle"] = Scenario("circle", "circle, vertical plane (Fig. 8f)",
                             lambda t: c + r * np.array([math.cos(v * t / r), 0.0, math.sin(v * t / r)]),
                             2 * math.pi * r / v)
    w = 0.52 if speed is None else speed
    out["circle3d"] = Scenario(
        "circle3d", f"3D circle [0.27 sin wt, 0.27 cos wt, 3.3 + 0.02 sin wt] dm at w = {w} rad/s (Fig. 9)",
        lambda t: np.array([0.027 * math.sin(w * t), 0.027 * math.cos(w * t), 0.33 + 0.002 * math.sin(w * t)]),
        2 * math.pi / w)
    return out


SCENARIOS = tuple(scenarios())


@dataclass
class SimulationResult:
    scenario: str
    controller: str
    speed: float | None
    t: np.ndarray
    desired: np.ndarray          # tip targets, (steps, 3)
    actual: np.ndarray           # true tip positions
    estimated: np.ndarray        # tip positions of the estimated configuration
    commands: np.ndarray         # motor commands
    scored: np.ndarray           # bool: after the approach
    violations: int
    counters: dict = field(default_factory=dict)
    log: dict | None = None      # with record=True: per-period states for pcckit.io.record
    samples: list | None = None  # with log_every: calibration data lines (pcckit.sim.collect)
    period: float = 0.0          # s, the control period (each entry of t stands for one)
    estimator: str = "fk"        # how the loop estimated the configuration (ESTIMATORS)
    raw_samples: list | None = None  # with raw_log: the EKF's inputs, one line per period

    def metrics(self) -> dict:
        err = np.linalg.norm(self.actual - self.desired, axis=1)
        e = err[self.scored]
        t = self.t[self.scored] - self.t[self.scored][0]
        above = np.nonzero(e >= SETTLE_TOLERANCE)[0]
        if len(above) == 0:
            settling = 0.0
        elif above[-1] == len(e) - 1:
            settling = None  # never settles within the run
        else:
            settling = float(t[above[-1] + 1])
        fk_err = np.linalg.norm(self.estimated - self.actual, axis=1)[self.scored]
        return {
            "scenario": self.scenario,
            "controller": self.controller,
            "speed_rad_s": self.speed,
            "duration_s": float(len(t) * self.period),  # the scored periods, each one control period long
            "rms_tip_error": float(np.sqrt(np.mean(e**2))),
            "max_tip_error": float(e.max()),
            "settling_time": settling,
            "limit_violations": int(self.violations),
            "estimator": self.estimator,
            "estimate_rms_tip_error": float(np.sqrt(np.mean(fk_err**2))),
            **({"fk_rms_tip_error": float(np.sqrt(np.mean(fk_err**2)))} if self.estimator == "fk" else {}),
            **self.counters,
            **self.outcome(),
        }

    def outcome(self) -> dict:
        """{"status": "ok"} or, when a rod plant's shape did not converge in some period (the plant
        then kept its last converged shape), {"status": "plant_unconverged", "message": ...}."""
        failed = self.counters.get("plant_solve_failures", 0)
        if not failed:
            return {"status": "ok"}
        return {"status": "plant_unconverged",
                "message": f"the rod plant's equilibrium did not converge in {failed} of "
                           f"{self.counters.get('plant_solves', 0)} solves (it kept its last converged shape there): "
                           f"the run does not show the robot's behaviour"}


RECORD_CHUNK = 250  # periods handed to a recorder at a time (the last chunk is written after the run)


class ClosedLoop:
    """One closed loop at the model's control rate: IMUs -> FK (C) -> IK to the tip target (C,
    warm-started from the last desired configuration) -> controller (C) -> plant. ``step(p_d)``
    runs one period; ``simulate`` and the live viewer drive it."""

    def __init__(self, model: RobotModel, controller: str = "qp", imu_mode: str = "attitude", seed: int = 0,
                 plant: str = "pcc", mismatch=None, plant_divider: int = PLANT_DIVIDER, plant_model: RobotModel | None = None,
                 estimator: str = "fk", estimator_settings: dict | None = None):
        if estimator not in ESTIMATORS:
            raise SimulationError(f"unknown estimator '{estimator}' (expected one of: {', '.join(ESTIMATORS)})")
        if controller not in CONTROLLERS + ("none",):
            raise SimulationError(f"unknown controller '{controller}' (expected one of: {', '.join(CONTROLLERS)}, none)")
        if plant not in PLANT_METHODS:
            raise SimulationError(f"unknown plant '{plant}' (expected one of: {', '.join(PLANT_METHODS)})")
        if plant == "pcc" and mismatch is not None:
            raise SimulationError("--mismatch needs a rod plant (--plant disks or cosserat)")
        self.model, self.controller = model, controller
        self.lib = load(model, "double")
        truth = model if plant_model is None else plant_model  # the robot the plant simulates
        if truth.n_sections != model.n_sections or truth.n_tendons != model.n_tendons:
            raise SimulationError(f"the plant's model {truth.name!r} has other sections or tendons than {model.name!r}")
        if plant != "pcc" and not truth.has_mechanics:
            raise SimulationError(f"--plant {plant} needs a [mechanics] table in the model file ({truth.source})")
        self.plant = Plant(truth, seed) if plant == "pcc" else RodPlant(truth, plant, seed, plant_divider, mismatch)
        self.imus = IMUs(model, self.plant.dt, imu_mode, seed + 1)
        self.control = LoopController(model, self.lib, controller)
        self.ik_settings = self.lib._settings(0, position_tol=1e-6, lambda_init=1e-3, max_restarts=4)
        self.dt = self.plant.dt
        self.u_c = np.zeros(model.n_config)
        self.counters = {"ik_failures": 0, "fk_failures": 0, "slack_tendon_steps": 0}
        self.violations = 0
        self.last = {}
        self.estimator, self.ekf, self.estimate, self.raw = estimator, None, None, None
        if estimator == "ekf":  # the raw IMUs and the encoders, homed at the straight start
            from pcckit.solvers.estimate import Estimator, EstimatorSettings

            self.ekf = Estimator(model, EstimatorSettings.for_model(model, **(estimator_settings or {})))
            self.ekf.home(np.zeros(model.n_config), self.plant.state.encoder)
            self._attitude = Evaluator(model_functions(model).imu_attitude)
        elif estimator == "fkf":  # the firmware's filter on FK's solutions (pcckit.solvers.fk_filter)
            from pcckit.solvers.fk_filter import FKFilter
            from pcckit.symbolic.estimation import FKFilterSettings

            self.ekf = FKFilter(model, FKFilterSettings.for_model(model, **(estimator_settings or {})))
        self.rod, self.tip_offset = None, np.zeros(3)
        if estimator == "rod":  # FK every period; the rod model's tip and force at ROD_RATE, on measured tensions
            from pcckit.solvers.rod_estimate import rod_estimator, rod_tolerances
            from pcckit.symbolic.rod_estimation import RodEstimatorSettings

            if not model.has_mechanics:
                raise SimulationError(f"--estimator rod needs a [mechanics] table in the model file ({model.source})")
            tolerances = rod_tolerances(mismatch) if mismatch is not None else {}
            self.rod = rod_estimator(model, RodEstimatorSettings.for_model(model, **{**tolerances,
                                                                                     **(estimator_settings or {})}),
                                     measure_tensions=True)  # the C update
            self.rod.home(self.plant.state.encoder)
            self.rod_every = max(1, int(round(1.0 / (ROD_RATE * self.plant.dt))))
            self.tension_rng = np.random.default_rng((seed, 29))  # the load cells' noise
            self._tip = Evaluator(model_functions(model).tip_pose)
            self.k = 0

    def step(self, p_d, R_d=None) -> dict:
        """One period towards the tip target p_d (and rotation R_d, or position only)."""
        lib, plant, control = self.lib, self.plant, self.control
        rods = getattr(plant, "imu_rotations", None)
        if self.estimator != "ekf":
            rp, rate = self.imus.read(rotations=rods()) if rods else self.imus.read(plant.state.u)
            st, u_c = lib.fk_raw(rp)
            if st < 0:
                self.counters["fk_failures"] += 1
            if self.ekf is not None:  # the FK filter: FK's solution, or a prediction when FK failed
                self.estimate = est = self.ekf.update_fk(u_c if st >= 0 else None)
                u_c = est.u
            elif st < 0:
                u_c = self.u_d
        else:
            accel, gyro = self.imus.raw(rotations=rods()) if rods else self.imus.raw(plant.state.u)
            self.raw = (accel, gyro, plant.state.encoder.copy())  # what the estimator was given
            self.estimate = est = self.ekf.step(accel, gyro, plant.state.encoder)
            if not est.converged:
                self.counters["estimator_unconverged"] = self.counters.get("estimator_unconverged", 0) + 1
            u_c = est.u
            rp, J = self._attitude(u_c)  # what the PID takes: the estimate's attitudes and their rates
            rp, rate = rp.ravel(), J @ est.du
        if self.rod is not None:
            self._rod_update(u_c)
            p_d = np.asarray(p_d, float) - self.tip_offset  # where the PCC model must put its tip
        st, u_new, ik_iterations = lib.ik_raw(p_d, R_d, control.u_d, self.ik_settings)
        if st < 0:
            self.counters["ik_failures"] += 1
            u_new = control.u_d
        elif st > 0:
            self.counters["ik_failures"] += 1
        control.desire(p_d, u_new)
        cmd = control.command(u_c, rp, rate, plant.state.encoder, plant.state.motor_velocity)
        info = plant.step(cmd)
        self.violations += info.violations
        self.counters["slack_tendon_steps"] += info.slack
        self.u_c = u_c
        self.last = {"rp": rp, "rate": rate, "gyro": self.imus.gyro.ravel().copy(), "cmd": cmd, "info": info,
                     "ik_status": st, "ik_iterations": ik_iterations}
        return self.last

    def _rod_update(self, u_c) -> None:
        """Every rod_every periods: the rod estimator's update on the accelerometers, the encoders and
        the tensions (with the load cells' noise), and the tip offset, its tip less the PCC model's
        tip of FK's configuration (held between updates: it changes with the load and the shape)."""
        if self.k % self.rod_every == 0:
            plant = self.plant
            tensions = plant.tensions() + self.tension_rng.normal(0.0, self.model.plant.tension_noise,
                                                                  self.model.n_tendons)
            self.estimate = est = self.rod.step(self.imus.accel, plant.state.encoder, tensions,
                                                dt=self.rod_every * self.dt)
            if est.status == "failed":
                self.counters["estimator_failed"] = self.counters.get("estimator_failed", 0) + 1
            else:
                if not est.converged:
                    self.counters["estimator_unconverged"] = self.counters.get("estimator_unconverged", 0) + 1
                self.tip_offset = est.tip_position - self._tip(u_c)[0].ravel()
        self.k += 1

    def estimated_tip(self, tip_of) -> np.ndarray:
        """The loop's estimate of the tip: the PCC model's tip of its configuration, corrected by the
        rod estimator's offset when it runs."""
        return tip_of(self.u_c)[0].ravel() + self.tip_offset

    @property
    def u_d(self) -> np.ndarray:
        """The desired configuration of the last period."""
        return self.control.u_d

    def close(self) -> None:
        self.control.close()


def tip_target(scenario: Scenario, p_home) -> Callable[[float], np.ndarray]:
    """The tip target at t (s) of a run from the tip's home p_home: APPROACH_TIME to the path's
    start (a smoothstep, then a hold of 0.5 s), then the scenario's path."""
    p_home, p_start = np.asarray(p_home, float), scenario.path(0.0)

    def target(t: float) -> np.ndarray:
        if t < APPROACH_TIME:
            s = min(t / (APPROACH_TIME - 0.5), 1.0)
            s = s * s * (3 - 2 * s)
            return p_home + s * (p_start - p_home)
        return scenario.path(t - APPROACH_TIME)

    return target


def simulate(model: RobotModel, scenario: str | Scenario, controller: str = "pid", speed: float | None = None,
             imu_mode: str = "attitude", seed: int = 0, progress: bool = False,
             duration: float | None = None, record: bool = False, plant: str = "pcc",
             mismatch: Mismatch | None = None, plant_divider: int = PLANT_DIVIDER,
             log_every: float | None = None, plant_model: RobotModel | None = None,
             recorder=None, estimator: str = "fk", load: str | None = None,
             raw_log: bool = False, estimator_settings: dict | None = None) -> SimulationResult:
    """Run one scenario in closed loop; ``duration`` shortens the scored phase. ``record`` keeps
    every period's configurations, IMU readings, encoder lengths and tensions in ``result.log``
    (for pcckit.io.record.write_mcap). ``log_every`` (s) records a calibration sample from
    the plant's sensors (the IMU readings the controller got, the tracker, the encoders) that
    often, in ``result.samples``. ``plant_model``: the robot the plant simulates (default
    ``model``, the controllers' own), before ``mismatch``. ``recorder`` (with ``record``): an
    McapRecorder or RecorderProcess given the recorded periods in chunks of RECORD_CHUNK as the
    run goes (the caller closes it). ``raw_log`` (with the EKF): every period's raw IMU samples and
    encoder lengths, as the estimator got them, in ``result.raw_samples`` (the lines
    ``pcckit estimate`` reads). ``estimator_settings``: overrides of the estimator's settings
    (EstimatorSettings, FKFilterSettings or RodEstimatorSettings fields, e.g. the rod estimator's
    ``response_time``)."""
    if raw_log and estimator != "ekf":
        raise SimulationError("the raw samples are logged with --estimator ekf only")
    if controller not in CONTROLLERS:
        raise SimulationError(f"unknown controller '{controller}' (expected one of: {', '.join(CONTROLLERS)})")
    if speed is not None and not (math.isfinite(speed) and 0 < speed <= 20):
        raise SimulationError(f"--speed must be a positive number of rad/s up to 20, got {speed}")
    if isinstance(scenario, Scenario):
        sc = scenario
    else:
        all_sc = scenarios(speed)
        if scenario not in all_sc:
            raise SimulationError(f"unknown scenario '{scenario}' (expected one of: {', '.join(all_sc)})")
        if speed is not None and scenario != "circle3d":
            raise SimulationError("--speed applies to the circle3d scenario only")
        sc = all_sc[scenario]
    scenario = sc.name
    tip_of = Evaluator(model_functions(model).tip_pose)
    loop = ClosedLoop(model, controller, imu_mode, seed, plant, mismatch, plant_divider, plant_model, estimator,
                      estimator_settings)
    plant = loop.plant
    force = None
    if load is not None:
        if not isinstance(plant, RodPlant):
            raise SimulationError("--load needs a rod plant (--plant disks or cosserat)")
        try:
            force = tip_load(load)
        except ValueError as exc:
            raise SimulationError(str(exc)) from None
    dt = loop.dt
    scored_time = sc.duration if duration is None else min(duration, sc.duration)
    steps = int(round((APPROACH_TIME + scored_time) / dt))
    p_home = plant.tip_position()

    target = tip_target(sc, p_home)

    nu, M = model.n_config, model.n_tendons
    T = np.arange(steps) * dt
    desired, actual, estimated = np.zeros((steps, 3)), np.zeros((steps, 3)), np.zeros((steps, 3))
    commands = np.zeros((steps, M))
    log = None
    if record:
        log = {"u_true": np.zeros((steps, nu)), "u_estimated": np.zeros((steps, nu)), "u_desired": np.zeros((steps, nu)),
               "imu": np.zeros((steps, 2 * model.n_sections)), "imu_rate": np.zeros((steps, 2 * model.n_sections)),
               "imu_gyro": np.zeros((steps, 3 * model.n_sections)), "encoder": np.zeros((steps, M)),
               "tension": np.zeros((steps, M)), "imu_accel": np.zeros((steps, 3 * model.n_sections))}
        if load is not None:  # the external tip force the plant applied
            log["tip_force"] = np.zeros((steps, 3))
        if estimator in ("ekf", "rod"):  # the tip pose's covariance (6 x 6, row-major), for the recording
            log["tip_covariance"] = np.zeros((steps, 36))
        if estimator == "rod":  # its tip, and its tip force with the force's covariance (3 x 3)
            log["tip_estimated"], log["force_estimated"] = np.zeros((steps, 3)), np.zeros((steps, 3))
            log["force_covariance"] = np.zeros((steps, 9))
    samples, sensors, every = None, None, 0
    raw_samples = [] if raw_log else None
    if log_every is not None:
        from pcckit.sim.collect import Sensors

        samples, sensors = [], Sensors(model, seed + 2)
        every = max(1, int(round(log_every / dt)))
    bar = None
    if progress and steps > 3000:
        from tqdm import tqdm

        bar = tqdm(total=steps, desc=f"{scenario} ({controller})", unit="step", leave=False)
    for k in range(steps):
        p_d = target(T[k])
        if force is not None:  # the load starts with the scored path
            plant.tip_force = force(T[k] - APPROACH_TIME) if T[k] >= APPROACH_TIME else np.zeros(3)
        out = loop.step(p_d)
        desired[k], commands[k] = p_d, out["cmd"]
        actual[k] = plant.tip_position()
        estimated[k] = loop.estimated_tip(tip_of)
        if log is not None:
            log["u_true"][k], log["u_estimated"][k], log["u_desired"][k] = plant.state.u, loop.u_c, loop.u_d
            log["imu"][k], log["imu_rate"][k], log["imu_gyro"][k] = out["rp"], out["rate"], out["gyro"]
            log["encoder"][k], log["tension"][k] = plant.state.encoder, out["info"].tension
            log["imu_accel"][k] = loop.imus.accel.ravel()  # the accelerometers (their own noise stream)
            if "tip_force" in log:
                log["tip_force"][k] = plant.tip_force
            if estimator == "ekf":
                log["tip_covariance"][k] = loop.estimate.tip_pose_covariance.ravel()
            elif estimator == "rod":  # the position's; the orientation is not estimated (1e6, as the IMUs' yaw)
                cov = np.diag(np.r_[np.zeros(3), np.full(3, 1e6)])
                cov[:3, :3] = loop.estimate.tip_covariance
                log["tip_covariance"][k] = cov.ravel()
                log["tip_estimated"][k] = estimated[k]
                log["force_estimated"][k] = loop.estimate.tip_force
                log["force_covariance"][k] = loop.estimate.force_covariance.ravel()
        if raw_samples is not None:
            accel, gyro, enc = loop.raw
            raw_samples.append({"t": float(T[k]), "accel": accel.tolist(), "gyro": gyro.tolist(), "encoders": enc.tolist()})
        if samples is not None and (k + 1) % every == 0:
            from pcckit.sim.collect import record as sample_line

            samples.append(sample_line(out["rp"], sensors.tracker(actual[k]), sensors.encoders(plant.state.encoder),
                                       sensors.tensions(plant.tensions())))
        if recorder is not None and (k + 1 == steps or (k + 1) % RECORD_CHUNK == 0):
            k0 = k - (k % RECORD_CHUNK)
            rows = slice(k0, k + 1)
            recorder.add(k0, T[rows], desired[rows], commands[rows], {key: v[rows] for key, v in log.items()})
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    counters, violations = loop.counters, loop.violations
    if load is not None:
        counters["load"] = load
    if controller in ("qp", "osqp"):
        counters["qp_fallbacks"] = int(loop.control.ctl.state.fallbacks)
    if isinstance(plant, RodPlant):
        counters["plant_solves"] = plant.solves["count"]
        counters["plant_solve_failures"] = plant.solves["failures"]
    loop.close()
    result = SimulationResult(scenario, controller, speed if scenario == "circle3d" else None, T, desired, actual,
                              estimated, commands, T >= APPROACH_TIME, violations, counters, log, samples, loop.dt,
                              estimator)
    result.raw_samples = raw_samples
    return result


def plot(result: SimulationResult, path: str) -> None:
    """Desired and actual tip paths (view of the path's plane) and the tip error over time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d, a, e = result.desired, result.actual, result.estimated
    s = result.scored
    vertical = np.ptp(d[s, 1]) < 1e-9
    i, j, labels = (0, 2, ("x (m)", "z (m)")) if vertical else (0, 1, ("x (m)", "y (m)"))
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.5))
    ax1.plot(d[s, i], d[s, j], "k--", label="desired")
    ax1.plot(a[s, i], a[s, j], "C0", label="actual tip")
    ax1.plot(e[s, i], e[s, j], "C1", alpha=0.6, lw=0.8, label=f"{result.estimator.upper()} estimate")
    ax1.set_xlabel(labels[0])
    ax1.set_ylabel(labels[1])
    ax1.set_aspect("equal", adjustable="datalim")
    ax1.legend(loc="best", fontsize=8)
    ax1.set_title(f"{result.scenario}: {result.controller}")
    err = np.linalg.norm(a - d, axis=1) * 1e3
    ax2.plot(result.t, err, "C0")
    ax2.axvline(result.t[s][0], color="0.6", lw=0.8)
    ax2.set_xlabel("t (s)")
    ax2.set_ylabel("tip error (mm)")
    m = result.metrics()
    ax2.set_title(f"RMS {m['rms_tip_error'] * 1e3:.2f} mm, max {m['max_tip_error'] * 1e3:.2f} mm, "
                  f"{m['limit_violations']} limit violations", fontsize=9)
    fig.tight_layout()
    import io

    from pcckit.io.atomic import write_atomic

    image = io.BytesIO()  # rendered whole, then written whole: a failed write leaves no half image
    fig.savefig(image, format=Path(path).suffix[1:].lower(), dpi=120)
    write_atomic(path, image.getvalue())
    plt.close(fig)
