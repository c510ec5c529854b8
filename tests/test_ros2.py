"""`pcckit ros2` on a live ROS 2 graph (rclpy, Python 3.12; skipped where rclpy is missing): the node
runs as a subprocess, and a test node here publishes IMU readings and targets built independently
(scipy rotations of known configurations, tests/pcc_reference.py) and checks what comes back."""

import math
import signal
import time
from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import Point, PointStamped, PoseStamped, Quaternion  # noqa: E402
from rclpy.qos import qos_profile_sensor_data  # noqa: E402
from sensor_msgs.msg import Imu, JointState  # noqa: E402
from visualization_msgs.msg import Marker, MarkerArray  # noqa: E402

from pcc_reference import arcs, imu_orientations  # noqa: E402
from ros2_graph import Inbox, _start, ros  # noqa: E402,F401  (ros: the module's fixture)
from pcckit.geometry import to_bending  # noqa: E402
from pcckit.model import load_model  # noqa: E402
from pcckit.symbolic import model_functions  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
MODEL = load_model(None)
N = MODEL.n_sections
CONFIG = np.array([[0.3, 0.5], [0.4, -1.0], [0.2, 2.0]])  # (alpha, beta) per section


def _imu_messages(config, frame=lambda i: f"imu_{i + 1}"):
    _, disk_R, _ = arcs(MODEL, config)
    msgs = []
    for i, R in enumerate(imu_orientations(MODEL, disk_R)):
        x, y, z, w = R.as_quat()
        m = Imu()
        m.header.frame_id = frame(i)
        m.orientation = Quaternion(x=x, y=y, z=z, w=w)
        m.orientation_covariance[0] = 1e-6
        msgs.append(m)
    return msgs


@pytest.fixture(scope="module")
def node_process(ros):
    proc = _start("--controller", "none")
    pubs = {i: ros.create_publisher(Imu, f"imu_{i + 1}", qos_profile_sensor_data) for i in range(N)}
    inbox = Inbox(ros, {"configuration/estimated": JointState, "tip/estimated": PoseStamped,
                        "configuration/desired": JointState, "tip/desired": PoseStamped, "/diagnostics": DiagnosticArray,
                        "tendons/desired": JointState, "shape": MarkerArray})
    # wait until the node hears us: publish readings until an estimate comes back
    ok = inbox.spin_until(lambda: (_publish(pubs, _imu_messages(CONFIG)) or inbox.got["configuration/estimated"]),
                          timeout=60)
    assert ok, proc.stderr.read() if proc.poll() is not None else "no estimate within 60 s"
    yield proc, pubs, inbox
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=20)


def _publish(pubs, msgs):
    for i, m in enumerate(msgs):
        pubs[i].publish(m)
    time.sleep(0.01)
    return False


