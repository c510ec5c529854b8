"""`pcckit ros2` on a live graph: message-to-answer latencies, the simulated loop's pace and tracking,
and the node's memory under a long stream of messages (run with a Python 3.12 that has the ros2
extra: pip install -e ".[ros2]").

- **IMU in to configuration/estimated out**: a set of IMU readings (one message per end disk) is
  published, one set at a time; readings of random configurations within the bending bounds.
- **Target in to configuration/desired out**: the same for random reachable tip poses
  (PoseStamped), each IK warm-started from the last answer, as the node runs.

  Two times for each answer, on the one system clock:
  - *in to out*: from just before this process publishes the last message of the set to the
    node's publication of its answer (the answer's DDS source timestamp, which DDS takes inside
    the node's publish): the node's whole path, the DDS hop in included;
  - *round trip*: until the answer has reached this process's own subscriber (rclpy's Python
    executor here: its own wake-up is in this figure).

  Meanwhile this process takes every output of the node (configuration, tips, tendons, shape,
  diagnostics), so the node computes and publishes all of them, as it does for a viewer.
- **The floor**: the same two times for a bare rclpy node (the same executor as pcckit's) that
  answers each Imu with a JointState and computes nothing.
- **--sim**: `pcckit ros2 --sim --scenario circle3d --controller qp` (the robot in a process of
  its own), its real-time factor as the simulated robot reports it on /diagnostics, with three
  loads taken here (TAKEN): /diagnostics alone (the node then publishes no output nobody takes);
  tip/true and target/position too, and the tip's RMS error against the target over the last
  8 s; and every output of the node as well. The usual noise seed (0) and a fresh one (20261220).
- **Memory**: the node's resident memory after the first 10 % and after all of N IMU messages
  (default 100,000) sent at 1 kHz.

The floor, the IMU sets and the targets run in ROUNDS rounds, in turn (the machine's slow spells
fall on all three alike); the figures pool the rounds, each round's p99 beside them.

Both processes, and this one, run on this machine's two cores.

    python scripts/bench_ros2.py [--samples 2000] [--messages 100000] [--sim-seconds 20] [--out docs/bench/ros2.json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
GOALS = {"imu_p99_ms": 1.0, "target_p99_ms": 2.0}
#: what the benchmark takes from the --sim loop: the robot's pace alone; the tip and its target,
#: to score the tracking; and every output of the node as well, as a viewer of it all would
TAKEN = ("/diagnostics", "tip/true, target/position", "everything")
KEEPS_PACE = 0.995  # the median real-time factor of 1 s windows, 1.00 to three figures
ROUNDS = 5  # the latency cases run in this many rounds, in turn


def _start(*args):
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen([sys.executable, "-m", "pcckit.cli", "ros2", *args], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, env=env)


def _stop(proc):
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()


ECHO = """
import rclpy
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Imu, JointState
rclpy.init()
node = rclpy.create_node("echo", namespace="/pcckit_echo")
out = node.create_publisher(JointState, "echo", 10)
reply = JointState()
def answer(msg):
    reply.header = msg.header
    out.publish(reply)
node.create_subscription(Imu, "ping", answer, qos_profile_sensor_data)
try:
    from rclpy.experimental import EventsExecutor as Executor
except ImportError:
    from rclpy.executors import SingleThreadedExecutor as Executor
ex = Executor()
ex.add_node(node)
try:
    while rclpy.ok():
        ex.spin_once(timeout_sec=0.1)  # as pcckit ros2 spins
except BaseException:
    pass
