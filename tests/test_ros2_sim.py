"""`pcckit ros2 --sim` on a live ROS 2 graph (rclpy, Python 3.12; skipped where rclpy is missing): the
whole loop over DDS, the node and the simulated robot as subprocesses, watched from this process.
Apart from tests/test_ros2.py so that no other pcckit node shares the graph with the loop (both
would command the robot)."""

import json
import math
import signal
import time
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from geometry_msgs.msg import Point, PointStamped, PoseStamped  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402

from pcc_reference import arcs  # noqa: E402
from pcckit.model import load_model  # noqa: E402
from ros2_graph import Inbox, _start, ros  # noqa: E402,F401  (ros: the module's fixture)

ROOT = Path(__file__).resolve().parents[1]
MODEL = load_model(None)
#: the --sim loop's RMS tip error may be this many times simulate's for the same circle
#: (docs/experiments/fig9.json, 0.40 mm): the same plant and controller, one period more of delay
#: (the DDS hop between the robot's process and the node's) and three processes on two cores;
#: measured here 0.43-0.72 mm over runs, FK and EKF alike
TRACKING_FACTOR = 2.5


def _circle(ros, *options, extra=None):
    """pcckit ros2 --sim --scenario circle3d at 0.52 rad/s with ``options``, watched for 10 s of the
    path: the tip's RMS error over the last 4 s, scored as simulate scores it (tip/true against
    target/position of the same stamp), and what arrived on the ``extra`` topics."""
    from rclpy.experimental import EventsExecutor

    # a watcher of its own on rclpy's C++ events executor, the 1 kHz streams taken raw and decoded
    # after the run: this process's load on the two cores stays small
    watch = rclpy.create_node("pcckit_test_watch", namespace="/pcckit")
    raw = {"tip/true": [], "target/position": []}
    for topic, kind in (("tip/true", PoseStamped), ("target/position", PointStamped)):
        watch.create_subscription(kind, topic, raw[topic].append, 10, raw=True)
    got = {topic: [] for topic in (extra or {})}
    for topic, kind in (extra or {}).items():
        watch.create_subscription(kind, topic, got[topic].append, 10)
    executor = EventsExecutor()
    executor.add_node(watch)
    proc = _start("--sim", "--scenario", "circle3d", "--speed", "0.52", "--controller", "qp", *options)
    try:
        t0, end = None, time.monotonic() + 90
        while time.monotonic() < end and (t0 is None or time.monotonic() - t0 < 10.0):
            executor.spin_once(timeout_sec=0.02)
            if raw["target/position"] and t0 is None:
                t0 = time.monotonic()
        assert t0 is not None and time.monotonic() - t0 >= 10.0, "the loop never started"
        assert proc.poll() is None
    finally:
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=20)
        executor.shutdown()
        watch.destroy_node()
    stamp = lambda m: round(m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec, 4)  # noqa: E731
    targets = {stamp(m): m.point for m in (deserialize_message(b, PointStamped) for b in raw["target/position"])}
    t_last = max(targets)
    pairs = [math.dist((m.pose.position.x, m.pose.position.y, m.pose.position.z), (q.x, q.y, q.z))
             for m in (deserialize_message(b, PoseStamped) for b in raw["tip/true"])  # the last 4 s: on the
             if (q := targets.get(stamp(m))) is not None and stamp(m) > t_last - 4.0]  # circle, the approach over
    assert len(pairs) > 300  # the last 4 s, as many as this process took in (it drops some at 1 kHz)
    return math.sqrt(np.mean(np.square(pairs))), got


def _simulates_figure():
    return json.loads((ROOT / "docs" / "experiments" / "fig9.json").read_text())["0.52"]["qp"]["rms_tip_error"]


