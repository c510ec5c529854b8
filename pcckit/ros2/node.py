"""pcckit on a ROS 2 graph (rclpy): the kinematics node, and a simulated robot for it.

`KinematicsNode` (node ``pcckit``, namespace ``/pcckit``) takes the end disks' IMUs, a tip target
and, optionally, the tendon motors' joint states, and publishes what the MCAP recording holds
under the same names and types (`pcckit.io.record`), so that a recorded run and a live graph look
alike in Foxglove:

    in   imu_<i>                  sensor_msgs/Imu (sensor-data QoS): its orientation, or its linear
                                  acceleration when orientation_covariance[0] is -1; its angular
                                  velocity (the body rate, in the IMU's frame) for the PID
         target                   geometry_msgs/PoseStamped: a 6-DOF tip target
         target/position          geometry_msgs/PointStamped: a position-only tip target
         joint_states             sensor_msgs/JointState of tendon_<j>: position = encoder length,
                                  velocity = motor velocity (optional; the controllers need it),
                                  effort = tension (N; the rod estimator needs it)
    out  configuration/estimated  sensor_msgs/JointState alpha_i, beta_i: FK of the IMUs
         configuration/desired    sensor_msgs/JointState alpha_i, beta_i: IK of the target
         tip/estimated, tip/desired  geometry_msgs/PoseStamped (with the rod estimator: moved by
                                  its tip's offset from the PCC model's)
         tip/estimated/covariance geometry_msgs/PoseWithCovarianceStamped (estimator ekf or rod)
         tip/force/estimated      geometry_msgs/WrenchStamped: the rod estimator's tip force, 50 Hz
         tendons/desired          sensor_msgs/JointState tendon_<j>: position = the desired
                                  configuration's tendon lengths, velocity = the controller's command
         shape                    visualization_msgs/MarkerArray of the estimated shape, 10 Hz
         /diagnostics             diagnostic_msgs/DiagnosticArray: bad and stale messages, IK and
                                  FK failures, solve times; 1 Hz, and at once on a new problem

A bad message (NaN, a non-unit quaternion, an unknown frame, an unreachable target) is reported on
/diagnostics and dropped; the last good outputs stay. No message stops the node.

`RobotSimNode` (node ``pcckit_sim``) is the robot of `pcckit simulate` on the graph: a PCC or
Cosserat-rod plant stepped at the model's control rate, publishing ``imu_<i>``, ``tip/true`` and
``joint_states`` (the tensions with their load cells' noise as effort) and moving its motors as
``tendons/desired`` commands; on a rod plant, optionally under simulate's tip load (published on
``tip/force/true``).
"""

from __future__ import annotations

import math
import threading
import time
from array import array
from dataclasses import dataclass

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import (Point, PointStamped, Pose, PoseStamped, PoseWithCovarianceStamped, Quaternion, Vector3,
                               WrenchStamped)
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from pcckit.io.record import shape_markers
from pcckit.geometry import quaternion_to_rotation, roll_pitch_rates, rotation_to_quaternion, to_alpha_beta
from pcckit.model import RobotModel
from pcckit.native.clib import load
from pcckit.ros2.cdr import CdrTemplate
from pcckit.ros2.convert import (BadMessage, configuration_names, finite, imu_orientation, imu_roll_pitch, read_imu,
                                 tendon_names, unit_quaternion)
from pcckit.sim.control import CONTROLLERS, LoopController

NAMESPACE = "/pcckit"
BACKENDS = ("c", "python")
#: FK alone, the FK filter on it, the shape's EKF, FK corrected by the rod-model estimator
ESTIMATORS = ("fk", "fkf", "ekf", "rod")
#: an IMU whose last reading is older than this (s) is stale: FK waits for it, and /diagnostics says so
STALE_AFTER = 0.1
SHAPE_PERIOD = 0.1  # s
#: IMU sets closer together than this (s) are a stream: the periodic outputs wait for the slack
#: after a set's answer (at most this long)
STREAMING = 0.02
DIAGNOSTICS_PERIOD = 1.0  # s
ARC_POINTS = 8
#: the simulated robot runs at most this many late periods in a row before it takes its commands
CATCH_UP = 5
#: further behind the wall clock than this (s), the simulated robot counts a stall and starts afresh
FALL_BEHIND = 0.05
#: a target not followed by another for this long (s) is held still: its rates run down
HOLD_AFTER = 0.005


@dataclass(frozen=True)
class Settings:
    """The node's parameters, checked (`check`): the model, the controller (none, qp, pid), the
    control rate (Hz), the frame of every output, the solvers' backend."""

    model: RobotModel
    controller: str = "qp"
    rate: float = 0.0  # 0: the model's control rate
    frame_id: str = "base"
    backend: str = "c"
    estimator: str = "fk"

    def check(self) -> Settings:
        if self.controller not in ("none",) + CONTROLLERS:
            raise ValueError(f"parameter controller: {self.controller!r} is not one of none, {', '.join(CONTROLLERS)}")
        if self.backend not in BACKENDS:
            raise ValueError(f"parameter backend: {self.backend!r} is not one of {', '.join(BACKENDS)}")
        if self.estimator not in ESTIMATORS:
            raise ValueError(f"parameter estimator: {self.estimator!r} is not one of {', '.join(ESTIMATORS)}")
        if self.estimator == "rod" and not (self.model.has_mechanics and float(np.linalg.norm(self.model.gravity)) > 0):
            raise ValueError(f"parameter estimator: rod needs a [mechanics] table and gravity in the model file "
                             f"({self.model.source})")
        rate = self.rate or 1.0 / self.model.plant.time_step
        if not (isinstance(rate, (int, float)) and math.isfinite(rate) and 1.0 <= rate <= 10000.0):
            raise ValueError(f"parameter rate: {self.rate!r} Hz is not between 1 and 10000")
        if not self.frame_id or not all(c.isalnum() or c in "_/" for c in self.frame_id):
            raise ValueError(f"parameter frame_id: {self.frame_id!r} is not a frame name (letters, digits, _ and /)")
        return Settings(self.model, self.controller, float(rate), self.frame_id, self.backend, self.estimator)