"""


def _rss_kb(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return -1


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=2000)
    ap.add_argument("--messages", type=int, default=100_000)
    ap.add_argument("--sim-seconds", type=float, default=20.0)
    ap.add_argument("--out", default=str(ROOT / "docs" / "bench" / "ros2.json"))
    args = ap.parse_args()
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.setdefault("ROS_DOMAIN_ID", str(100 + os.getpid() % 100))

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PointStamped, PoseStamped, Quaternion
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import Imu, JointState
    from visualization_msgs.msg import MarkerArray

    from pcckit.geometry import rotation_to_quaternion, to_bending
    from pcckit.model import load_model
    from pcckit.native.clib import load
    from pcckit.ros2.convert import imu_orientation
    from pcckit.symbolic import model_functions

    model = load_model(None)
    n = model.n_sections
    lib, fns = load(model, "double"), model_functions(model)
    rng = np.random.default_rng(2026)

    def random_config():
        a = np.array(model.max_bending) * np.sqrt(rng.uniform(0, 1, n)) * 0.9
        return to_bending(np.column_stack([a, rng.uniform(-math.pi, math.pi, n)]))

    rclpy.init()
    bench = rclpy.create_node("pcckit_bench", namespace="/pcckit")
    got = {"estimated": [], "desired": []}

    def arrival(key):  # (when it arrived here, when the sender published it), ns on the system clock
        return lambda m, info: got[key].append((time.time_ns(), info["source_timestamp"]))

    bench.create_subscription(JointState, "configuration/estimated", arrival("estimated"), 10)
    bench.create_subscription(JointState, "configuration/desired", arrival("desired"), 10)
    imu_pubs = [bench.create_publisher(Imu, f"imu_{i + 1}", qos_profile_sensor_data) for i in range(n)]
    target_pub = bench.create_publisher(PoseStamped, "target", 10)

    def watch_outputs():
        """Subscriptions to every output of the node, as a viewer takes them (what arrives is dropped)."""
        drop = lambda m: None  # noqa: E731
        return [bench.create_subscription(t, name, drop, 10) for t, name in (
            (PoseStamped, "tip/estimated"), (PoseStamped, "tip/desired"), (JointState, "tendons/desired"),
            (MarkerArray, "shape"), (DiagnosticArray, "/diagnostics"))]

    def wait(key, count, timeout=2.0):
        end = time.perf_counter() + timeout
        while len(got[key]) < count and time.perf_counter() < end:
            rclpy.spin_once(bench, timeout_sec=0.001)
        return len(got[key]) >= count

    def imu_set(u):
        rp = np.asarray(fns.imu_roll_pitch(u), float).ravel()
        msgs = []
        for i in range(n):
            m = Imu()
            m.header.frame_id = f"imu_{i + 1}"
            x, y, z, w = imu_orientation(float(rp[2 * i]), float(rp[2 * i + 1]))
            m.orientation = Quaternion(x=x, y=y, z=z, w=w)
            msgs.append(m)
        return msgs

    result = {"model": model.name, "machine": {"cpus": os.cpu_count(), "python": sys.version.split()[0]}}
    # the floor: one Imu to a bare rclpy node and one JointState back, the same executor, nothing computed
    got["echo"] = []
    bench.create_subscription(JointState, "/pcckit_echo/echo", arrival("echo"), 10)
    ping = bench.create_publisher(Imu, "/pcckit_echo/ping", qos_profile_sensor_data)
    echo = subprocess.Popen([sys.executable, "-c", ECHO], env={**os.environ}, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    while not got["echo"]:  # until the echo hears us
        ping.publish(Imu())
        rclpy.spin_once(bench, timeout_sec=0.05)
    node = _start("--controller", "none")
    watching = watch_outputs()
    try:
        warm = imu_set(random_config())
        while not got["estimated"]:  # until the node hears us
            for p, m in zip(imu_pubs, warm):
                p.publish(m)
            rclpy.spin_once(bench, timeout_sec=0.05)
        time.sleep(0.5)
        rclpy.spin_once(bench, timeout_sec=0.05)
        def round_trips(messages, answer: str):
            """Each item of ``messages`` ((publisher, message) pairs) sent, then the node's next
            ``answer`` awaited, one item at a time: (in to out, round trip (ms), answers lost)."""
            in_out, trip, lost = [], [], 0
            for item in messages:
                before = len(got[answer])
                for pub, msg in item[:-1]:
                    pub.publish(msg)
                sent = time.time_ns()
                item[-1][0].publish(item[-1][1])
                if wait(answer, before + 1):
                    arrived, published = got[answer][before]
                    in_out.append((published - sent) * 1e-6)
                    trip.append((arrived - sent) * 1e-6)
                else:
                    lost += 1
            return in_out, trip, lost

        def stats(ms) -> dict:
            return {"median_ms": float(np.median(ms)), "p99_ms": float(np.percentile(ms, 99)), "max_ms": float(np.max(ms))}

        def pose_target(u):
            p, R, _ = lib.maps(u)
            msg = PoseStamped()
            msg.header.frame_id = "base"
            msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(x) for x in p)
            q = rotation_to_quaternion(R)
            msg.pose.orientation = Quaternion(w=float(q[0]), x=float(q[1]), y=float(q[2]), z=float(q[3]))
            return [(target_pub, msg)]

        # the three in ROUNDS rounds, taken in turn, so that the machine's slow spells fall on all
        # three alike; the figures pool the rounds, and each round's p99 is given beside them
        per_round = args.samples // ROUNDS
        cases = {"echo_floor": (lambda: [(ping, Imu())], "echo", None),
                 "imu_to_estimate": (lambda: list(zip(imu_pubs, imu_set(random_config()))), "estimated",
                                     GOALS["imu_p99_ms"]),
                 "target_to_desired": (lambda: pose_target(random_config()), "desired", GOALS["target_p99_ms"])}
        pooled = {name: ([], [], 0, []) for name in cases}
        for _ in range(ROUNDS):
            for name, (make, answer, _goal) in cases.items():
                in_out, trip, lost = round_trips([make() for _ in range(per_round)], answer)
                pooled[name][0].extend(in_out)
                pooled[name][1].extend(trip)
                pooled[name][3].append(float(np.percentile(in_out, 99)))
                pooled[name] = (*pooled[name][:2], pooled[name][2] + lost, pooled[name][3])
        echo.kill()
        echo.wait(timeout=10)
        for name, (_make, _answer, goal) in cases.items():
            in_out, trip, lost, p99s = pooled[name]
            result[name] = {"samples": len(in_out), "lost": lost, "rounds": ROUNDS, "in_to_out": stats(in_out),
                            "in_to_out_p99_ms_per_round": p99s, "round_trip": stats(trip),
                            **({"goal_in_to_out_p99_ms": goal} if goal is not None else {})}
        # memory under a long stream at 1 kHz
        stream = [imu_set(random_config()) for _ in range(50)]
        rss, t0, k = {}, time.perf_counter(), 0
        while k < args.messages:
            msgs = stream[(k // n) % len(stream)]
            imu_pubs[k % n].publish(msgs[k % n])
            k += 1
            if k == args.messages // 10:
                rss["after_10_percent_kb"] = _rss_kb(node.pid)
            next_t = t0 + k * 1e-3
            while time.perf_counter() < next_t:
                rclpy.spin_once(bench, timeout_sec=0)
        time.sleep(1.0)
        rss["after_all_kb"] = _rss_kb(node.pid)
        result["memory"] = {"messages": args.messages, "rate_hz": args.messages / (time.perf_counter() - t0), **rss,
                            "growth_kb": rss["after_all_kb"] - rss["after_10_percent_kb"], "alive": node.poll() is None}
    finally:
        _stop(node)
        for sub in watching:
            bench.destroy_subscription(sub)

    # the simulated loop, watched by a node of its own on the events executor (pcckit's): the
    # 1 kHz streams are taken raw and decoded after the run, so this process loads the two cores
    # about as a recorder does
    bench.destroy_node()
    from rclpy.serialization import deserialize_message

    try:
        from rclpy.experimental import EventsExecutor as Executor
    except ImportError:  # pragma: no cover - older rclpy
        from rclpy.executors import SingleThreadedExecutor as Executor

    def sim_run(seed, taken: str):
        """One --sim run: the robot's real-time factor from /diagnostics; unless ``taken`` is
        "/diagnostics", the tip's RMS error from tip/true and target/position, taken here at 1 kHz
        (with "everything", all the node's outputs too)."""
        watcher = rclpy.create_node("pcckit_bench_sim", namespace="/pcckit")
        diagnostics, raw = [], {"tip/true": [], "target/position": []}
        watcher.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, 10)
        if taken != "/diagnostics":
            for name, t in (("tip/true", PoseStamped), ("target/position", PointStamped)):
                watcher.create_subscription(t, name, raw[name].append, 10, raw=True)
        if taken == "everything":
            for t, name in ((JointState, "configuration/estimated"), (JointState, "configuration/desired"),
                            (PoseStamped, "tip/estimated"), (PoseStamped, "tip/desired"),
                            (JointState, "tendons/desired"), (MarkerArray, "shape")):
                watcher.create_subscription(t, name, lambda m: None, 10, raw=True)
        executor = Executor()
        executor.add_node(watcher)
        sim = _start("--sim", "--scenario", "circle3d", "--speed", "1.3", "--controller", "qp", "--seed", str(seed))
        try:
            end, t_first = time.monotonic() + args.sim_seconds + 30, None
            while time.monotonic() < end and (t_first is None or time.monotonic() - t_first < args.sim_seconds):
                executor.spin_once(timeout_sec=0.01)
                if diagnostics and t_first is None:
                    t_first = time.monotonic()
        finally:
            _stop(sim)
            executor.shutdown()
            watcher.destroy_node()
        values = lambda key: [float(v.value) for arr in diagnostics for st in arr.status  # noqa: E731
                              if st.name == "pcckit: simulated robot" for v in st.values if v.key == key]
        rtf, overall, stalls = values("real_time_factor"), values("real_time_factor_overall"), values("fell_behind")
        windows = rtf[2:-1]  # the windows wholly inside the run (the robot starts and stops in the others)
        out = {"seed": seed, "taken_here": taken,
               "real_time_factor_median": float(np.median(windows)) if windows else None,
               "real_time_factor_worst": float(np.min(windows)) if windows else None,
               "real_time_factor_overall": overall[-1] if overall else None,
               "windows": len(windows), "stalls": int(stalls[-1]) if stalls else None,
               "longest_stall_s": values("longest_stall_s")[-1] if stalls else None}
        if taken != "/diagnostics":
            tips = [deserialize_message(b, PoseStamped) for b in raw["tip/true"]]
            stamp = lambda m: round(m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec, 4)  # noqa: E731
            targets = {stamp(m): m.point for m in (deserialize_message(b, PointStamped) for b in raw["target/position"])}
            t_last = max(targets) if targets else 0.0
            err = [math.dist((m.pose.position.x, m.pose.position.y, m.pose.position.z), (q.x, q.y, q.z))
                   for m in tips if (q := targets.get(stamp(m))) is not None and stamp(m) > t_last - 8.0]
            out.update({"tip_rms_error_mm": float(np.sqrt(np.mean(np.square(err)))) * 1e3 if err else None,
                        "scored_pairs": len(err)})
        return out

    runs = [sim_run(seed, taken) for seed in (0, 20261220) for taken in TAKEN]
    # a robot paced by the wall clock cannot run faster than it: "a real-time factor >= 1" is read
    # as keeping pace, the median 1 s window at 1.00 to three figures
    result["sim"] = {"command": "pcckit ros2 --sim --scenario circle3d --speed 1.3 --controller qp",
                     "keeps_pace_at": KEEPS_PACE, "runs": runs}
    rclpy.shutdown()
    Path(args.out).write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