def test_the_simulated_robot_tracks_the_circle(ros):
    """The whole loop over DDS, against pcckit simulate's own figure for the same scenario; the
    node's periodic outputs (the shape at 10 Hz, its diagnostics at 1 Hz) keep coming while the
    IMUs stream at 1 kHz (they wait for the slack after a set's answer)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from visualization_msgs.msg import MarkerArray

    rms, got = _circle(ros, extra={"shape": MarkerArray, "/diagnostics": DiagnosticArray})
    assert rms < TRACKING_FACTOR * _simulates_figure(), rms
    # at least 6 Hz and 0.6 Hz over the 10 s: the IMU sets clock them while they stream, so a loaded
    # executor late with its timers does not slow them (measured 88-90 shapes, with a busy loop on
    # one of the two cores beside the three processes; timed by the timers alone, 34)
    assert len(got["shape"]) >= 60, len(got["shape"])
    fk = [st for m in got["/diagnostics"] for st in m.status if st.name == "pcckit: fk"]
    assert len(fk) >= 6 and fk[-1].message == "ok", fk[-1:]


def test_a_published_target_moves_the_simulated_robot_to_it(ros):
    """pcckit ros2 --sim with no scenario: one PointStamped from this node (a pose built from a
    known configuration with scipy), and the simulated robot's true tip settles on it."""
    proc = _start("--sim", "--controller", "qp")
    inbox = Inbox(ros, {"tip/true": PoseStamped})
    pub = ros.create_publisher(PointStamped, "target/position", 10)
    disk_p, _, _ = arcs(MODEL, np.array([[0.25, 0.4], [0.2, -1.5], [0.15, 2.5]]))
    goal = disk_p[-1]
    target = PointStamped()
    target.header.frame_id = "base"
    target.point = Point(x=goal[0], y=goal[1], z=goal[2])
    try:
        assert inbox.spin_until(lambda: inbox.got["tip/true"], timeout=60), "the simulated robot never started"
        start = inbox.got["tip/true"][-1].pose.position
        assert math.dist((start.x, start.y, start.z), goal) > 0.02  # a move of centimetres

        def settled():
            pub.publish(target)  # until the node has heard it (and again: the same target)
            p = inbox.got["tip/true"][-1].pose.position
            return math.dist((p.x, p.y, p.z), goal) < 1e-3

        assert inbox.spin_until(settled, timeout=30)
        assert proc.poll() is None
    finally:
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=20)


def test_the_ekf_node_closes_the_loop_and_publishes_its_covariance(ros):
    """--estimator ekf: the node runs the C filter on the simulated IMUs' accelerometers and
    gyroscopes and the encoders; the loop tracks the circle as FK's does, and
    tip/estimated/covariance carries a symmetric, positive definite covariance."""
    from geometry_msgs.msg import PoseWithCovarianceStamped

    rms, got = _circle(ros, "--estimator", "ekf", extra={"tip/estimated/covariance": PoseWithCovarianceStamped})
    assert rms < TRACKING_FACTOR * _simulates_figure(), rms
    covs = got["tip/estimated/covariance"]
    assert len(covs) > 100
    for m in covs[-50:]:
        C = np.asarray(m.pose.covariance, float).reshape(6, 6)
        assert np.allclose(C, C.T) and np.linalg.eigvalsh(C).min() > 0


def _vec(v):
    return np.array([v.x, v.y, v.z])


