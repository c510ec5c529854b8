"""simulate --record: MCAP with ROS 2 messages, read back by two independent decoders (the mcap
ROS 2 decoder and rosbags), with topic rates and the tracking error checked against the run."""

import json
import subprocess
import sys

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from pcckit.io.record import RATES

TOPICS = {
    "/pcckit/target": ("geometry_msgs/PoseStamped", RATES["pose"]),
    "/pcckit/tip/true": ("geometry_msgs/PoseStamped", RATES["pose"]),
    "/pcckit/tip/estimated": ("geometry_msgs/PoseStamped", RATES["state"]),
    "/pcckit/configuration/desired": ("sensor_msgs/JointState", RATES["state"]),
    "/pcckit/configuration/estimated": ("sensor_msgs/JointState", RATES["state"]),
    "/pcckit/configuration/true": ("sensor_msgs/JointState", RATES["state"]),
    "/pcckit/tendons": ("sensor_msgs/JointState", RATES["state"]),
    "/pcckit/imu_1": ("sensor_msgs/Imu", RATES["state"]),
    "/pcckit/imu_2": ("sensor_msgs/Imu", RATES["state"]),
    "/pcckit/imu_3": ("sensor_msgs/Imu", RATES["state"]),
    "/tf": ("tf2_msgs/TFMessage", RATES["tf"]),
    "/pcckit/shape": ("visualization_msgs/MarkerArray", RATES["shape"]),
}