def _now() -> tuple[int, int]:
    """Now as a header stamp's (sec, nanosec), on the system clock (the nodes' clock: they take no
    simulated time)."""
    ns = time.time_ns()
    return ns // 1_000_000_000, ns % 1_000_000_000


def _stamp(node: Node) -> Time:
    """Now as a builtin_interfaces/Time (`_now`)."""
    sec, nanosec = _now()
    return Time(sec=sec, nanosec=nanosec)


class _Out:
    """A publisher of messages of one layout: each publish refills the message's serialized bytes
    (`pcckit.ros2.cdr`; a message object built and converted per publish costs 0.1 to 2 ms);
    ``wanted`` when someone subscribes (outputs nobody takes are neither computed nor published:
    at 1 kHz, each costs tens of microseconds)."""

    def __init__(self, publisher, frame_id: str):
        self.publisher, self.frame_id = publisher, frame_id
        self._templates: dict = {}

    @property
    def wanted(self) -> bool:
        return self.publisher.get_subscription_count() > 0

    def _send(self, layout, values: np.ndarray, stamp: tuple[int, int]) -> None:
        """Publish ``self.message(layout, values, stamp)``, as bytes refilled from its template."""
        template = self._templates.get(layout)
        if template is None:
            template = self._templates[layout] = CdrTemplate(
                lambda v, s: self.message(layout, v, s), values.size, serialize_message)
        self.publisher.publish(template.fill(values, stamp))

    def message(self, layout, values, stamp):  # pragma: no cover - each output has its own
        raise NotImplementedError

    def _header(self, msg, stamp) -> None:
        msg.header.frame_id = self.frame_id
        msg.header.stamp = Time(sec=stamp[0], nanosec=stamp[1])


class PoseOut(_Out):
    """A PoseStamped output."""

    def message(self, layout, v, stamp) -> PoseStamped:
        msg = PoseStamped()
        self._header(msg, stamp)
        msg.pose = Pose(position=Point(x=v[0], y=v[1], z=v[2]), orientation=Quaternion(w=v[3], x=v[4], y=v[5], z=v[6]))
        return msg

    def publish(self, stamp: tuple[int, int], p, R) -> None:
        self._send(None, np.concatenate([np.asarray(p, float).ravel(), rotation_to_quaternion(R)]), stamp)


class PointOut(_Out):
    """A PointStamped output."""

    def message(self, layout, v, stamp) -> PointStamped:
        msg = PointStamped()
        self._header(msg, stamp)
        msg.point = Point(x=v[0], y=v[1], z=v[2])
        return msg

    def publish(self, stamp: tuple[int, int], p) -> None:
        self._send(None, np.asarray(p, float).ravel(), stamp)


class PoseCovarianceOut(_Out):
    """A PoseWithCovarianceStamped output (the covariance 6 x 6: position, then rotation about the
    frame's axes)."""

    def message(self, layout, v, stamp) -> PoseWithCovarianceStamped:
        msg = PoseWithCovarianceStamped()
        self._header(msg, stamp)
        msg.pose.pose = Pose(position=Point(x=v[0], y=v[1], z=v[2]),
                             orientation=Quaternion(w=v[3], x=v[4], y=v[5], z=v[6]))
        msg.pose.covariance = [float(x) for x in v[7:43]]
        return msg

    def publish(self, stamp: tuple[int, int], p, R, covariance) -> None:
        self._send(None, np.concatenate([np.asarray(p, float).ravel(), rotation_to_quaternion(R),
                                         np.asarray(covariance, float).ravel()]), stamp)


class JointsOut(_Out):
    """A JointState output (its names fixed): positions, and velocities and efforts when given."""

    def __init__(self, publisher, frame_id: str, names):
        super().__init__(publisher, frame_id)
        self.names = list(names)

    def message(self, layout, v, stamp) -> JointState:
        msg = JointState()
        self._header(msg, stamp)
        msg.name = self.names
        n, k = len(self.names), 1
        msg.position = array("d", v[:n])
        for field, given in zip(("velocity", "effort"), layout):
            if given:
                setattr(msg, field, array("d", v[k * n:(k + 1) * n]))
                k += 1
        return msg

    def publish(self, stamp: tuple[int, int], position, velocity=None, effort=None) -> None:
        parts = [np.asarray(v, float).ravel() for v in (position, velocity, effort) if v is not None]
        n = len(self.names)
        if any(v.size != n for v in parts):
            raise ValueError(f"joint state of {n} joints given {[v.size for v in parts]} values")
        self._send((velocity is not None, effort is not None), np.concatenate(parts), stamp)


class WrenchOut(_Out):
    """A WrenchStamped output: force and torque (N, N m), in the output frame."""

    def message(self, layout, v, stamp) -> WrenchStamped:
        msg = WrenchStamped()
        self._header(msg, stamp)
        msg.wrench.force = Vector3(x=v[0], y=v[1], z=v[2])
        msg.wrench.torque = Vector3(x=v[3], y=v[4], z=v[5])
        return msg

    def publish(self, stamp: tuple[int, int], force, torque=(0.0, 0.0, 0.0)) -> None:
        self._send(None, np.concatenate([np.asarray(force, float).ravel(), np.asarray(torque, float).ravel()]), stamp)


