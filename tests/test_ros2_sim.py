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
    # at least 4 Hz and 0.6 Hz over the 10 s: measured 61-77 shapes and 8-10 diagnostics here, the
    # two timers held back by the three loaded processes on two cores, with or without the slack
    assert len(got["shape"]) >= 40, len(got["shape"])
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
