"""Runs recorded as MCAP with ROS 2 messages (ros2msg schemas, CDR), stamped with simulated time.

The file opens in Foxglove and plays with ``ros2 bag play`` (chunks LZ4-compressed). Definitions and CDR encoding come
from rosbags' ROS 2 Humble type store; the container is written by the ``mcap`` library.

Topics (frame ``base``: the robot's base frame, metres):

    /pcckit/target                  geometry_msgs/PoseStamped   1 kHz  tip target (orientation: the IK solution's)
    /pcckit/tip/true                geometry_msgs/PoseStamped   1 kHz  the simulated robot's tip
    /pcckit/tip/estimated           geometry_msgs/PoseStamped   100 Hz the tip of the estimated configuration
    /pcckit/tip/estimated/covariance  geometry_msgs/PoseWithCovarianceStamped  100 Hz  with the EKF
                                    (simulate --estimator ekf): the same pose, with the estimator's
                                    covariance (position, then rotation about the base axes); with
                                    the rod estimator (--estimator rod) its tip, the position's
                                    covariance, the rotation's 1e6 (not estimated)
    /pcckit/tip/force/estimated     geometry_msgs/WrenchStamped 100 Hz  --estimator rod: the estimated
                                                                       external tip force (N, base frame)
    /pcckit/tip/force/true          geometry_msgs/WrenchStamped 100 Hz  --load: the force the plant applied
    /pcckit/configuration/desired   sensor_msgs/JointState      100 Hz alpha_i, beta_i from IK
    /pcckit/configuration/estimated sensor_msgs/JointState      100 Hz alpha_i, beta_i from FK (or the EKF)
    /pcckit/configuration/true      sensor_msgs/JointState      100 Hz the simulated robot's (for replay)
    /pcckit/tendons                 sensor_msgs/JointState      100 Hz position: encoder length (m),
                                                                       velocity: motor command (m/s),
                                                                       effort: tension (N)
    /pcckit/imu_<i>                 sensor_msgs/Imu             100 Hz roll and pitch (yaw unobservable:
                                                                       its variance is 1e6), the gyroscope's
                                                                       body angular velocity, gravity
    /tf                             tf2_msgs/TFMessage          50 Hz  base -> disk_<i> (true shape)
    /pcckit/shape                   visualization_msgs/MarkerArray 10 Hz backbone arcs and end disks
"""

from __future__ import annotations

import math
import multiprocessing
import os
import sys
from functools import lru_cache
from pathlib import Path

import numpy as np

from pcckit.geometry import euler_zyx, to_alpha_beta
from pcckit.model import RobotModel
from pcckit.symbolic import model_functions

from pcckit.io.atomic import temp_beside

RATES = {"pose": 1, "state": 10, "tf": 20, "shape": 100}  # record every k-th control period
ARC_POINTS = 8  # backbone points per section in /pcckit/shape
METADATA = "pcckit"  # the MCAP metadata record naming the model


def _typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_HUMBLE)


def _quaternions(R: np.ndarray) -> np.ndarray:
    from pcckit.geometry import rotations_to_quaternions

    return rotations_to_quaternions(R)


def _stamp(T, t: float):
    sec = int(math.floor(t))
    return T["builtin_interfaces/msg/Time"](sec=sec, nanosec=int(round((t - sec) * 1e9)))


def write_mcap(path, model: RobotModel, result) -> dict:
    """Write ``result`` (a SimulationResult recorded with ``record=True``) to ``path``; returns
    the message count per topic."""
    if result.log is None:
        raise ValueError("the run was not recorded (simulate(..., record=True))")
    with McapRecorder(path, model) as rec:
        rec.add(0, result.t, result.desired, result.commands, result.log)
    return rec.counts