class ImuOut(_Out):
    """A sensor_msgs/Imu output: orientation (x, y, z, w), angular velocity, linear acceleration;
    the covariances fixed."""

    def __init__(self, publisher, frame_id: str, orientation_covariance):
        super().__init__(publisher, frame_id)
        self.orientation_covariance = [float(c) for c in orientation_covariance]

    def message(self, layout, v, stamp) -> Imu:
        msg = Imu()
        self._header(msg, stamp)
        msg.orientation = Quaternion(x=v[0], y=v[1], z=v[2], w=v[3])
        msg.orientation_covariance = self.orientation_covariance
        msg.angular_velocity = Vector3(x=v[4], y=v[5], z=v[6])
        msg.linear_acceleration = Vector3(x=v[7], y=v[8], z=v[9])
        return msg

    def publish(self, stamp: tuple[int, int], orientation, angular_velocity, linear_acceleration) -> None:
        self._send(None, np.concatenate([orientation, angular_velocity, linear_acceleration]).astype(float), stamp)


class ShapeOut(_Out):
    """The shape's MarkerArray (`pcckit.io.record.shape_markers`): each marker's pose, and the
    backbone's points; ids, types, scales and colours are its layout."""

    def message(self, layout, v, stamp) -> MarkerArray:
        arr, k = MarkerArray(), 0
        for mid, mtype, scale, color, n_points in layout:
            m = Marker()
            self._header(m, stamp)
            m.ns, m.id, m.type, m.action = "pcckit", mid, getattr(Marker, mtype), Marker.ADD
            m.pose = Pose(position=Point(x=v[k], y=v[k + 1], z=v[k + 2]),
                          orientation=Quaternion(w=v[k + 3], x=v[k + 4], y=v[k + 5], z=v[k + 6]))
            m.scale = Vector3(x=scale[0], y=scale[1], z=scale[2])
            m.color = ColorRGBA(r=color[0], g=color[1], b=color[2], a=1.0)
            k += 7
            m.points = [Point(x=v[k + 3 * j], y=v[k + 3 * j + 1], z=v[k + 3 * j + 2]) for j in range(n_points)]
            k += 3 * n_points
            arr.markers.append(m)
        return arr

    def publish(self, stamp: tuple[int, int], markers) -> None:
        layout = tuple((mk["id"], mk["type"], tuple(mk["scale"]), tuple(mk["color"]), len(mk["points"]))
                       for mk in markers)
        values = np.concatenate([np.r_[mk["position"], mk["quaternion"], np.ravel(mk["points"])] for mk in markers])
        self._send(layout, values, stamp)