def ros2_messages(path):
    """(topic, schema name, log time, decoded message) by mcap's ROS 2 decoder."""
    with open(path, "rb") as fh:
        for schema, channel, message, msg in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            yield channel.topic, schema.name, message.log_time, msg


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    path = tmp_path_factory.mktemp("rec") / "run.mcap"
    proc = subprocess.run([sys.executable, "-m", "pcckit.cli", "simulate", "--scenario", "circle",
                           "--duration", "0.5", "--record", str(path), "--json"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return path, json.loads(proc.stdout)


def test_topics_schemas_and_counts(recorded, model):
    path, metrics = recorded
    steps = int(round((1.5 + metrics["duration_s"]) / model.plant.time_step))  # approach + scored periods
    counts, schemas = {}, {}
    for topic, schema, _, _ in ros2_messages(path):
        counts[topic] = counts.get(topic, 0) + 1
        schemas[topic] = schema
    assert set(counts) == set(TOPICS)
    for topic, (schema, every) in TOPICS.items():
        assert schemas[topic] == schema
        assert counts[topic] == -(-steps // every), (topic, counts[topic], steps, every)
    assert metrics["record"] == str(path)


def test_two_decoders_agree_and_rms_matches_simulate(recorded, model):
    path, metrics = recorded
    store = get_typestore(Stores.ROS2_HUMBLE)
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        raw = list(reader.iter_messages())
    # the embedded definitions parse on their own (rosbags' msg parser), and decode every message
    for schema in {s.id: s for s, _, _ in raw}.values():
        types = get_types_from_msg(schema.data.decode(), schema.name.replace("/", "/msg/"))
        assert schema.name.replace("/", "/msg/") in types
    decoded_rosbags = {}
    for schema, channel, message in raw:
        msg = store.deserialize_cdr(message.data, schema.name.replace("/", "/msg/"))
        decoded_rosbags.setdefault(channel.topic, []).append((message.log_time, msg))
    decoded_mcap = {}
    for topic, _, ns, msg in ros2_messages(path):
        decoded_mcap.setdefault(topic, []).append((ns, msg))

    def xyz(msg):
        return np.array([msg.pose.position.x, msg.pose.position.y, msg.pose.position.z])

    for topic in ("/pcckit/target", "/pcckit/tip/true"):
        a = np.array([xyz(m) for _, m in decoded_rosbags[topic]])
        b = np.array([xyz(m) for _, m in decoded_mcap[topic]])
        np.testing.assert_array_equal(a, b)
    t = np.array([ns for ns, _ in decoded_rosbags["/pcckit/target"]]) * 1e-9
    target = np.array([xyz(m) for _, m in decoded_rosbags["/pcckit/target"]])
    tip = np.array([xyz(m) for _, m in decoded_rosbags["/pcckit/tip/true"]])
    scored = t >= 1.5 - 1e-9
    rms = float(np.sqrt(np.mean(np.sum((tip[scored] - target[scored]) ** 2, axis=1))))
    assert abs(rms - metrics["rms_tip_error"]) <= 1e-9
    # joint states: names and sizes; tendons carry lengths, commands and tensions
    js = decoded_mcap["/pcckit/configuration/desired"][-1][1]
    assert list(js.name) == ["alpha_1", "beta_1", "alpha_2", "beta_2", "alpha_3", "beta_3"]
    tendons = decoded_rosbags["/pcckit/tendons"][-1][1]
    assert len(tendons.position) == len(tendons.velocity) == len(tendons.effort) == model.n_tendons
    assert np.all(np.asarray(tendons.effort) >= 0) and np.all(np.abs(tendons.velocity) <= model.plant.motor_max_velocity)
    tf = decoded_rosbags["/tf"][-1][1]
    assert [x.child_frame_id for x in tf.transforms] == ["disk_1", "disk_2", "disk_3"]
    last_tip = xyz(decoded_rosbags["/pcckit/tip/true"][-1][1])
    disk3 = tf.transforms[-1].transform.translation
    assert np.linalg.norm(np.array([disk3.x, disk3.y, disk3.z]) - last_tip) < 0.01  # the tip is the last disk
    imu = decoded_mcap["/pcckit/imu_1"][-1][1]
    g = np.array([imu.linear_acceleration.x, imu.linear_acceleration.y, imu.linear_acceleration.z])
    assert abs(np.linalg.norm(g) - 9.81) < 1e-9
    # the backbone ends at the last disk of the true shape
    shape_ns, shape = decoded_rosbags["/pcckit/shape"][-1]
    tf_at = dict(decoded_rosbags["/tf"])[shape_ns]
    end = shape.markers[0].points[-1]
    d3 = tf_at.transforms[-1].transform.translation
    assert np.linalg.norm(np.array([end.x - d3.x, end.y - d3.y, end.z - d3.z])) < 1e-12


def test_streamed_recording_equals_writing_the_run_whole(recorded, model, tmp_path):
    """The CLI's file (chunks streamed to a recording process during the run) is byte for byte the
    file write_mcap writes from the whole run afterwards; odd chunk sizes give it too."""
    from pcckit.io.record import McapRecorder, write_mcap
    from pcckit.sim.simulate import simulate

    path, _ = recorded
    result = simulate(model, "circle", "qp", duration=0.5, record=True)
    whole = tmp_path / "whole.mcap"
    write_mcap(whole, model, result)
    assert whole.read_bytes() == path.read_bytes()
    chunks = tmp_path / "chunks.mcap"
    with McapRecorder(chunks, model) as rec:
        edges = [0, 7, 500, 1234, len(result.t)]
        for a, b in zip(edges[:-1], edges[1:]):
            rec.add(a, result.t[a:b], result.desired[a:b], result.commands[a:b],
                    {k: v[a:b] for k, v in result.log.items()})
        with pytest.raises(ValueError, match="in order"):
            rec.add(3, result.t[:1], result.desired[:1], result.commands[:1], {k: v[:1] for k, v in result.log.items()})
    assert chunks.read_bytes() == path.read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["chunks.mcap", "whole.mcap"]  # no temporary left


def test_failed_run_leaves_the_record_path_as_it_was(tmp_path):
    """A run that fails (here: a bad --speed) exits 2 with a message; the recording is dropped and
    a file already at the path keeps its content; no temporary file stays behind."""
    path = tmp_path / "run.mcap"
    path.write_bytes(b"an older recording")
    proc = subprocess.run([sys.executable, "-m", "pcckit.cli", "simulate", "--scenario", "circle3d",
                           "--speed", "50", "--record", str(path)], capture_output=True, text=True)
    assert proc.returncode == 2, proc.stderr
    assert "speed" in proc.stderr and "Traceback" not in proc.stderr
    assert path.read_bytes() == b"an older recording"
    assert [p.name for p in tmp_path.iterdir()] == ["run.mcap"]
