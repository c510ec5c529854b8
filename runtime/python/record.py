"""Runs recorded as MCAP with ROS 2 messages (ros2msg schemas, CDR), stamped with simulated time.

The file opens in Foxglove and plays with ``ros2 bag play`` (chunks LZ4-compressed). Definitions and CDR encoding come
from rosbags' ROS 2 Humble type store; the container is written by the ``mcap`` library.

Topics (frame ``base``: the robot's base frame, metres):

    /pcckit/target                  geometry_msgs/PoseStamped   1 kHz  tip target (orientation: the IK solution's)
    /pcckit/tip/true                geometry_msgs/PoseStamped   1 kHz  the simulated robot's tip
    /pcckit/tip/estimated           geometry_msgs/PoseStamped   100 Hz the tip of the FK configuration
    /pcckit/configuration/desired   sensor_msgs/JointState      100 Hz alpha_i, beta_i from IK
    /pcckit/configuration/estimated sensor_msgs/JointState      100 Hz alpha_i, beta_i from FK
    /pcckit/configuration/true      sensor_msgs/JointState      100 Hz the simulated robot's (for replay)
    /pcckit/tendons                 sensor_msgs/JointState      100 Hz position: encoder length (m),
                                                                       velocity: motor command (m/s),
                                                                       effort: tension (N)
    /pcckit/imu_<i>                 sensor_msgs/Imu             100 Hz roll and pitch (yaw unobservable:
                                                                       its variance is 1e6), rates, gravity
    /tf                             tf2_msgs/TFMessage          50 Hz  base -> disk_<i> (true shape)
    /pcckit/shape                   visualization_msgs/MarkerArray 10 Hz backbone arcs and end disks
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from pcckit.symbolic import RobotModel, model_functions

RATES = {"pose": 1, "state": 10, "tf": 20, "shape": 100}  # record every k-th control period
GRAVITY = 9.81
ARC_POINTS = 8  # backbone points per section in /pcckit/shape


def _typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_HUMBLE)


def _quaternions(R: np.ndarray) -> np.ndarray:
    from .geometry import rotations_to_quaternions

    return rotations_to_quaternions(R)


def _stamp(T, t: float):
    sec = int(math.floor(t))
    return T["builtin_interfaces/msg/Time"](sec=sec, nanosec=int(round((t - sec) * 1e9)))


def write_mcap(path, model: RobotModel, result) -> dict:
    """Write ``result`` (a SimulationResult recorded with ``record=True``) to ``path``; returns
    the message count per topic."""
    from mcap.writer import CompressionType, IndexType, Writer

    from .clib import load

    log = result.log
    if log is None:
        raise ValueError("the run was not recorded (simulate(..., record=True))")
    ts = _typestore()
    T = ts.types
    lib = load(model, "double")
    fns = model_functions(model)
    n, M = model.n_sections, model.n_tendons
    steps = len(result.t)

    def poses_of(U):
        p, R, _ = lib.maps_batch(U)
        return p, R

    p_true, R_true = poses_of(log["u_true"])
    p_est, R_est = poses_of(log["u_estimated"])
    _, R_des = poses_of(log["u_desired"])
    q_true, q_est, q_des = (_quaternions(R).tolist() for R in (R_true, R_est, R_des))
    p_true, p_est, p_target = p_true.tolist(), p_est.tolist(), result.desired.tolist()

    Header, Pose, Point, Quat = (T[k] for k in ("std_msgs/msg/Header", "geometry_msgs/msg/Pose",
                                                "geometry_msgs/msg/Point", "geometry_msgs/msg/Quaternion"))
    PoseStamped, JointState, Imu, Vector3 = (T[k] for k in ("geometry_msgs/msg/PoseStamped", "sensor_msgs/msg/JointState",
                                                            "sensor_msgs/msg/Imu", "geometry_msgs/msg/Vector3"))
    counts: dict[str, int] = {}
    path = Path(path)
    with open(path, "wb") as fh:
        writer = Writer(fh, compression=CompressionType.LZ4, index_types=IndexType.CHUNK)
        writer.start(profile="ros2", library="pcckit")
        channels = {}

        def channel(topic, typename):
            if topic not in channels:
                text, _ = ts.generate_msgdef(typename, ros_version=2)
                schema = writer.register_schema(name=typename.replace("/msg/", "/"), encoding="ros2msg",
                                                data=text.encode())
                channels[topic] = (writer.register_channel(topic=topic, message_encoding="cdr", schema_id=schema),
                                   typename)
            return channels[topic]

        def emit(topic, typename, msg, t):
            cid, tn = channel(topic, typename)
            ns = int(round(t * 1e9))
            writer.add_message(channel_id=cid, log_time=ns, data=ts.serialize_cdr(msg, tn), publish_time=ns)
            counts[topic] = counts.get(topic, 0) + 1

        def pose_msg(stamp, p, q):
            return PoseStamped(Header(stamp, "base"), Pose(Point(x=p[0], y=p[1], z=p[2]),
                                                           Quat(x=q[1], y=q[2], z=q[3], w=q[0])))

        rec = np.arange(0, steps, RATES["state"])
        imu = log["imu"][rec].reshape(len(rec), n, 2)
        imu_q = _quaternions(_rpy_batch(imu[..., 0].ravel(), imu[..., 1].ravel())).reshape(len(rec), n, 4)
        names = [f"{c}_{i}" for i in range(1, n + 1) for c in ("alpha", "beta")]
        tendon_names = [f"tendon_{j}" for j in range(1, M + 1)]
        empty = np.zeros(0)
        imu_cov = np.diag([model.plant.imu_noise ** 2, model.plant.imu_noise ** 2, 1e6]).ravel()
        tf_steps = np.arange(0, steps, RATES["tf"])
        disk_p, disk_R = fns.disk_poses.map(len(tf_steps))(log["u_true"][tf_steps].T)
        disk_p = np.asarray(disk_p).reshape(3, len(tf_steps), n).transpose(1, 2, 0)        # (K, n, 3)
        disk_R = np.asarray(disk_R).reshape(3, len(tf_steps), n, 3).transpose(1, 2, 0, 3)  # (K, n, 3, 3)
        disk_q = _quaternions(disk_R.reshape(-1, 3, 3)).reshape(len(tf_steps), n, 4)
        for k in range(steps):
            t = float(result.t[k])
            stamp = _stamp(T, t)
            emit("/pcckit/target", "geometry_msgs/msg/PoseStamped", pose_msg(stamp, p_target[k], q_des[k]), t)
            emit("/pcckit/tip/true", "geometry_msgs/msg/PoseStamped", pose_msg(stamp, p_true[k], q_true[k]), t)
            if k % RATES["state"] == 0:
                emit("/pcckit/tip/estimated", "geometry_msgs/msg/PoseStamped", pose_msg(stamp, p_est[k], q_est[k]), t)
                for topic, key in (("desired", "u_desired"), ("estimated", "u_estimated"), ("true", "u_true")):
                    ab = _alpha_beta(log[key][k])
                    emit(f"/pcckit/configuration/{topic}", "sensor_msgs/msg/JointState",
                         JointState(Header(stamp, "base"), names, ab, empty, empty), t)
                emit("/pcckit/tendons", "sensor_msgs/msg/JointState",
                     JointState(Header(stamp, "base"), tendon_names, log["encoder"][k].astype(float),
                                result.commands[k].astype(float), log["tension"][k].astype(float)), t)
                for i in range(n):
                    roll, pitch = log["imu"][k, 2 * i], log["imu"][k, 2 * i + 1]
                    q = imu_q[k // RATES["state"], i]
                    g = GRAVITY * np.array([-math.sin(pitch), math.cos(pitch) * math.sin(roll),
                                            math.cos(pitch) * math.cos(roll)])
                    rate = log["imu_rate"][k, 2 * i: 2 * i + 2]
                    emit(f"/pcckit/imu_{i + 1}", "sensor_msgs/msg/Imu",
                         Imu(Header(stamp, f"imu_{i + 1}"), Quat(x=q[1], y=q[2], z=q[3], w=q[0]), imu_cov,
                             Vector3(x=float(rate[0]), y=float(rate[1]), z=0.0), np.zeros(9),
                             Vector3(x=g[0], y=g[1], z=g[2]), np.zeros(9)), t)
            if k % RATES["tf"] == 0:
                j = k // RATES["tf"]
                emit("/tf", "tf2_msgs/msg/TFMessage", _tf_message(T, disk_p[j], disk_q[j], stamp), t)
                if k % RATES["shape"] == 0:
                    emit("/pcckit/shape", "visualization_msgs/msg/MarkerArray",
                         _shape_message(T, model, log["u_true"][k], disk_p[j], disk_R[j], disk_q[j], stamp), t)
        writer.finish()
    return counts


def _alpha_beta(u) -> np.ndarray:
    uu = np.asarray(u, float).reshape(-1, 2)
    alpha = np.hypot(uu[:, 0], uu[:, 1])
    beta = np.where(alpha > 0, np.arctan2(uu[:, 0], uu[:, 1]), 0.0)
    return np.column_stack([alpha, beta]).ravel()


def _rpy_batch(roll: np.ndarray, pitch: np.ndarray) -> np.ndarray:
    """(K, 3, 3) rotations of IMUs with these rolls and pitches and zero yaw: Ry(pitch) Rx(roll)."""
    cr, sr, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
    zero = np.zeros_like(roll)
    return np.stack([np.stack([cp, sp * sr, sp * cr], -1), np.stack([zero, cr, -sr], -1),
                     np.stack([-sp, cp * sr, cp * cr], -1)], axis=1)


def _tf_message(T, P, Q, stamp):
    """/tf: base -> disk_i for disk positions P (n, 3) and quaternions Q (n, 4)."""
    Header, TransformStamped, Transform, Vector3, Quat = (T[k] for k in (
        "std_msgs/msg/Header", "geometry_msgs/msg/TransformStamped", "geometry_msgs/msg/Transform",
        "geometry_msgs/msg/Vector3", "geometry_msgs/msg/Quaternion"))
    return T["tf2_msgs/msg/TFMessage"]([
        TransformStamped(Header(stamp, "base"), f"disk_{i + 1}",
                         Transform(Vector3(x=p[0], y=p[1], z=p[2]), Quat(x=q[1], y=q[2], z=q[3], w=q[0])))
        for i, (p, q) in enumerate(zip(P.tolist(), Q.tolist()))])


def _shape_message(T, model, u, P, R, Q, stamp):
    """/pcckit/shape: the backbone as a line strip (ARC_POINTS per section) and the end disks."""
    Header, Vector3, Quat = (T[k] for k in ("std_msgs/msg/Header", "geometry_msgs/msg/Vector3",
                                            "geometry_msgs/msg/Quaternion"))
    Marker, Point, Pose, ColorRGBA, Duration = (T[k] for k in (
        "visualization_msgs/msg/Marker", "geometry_msgs/msg/Point", "geometry_msgs/msg/Pose",
        "std_msgs/msg/ColorRGBA", "builtin_interfaces/msg/Duration"))
    Image, MeshFile = T["sensor_msgs/msg/CompressedImage"], T["visualization_msgs/msg/MeshFile"]

    def marker(mid, kind, pose, scale, color, points):
        return Marker(Header(stamp, "base"), "pcckit", mid, kind, 0, pose, Vector3(x=scale[0], y=scale[1], z=scale[2]),
                      ColorRGBA(r=color[0], g=color[1], b=color[2], a=1.0), Duration(sec=0, nanosec=0), False,
                      points, [], "", Image(Header(stamp, ""), "", np.zeros(0, np.uint8)), [], "", "",
                      MeshFile("", np.zeros(0, np.uint8)), False)

    from .shape import backbone as backbone_points

    identity = Pose(Point(x=0.0, y=0.0, z=0.0), Quat(x=0.0, y=0.0, z=0.0, w=1.0))
    backbone = [Point(x=q[0], y=q[1], z=q[2]) for q in backbone_points(model, u, P, R, ARC_POINTS).tolist()]
    markers = [marker(0, Marker.LINE_STRIP, identity, (0.002, 0.0, 0.0), (0.2, 0.4, 0.9), backbone)]
    for i, (sec, p, q) in enumerate(zip(model.sections, P.tolist(), Q.tolist())):
        d = 2 * sec.pitch_radius * 1.3
        markers.append(marker(1 + i, Marker.CYLINDER, Pose(Point(x=p[0], y=p[1], z=p[2]),
                                                            Quat(x=q[1], y=q[2], z=q[3], w=q[0])),
                              (d, d, 0.003), (0.6, 0.6, 0.6), []))
    return T["visualization_msgs/msg/MarkerArray"](markers)