class KinematicsNode(Node):
    """FK of the IMUs, IK of the target, the controller at the control rate (module docstring)."""

    def __init__(self, settings: Settings):
        super().__init__("pcckit", namespace=NAMESPACE)
        self.settings = s = settings
        m = self.model = s.model
        self.n, self.M = m.n_sections, m.n_tendons
        self.lib = load(m, "double")
        self.ik_settings = self.lib._settings(0, max_restarts=12)
        self.lock = threading.Lock()
        self.names, self.tendons = configuration_names(self.n), tendon_names(self.M)
        self.imu = np.full(2 * self.n, np.nan)  # the last good roll, pitch of every IMU
        self.accel, self.gyro = np.zeros((self.n, 3)), np.zeros((self.n, 3))  # and its raw samples
        self.ekf = self.fkf = None
        if s.estimator == "fkf":  # the firmware's filter on FK's solutions (the C runtime's, or Python's)
            from pcckit.solvers.fk_filter import CFKFilter, FKFilter

            self.fkf = CFKFilter(m) if s.backend == "c" else FKFilter(m)
        if s.estimator == "ekf":  # the C runtime's filter (or the Python one with the python backend)
            from pcckit.solvers.estimate import CEstimator, Estimator

            self.ekf = CEstimator(m) if s.backend == "c" else Estimator(m)
            self.ekf_homed = False
        self.imu_rate = np.zeros(2 * self.n)
        self.imu_time = np.full(self.n, -math.inf)  # when each arrived (monotonic s)
        self.fresh = np.zeros(self.n, bool)  # arrived since the last FK
        self.u_c = None  # the last good estimate
        self.u_d = np.zeros(m.n_config)  # the last good desired configuration (straight until a target)
        self.p_d = None
        self._target_time, self._target_arrival = None, -math.inf  # the last target's stamp (s), arrival
        self.encoder, self.motor_velocity = None, np.zeros(self.M)
        self.problems: dict[str, str] = {}  # what -> the last problem, until the next diagnostics
        self.counts = {"bad_messages": 0, "fk_failures": 0, "ik_failures": 0, "ik_nearest": 0, "fk_solves": 0,
                       "ik_solves": 0}
        self.times = {"fk": 0.0, "ik": 0.0}  # the last solve's wall time, s
        self._last_urgent = -math.inf
        # the controller's side of a period, as simulate's loop has it (the feedforward, the homing)
        self.control = LoopController(m, self.lib, s.controller)
        fid = s.frame_id
        self.out = {
            "estimated": JointsOut(self.create_publisher(JointState, "configuration/estimated", 10), fid, self.names),
            "desired": JointsOut(self.create_publisher(JointState, "configuration/desired", 10), fid, self.names),
            "tip_estimated": PoseOut(self.create_publisher(PoseStamped, "tip/estimated", 10), fid),
            "tip_desired": PoseOut(self.create_publisher(PoseStamped, "tip/desired", 10), fid),
            "tendons": JointsOut(self.create_publisher(JointState, "tendons/desired", 10), fid, self.tendons),
            "shape": ShapeOut(self.create_publisher(MarkerArray, "shape", 10), fid),
        }
        if self.ekf is not None or s.estimator == "rod":
            self.out["tip_covariance"] = PoseCovarianceOut(
                self.create_publisher(PoseWithCovarianceStamped, "tip/estimated/covariance", 10), fid)
        # the rod-model estimator (estimator rod): FK every IMU set, and at ROD_RATE the rod model's tip
        # and tip force from the accelerometers, the encoders and the tensions (joint_states effort)
        # on a thread of its own; the tips and the IK's target are moved by its tip's offset from the
        # PCC model's tip, as simulate --estimator rod moves them
        self.rod, self.tip_offset, self.tensions, self.goal = None, np.zeros(3), None, None
        if s.estimator == "rod":
            from pcckit.sim.simulate import ROD_RATE
            from pcckit.solvers.rod_estimate import rod_estimator
            from pcckit.symbolic.rod_estimation import RodEstimatorSettings

            self.rod = RodWorker(rod_estimator(m, RodEstimatorSettings.for_model(m), measure_tensions=True,
                                               backend=s.backend))
            self.rod_homed, self._rod_last, self.rod_estimate = False, -math.inf, None
            self.counts.update({"rod_updates": 0, "rod_failures": 0, "rod_not_converged": 0})
            self.times["rod"] = 0.0
            self.out["force"] = WrenchOut(self.create_publisher(WrenchStamped, "tip/force/estimated", 10), fid)
        self.pub = {
            "diagnostics": self.create_publisher(DiagnosticArray, "/diagnostics", 10),
        }
        for i in range(self.n):
            # taken raw: the few numbers FK needs are read from the CDR bytes (rclpy's own
            # deserialization of an Imu costs about 60 us, three times a set)
            self.create_subscription(Imu, f"imu_{i + 1}", lambda buf, i=i: self._guarded(self._on_imu, buf, i),
                                     qos_profile_sensor_data, raw=True)
        self.create_subscription(PoseStamped, "target", lambda msg: self._guarded(self._on_pose_target, msg), 10)
        self.create_subscription(PointStamped, "target/position",
                                 lambda msg: self._guarded(self._on_position_target, msg), 10)
        self.create_subscription(JointState, "joint_states", lambda msg: self._guarded(self._on_joints, msg), 10)
        # the controller steps once per joint_states message of the motors (their encoders and
        # velocities are its input), at most at `rate`; without them, tendons/desired carries the
        # desired lengths at `rate`
        # with controller none the desired lengths change only with the target: without motor
        # states they are published with each desired configuration and at the shape's rate (a
        # 1 kHz timer of constant lengths would load the node for nothing)
        self._last_control = -math.inf
        idle_period = SHAPE_PERIOD if s.controller == "none" else 1.0 / s.rate
        # the periodic outputs that no control period waits for (the shape, the diagnostics, the rod
        # estimator's tick, and with controller none the lengths' republication) run in the slack
        # after an IMU set's estimate, one a set, while the IMUs stream: never between a set's
        # arrival and its answer. While they stream, the sets are the outputs' clock (an output is
        # due a period after it last ran), so a loaded executor that is late with its timers does
        # not slow them; the timers keep them going when no set comes
        self._last_set = -math.inf  # when the last IMU set was answered (monotonic s)
        self._background_work = {"shape": (SHAPE_PERIOD, self._shape),
                                 "diagnostics": (DIAGNOSTICS_PERIOD, self._diagnostics)}
        if s.controller == "none":
            self._background_work["idle"] = (idle_period, self._idle_tick)
        else:
            self.create_timer(idle_period, lambda: self._guarded(self._idle_tick))
        if self.rod is not None:
            self._background_work["rod"] = (1.0 / ROD_RATE, self._rod_tick)
        self._last_run = dict.fromkeys(self._background_work, -math.inf)  # output -> monotonic s
        for name, (period, _) in self._background_work.items():
            self.create_timer(period, lambda name=name: self._guarded(self._background, name))
        shape_markers(m, np.zeros(m.n_config), ARC_POINTS)  # its CasADi function built now, not at the first set

    # ---- input ------------------------------------------------------------------------------

    def _guarded(self, fn, *args):
        """Run a callback; any failure is a problem on /diagnostics, never the node's end."""
        try:
            with self.lock:
                fn(*args)
        except BadMessage as exc:
            self._problem(getattr(exc, "source", "input"), str(exc))
        except Exception as exc:  # noqa: BLE001 - the node never dies on a message
            self._problem("internal", f"{type(exc).__name__}: {exc}")

    def _problem(self, what: str, message: str) -> None:
        self.counts["bad_messages"] += what not in ("fk", "ik", "rod", "internal")
        new = what not in self.problems
        self.problems[what] = message
        if new and time.monotonic() - self._last_urgent > 0.1:  # a new kind of problem: said at once
            self._last_urgent = time.monotonic()
            self._diagnostics(clear=False)

    def _frame(self, msg, expected: tuple[str, ...], source: str) -> None:
        if msg.header.frame_id not in expected:
            err = BadMessage(f"frame_id {msg.header.frame_id!r} is not {' or '.join(map(repr, expected))}")
            err.source = source
            raise err

    def _on_imu(self, buffer: bytes, i: int) -> None:
        source = f"imu_{i + 1}"
        # a bad reading withdraws this IMU's earlier one from the set: FK waits for a good reading
        self.fresh[i] = False
        try:
            frame_id, o, cov0, w, a = read_imu(buffer, lambda b: deserialize_message(b, Imu))
            if frame_id not in (f"imu_{i + 1}", f"disk_{i + 1}"):
                raise BadMessage(f"frame_id {frame_id!r} is not 'imu_{i + 1}' or 'disk_{i + 1}'")
            roll, pitch = imu_roll_pitch(o, cov0, a)
            if not (math.isfinite(w[0]) and math.isfinite(w[1]) and math.isfinite(w[2])):
                raise BadMessage("angular_velocity is not finite")
            if self.ekf is not None:  # the EKF reads the accelerometer itself
                finite(a, "linear_acceleration")
        except BadMessage as exc:
            exc.source = source
            raise
        self.imu[2 * i], self.imu[2 * i + 1] = roll, pitch
        self.accel[i] = a
        self.gyro[i] = w
        # the gyroscope's body angular velocity as roll and pitch rates (what the PID takes)
        self.imu_rate[2 * i], self.imu_rate[2 * i + 1] = roll_pitch_rates(roll, pitch, w)
        self.imu_time[i] = time.monotonic()
        self.fresh[i] = True
        if self.fresh.all():
            self.fresh[:] = False
            self._estimate()
            self._last_set = now = time.monotonic()
            # the output most overdue, if one is: one a set
            name = min(self._last_run, key=lambda k: self._last_run[k] + self._background_work[k][0])
            if now - self._last_run[name] >= self._background_work[name][0]:
                self._run_background(name, now)

    def _background(self, name: str) -> None:
        """A periodic output at its timer: left to the IMU sets while they stream (one came within
        STREAMING), done now otherwise, unless the sets ran it less than half a period ago."""
        now = time.monotonic()
        if now - self._last_set < STREAMING or now - self._last_run[name] < 0.5 * self._background_work[name][0]:
            return
        self._run_background(name, now)

    def _run_background(self, name: str, now: float) -> None:
        self._last_run[name] = now
        self._background_work[name][1]()

    def _estimate(self) -> None:
        if self.ekf is not None:
            self._filter()
            return
        t0 = time.perf_counter()
        if self.settings.backend == "c":
            st, u = self.lib.fk_raw(self.imu)
        else:
            from pcckit.solvers.fk import solve_fk

            sol = solve_fk(self.model, self.imu)
            st, u = (0 if sol.converged else 1), sol.u
        if self.fkf is not None:  # its tick: FK's solution, or a prediction when FK did not converge
            u = self.fkf.update_fk(u if st == 0 else None).u
        self.times["fk"] = time.perf_counter() - t0
        self.counts["fk_solves"] += 1
        if st != 0:
            self.counts["fk_failures"] += 1
            self._problem("fk", f"FK did not converge on the readings (status {st}); the last estimate stays")
            return
        self.u_c = u
        self._publish_configuration("estimated", "tip_estimated", u)

    def _filter(self) -> None:
        """One EKF period on the IMU set and the last motor state (homed at the first: the robot
        straight, at rest and pretensioned)."""
        if self.encoder is None:
            self._problem("fk", "the EKF waits for the motors' joint_states (its encoders' zero is set at the first)")
            return
        if not self.ekf_homed:
            self.ekf.home(np.zeros(self.model.n_config), self.encoder)
            self.ekf_homed = True
        t0 = time.perf_counter()
        est = self.ekf.step(self.accel, self.gyro, self.encoder)
        self.times["fk"] = time.perf_counter() - t0
        self.counts["fk_solves"] += 1
        if not est.converged:
            self.counts["fk_failures"] += 1
            self._problem("fk", f"the EKF's update stopped at its iteration limit ({est.iterations}); its estimate is "
                                "the last iterate")
        self.u_c = est.u
        self._publish_configuration("estimated", "tip_estimated", est.u)
        if self.out["tip_covariance"].wanted:
            self.out["tip_covariance"].publish(_now(), est.tip_position, self.lib.maps(est.u)[1],
                                               est.tip_pose_covariance)

    def _on_pose_target(self, msg: PoseStamped) -> None:
        self._frame(msg, (self.settings.frame_id,), "target")
        p, o = msg.pose.position, msg.pose.orientation
        try:
            pos = finite((p.x, p.y, p.z), "target position")
            R = quaternion_to_rotation(unit_quaternion(o.w, o.x, o.y, o.z, "target orientation"))
        except BadMessage as exc:
            exc.source = "target"
            raise
        self._solve_target(pos, R, msg.header.stamp)

    def _on_position_target(self, msg: PointStamped) -> None:
        self._frame(msg, (self.settings.frame_id,), "target")
        try:
            pos = finite((msg.point.x, msg.point.y, msg.point.z), "target position")
        except BadMessage as exc:
            exc.source = "target"
            raise
        self._solve_target(pos, None, msg.header.stamp)

    def _solve_target(self, p, R, stamp: Time) -> None:
        self.goal = (np.asarray(p, float), R)
        if self._solve_goal():
            self._desire(stamp)
            if self.settings.controller == "none":
                self._idle_tick()

    def _solve_goal(self) -> bool:
        """IK for the last target, moved by the rod estimate's tip offset (zero without it): the desired
        configuration and its tip published; False (a problem said) when IK found none."""
        p, R = self.goal
        target = p - self.tip_offset  # where the PCC model must put its tip
        t0 = time.perf_counter()
        if self.settings.backend == "c":
            st, u, _ = self.lib.ik_raw(target, R, self.u_d, self.ik_settings)
        else:
            from pcckit.solvers.ik import Target, solve_ik

            sol = solve_ik(self.model, Target(target, R), start=self.u_d)
            st, u = {"solved": 0, "nearest": 2}.get(sol.status, 1), sol.u
        self.times["ik"] = time.perf_counter() - t0
        self.counts["ik_solves"] += 1
        if st not in (0, 2):  # failed, or an error: the last desired configuration stays
            self.counts["ik_failures"] += 1
            self._problem("ik", f"IK found no configuration for the target at {np.round(p, 6).tolist()} "
                                f"(status {st}); the last desired configuration stays")
            return False
        if st == 2:
            self.counts["ik_nearest"] += 1
            self._problem("ik", f"the target at {np.round(p, 6).tolist()} is out of reach: the nearest reachable "
                                "pose is desired")
        self.u_d, self.p_d = u, target
        self._publish_configuration("desired", "tip_desired", u)
        return True

    def _on_joints(self, msg: JointState) -> None:
        index = {name: k for k, name in enumerate(msg.name)}
        if not all(t in index for t in self.tendons):
            err = BadMessage(f"joint_states names {list(msg.name)[:4]}... lack {self.tendons[0]}..{self.tendons[-1]}")
            err.source = "joint_states"
            raise err
        k = [index[t] for t in self.tendons]
        try:
            enc = finite([msg.position[j] for j in k], "joint_states position")
            vel = finite([msg.velocity[j] for j in k], "joint_states velocity") if len(msg.velocity) else None
            eff = finite([msg.effort[j] for j in k], "joint_states effort") if len(msg.effort) else None
        except (BadMessage, IndexError) as exc:
            err = BadMessage(str(exc) if isinstance(exc, BadMessage) else
                             "joint_states has fewer positions, velocities or efforts than names")
            err.source = "joint_states"
            raise err from None
        self.encoder = enc
        if vel is not None:
            self.motor_velocity = vel
        if eff is not None:  # the tendons' tensions (N): the rod estimator's readings
            self.tensions = eff
        now = time.monotonic()
        if now - self._last_control >= 0.999 / self.settings.rate:
            self._last_control = now
            self._control()

    def _idle_tick(self) -> None:
        if time.monotonic() - self._last_control > 0.1:  # no motor states: the desired lengths alone
            self._control()

    # ---- output ------------------------------------------------------------------------------

    def _publish_configuration(self, configuration: str, tip: str, u) -> None:
        """A configuration (as alpha, beta per section) and its tip pose, to whoever takes them."""
        stamp = _now()
        if self.out[configuration].wanted:
            self.out[configuration].publish(stamp, to_alpha_beta(u).ravel())
        if self.out[tip].wanted:
            p, R, _ = self.lib.maps(u)
            self.out[tip].publish(stamp, p + self.tip_offset, R)  # the rod estimate's correction (or none)

    def _desire(self, stamp: Time) -> None:
        """The new target to the controller, its rates taken over the time since the last one: by
        the targets' own stamps (the spacing they were sent with, whatever the transport did to
        it), or by their arrival when they carry none; never over less than a control period."""
        now = time.monotonic()
        t = stamp.sec + 1e-9 * stamp.nanosec if (stamp.sec or stamp.nanosec) else now
        last, self._target_time, self._target_arrival = self._target_time, t, now
        if last is not None and t <= last:  # a repeated or older stamp: no time has passed
            return
        dt = math.inf if last is None else max(t - last, 1.0 / self.settings.rate)
        self.control.desire(self.p_d, self.u_d, dt)

    def _control(self) -> None:
        """One control period: its command from the estimate, the IMUs and the motors towards the
        last target (rates and the feedforward from `_desire`); zeros until there is a target, an
        estimate with fresh IMUs and (QP) the encoders. A target held still (none new for
        HOLD_AFTER) has its rates run down, period by period, as simulate's loop does."""
        control, cmd = self.control, np.zeros(self.M)
        if self.p_d is not None:
            if time.monotonic() - self._target_arrival > HOLD_AFTER:
                control.desire(self.p_d, self.u_d, 1.0 / self.settings.rate)
            measured = self.u_c is not None and not self._stale()
            if measured and (self.encoder is not None or self.settings.controller in ("none", "pid")):
                cmd = control.command(self.u_c, self.imu, self.imu_rate, self.encoder, self.motor_velocity)
        self.out["tendons"].publish(_now(), self.lib.maps(control.u_d)[2], cmd)

    def _rod_tick(self) -> None:
        """The rod estimator at ROD_RATE: its last result taken (the offset, the force, the tip's
        covariance, the target solved again with the new offset), then the latest readings handed
        to its thread. It homes at its first readings (the robot straight, at rest, pretensioned
        and unloaded, as the EKF homes)."""
        result = self.rod.take()
        if result is not None:
            self._rod_result(*result)
        if self.encoder is None or self.tensions is None or self.u_c is None or self._stale():
            self._problem("rod", "the rod estimator waits for fresh IMUs and joint_states with efforts "
                                 "(the tendons' tensions)")
            return
        now = time.monotonic()
        if not self.rod_homed:
            self.rod.estimator.home(self.encoder)  # the thread is idle: nothing was handed to it yet
            self.rod_homed, self._rod_last = True, now
        dt = min(max(now - self._rod_last, 1e-3), 1.0)
        self._rod_last = now
        self.rod.submit(self.accel.copy(), self.encoder.copy(), self.tensions.copy(), dt, self.u_c.copy())

    def _rod_result(self, est, u_c, error, seconds) -> None:
        self.times["rod"] = seconds
        self.counts["rod_updates"] += 1
        if error is not None or est.status == "failed":
            self.counts["rod_failures"] += 1
            self._problem("rod", error or "the rod estimator found no equilibrium for the readings; the last "
                                          "offset stays")
            return
        if not est.converged:
            self.counts["rod_not_converged"] += 1
        p_c, R_c, _ = self.lib.maps(u_c)
        self.tip_offset, self.rod_estimate = est.tip_position - p_c, est
        stamp = _now()
        if self.out["force"].wanted:
            self.out["force"].publish(stamp, est.tip_force)
        if self.out["tip_covariance"].wanted and np.all(np.isfinite(est.tip_covariance)):
            cov = np.diag(np.r_[np.zeros(3), np.full(3, 1e6)])  # the orientation is not estimated (as the IMUs' yaw)
            cov[:3, :3] = est.tip_covariance
            self.out["tip_covariance"].publish(stamp, est.tip_position, R_c, cov)
        if self.goal is not None:  # the held target, moved by the new offset
            self._solve_goal()

    def _stale(self) -> bool:
        return bool(np.any(time.monotonic() - self.imu_time > STALE_AFTER))

    def _shape(self) -> None:
        if self.u_c is not None and self.out["shape"].wanted:
            self.out["shape"].publish(_now(), shape_markers(self.model, self.u_c, ARC_POINTS))

    def _diagnostics(self, clear: bool = True) -> None:
        now = time.monotonic()
        statuses = []
        for i in range(self.n):
            age = now - self.imu_time[i]
            problem = self.problems.get(f"imu_{i + 1}")
            level = DiagnosticStatus.ERROR if problem else (DiagnosticStatus.WARN if age > STALE_AFTER else
                                                            DiagnosticStatus.OK)
            text = problem or ("no reading yet" if age == math.inf else
                               f"stale: last reading {age:.3f} s ago" if age > STALE_AFTER else "ok")
            statuses.append(self._status(f"pcckit: imu_{i + 1}", level, text, {"age_s": age}))
        for what in ("fk", "ik", "target", "joint_states", "internal"):
            problem = self.problems.get(what)
            key = what if what in ("fk", "ik") else None
            values = {f"{key}_solves": self.counts[f"{key}_solves"], f"{key}_failures": self.counts[f"{key}_failures"],
                      f"{key}_time_s": self.times[key]} if key else {}
            statuses.append(self._status(f"pcckit: {what}", DiagnosticStatus.WARN if problem else DiagnosticStatus.OK,
                                         problem or "ok", values))
        if self.rod is not None:
            problem, est = self.problems.get("rod"), self.rod_estimate
            values = {k: self.counts[k] for k in ("rod_updates", "rod_failures", "rod_not_converged")}
            values["rod_time_s"] = self.times["rod"]
            if est is not None:
                values.update({f"force_{a}_n": float(v) for a, v in zip("xyz", est.tip_force)})
            statuses.append(self._status("pcckit: rod", DiagnosticStatus.WARN if problem else DiagnosticStatus.OK,
                                         problem or "ok", values))
        msg = DiagnosticArray()
        msg.header.stamp = _stamp(self)
        msg.status = statuses
        self.pub["diagnostics"].publish(msg)
        if clear:
            self.problems.clear()

    def _status(self, name, level, message, values) -> DiagnosticStatus:
        st = DiagnosticStatus()
        st.level, st.name, st.message, st.hardware_id = level, name, message, self.model.name
        st.values = [KeyValue(key=k, value=f"{v:.6g}" if isinstance(v, float) else str(v)) for k, v in values.items()]
        return st

    def close(self) -> None:
        if self.rod is not None:
            self.rod.close()
        self.control.close()