def _publish_until(inbox, pubs, msgs, answered, timeout=10.0):
    """Publish one set of readings until the node answers it. The IMU topics are best effort (sensor-data
    QoS): a reading may be dropped, and a set is complete when each IMU has a reading newer than the last
    FK, so a dropped reading lets one set's FK take an earlier set's reading of that IMU; the next set
    whole mends it."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        _publish(pubs, msgs)
        if inbox.spin_until(answered, timeout=0.2):
            return True
    return False


def _alpha_beta(msg):
    return np.array(msg.position).reshape(-1, 2)


def _close_configs(a, b, tol):
    """(alpha, beta) pairs equal up to beta's wrap (and beta's meaninglessness at alpha = 0)."""
    a, b = np.asarray(a), np.asarray(b)
    dbeta = np.abs((a[:, 1] - b[:, 1] + math.pi) % (2 * math.pi) - math.pi)
    return np.all(np.abs(a[:, 0] - b[:, 0]) < tol) and np.all(dbeta * b[:, 0] < tol)


def test_imu_readings_give_the_configuration_and_tip(node_process):
    proc, pubs, inbox = node_process
    for config in (CONFIG, np.array([[0.1, -2.5], [0.6, 0.3], [0.35, 1.2]])):
        disk_p, _, _ = arcs(MODEL, config)

        def answered():  # the estimate of these readings (earlier ones may still be in flight)
            est, tips = inbox.got["configuration/estimated"], inbox.got["tip/estimated"]
            if not (est and tips):
                return False
            p = tips[-1].pose.position
            return (_close_configs(_alpha_beta(est[-1]), config, 1e-9)
                    and np.allclose([p.x, p.y, p.z], disk_p[-1], atol=1e-9, rtol=0))

        msgs = _imu_messages(config)
        assert _publish_until(inbox, pubs, msgs, answered), (inbox.got["configuration/estimated"][-1:], config)
        est = inbox.got["configuration/estimated"][-1]
        assert list(est.name) == [f"{c}_{i}" for i in range(1, N + 1) for c in ("alpha", "beta")]
        # the shape (10 Hz) of these readings: the backbone through the arcs, a cylinder at each end disk
        _, disk_R, spine = arcs(MODEL, config, points=8)

        def drawn():
            if not inbox.got["shape"]:
                return False
            line = [m for m in inbox.got["shape"][-1].markers if m.type == Marker.LINE_STRIP][0]
            return np.allclose([(q.x, q.y, q.z) for q in line.points], spine, atol=1e-9, rtol=0)

        assert inbox.spin_until(drawn, timeout=5), inbox.got["shape"][-1:]
        disks = [m for m in inbox.got["shape"][-1].markers if m.type == Marker.CYLINDER]
        assert len(disks) == N and all(m.header.frame_id == "base" and m.ns == "pcckit" for m in disks)
        for m, p, R in zip(disks, disk_p, disk_R):
            o = m.pose.orientation
            np.testing.assert_allclose([m.pose.position.x, m.pose.position.y, m.pose.position.z], p, atol=1e-9)
            assert abs(abs(np.dot([o.x, o.y, o.z, o.w], R.as_quat())) - 1) < 1e-9


def test_accelerometer_only_readings_work_too(node_process):
    proc, pubs, inbox = node_process
    _, disk_R, _ = arcs(MODEL, CONFIG)
    msgs = []
    for i, R in enumerate(imu_orientations(MODEL, disk_R)):
        up = R.inv().apply([0.0, 0.0, 1.0])  # the specific force of a sensor at rest points away from gravity
        m = Imu()
        m.header.frame_id = f"imu_{i + 1}"
        m.orientation_covariance[0] = -1.0
        m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z = (9.81 * up).tolist()
        msgs.append(m)
    inbox.got["configuration/estimated"].clear()

    def answered():
        est = inbox.got["configuration/estimated"]
        return bool(est) and _close_configs(_alpha_beta(est[-1]), CONFIG, 1e-9)

    assert _publish_until(inbox, pubs, msgs, answered), inbox.got["configuration/estimated"][-1:]


def test_a_target_gives_a_desired_configuration_that_reaches_it(ros, node_process):
    proc, pubs, inbox = node_process
    pub = ros.create_publisher(PoseStamped, "target", 10)
    config = np.array([[0.5, 0.7], [0.3, -2.0], [0.45, 1.0]])
    disk_p, disk_R, _ = arcs(MODEL, config)
    target = PoseStamped()
    target.header.frame_id = "base"
    target.pose.position = Point(x=disk_p[-1][0], y=disk_p[-1][1], z=disk_p[-1][2])
    x, y, z, w = disk_R[-1].as_quat()
    target.pose.orientation = Quaternion(x=x, y=y, z=z, w=w)
    inbox.got["configuration/desired"].clear()
    pub.publish(target)
    assert inbox.spin_until(lambda: inbox.got["configuration/desired"] and inbox.got["tip/desired"])
    got_p, got_R, _ = arcs(MODEL, _alpha_beta(inbox.got["configuration/desired"][-1]))
    np.testing.assert_allclose(got_p[-1], disk_p[-1], atol=1e-8)
    assert (got_R[-1].inv() * disk_R[-1]).magnitude() < 1e-8
    # with controller none and no motor states, tendons/desired follows the desired configuration: the
    # new lengths at once, then at 10 Hz, not the control rate's 1 kHz of constant lengths
    u_d = to_bending(_alpha_beta(inbox.got["configuration/desired"][-1]))
    lengths = np.asarray(model_functions(MODEL).tendon_lengths(u_d)[0], float).ravel()

    def new_lengths():
        return any(np.allclose(m.position, lengths, atol=1e-12, rtol=0) for m in inbox.got["tendons/desired"])

    assert inbox.spin_until(new_lengths, timeout=5), inbox.got["tendons/desired"][-1:]
    inbox.got["tendons/desired"].clear()
    t0 = time.monotonic()
    inbox.spin_until(lambda: time.monotonic() - t0 > 1.0, timeout=2)
    assert 3 <= len(inbox.got["tendons/desired"]) <= 15, len(inbox.got["tendons/desired"])


def _level(status) -> int:
    """A DiagnosticStatus level (a byte in rclpy's message class) as a number."""
    return status.level[0] if isinstance(status.level, bytes) else int(status.level)


def _diagnostic(inbox, name, words):
    def seen():
        return any(st.name == name and all(w in st.message for w in words) and _level(st) > 0
                   for arr in inbox.got["/diagnostics"] for st in arr.status)
    return seen


@pytest.mark.parametrize("bad", ["nan", "non-unit", "unknown frame"])
def test_a_bad_imu_message_is_reported_and_the_last_estimate_stays(node_process, bad):
    proc, pubs, inbox = node_process
    msgs = _imu_messages(CONFIG)
    if bad == "nan":
        msgs[1].orientation.x = float("nan")
        words = ["not finite"]
    elif bad == "non-unit":
        msgs[1].orientation.w *= 1.5
        words = ["norm"]
    else:
        msgs = _imu_messages(CONFIG, frame=lambda i: "elsewhere" if i == 1 else f"imu_{i + 1}")
        words = ["frame_id", "elsewhere"]
    inbox.spin_until(lambda: False, timeout=0.3)  # the answers to earlier tests' readings land first
    inbox.got["/diagnostics"].clear()
    inbox.got["configuration/estimated"].clear()
    _publish(pubs, msgs)
    assert inbox.spin_until(_diagnostic(inbox, "pcckit: imu_2", words), timeout=5)
    # no estimate of the bad reading: a set is complete when each IMU has a good reading newer than
    # the last estimate, and the three topics may deliver out of order, so one may still come of the
    # others' new readings and imu_2's last good one (an earlier test's, of CONFIG as these are)
    for m in inbox.got["configuration/estimated"]:
        assert np.all(np.isfinite(m.position)) and _close_configs(_alpha_beta(m), CONFIG, 1e-9), m.position
    assert proc.poll() is None


def test_a_missing_imu_is_stale_on_the_diagnostics(node_process):
    proc, pubs, inbox = node_process
    inbox.got["/diagnostics"].clear()
    end = time.monotonic() + 2.5
    while time.monotonic() < end:  # imu_3 silent
        _publish({0: pubs[0], 1: pubs[1]}, _imu_messages(CONFIG)[:2])
        rclpy.spin_once(inbox.node, timeout_sec=0.02)
    assert _diagnostic(inbox, "pcckit: imu_3", ["stale"])()
    assert proc.poll() is None


def test_an_unreachable_target_is_reported_and_the_desired_configuration_stays(ros, node_process):
    proc, pubs, inbox = node_process
    pub = ros.create_publisher(PointStamped, "target/position", 10)
    inbox.got["/diagnostics"].clear()
    inbox.got["configuration/desired"].clear()
    far = PointStamped()
    far.header.frame_id = "base"
    far.point = Point(x=0.0, y=0.0, z=-5.0)
    pub.publish(far)
    assert inbox.spin_until(_diagnostic(inbox, "pcckit: ik", ["out of reach"]) , timeout=5) or \
        inbox.spin_until(_diagnostic(inbox, "pcckit: ik", ["no configuration"]), timeout=5)
    bad = PointStamped()
    bad.header.frame_id = "base"
    bad.point = Point(x=float("nan"), y=0.0, z=0.3)
    pub.publish(bad)
    assert inbox.spin_until(_diagnostic(inbox, "pcckit: target", ["not finite"]), timeout=5)
    assert proc.poll() is None


def test_sigint_stops_the_node_cleanly(ros):
    proc = _start("--controller", "none")
    time.sleep(3)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=20)
    assert proc.returncode == 0 and "Traceback" not in err, err[-2000:]