class McapRecorder:
    """An MCAP file written period by period: ``add(k0, t, desired, commands, log)`` appends the
    periods k0, k0 + 1, ... (in order, in chunks of any size; the topic rates count from period
    0), ``close()`` finishes the file. ``log`` holds the arrays of ``simulate(record=True)``."""

    def __init__(self, path, model: RobotModel):
        from mcap.writer import CompressionType, IndexType, Writer

        from pcckit.native.clib import load

        self.model, self.path = model, Path(path)
        self.ts = _typestore()
        self.lib = load(model, "double")
        self.fns = model_functions(model)
        self.counts: dict[str, int] = {}
        self.next_period = 0
        self._channels: dict[str, tuple[int, str]] = {}
        # written next to the target and moved onto it when finished: a reader never sees half a file
        fd, self._tmp = temp_beside(self.path)
        self._fh = os.fdopen(fd, "wb")
        self._writer = Writer(self._fh, compression=CompressionType.LZ4,
                              index_types=IndexType.CHUNK | IndexType.METADATA)
        self._writer.start(profile="ros2", library="pcckit")
        # which robot this is a run of (replay checks it against the model it is given)
        self._writer.add_metadata(METADATA, {"model": model.name, "sections": str(model.n_sections),
                                             "tendons": str(model.n_tendons)})

    def __enter__(self):
        return self

    def __exit__(self, kind, *exc):
        if kind is None:
            self.close()
        else:
            self.abort()

    def close(self) -> dict:
        """Finish the file and move it onto ``path``; the message count per topic."""
        if self._fh is not None:
            try:
                self._writer.finish()
                self._fh.close()
                self._fh = None
                os.replace(self._tmp, self.path)
            except BaseException:
                self.abort()
                raise
        return self.counts

    def size(self) -> int:
        """Bytes written so far (the open chunk, up to the writer's chunk size, not counted)."""
        return self._fh.tell() if self._fh is not None else os.path.getsize(self.path)

    def abort(self) -> None:
        """Drop the unfinished file (``path`` is left as it was)."""
        if self._fh is not None:
            self._fh.close()
            self._fh = None
        if os.path.exists(self._tmp):
            os.unlink(self._tmp)

    def _channel(self, topic, typename):
        if topic not in self._channels:
            text, _ = self.ts.generate_msgdef(typename, ros_version=2)
            schema = self._writer.register_schema(name=typename.replace("/msg/", "/"), encoding="ros2msg",
                                                  data=text.encode())
            self._channels[topic] = (self._writer.register_channel(topic=topic, message_encoding="cdr",
                                                                   schema_id=schema), typename)
        return self._channels[topic]

    def _emit(self, topic, typename, msg, t):
        cid, tn = self._channel(topic, typename)
        ns = int(round(t * 1e9))
        self._writer.add_message(channel_id=cid, log_time=ns, data=self.ts.serialize_cdr(msg, tn), publish_time=ns)
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def add(self, k0: int, t, desired, commands, log) -> None:
        """Periods k0 .. k0 + len(t) - 1."""
        if k0 != self.next_period:
            raise ValueError(f"periods must come in order: expected period {self.next_period}, got {k0}")
        model, T, lib, emit = self.model, self.ts.types, self.lib, self._emit
        n, M = model.n_sections, model.n_tendons
        steps = len(t)
        self.next_period += steps
        if steps == 0:
            return

        def poses_of(U):
            p, R, _ = lib.maps_batch(U)
            return p, R

        p_true, R_true = poses_of(log["u_true"])
        p_est, R_est = poses_of(log["u_estimated"])
        _, R_des = poses_of(log["u_desired"])
        q_true, q_est, q_des = (_quaternions(R).tolist() for R in (R_true, R_est, R_des))
        if "tip_estimated" in log:  # the estimator's own tip (the rod estimator's), not its configuration's
            p_est = np.asarray(log["tip_estimated"], float)
        p_true, p_est, p_target = p_true.tolist(), p_est.tolist(), np.asarray(desired).tolist()

        Header, Pose, Point, Quat = (T[k] for k in ("std_msgs/msg/Header", "geometry_msgs/msg/Pose",
                                                    "geometry_msgs/msg/Point", "geometry_msgs/msg/Quaternion"))
        PoseStamped, JointState, Imu, Vector3 = (T[k] for k in ("geometry_msgs/msg/PoseStamped",
                                                                "sensor_msgs/msg/JointState", "sensor_msgs/msg/Imu",
                                                                "geometry_msgs/msg/Vector3"))

        PoseWithCov, PoseCov = (T[k] for k in ("geometry_msgs/msg/PoseWithCovarianceStamped",
                                               "geometry_msgs/msg/PoseWithCovariance"))

        Wrench, WrenchStamped = T["geometry_msgs/msg/Wrench"], T["geometry_msgs/msg/WrenchStamped"]
        zero3 = Vector3(x=0.0, y=0.0, z=0.0)

        def wrench_msg(stamp, f):
            return WrenchStamped(Header(stamp, "base"), Wrench(Vector3(x=float(f[0]), y=float(f[1]), z=float(f[2])),
                                                               zero3))

        def pose_msg(stamp, p, q):
            return PoseStamped(Header(stamp, "base"), Pose(Point(x=p[0], y=p[1], z=p[2]),
                                                           Quat(x=q[1], y=q[2], z=q[3], w=q[0])))

        def due(rate):  # this chunk's local indices of the periods recorded every `rate` periods
            return np.arange((-k0) % rate, steps, rate)

        rec = due(RATES["state"])
        imu = np.asarray(log["imu"])[rec].reshape(len(rec), n, 2)
        imu_q = _quaternions(euler_zyx(imu[..., 0].ravel(), imu[..., 1].ravel(), 0.0)).reshape(len(rec), n, 4)
        names = [f"{c}_{i}" for i in range(1, n + 1) for c in ("alpha", "beta")]
        tendon_names = [f"tendon_{j}" for j in range(1, M + 1)]
        empty = np.zeros(0)
        g_norm = float(np.linalg.norm(model.gravity))  # the specific force's magnitude at rest
        imu_cov = np.diag([model.plant.imu_noise ** 2, model.plant.imu_noise ** 2, 1e6]).ravel()
        tf_steps = due(RATES["tf"])
        disk_p = disk_R = disk_q = None
        if len(tf_steps):
            disk_p, disk_R = self.fns.disk_poses.map(len(tf_steps))(np.asarray(log["u_true"])[tf_steps].T)
            disk_p = np.asarray(disk_p).reshape(3, len(tf_steps), n).transpose(1, 2, 0)        # (K, n, 3)
            disk_R = np.asarray(disk_R).reshape(3, len(tf_steps), n, 3).transpose(1, 2, 0, 3)  # (K, n, 3, 3)
            disk_q = _quaternions(disk_R.reshape(-1, 3, 3)).reshape(len(tf_steps), n, 4)
        state_row, tf_row = 0, 0
        for j in range(steps):
            k = k0 + j
            tk = float(t[j])
            stamp = _stamp(T, tk)
            emit("/pcckit/target", "geometry_msgs/msg/PoseStamped", pose_msg(stamp, p_target[j], q_des[j]), tk)
            emit("/pcckit/tip/true", "geometry_msgs/msg/PoseStamped", pose_msg(stamp, p_true[j], q_true[j]), tk)
            if k % RATES["state"] == 0:
                emit("/pcckit/tip/estimated", "geometry_msgs/msg/PoseStamped", pose_msg(stamp, p_est[j], q_est[j]), tk)
                if "tip_covariance" in log:  # the estimator's covariance of that pose
                    pose = pose_msg(stamp, p_est[j], q_est[j]).pose
                    emit("/pcckit/tip/estimated/covariance", "geometry_msgs/msg/PoseWithCovarianceStamped",
                         PoseWithCov(Header(stamp, "base"), PoseCov(pose, np.asarray(log["tip_covariance"][j], float))),
                         tk)
                for topic, key in (("estimated", "force_estimated"), ("true", "tip_force")):
                    if key in log:
                        emit(f"/pcckit/tip/force/{topic}", "geometry_msgs/msg/WrenchStamped",
                             wrench_msg(stamp, log[key][j]), tk)
                for topic, key in (("desired", "u_desired"), ("estimated", "u_estimated"), ("true", "u_true")):
                    ab = to_alpha_beta(log[key][j]).ravel()
                    emit(f"/pcckit/configuration/{topic}", "sensor_msgs/msg/JointState",
                         JointState(Header(stamp, "base"), names, ab, empty, empty), tk)
                emit("/pcckit/tendons", "sensor_msgs/msg/JointState",
                     JointState(Header(stamp, "base"), tendon_names, np.asarray(log["encoder"][j], float),
                                np.asarray(commands[j], float), np.asarray(log["tension"][j], float)), tk)
                for i in range(n):
                    roll, pitch = log["imu"][j][2 * i], log["imu"][j][2 * i + 1]
                    q = imu_q[state_row, i]
                    g = g_norm * np.array([-math.sin(pitch), math.cos(pitch) * math.sin(roll),
                                            math.cos(pitch) * math.cos(roll)])
                    w = log["imu_gyro"][j][3 * i: 3 * i + 3]  # the gyroscope: body angular velocity
                    emit(f"/pcckit/imu_{i + 1}", "sensor_msgs/msg/Imu",
                         Imu(Header(stamp, f"imu_{i + 1}"), Quat(x=q[1], y=q[2], z=q[3], w=q[0]), imu_cov,
                             Vector3(x=float(w[0]), y=float(w[1]), z=float(w[2])), np.zeros(9),
                             Vector3(x=g[0], y=g[1], z=g[2]), np.zeros(9)), tk)
                state_row += 1
            if k % RATES["tf"] == 0:
                emit("/tf", "tf2_msgs/msg/TFMessage", _tf_message(T, disk_p[tf_row], disk_q[tf_row], stamp), tk)
                if k % RATES["shape"] == 0:
                    emit("/pcckit/shape", "visualization_msgs/msg/MarkerArray",
                         _shape_message(T, model, log["u_true"][j], stamp), tk)
                tf_row += 1