def test_the_rod_estimator_node_sees_the_tip_load(ros):
    """--estimator rod on the disks robot under the steps load (0.3 N), the motors held (controller
    none): in the second half of each load phase the estimated tip force (tip/force/estimated) is
    the force the simulated robot applies (tip/force/true) within 0.1 N across the robot (along it,
    the force is not observable and is not checked; measured here 0.02 to 0.04 N off across), and
    the corrected tip (tip/estimated) is near the robot's true tip (median within 0.6 mm, 95 % of
    the periods within 1.2 mm), under a load less than half as far as FK's tip (the PCC tip of configuration/estimated;
    measured 0.3 mm against 4.5 to 7); tip/estimated/covariance is symmetric and positive definite
    in its position block."""
    from geometry_msgs.msg import PoseWithCovarianceStamped, WrenchStamped
    from rclpy.experimental import EventsExecutor
    from sensor_msgs.msg import JointState

    from pcckit.geometry import to_bending
    from pcckit.native.clib import load

    watch = rclpy.create_node("pcckit_test_rod", namespace="/pcckit")
    kinds = {"tip/force/true": WrenchStamped, "tip/force/estimated": WrenchStamped, "tip/true": PoseStamped,
             "tip/estimated": PoseStamped, "configuration/estimated": JointState,
             "tip/estimated/covariance": PoseWithCovarianceStamped}
    raw = {topic: [] for topic in kinds}
    for topic, kind in kinds.items():  # taken raw (the 1 kHz streams), with this process's arrival time
        watch.create_subscription(kind, topic, lambda b, t=topic: raw[t].append((time.monotonic(), b)), 10, raw=True)
    executor = EventsExecutor()
    executor.add_node(watch)
    proc = _start("--sim", "--plant", "disks", "--load", "steps", "--estimator", "rod", "--controller", "none")
    try:
        end = time.monotonic() + 90
        while time.monotonic() < end and len(raw["tip/force/true"]) < 4500:  # the robot's first 4.5 s, at least
            executor.spin_once(timeout_sec=0.02)
        assert proc.poll() is None
    finally:
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=20)
        executor.shutdown()
        watch.destroy_node()
    assert proc.returncode == 0 and "Traceback" not in err, err[-2000:]
    msgs = {t: [(when, deserialize_message(b, kinds[t])) for when, b in raw[t]] for t in kinds}
    assert len(msgs["tip/force/estimated"]) > 100, {t: len(v) for t, v in msgs.items()}
    # the load's phases, by the arrival of the true force (1 kHz): where it changes
    true = [(when, _vec(m.wrench.force)) for when, m in msgs["tip/force/true"]]
    changes = [k for k in range(1, len(true)) if np.linalg.norm(true[k][1] - true[k - 1][1]) > 1e-9]
    assert len(changes) >= 3, "the load did not step"
    lib = load(MODEL, "double")
    checked = 0
    for a, b in zip(changes, changes[1:] + [len(true)]):
        start, stop, force = true[a][0], true[b - 1][0], true[a][1]
        if stop - start < 0.6:
            continue
        half = (start + stop) / 2
        est = [_vec(m.wrench.force) for when, m in msgs["tip/force/estimated"] if half < when < stop]
        assert est, (start, stop)
        assert np.abs(np.array(est)[:, :2] - force[:2]).max() < 0.1, (force, est[-1])
        tips = [_vec(m.pose.position) for when, m in msgs["tip/true"] if half < when < stop]
        corrected = [_vec(m.pose.position) for when, m in msgs["tip/estimated"] if half < when < stop]
        configs = [np.array(m.position) for when, m in msgs["configuration/estimated"] if half < when < stop]
        truth = np.mean(tips, axis=0)  # the motors are held: the tip is still within the half phase
        assert np.ptp(np.array(tips), axis=0).max() < 1e-3
        fk = [lib.maps(to_bending(np.column_stack([u[0::2], u[1::2]])))[0] for u in configs]
        err_rod = np.linalg.norm(np.array(corrected) - truth, axis=1)
        err_fk = np.linalg.norm(np.array(fk) - truth, axis=1)
        # tip/estimated is every period's FK tip (the IMUs' noise at 1 kHz) moved by the rod estimate's
        # offset (50 Hz): its median is the estimate's, its tail FK's noise, whose maximum grows with the
        # number of messages this process took in (144-612 a phase); measured over 56 phases: median
        # 0.33-0.45 mm, 95th percentile 0.64-0.90 mm, maximum 0.82-1.48 mm
        assert np.median(err_rod) < 0.6e-3 and np.percentile(err_rod, 95) < 1.2e-3, \
            (force, np.median(err_rod), np.percentile(err_rod, 95))
        if np.linalg.norm(force) > 0.1:  # loaded: FK's arcs miss the bent rod's tip by millimetres
            assert np.median(err_rod) < 0.5 * np.median(err_fk), (force, np.median(err_rod), np.median(err_fk))
        checked += 1
    assert checked >= 2
    for _, m in msgs["tip/estimated/covariance"][-20:]:
        C = np.asarray(m.pose.covariance, float).reshape(6, 6)[:3, :3]
        assert np.allclose(C, C.T) and np.linalg.eigvalsh(C).min() > 0