class RodWorker:
    """The rod estimator's updates on a thread of their own. The C update releases the interpreter
    (a ctypes call), so it runs beside the executor, on the other core, and never holds up an IMU
    set's answer: `submit` hands it the latest readings (newer ones replace any not yet begun),
    `take` gives the last result, (estimate, the FK configuration handed with the readings, an
    error's one line or None, the update's wall time)."""

    def __init__(self, estimator):
        self.estimator = estimator
        self._cv = threading.Condition()
        self._job = self._result = None
        self._stop = False
        self.thread = threading.Thread(target=self._run, name="pcckit-rod", daemon=True)
        self.thread.start()

    def submit(self, accel, encoders, tensions, dt: float, u_c) -> None:
        with self._cv:
            self._job = (accel, encoders, tensions, dt, u_c)
            self._cv.notify()

    def take(self):
        with self._cv:
            result, self._result = self._result, None
            return result

    def _run(self) -> None:
        from pcckit.results import InputError

        while True:
            with self._cv:
                while self._job is None and not self._stop:
                    self._cv.wait()
                if self._stop:
                    return
                (accel, encoders, tensions, dt, u_c), self._job = self._job, None
            t0, est, error = time.perf_counter(), None, None
            try:
                est = self.estimator.step(accel, encoders, tensions, dt=dt)
            except InputError as exc:
                error = str(exc)
            except Exception as exc:  # noqa: BLE001 - said on /diagnostics, never the thread's end
                error = f"rod estimator: {type(exc).__name__}: {exc}"
            with self._cv:
                self._result = (est, u_c, error, time.perf_counter() - t0)

    def close(self) -> None:
        with self._cv:
            self._stop = True
            self._cv.notify()
        self.thread.join(timeout=5)