class RecorderProcess:
    """An McapRecorder in a process of its own, sent chunks of periods while the simulation runs,
    so that writing overlaps simulating (on a second core). ``add`` as McapRecorder's; ``close``
    waits for the file and returns the counts; ``abort`` stops it and leaves ``path`` as it was.

    ``start_method``: multiprocessing's; fork (the default on Linux) starts at once with everything
    imported, spawn is for a parent with threads of its own (the viewer's server). With
    ``max_bytes``, the file stops growing once it is that large: later periods are dropped and
    ``full`` turns true (the file closes as usual)."""

    def __init__(self, path, model: RobotModel, *, start_method: str | None = None, max_bytes: int | None = None):
        # elsewhere than Linux the platform's default (spawn on macOS and Windows: the model pickles)
        method = start_method or ("fork" if sys.platform.startswith("linux") else None)
        ctx = multiprocessing.get_context(method)
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_recorder_main, args=(child, str(path), model, max_bytes), daemon=True,
                                 name="pcckit-record")
        self._proc.start()
        child.close()
        self.full = False

    def add(self, k0: int, t, desired, commands, log) -> None:
        self._conn.send(("add", k0, t, desired, commands, log))
        while self._conn.poll():  # the size cap's notice
            if self._conn.recv()[0] == "full":
                self.full = True

    def close(self) -> dict:
        try:
            self._conn.send(("close",))
            kind, value = self._conn.recv()
            while kind == "full":
                self.full = True
                kind, value = self._conn.recv()
        except (EOFError, OSError):
            kind, value = "error", OSError("the recording process ended early")
        finally:
            self._proc.join(timeout=60)
        if kind == "error":
            raise value
        return value

    def abort(self) -> None:
        try:
            self._conn.send(("abort",))
        except OSError:
            pass
        self._proc.join(timeout=10)
        if self._proc.is_alive():
            self._proc.terminate()


