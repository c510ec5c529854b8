"""pcckit simulate: closed-loop tracking of a Fig. 8 or Fig. 9 path on the simulated robot (PCC or rod plant), with a plot, an MCAP recording and calibration samples on request."""

from __future__ import annotations

import math
import sys

from pcckit.cli.common import (UsageError, add_common, c_library, check_output_path, check_plot_path, dumps, model_input,
                               model_of, refuse_clobbering, write_lines)
from pcckit.model import load_model
from pcckit.native.cbuild import BuildError
from pcckit.sim.control import CONTROLLERS
from pcckit.sim.simulate import ESTIMATORS, SCENARIOS
from pcckit.symbolic.mechanics import METHODS as STATICS_METHODS


def add_arguments(p) -> None:
    add_common(p)
    p.add_argument("--scenario", choices=SCENARIOS, required=True,
                   help="Fig. 8 shapes (triangle ... circle) or Fig. 9's 3D circle (circle3d)")
    p.add_argument("--controller", choices=CONTROLLERS, default="qp",
                   help="pid: the paper's cascade, eqs. (12)-(20); qp: the velocity-level QP, solved exactly "
                        "(active set); osqp: the same QP solved by OSQP")
    p.add_argument("--speed", type=float, metavar="W", help="circle3d angular speed in rad/s (default 0.52)")
    p.add_argument("--imu", choices=("attitude", "raw"), default="attitude",
                   help="IMU attitude output, or raw accelerometer + gyroscope through a complementary filter")
    p.add_argument("--estimator", choices=ESTIMATORS, default="fk",
                   help="how the controllers see the robot: fk, the IMUs' attitudes through eqs. (4)-(7) (--imu "
                        "says which); fkf, the FK filter on those solutions (the configuration and its rate, "
                        "the firmware's); ekf, an iterated EKF of the raw accelerometers, gyroscopes and encoders "
                        "(the configuration, its rate, the gyroscope biases and the tendon tensions, with their "
                        "covariance); rod, FK with the IK's target corrected by the rod-model estimator's tip "
                        "(accelerometers, encoders and measured tensions on the disks statics, at 50 Hz; it "
                        "estimates the tip force too)")
    p.add_argument("--duration", type=float, metavar="S", help="score only the first S seconds of the path")
    p.add_argument("--seed", type=int, default=0, help="noise seed")
    p.add_argument("--plant", choices=("pcc", *STATICS_METHODS), default="pcc",
                   help="the simulated robot: pcc (the controllers' own model), or a Cosserat rod: disks "
                        "(tdcr-modeling's subsegment model) or cosserat (continuous routing); rod plants need a "
                        "[mechanics] table")
    p.add_argument("--plant-rate", type=float, default=100.0, metavar="HZ",
                   help="rod plants: statics solves per second, the shape interpolated between them (default 100)")
    p.add_argument("--mismatch", action="store_true",
                   help="rod plants: perturb the plant's section lengths (2 %%), pitch radii (5 %%), tendon angles "
                        "(2 deg), IMU mounting (1 deg), tendon stiffness (10 %%) and slack (25 %%), and add a 20 g "
                        "payload; the controllers keep the model file")
    p.add_argument("--load", choices=("steps", "sine", "steps+sine"),
                   help="rod plants: an external tip force from the start of the path: steps of 0.3 N (x, y, "
                        "both; 1 s each), a 0.25 Hz sine of 0.3 N along x, or both (the controllers are not told)")
    p.add_argument("--plot", metavar="FILE.png", help="write the desired and actual paths and the error")
    p.add_argument("--record", metavar="RUN.mcap",
                   help="record the run as MCAP with ROS 2 messages (Foxglove, ros2 bag play)")
    p.add_argument("--plant-model", metavar="FILE",
                   help="the robot the plant simulates (default: --model, the controllers' own), before "
                        "--mismatch: run a calibrated --model against the robot it was calibrated on")
    p.add_argument("--log", metavar="SAMPLES.jsonl",
                   help="write calibration samples from the plant's sensors (the pcckit calibrate format)")
    p.add_argument("--raw-log", metavar="RAW.jsonl",
                   help="with --estimator ekf: every period's raw IMU samples and encoder lengths, as the estimator "
                        "got them (the lines pcckit estimate reads)")
    p.add_argument("--response-time", type=float, default=None, metavar="S",
                   help="with --estimator rod: how late the robot's shape follows its motors and its load (s, at most "
                        "1; default 0: quasi-static); the rod estimator's force rate is then a state")
    p.add_argument("--log-every", type=float, default=0.1, metavar="S",
                   help="--log: one sample every S seconds (default 0.1)")
    p.set_defaults(func=run)