@pytest.mark.parametrize("args, words", [
    (["--ros-args", "-p", "rate:=-5"], "rate"),
    (["--ros-args", "-p", "backend:=fortran"], "backend"),
    (["--controller", "fuzzy"], "controller"),
    (["--model", "no-such-robot"], "no-such-robot"),
])
def test_a_bad_parameter_stops_the_node_with_one_line(args, words):
    proc = _start(*args)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 2 and words in err and "Traceback" not in err, err[-2000:]
    assert len([line for line in err.splitlines() if line.strip()]) == 1, err


def test_the_raw_imu_reader_reads_what_rclpy_serializes():
    """read_imu's numbers from the CDR bytes equal the message rclpy serialized, for frame_ids of every
    length mod 8 (the doubles' alignment), non-finite values included; a cut buffer is a BadMessage."""
    from rclpy.serialization import deserialize_message, serialize_message

    from pcckit.ros2.convert import BadMessage, read_imu

    rng = np.random.default_rng(3)
    for n in range(0, 17):
        m = Imu()
        m.header.frame_id = "f" * n
        m.header.stamp.sec, m.header.stamp.nanosec = int(rng.integers(0, 2**31)), int(rng.integers(0, 10**9))
        v = rng.normal(size=13)
        v[int(rng.integers(0, 13))] = [math.nan, math.inf, -math.inf][n % 3]
        m.orientation = Quaternion(x=v[0], y=v[1], z=v[2], w=v[3])
        m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z = v[4:7]
        m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z = v[7:10]
        m.orientation_covariance = rng.normal(size=9)
        m.angular_velocity_covariance = rng.normal(size=9)
        m.linear_acceleration_covariance = rng.normal(size=9)
        buf = serialize_message(m)
        frame, o, cov0, w, a = read_imu(buf)
        assert frame == m.header.frame_id
        np.testing.assert_array_equal(o, [m.orientation.x, m.orientation.y, m.orientation.z, m.orientation.w])
        assert cov0 == m.orientation_covariance[0]
        np.testing.assert_array_equal(w, [m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z])
        np.testing.assert_array_equal(a, [m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z])
        with pytest.raises(BadMessage, match="too short"):
            read_imu(buf[:-8])
        # another encapsulation goes to the fallback, rclpy's own deserialization
        other = b"\x00\x00" + buf[2:]
        assert read_imu(other, lambda b: deserialize_message(buf, Imu))[0] == m.header.frame_id
        with pytest.raises(BadMessage, match="encapsulation"):
            read_imu(other)


