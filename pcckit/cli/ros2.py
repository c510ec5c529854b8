"""pcckit ros2: the kinematics node on a ROS 2 graph (rclpy), and with --sim the simulated robot it
drives (the ros2 extra, Python 3.12: pip install "pcckit[ros2]")."""

from __future__ import annotations

import argparse
import math

from pcckit.cli.common import UsageError, model_of

PLANTS = ("pcc", "disks", "cosserat")
CONTROLLER_CHOICES = ("none", "qp", "osqp", "pid")


def add_arguments(p) -> None:
    p.add_argument("--model", metavar="FILE", help="robot model file or shipped model name (default: hku-triple)")
    p.add_argument("--controller", default="qp", metavar="|".join(CONTROLLER_CHOICES),
                   help="the controller that turns desired and estimated configuration into tendon velocities "
                        "(default qp; none: tendons/desired carries lengths only)")
    p.add_argument("--rate", type=float, default=0.0, metavar="HZ",
                   help="control rate (default: the model's, 1 / [plant] time_step)")
    p.add_argument("--frame-id", default="base", help="the frame of every output and of the targets (default base)")
    p.add_argument("--backend", default="c", metavar="c|python", help="the solvers' backend (default c)")
    p.add_argument("--estimator", default="fk", metavar="fk|fkf|ekf|rod",
                   help="the estimate: FK of the IMUs' orientations; the FK filter on FK's solutions (the firmware's); "
                        "the iterated EKF of their accelerometers and gyroscopes and the motors' encoders "
                        "(publishes tip/estimated/covariance too); or FK corrected by the rod-model estimator of the "
                        "tip and its force, from the accelerometers, the encoders and the tensions in joint_states' "
                        "effort (a [mechanics] table; publishes tip/estimated/covariance and tip/force/estimated)")
    p.add_argument("--sim", action="store_true",
                   help="also run the simulated robot (the plant of pcckit simulate) on the graph")
    p.add_argument("--plant", choices=PLANTS, default="pcc", help="--sim: the simulated robot (default pcc)")
    p.add_argument("--scenario", metavar="NAME",
                   help="--sim: publish a scenario's tip targets on target/position, as pcckit simulate moves them")
    p.add_argument("--speed", type=float, metavar="W", help="--sim --scenario circle3d: angular speed in rad/s")
    p.add_argument("--seed", type=int, default=0, help="--sim: the simulated sensors' noise seed")
    p.add_argument("--load", metavar="NAME",
                   help="--sim with a rod plant: an external tip force (steps, sine, steps+sine), as pcckit simulate "
                        "--load applies it (published on tip/force/true)")
    p.add_argument("--ros-args", nargs=argparse.REMAINDER, default=[], dest="ros_args", metavar="ARG",
                   help="the rest of the command line goes to ROS, e.g. --ros-args -p rate:=500 -r __ns:=/robot2 (parameters: controller, "
                        "rate, frame_id, backend, estimator)")
    p.set_defaults(func=run)


def run(args) -> int:
    try:
        import rclpy  # noqa: F401
    except ImportError:
        raise UsageError("pcckit ros2 needs ROS 2 Jazzy's rclpy and its message packages (Python 3.12): "
                         "pip install \"pcckit[ros2]\"") from None
    model = model_of(args)
    if args.sim and args.plant != "pcc" and not model.has_mechanics:
        raise UsageError(f"--plant {args.plant} needs a [mechanics] table in the model file ({model.source})")
    if args.scenario and not args.sim:
        raise UsageError("--scenario needs --sim")
    if args.load is not None:
        from pcckit.sim.rod_plant import LOADS

        if not args.sim or args.plant == "pcc":
            raise UsageError("--load needs --sim with a rod plant (--plant disks or cosserat)")
        if args.load not in LOADS:
            raise UsageError(f"unknown load '{args.load}' (expected one of: {', '.join(LOADS)})")
    if args.scenario:
        from pcckit.sim.simulate import scenarios

        if args.scenario not in scenarios(args.speed):
            raise UsageError(f"unknown scenario '{args.scenario}' (expected one of: {', '.join(scenarios())})")
    if args.speed is not None and not (math.isfinite(args.speed) and 0 < args.speed <= 20):
        raise UsageError(f"--speed must be a positive number of rad/s up to 20, got {args.speed}")
    if args.seed < 0:
        raise UsageError(f"--seed must be a non-negative integer, got {args.seed}")
    from pcckit.ros2.run import run as spin

    return spin(model, args.controller, args.rate, args.frame_id, args.backend, args.sim, args.plant, args.scenario,
                args.speed, args.seed, args.ros_args, args.estimator, args.load)
