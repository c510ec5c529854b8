"""The `pcckit ros2` process: the kinematics node, and with ``--sim`` the simulated robot, spun
until SIGINT or SIGTERM; parameters checked before anything is published."""

from __future__ import annotations

import signal
import sys


def run(model, controller: str, rate: float, frame_id: str, backend: str, sim: bool, plant: str,
        scenario: str | None, speed: float | None, seed: int, ros_args: list[str], estimator: str = "fk",
        load: str | None = None) -> int:
    """Spin the nodes; 0 on SIGINT/SIGTERM, 2 (one line on stderr) on a bad parameter."""
    import rclpy
    from rclpy.executors import ExternalShutdownException

    try:  # rclpy's C++ events executor: a tenth of the Python executor's overhead per callback
        from rclpy.experimental import EventsExecutor as Executor
    except ImportError:  # pragma: no cover - older rclpy
        from rclpy.executors import SingleThreadedExecutor as Executor

    from pcckit.ros2.node import KinematicsNode, Settings

    from rclpy.signals import SignalHandlerOptions

    # SIGINT and SIGTERM are this process's own: they end the spin below, then the nodes close
    rclpy.init(args=["pcckit", "--ros-args", *ros_args] if ros_args else None,
               signal_handler_options=SignalHandlerOptions.NO)
    nodes, robot = [], None
    try:
        params = rclpy.create_node("pcckit_parameters", namespace="/pcckit",
                                   automatically_declare_parameters_from_overrides=True)
        values = {k: params.get_parameter(k).value for k in ("controller", "rate", "frame_id", "backend", "estimator")
                  if params.has_parameter(k)}
        params.destroy_node()
        settings = Settings(model, values.get("controller", controller), values.get("rate", rate),
                            values.get("frame_id", frame_id), values.get("backend", backend),
                            values.get("estimator", estimator))
        try:
            settings = settings.check()
        except ValueError as exc:
            print(f"pcckit: error: {exc}", file=sys.stderr)
            return 2
        node = KinematicsNode(settings)
        nodes.append(node)
        if sim:  # the robot in a process of its own, as a real one is: the two share no interpreter
            robot = _start_robot(model, plant, seed, settings.frame_id, scenario, speed, ros_args, load)
        executor = Executor()
        for n in nodes:
            executor.add_node(n)
        _freeze_heap()
        node.get_logger().info(f"pcckit ros2: model {model.name}, controller {settings.controller}, "
                               f"{settings.rate:g} Hz, backend {settings.backend}, estimator {settings.estimator}" + (f", simulated {plant} robot" if sim else "") + (f" under the {load} tip load" if load else ""))
        stop = []
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, lambda signum, frame: stop.append(signum))
        try:
            while not stop:
                executor.spin_once(timeout_sec=0.1)  # back in Python at least every 0.1 s: signals are seen
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        return 0
    finally:
        if robot is not None:
            robot.stop()
        for n in nodes:
            if hasattr(n, "stop"):
                n.stop()
            if hasattr(n, "close"):
                n.close()
            n.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()


def _freeze_heap() -> None:
    """Everything made at start-up (the model, CasADi's and the library's objects) moved out of the
    garbage collector's sight: a full collection then walks only what the loop makes, a fraction
    of a millisecond, instead of stalling the 1 kHz loop for tens of milliseconds."""
    import gc

    gc.collect()
    gc.freeze()


class _Robot:
    """The simulated robot's process (`_robot_main`), stopped through an event."""

    def __init__(self, process, stop_event):
        self.process, self.stop_event = process, stop_event

    def stop(self) -> None:
        self.stop_event.set()
        self.process.join(timeout=10)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(timeout=5)


def _start_robot(model, plant, seed, frame_id, scenario, speed, ros_args, load=None) -> _Robot:
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    stop_event = ctx.Event()
    process = ctx.Process(target=_robot_main, args=(model, plant, seed, frame_id, scenario, speed, ros_args, load, stop_event),
                          name="pcckit-sim", daemon=True)
    process.start()
    return _Robot(process, stop_event)


def _robot_main(model, plant, seed, frame_id, scenario, speed, ros_args, load, stop_event) -> None:
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from pcckit.ros2.node import RobotSimNode

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent stops this process (a Ctrl+C reaches both)
    rclpy.init(args=["pcckit", "--ros-args", *ros_args] if ros_args else None,
               signal_handler_options=SignalHandlerOptions.NO)
    try:
        from rclpy.experimental import EventsExecutor as Executor
    except ImportError:  # pragma: no cover
        from rclpy.executors import SingleThreadedExecutor as Executor
    node = RobotSimNode(model, plant, seed, frame_id, scenario, speed, load)
    executor = Executor()
    executor.add_node(node)
    _freeze_heap()
    try:
        while not stop_event.is_set():  # the plant's due periods, then the commands until the next
            executor.spin_once(timeout_sec=min(node.advance(), 0.1))
    finally:
        node.stop()
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