def run(args) -> int:
    from pcckit.sim.simulate import SimulationError, plot, simulate

    model = model_of(args)
    refuse_clobbering([("--plot", args.plot), ("--record", args.record), ("--log", args.log), ("--raw-log", args.raw_log)],
                       [model_input(model), ("the --plant-model file", args.plant_model)])
    if args.plot:
        check_plot_path(args.plot)
    if args.record:
        check_output_path(args.record, "--record", (".mcap",))
    if args.log:
        check_output_path(args.log, "--log", (".jsonl",))
    if args.raw_log:
        check_output_path(args.raw_log, "--raw-log", (".jsonl",))
        if args.estimator != "ekf":
            raise UsageError("--raw-log logs what the EKF is given: it needs --estimator ekf")
    dt = model.plant.time_step
    if not (math.isfinite(args.log_every) and dt <= args.log_every <= 3600):
        raise UsageError(f"--log-every must be between one control period ({dt:g} s) and 3600 s, got {args.log_every}")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration >= dt):
        raise UsageError(f"--duration must be at least one control period ({dt:g} s), got {args.duration}")
    if args.seed < 0:
        raise UsageError(f"--seed must be a non-negative integer, got {args.seed}")
    if args.response_time is not None:
        if args.estimator != "rod":
            raise UsageError("--response-time is the rod estimator's: it needs --estimator rod")
        from pcckit.symbolic.rod_estimation import RodEstimatorSettings

        try:  # the estimator's own check
            RodEstimatorSettings(response_time=args.response_time).check()
        except ValueError as exc:
            raise UsageError(f"--response-time: {exc}") from None
    rate = args.plant_rate
    divider = round(1.0 / (rate * dt)) if math.isfinite(rate) and rate > 0 else 0
    if args.plant != "pcc" and not (1 <= divider <= 1000 and math.isclose(divider * rate * dt, 1.0, rel_tol=1e-6)):
        raise UsageError(f"--plant-rate must divide the control rate ({1 / dt:g} Hz) by a whole number up to 1000, "
                         f"got {rate:g}")
    c_library(model)
    from pcckit.sim.rod_plant import Mismatch

    recorder = None
    if args.record:  # written by a process of its own while the run goes
        from pcckit.io.record import RecorderProcess

        recorder = RecorderProcess(args.record, model)
    try:
        result = simulate(model, args.scenario, args.controller, args.speed, imu_mode=args.imu, seed=args.seed,
                          progress=not args.json and sys.stderr.isatty(), duration=args.duration,
                          record=bool(args.record), plant=args.plant,
                          mismatch=Mismatch() if args.mismatch else None, plant_divider=max(divider, 1),
                          log_every=args.log_every if args.log else None,
                          plant_model=load_model(args.plant_model) if args.plant_model else None, recorder=recorder,
                          estimator=args.estimator, load=args.load, raw_log=bool(args.raw_log),
                          estimator_settings=None if args.response_time is None else
                          {"response_time": args.response_time})
    except BaseException as exc:
        if recorder is not None:
            recorder.abort()
        if isinstance(exc, SimulationError):
            raise UsageError(str(exc)) from None
        if isinstance(exc, BuildError):
            raise UsageError(f"the C statics could not be built: {exc}") from None
        raise
    metrics = result.metrics()
    if args.raw_log:
        write_lines(args.raw_log, result.raw_samples)
        metrics["raw_log"] = str(args.raw_log)
    if args.log:
        write_lines(args.log, result.samples)
        metrics["log"], metrics["log_samples"] = str(args.log), len(result.samples)
    if args.plot:
        try:
            plot(result, args.plot)
        except OSError as exc:
            if recorder is not None:
                recorder.abort()
            raise UsageError(f"--plot: cannot write {args.plot}: {exc.strerror or exc}") from None
        metrics["plot"] = str(args.plot)
    if args.record:
        try:
            recorder.close()
        except OSError as exc:
            raise UsageError(f"--record: cannot write {args.record}: {exc.strerror or exc}") from None
        metrics["record"] = str(args.record)
    code = 0 if metrics["status"] == "ok" else 1
    if args.json:
        print(dumps(metrics))
        return code
    plant = args.plant + (" plant with mismatch" if args.mismatch else " plant")
    print(f"{args.scenario} with the {args.controller} controller on the {plant} ({model.name}, "
          f"{metrics['duration_s']:.2f} s scored)")
    for key in ("rms_tip_error", "max_tip_error", "estimate_rms_tip_error"):
        print(f"  {key:22s} {metrics[key] * 1e3:10.3f} mm" + (f"  ({args.estimator})" if key.startswith("estimate") else ""))
    settle = metrics["settling_time"]
    print(f"  {'settling_time':22s} {'never' if settle is None else f'{settle:.3f} s':>13s}")
    for key in ("limit_violations", "ik_failures", "fk_failures", "estimator_unconverged", "slack_tendon_steps",
                "qp_fallbacks", "plant_solves", "plant_solve_failures"):
        if key in metrics:
            print(f"  {key:22s} {metrics[key]:10d}")
    if args.plot:
        print(f"  plot written to {args.plot}")
    if args.record:
        print(f"  run recorded to {args.record} (MCAP, ROS 2 messages)")
    if args.log:
        print(f"  {len(result.samples)} calibration samples written to {args.log}")
    if code:
        print(f"  NOT valid: {metrics['message']}")
    return code