class RobotSimNode(Node):
    """The simulated robot (module docstring): the plant at the model's control rate, paced by the
    wall clock (`advance`, between the executor's callbacks); IMUs, joint states and the tip every
    period."""

    def __init__(self, model: RobotModel, plant: str = "pcc", seed: int = 0, frame_id: str = "base",
                 scenario: str | None = None, speed: float | None = None, load_scenario: str | None = None):
        super().__init__("pcckit_sim", namespace=NAMESPACE)
        from pcckit.sim.plant import IMUs, Plant
        from pcckit.sim.rod_plant import RodPlant, tip_load

        self.model, self.frame_id = model, frame_id
        self.plant = Plant(model, seed) if plant == "pcc" else RodPlant(model, plant, seed, 10, None)
        self.imus = IMUs(model, self.plant.dt, "attitude", seed + 1)
        self.lib = load(model, "double")
        self.dt = self.plant.dt
        self.g = float(np.linalg.norm(model.gravity)) or 9.81
        self.command = np.zeros(model.n_tendons)
        self.tendons = tendon_names(model.n_tendons)
        self.steps, self.late, self.longest_stall = 0, 0, 0.0
        yaw_unmeasured = [1e-6, 0.0, 0.0, 0.0, 1e-6, 0.0, 0.0, 0.0, 1e6]  # the orientation covariance
        self.out_imu = [ImuOut(self.create_publisher(Imu, f"imu_{i + 1}", qos_profile_sensor_data), f"imu_{i + 1}",
                               yaw_unmeasured) for i in range(model.n_sections)]
        self.out_tip = PoseOut(self.create_publisher(PoseStamped, "tip/true", 10), frame_id)
        self.out_joints = JointsOut(self.create_publisher(JointState, "joint_states", 10), frame_id, self.tendons)
        self.pcc = plant == "pcc"
        # the tendons' tensions as load cells read them (the model's tension noise), in joint_states' effort
        self.tension_rng, self.tension_noise = np.random.default_rng((seed, 29)), model.plant.tension_noise
        self.tensions = np.asarray(self.plant.tensions(), float).ravel()
        # an external tip force on a rod plant (simulate --load)
        self.load = tip_load(load_scenario) if load_scenario else None
        from pcckit.sim.simulate import APPROACH_TIME

        self.approach = APPROACH_TIME
        self.out_force = WrenchOut(self.create_publisher(WrenchStamped, "tip/force/true", 10), frame_id) \
            if self.load else None
        self.out_target = PointOut(self.create_publisher(PointStamped, "target/position", 10), frame_id) \
            if scenario else None
        self.create_subscription(JointState, "tendons/desired", self._on_command, 10)
        self.scenario_start = None  # the period of the first command (the scenario waits for it)
        self.path = None
        if scenario:
            from pcckit.sim.simulate import scenarios, tip_target

            self.path = scenarios(speed)[scenario]
            self._target = tip_target(self.path, self.plant.tip_position())
        self.pub_diagnostics = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._rtf_mark = (time.monotonic(), 0)
        self.create_timer(DIAGNOSTICS_PERIOD, self._diagnostics)
        self.started = self.next_t = time.monotonic()

    def _on_command(self, msg: JointState) -> None:
        if list(msg.name) == self.tendons and len(msg.velocity) == len(self.tendons):
            v = np.asarray(msg.velocity, float)
            if np.all(np.isfinite(v)):
                self.command = v
                if self.scenario_start is None:  # the controller is live: the scenario's clock starts
                    self.scenario_start = self.steps

    def target(self, t: float):
        """The scenario's tip target at t (s), from the plant's home, as `simulate` moves it."""
        return self._target(t)

    def advance(self) -> float:
        """Run the periods that are due by the wall clock (at most CATCH_UP in a row, then the
        commands that arrived meanwhile are taken first); the seconds until the next one is due.
        Called between the executor's callbacks, on its thread: the plant and the callbacks share
        one thread, and never wait for each other's turn at the interpreter."""
        now = time.monotonic()
        if now - self.next_t > FALL_BEHIND:  # a stall (a paused process): do not race to catch up
            self.late += 1
            self.longest_stall = max(self.longest_stall, now - self.next_t)
            self.next_t = now
        for _ in range(CATCH_UP):
            if now < self.next_t:
                break
            self._period()
            self.next_t += self.dt
            now = time.monotonic()
        return max(self.next_t - now, 0.0)

    def _period(self) -> None:
        plant = self.plant
        rods = getattr(plant, "imu_rotations", None)
        rp, _ = self.imus.read(rotations=rods()) if rods else self.imus.read(plant.state.u)
        gyro = self.imus.gyro
        stamp = _now()
        for i, out in enumerate(self.out_imu):
            out.publish(stamp, imu_orientation(float(rp[2 * i]), float(rp[2 * i + 1])), gyro[i],  # body rates
                        self.imus.accel[i])  # the accelerometer, with its noise
        start = self.scenario_start
        if self.out_target is not None:
            self.out_target.publish(stamp, self.target(0.0 if start is None else (self.steps - start) * self.dt))
        if self.load is not None:  # with a scenario, from its path's start (as simulate applies it); else from now
            t = self.steps * self.dt if self.path is None else \
                -1.0 if start is None else (self.steps - start) * self.dt - self.approach
            plant.tip_force = self.load(t) if t >= 0 else np.zeros(3)
            if self.out_force.wanted:
                self.out_force.publish(stamp, plant.tip_force)
        info = plant.step(self.command)
        self.steps += 1
        if self.out_tip.wanted:  # the truth, for whoever scores the loop
            p, R, _ = self.lib.maps(plant.state.u)  # the PCC plant's tip; a rod's is its own
            self.out_tip.publish(stamp, p if self.pcc else plant.tip_position(), R)
        self.tensions = np.asarray(info.tension, float).ravel()
        measured = self.tensions + self.tension_rng.normal(0.0, self.tension_noise, self.tensions.size)
        self.out_joints.publish(stamp, plant.state.encoder, plant.state.motor_velocity, measured)

    def real_time_factor(self) -> float:
        return self.steps * self.dt / max(time.monotonic() - self.started, 1e-9)

    def _diagnostics(self) -> None:
        """The simulated robot's pace: the real-time factor over the last period, and in all."""
        now, steps = time.monotonic(), self.steps
        t0, s0 = self._rtf_mark
        self._rtf_mark = (now, steps)
        recent = (steps - s0) * self.dt / max(now - t0, 1e-9)
        st = DiagnosticStatus()
        st.name, st.hardware_id = "pcckit: simulated robot", self.model.name
        st.level = DiagnosticStatus.OK if recent >= 0.99 else DiagnosticStatus.WARN
        st.message = f"real-time factor {recent:.3f}"
        st.values = [KeyValue(key="real_time_factor", value=f"{recent:.6g}"),
                     KeyValue(key="real_time_factor_overall", value=f"{self.real_time_factor():.6g}"),
                     KeyValue(key="steps", value=str(steps)), KeyValue(key="fell_behind", value=str(self.late)),
                     KeyValue(key="longest_stall_s", value=f"{self.longest_stall:.6g}")]
        msg = DiagnosticArray()
        msg.header.stamp = _stamp(self)
        msg.status = [st]
        self.pub_diagnostics.publish(msg)

    def stop(self) -> None:
        """Nothing runs between calls of `advance`: nothing to stop."""
