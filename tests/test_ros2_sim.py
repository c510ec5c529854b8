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

from pcc_reference import arcs  # noqa: E402
from pcckit.model import load_model  # noqa: E402
from ros2_graph import Inbox, _start, ros  # noqa: E402,F401  (ros: the module's fixture)

ROOT = Path(__file__).resolve().parents[1]
MODEL = load_model(None)
#: the --sim loop's RMS tip error may be this many times simulate's for the same circle
#: (docs/experiments/fig9.json): the same plant and controller, one period more of delay (the DDS
#: hop between the robot's process and the node's)
TRACKING_FACTOR = 2.0


def test_the_simulated_robot_tracks_the_circle(ros):
    """pcckit ros2 --sim --scenario circle3d: the whole loop over DDS, scored as simulate scores it
    (after the 1.5 s approach) against pcckit simulate's own figure for the same scenario."""
    proc = _start("--sim", "--scenario", "circle3d", "--speed", "0.52", "--controller", "qp")
    inbox = Inbox(ros, {"tip/true": PoseStamped, "target/position": PointStamped})
    try:
        t0 = None
        pairs = []

        def enough():
            nonlocal t0
            if inbox.got["target/position"] and t0 is None:
                t0 = time.monotonic()
            return t0 is not None and time.monotonic() - t0 > 10.0

        assert inbox.spin_until(enough, timeout=90)
        assert proc.poll() is None
    finally:
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=20)
    stamp = lambda m: m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec  # noqa: E731
    targets = {round(stamp(m), 4): m.point for m in inbox.got["target/position"]}
    t_last = max(targets)
    for m in inbox.got["tip/true"]:  # the last 4 s: on the circle, the approach (from the first command) long over
        t = round(stamp(m), 4)
        if t in targets and t > t_last - 4.0:
            p, q = m.pose.position, targets[t]
            pairs.append(math.dist((p.x, p.y, p.z), (q.x, q.y, q.z)))
    assert len(pairs) > 300  # the last 4 s, as many as this process took in (it drops some at 1 kHz)
    rms = math.sqrt(np.mean(np.square(pairs)))
    reference = json.loads((ROOT / "docs" / "experiments" / "fig9.json").read_text())["0.52"]["qp"]["rms_tip_error"]
    assert rms < TRACKING_FACTOR * reference, (rms, reference)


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

    proc = _start("--sim", "--scenario", "circle3d", "--speed", "0.52", "--controller", "qp", "--estimator", "ekf")
    inbox = Inbox(ros, {"tip/true": PoseStamped, "target/position": PointStamped,
                        "tip/estimated/covariance": PoseWithCovarianceStamped})
    try:
        t0 = None

        def enough():
            nonlocal t0
            if inbox.got["target/position"] and t0 is None:
                t0 = time.monotonic()
            return t0 is not None and time.monotonic() - t0 > 10.0

        assert inbox.spin_until(enough, timeout=90)
        assert proc.poll() is None
    finally:
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=20)
    stamp = lambda m: m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec  # noqa: E731
    targets = {round(stamp(m), 4): m.point for m in inbox.got["target/position"]}
    t_last = max(targets)
    pairs = [math.dist((m.pose.position.x, m.pose.position.y, m.pose.position.z), (q.x, q.y, q.z))
             for m in inbox.got["tip/true"] if (q := targets.get(round(stamp(m), 4))) is not None
             and round(stamp(m), 4) > t_last - 4.0]
    assert len(pairs) > 300
    rms = math.sqrt(np.mean(np.square(pairs)))
    reference = json.loads((ROOT / "docs" / "experiments" / "fig9.json").read_text())["0.52"]["qp"]["rms_tip_error"]
    assert rms < TRACKING_FACTOR * reference, (rms, reference)
    covs = inbox.got["tip/estimated/covariance"]
    assert len(covs) > 100
    for m in covs[-50:]:
        C = np.asarray(m.pose.covariance, float).reshape(6, 6)
        assert np.allclose(C, C.T) and np.linalg.eigvalsh(C).min() > 0