def _recorder_main(conn, path, model, max_bytes=None) -> None:
    """The recording process: McapRecorder.add for every chunk, then close or abort. A failure is
    kept and answered at close (the parent then raises it); the unfinished file is dropped. Past
    ``max_bytes`` the chunks are dropped and the parent is told once ("full")."""
    rec, error, full = None, None, False
    try:
        os.nice(5)  # the simulation beside it goes first where the two share a core
    except OSError:
        pass
    try:
        rec = McapRecorder(path, model)
    except BaseException as exc:
        error = exc
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):  # the parent is gone
            msg = ("abort",)
        if msg[0] == "add":
            if error is None and not full:
                try:
                    rec.add(*msg[1:])
                    if max_bytes is not None and rec.size() >= max_bytes:
                        full = True
                        conn.send(("full", rec.size()))
                except BaseException as exc:
                    error = exc
                    rec.abort()
            continue
        if msg[0] == "close" and error is None:
            try:
                conn.send(("ok", rec.close()))
                return
            except BaseException as exc:
                error = exc
        if msg[0] == "close":
            conn.send(("error", error if isinstance(error, OSError) else RuntimeError(f"recording failed: {error!r}")))
        elif rec is not None:
            rec.abort()
        return


def _tf_message(T, P, Q, stamp):
    """/tf: base -> disk_i for disk positions P (n, 3) and quaternions Q (n, 4)."""
    Header, TransformStamped, Transform, Vector3, Quat = (T[k] for k in (
        "std_msgs/msg/Header", "geometry_msgs/msg/TransformStamped", "geometry_msgs/msg/Transform",
        "geometry_msgs/msg/Vector3", "geometry_msgs/msg/Quaternion"))
    return T["tf2_msgs/msg/TFMessage"]([
        TransformStamped(Header(stamp, "base"), f"disk_{i + 1}",
                         Transform(Vector3(x=p[0], y=p[1], z=p[2]), Quat(x=q[1], y=q[2], z=q[3], w=q[0])))
        for i, (p, q) in enumerate(zip(P.tolist(), Q.tolist()))])