def test_the_fk_filter_node_estimates_the_configuration_of_steady_readings(ros):
    """--estimator fkf: the estimate is the FK filter's on each set's FK solution; readings of one
    configuration, repeated, draw it to that configuration (a filter fed the same solution converges
    to it), and it is not FK's own answer at the first set. The node runs in a namespace of its own,
    apart from the module's FK node."""
    ns = "/pcckit_fkf"
    proc = _start("--controller", "none", "--estimator", "fkf", "--ros-args", "-r", f"__ns:={ns}")
    try:
        pubs = {i: ros.create_publisher(Imu, f"{ns}/imu_{i + 1}", qos_profile_sensor_data) for i in range(N)}
        inbox = Inbox(ros, {f"{ns}/configuration/estimated": JointState})
        got = inbox.got[f"{ns}/configuration/estimated"]
        msgs = _imu_messages(CONFIG)
        first = inbox.spin_until(lambda: _publish(pubs, msgs) or got, timeout=60)
        assert first, proc.stderr.read() if proc.poll() is not None else "no estimate within 60 s"
        assert not _close_configs(_alpha_beta(got[0]), CONFIG, 1e-6)

        def converged():
            return bool(got) and _close_configs(_alpha_beta(got[-1]), CONFIG, 1e-6)

        assert _publish_until(inbox, pubs, msgs, converged, timeout=30), got[-1:]
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=20)


class _Captured:
    """A publisher stand-in: what the node's outputs hand it."""

    def __init__(self):
        self.sent = []

    def publish(self, data):
        self.sent.append(data)

    def get_subscription_count(self):
        return 1