@lru_cache(maxsize=8)
def _geometry(model, points: int = ARC_POINTS):
    from pcckit.symbolic.shape import ShapeGeometry

    return ShapeGeometry(model, points)


def shape_markers(model, u, points: int = ARC_POINTS) -> list[dict]:
    """The /pcckit/shape markers of configuration u as plain numbers (metres, base frame): the
    backbone as a line strip (``points`` per section, the drawn shape's) and every end disk as a
    cylinder. The MCAP recording and the ROS 2 node make their own message classes of them."""
    P, _, Q, backbone = _geometry(model, points).frames(u)
    out = [{"id": 0, "type": "LINE_STRIP", "position": (0.0, 0.0, 0.0), "quaternion": (1.0, 0.0, 0.0, 0.0),
            "scale": (0.002, 0.0, 0.0), "color": (0.2, 0.4, 0.9), "points": backbone.tolist()}]
    for i, sec in enumerate(model.sections):
        d = 2 * sec.pitch_radius * 1.3
        out.append({"id": 1 + i, "type": "CYLINDER", "position": tuple(P[i].tolist()),
                    "quaternion": tuple(Q[i].tolist()), "scale": (d, d, 0.003), "color": (0.6, 0.6, 0.6),
                    "points": []})
    return out


def _shape_message(T, model, u, stamp):
    """/pcckit/shape (`shape_markers`) as a rosbags MarkerArray."""
    Header, Vector3, Quat = (T[k] for k in ("std_msgs/msg/Header", "geometry_msgs/msg/Vector3",
                                            "geometry_msgs/msg/Quaternion"))
    Marker, Point, Pose, ColorRGBA, Duration = (T[k] for k in (
        "visualization_msgs/msg/Marker", "geometry_msgs/msg/Point", "geometry_msgs/msg/Pose",
        "std_msgs/msg/ColorRGBA", "builtin_interfaces/msg/Duration"))
    Image, MeshFile = T["sensor_msgs/msg/CompressedImage"], T["visualization_msgs/msg/MeshFile"]
    markers = []
    for mk in shape_markers(model, u):
        (px, py, pz), (qw, qx, qy, qz), scale, color = mk["position"], mk["quaternion"], mk["scale"], mk["color"]
        pose = Pose(Point(x=px, y=py, z=pz), Quat(x=qx, y=qy, z=qz, w=qw))
        markers.append(Marker(Header(stamp, "base"), "pcckit", mk["id"], getattr(Marker, mk["type"]), 0, pose,
                              Vector3(x=scale[0], y=scale[1], z=scale[2]),
                              ColorRGBA(r=color[0], g=color[1], b=color[2], a=1.0), Duration(sec=0, nanosec=0), False,
                              [Point(x=x, y=y, z=z) for x, y, z in mk["points"]], [], "",
                              Image(Header(stamp, ""), "", np.zeros(0, np.uint8)), [], "", "",
                              MeshFile("", np.zeros(0, np.uint8)), False))
    return T["visualization_msgs/msg/MarkerArray"](markers)