def test_refilled_messages_are_the_serialization_of_their_numbers():
    """CdrTemplate: refilled bytes deserialize (rclpy) to the message of those numbers, for frame_ids
    of every length mod 8 (the fields' alignment), non-finite values and stamps included; a wrong
    count is refused, and a value placed in no field or in two is refused at the template."""
    from rclpy.serialization import deserialize_message, serialize_message

    from pcckit.ros2.cdr import CdrTemplate

    rng = np.random.default_rng(5)
    for n in range(0, 17):
        def make(v, stamp, frame="f" * n):
            m = PoseStamped()
            m.header.frame_id = frame
            m.header.stamp.sec, m.header.stamp.nanosec = stamp
            m.pose.position = Point(x=v[0], y=v[1], z=v[2])
            m.pose.orientation = Quaternion(x=v[3], y=v[4], z=v[5], w=v[6])
            return m

        t = CdrTemplate(make, 7, serialize_message)
        for _ in range(3):
            v = rng.normal(size=7)
            v[int(rng.integers(0, 7))] = [math.nan, math.inf, -math.inf, 0.0][int(rng.integers(0, 4))]
            stamp = (int(rng.integers(0, 2**31)), int(rng.integers(0, 10**9)))
            m = deserialize_message(t.fill(v, stamp), PoseStamped)
            got = [m.pose.position.x, m.pose.position.y, m.pose.position.z,
                   m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w]
            np.testing.assert_array_equal(got, v)
            assert (m.header.stamp.sec, m.header.stamp.nanosec) == stamp and m.header.frame_id == "f" * n
        with pytest.raises(ValueError, match="6 values"):
            t.fill(np.zeros(6))
    with pytest.raises(ValueError, match="value 1"):  # value 1 written nowhere
        CdrTemplate(lambda v, s: make(np.r_[v[0], 0.0, v[2:]], s), 7, serialize_message)
    with pytest.raises(ValueError, match="value 0"):  # value 0 written twice
        CdrTemplate(lambda v, s: make(np.r_[v[0], v[0], v[1:6]], s), 7, serialize_message)


def test_the_node_outputs_carry_their_numbers():
    """Each output of the node, refilled from its template, deserializes to what it was given: a pose
    with the rotation's quaternion (scipy's, up to sign), a joint state with and without velocities
    and efforts, a wrench, a covariance, an IMU, a point, and the shape's markers (`shape_markers`'
    numbers, frame and ids)."""
    from rclpy.serialization import deserialize_message
    from scipy.spatial.transform import Rotation

    from geometry_msgs.msg import PoseWithCovarianceStamped, WrenchStamped
    from pcckit.io.record import shape_markers
    from pcckit.ros2.node import ImuOut, JointsOut, PointOut, PoseCovarianceOut, PoseOut, ShapeOut, WrenchOut

    rng = np.random.default_rng(8)
    stamp = (1766320000, 123456789)

    def stamped(m, frame="base_link"):
        return (m.header.stamp.sec, m.header.stamp.nanosec) == stamp and m.header.frame_id == frame

    for _ in range(3):
        p, R = rng.normal(size=3), Rotation.random(random_state=rng)
        out = PoseOut(_Captured(), "base_link")
        out.publish(stamp, p, R.as_matrix())
        m = deserialize_message(out.publisher.sent[-1], PoseStamped)
        o = m.pose.orientation
        assert stamped(m) and np.allclose([m.pose.position.x, m.pose.position.y, m.pose.position.z], p, 0, 0)
        assert abs(abs(np.dot([o.x, o.y, o.z, o.w], R.as_quat())) - 1) < 1e-12

        cov = rng.normal(size=(6, 6))
        out = PoseCovarianceOut(_Captured(), "base_link")
        out.publish(stamp, p, R.as_matrix(), cov)
        m = deserialize_message(out.publisher.sent[-1], PoseWithCovarianceStamped)
        assert stamped(m) and np.array_equal(np.reshape(m.pose.covariance, (6, 6)), cov)
        assert np.array_equal([m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z], p)

        names = [f"tendon_{j}" for j in range(1, 10)]
        out = JointsOut(_Captured(), "base_link", names)
        pos, vel, eff = rng.normal(size=9), rng.normal(size=9), rng.normal(size=9)
        out.publish(stamp, pos)
        out.publish(stamp, pos, vel)
        out.publish(stamp, pos, vel, eff)
        out.publish(stamp, pos, effort=eff)
        a, b, c, d = (deserialize_message(x, JointState) for x in out.publisher.sent)
        assert all(stamped(x) and list(x.name) == names for x in (a, b, c, d))
        assert np.array_equal(a.position, pos) and len(a.velocity) == 0 and len(a.effort) == 0
        assert np.array_equal(b.position, pos) and np.array_equal(b.velocity, vel) and len(b.effort) == 0
        assert np.array_equal(c.position, pos) and np.array_equal(c.velocity, vel) and np.array_equal(c.effort, eff)
        assert np.array_equal(d.position, pos) and len(d.velocity) == 0 and np.array_equal(d.effort, eff)
        for bad in ((pos[:8],), (pos, vel[:8]), (pos, vel, eff[:8])):
            with pytest.raises(ValueError):
                out.publish(stamp, *bad)

        out = WrenchOut(_Captured(), "base_link")
        force, torque = rng.normal(size=3), rng.normal(size=3)
        out.publish(stamp, force, torque)
        out.publish(stamp, force)
        a, b = (deserialize_message(x, WrenchStamped) for x in out.publisher.sent)
        for m, t in ((a, torque), (b, np.zeros(3))):
            f, q = m.wrench.force, m.wrench.torque
            assert stamped(m) and np.array_equal([f.x, f.y, f.z], force) and np.array_equal([q.x, q.y, q.z], t)

        out = ImuOut(_Captured(), "imu_2", [0.5] * 9)
        q, w, acc = R.as_quat(), rng.normal(size=3), rng.normal(size=3)
        out.publish(stamp, q, w, acc)
        m = deserialize_message(out.publisher.sent[-1], Imu)
        assert stamped(m, "imu_2") and list(m.orientation_covariance) == [0.5] * 9
        assert np.array_equal([m.orientation.x, m.orientation.y, m.orientation.z, m.orientation.w], q)
        assert np.array_equal([m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z], w)
        assert np.array_equal([m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z], acc)

        out = PointOut(_Captured(), "base_link")
        out.publish(stamp, p)
        m = deserialize_message(out.publisher.sent[-1], PointStamped)
        assert stamped(m) and np.array_equal([m.point.x, m.point.y, m.point.z], p)

        markers = shape_markers(MODEL, rng.uniform(-0.4, 0.4, MODEL.n_config))
        out = ShapeOut(_Captured(), "base_link")
        out.publish(stamp, markers)
        arr = deserialize_message(out.publisher.sent[-1], MarkerArray)
        assert len(arr.markers) == len(markers)
        for m, mk in zip(arr.markers, markers):
            assert stamped(m) and m.id == mk["id"] and m.type == getattr(Marker, mk["type"]) and m.ns == "pcckit"
            assert np.array_equal([m.pose.position.x, m.pose.position.y, m.pose.position.z], mk["position"])
            o = m.pose.orientation
            assert np.array_equal([o.w, o.x, o.y, o.z], mk["quaternion"])
            assert np.array_equal(np.reshape([(q.x, q.y, q.z) for q in m.points], (-1, 3)),
                                  np.reshape(mk["points"], (-1, 3)))
            assert np.allclose([m.scale.x, m.scale.y, m.scale.z], mk["scale"])
            assert np.allclose([m.color.r, m.color.g, m.color.b, m.color.a], (*mk["color"], 1.0), atol=1e-7)


def test_the_rod_estimator_and_the_load_need_what_they_name(tmp_path):
    """--estimator rod on a model without a [mechanics] table, and --load without a rod plant, stop
    `pcckit ros2` with one line and exit 2."""
    text = (ROOT / "pcckit" / "model" / "models" / "hku-triple.toml").read_text()
    start, stop = text.index("\n[mechanics]"), text.index("\n[control]")
    bare = tmp_path / "no-mechanics.toml"
    bare.write_text(text[:start] + text[stop:])
    for args, words in ((["--model", str(bare), "--estimator", "rod"], "[mechanics]"),
                        (["--sim", "--load", "steps"], "--load needs"),
                        (["--sim", "--plant", "disks", "--load", "gale"], "unknown load")):
        proc = _start(*args)
        out, err = proc.communicate(timeout=60)
        assert proc.returncode == 2 and words in err and "Traceback" not in err, (args, err[-2000:])
        assert len([line for line in err.splitlines() if line.strip()]) == 1, err
