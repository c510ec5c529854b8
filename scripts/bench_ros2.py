"""`pcckit ros2` on a live graph: message-to-answer latencies, the simulated loop's pace and tracking,
and the node's memory under a long stream of messages (run with a Python 3.12 that has the ros2
extra: pip install -e ".[ros2]").

- **IMU in to configuration/estimated out**: a set of IMU readings (one message per end disk) is
  published, and the time until the node's estimate arrives here is taken, one set at a time;
  readings of random configurations within the bending bounds.
- **Target in to configuration/desired out**: the same for random reachable tip poses
  (PoseStamped), each IK warm-started from the last answer, as the node runs.
- **--sim**: `pcckit ros2 --sim --scenario circle3d --controller qp` (the robot in a process of
  its own), its real-time factor as the simulated robot reports it on /diagnostics, with only
  /diagnostics taken here; then again with tip/true and target/position taken here too, and the
  tip's RMS error against the target over the last 8 s; the usual noise seed (0) and a fresh one
  (20261220).
- **Memory**: the node's resident memory after the first 10 % and after all of N IMU messages
  (default 100,000) sent at 1 kHz.

Both processes run on this machine's two cores with this process's own subscriber; the times
are wall times of the whole round trip through DDS.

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
GOALS = {"imu_p99_ms": 1.0, "target_p99_ms": 2.0, "real_time_factor": 1.0}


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
import os, rclpy
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Imu, JointState
rclpy.init()
node = rclpy.create_node("echo", namespace="/pcckit_echo")
out = node.create_publisher(JointState, "echo", 10)
def answer(msg):
    reply = JointState()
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
    got = {"estimated": [], "desired": [], "diagnostics": [], "tip": [], "target": []}
    bench.create_subscription(JointState, "configuration/estimated", lambda m: got["estimated"].append(time.perf_counter()), 10)
    bench.create_subscription(JointState, "configuration/desired", lambda m: got["desired"].append(time.perf_counter()), 10)
    imu_pubs = [bench.create_publisher(Imu, f"imu_{i + 1}", qos_profile_sensor_data) for i in range(n)]
    target_pub = bench.create_publisher(PoseStamped, "target", 10)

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
    bench.create_subscription(JointState, "/pcckit_echo/echo", lambda m: got["echo"].append(time.perf_counter()), 10)
    ping = bench.create_publisher(Imu, "/pcckit_echo/ping", qos_profile_sensor_data)
    echo = subprocess.Popen([sys.executable, "-c", ECHO], env={**os.environ}, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    while not got["echo"]:  # until the echo hears us
        ping.publish(Imu())
        rclpy.spin_once(bench, timeout_sec=0.05)
    node = _start("--controller", "none")
    try:
        warm = imu_set(random_config())
        while not got["estimated"]:  # until the node hears us
            for p, m in zip(imu_pubs, warm):
                p.publish(m)
            rclpy.spin_once(bench, timeout_sec=0.05)
        time.sleep(0.5)
        rclpy.spin_once(bench, timeout_sec=0.05)
        def round_trips(messages, answer: str, goal: float) -> dict:
            """Each item of ``messages`` ((publisher, message) pairs) sent, then the time until the
            node's next ``answer`` arrives, one item at a time."""
            lat, lost = [], 0
            for item in messages:
                before = len(got[answer])
                for pub, msg in item:
                    pub.publish(msg)
                sent = time.perf_counter()
                if wait(answer, before + 1):
                    lat.append(got[answer][before] - sent)
                else:
                    lost += 1
            ms = np.array(lat) * 1e3
            out = {"samples": len(lat), "lost": lost, "median_ms": float(np.median(ms)),
                   "p99_ms": float(np.percentile(ms, 99)), "max_ms": float(ms.max())}
            return out if goal is None else {**out, "goal_p99_ms": goal}

        def pose_target(u):
            p, R, _ = lib.maps(u)
            msg = PoseStamped()
            msg.header.frame_id = "base"
            msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(x) for x in p)
            q = rotation_to_quaternion(R)
            msg.pose.orientation = Quaternion(w=float(q[0]), x=float(q[1]), y=float(q[2]), z=float(q[3]))
            return [(target_pub, msg)]

        result["echo_floor"] = round_trips([[(ping, Imu())] for _ in range(args.samples)], "echo", None)
        echo.kill()
        echo.wait(timeout=10)
        result["imu_to_estimate"] = round_trips(
            [list(zip(imu_pubs, imu_set(random_config()))) for _ in range(args.samples)], "estimated", GOALS["imu_p99_ms"])
        result["target_to_desired"] = round_trips(
            [pose_target(random_config()) for _ in range(args.samples)], "desired", GOALS["target_p99_ms"])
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

    # the simulated loop
    def sim_run(seed, watch_tip: bool):
        """One --sim run: the robot's real-time factor from /diagnostics, and with ``watch_tip`` the
        tip's RMS error (this process then takes tip/true and target/position at 1 kHz, a load of
        its own on the two cores)."""
        for key in ("diagnostics", "tip", "target"):
            got[key].clear()
        subs = []
        if watch_tip:
            subs = [bench.create_subscription(PoseStamped, "tip/true", lambda m: got["tip"].append(m), 10),
                    bench.create_subscription(PointStamped, "target/position", lambda m: got["target"].append(m), 10)]
        sim = _start("--sim", "--scenario", "circle3d", "--speed", "1.3", "--controller", "qp", "--seed", str(seed))
        try:
            end, t_first = time.monotonic() + args.sim_seconds + 30, None
            while time.monotonic() < end and (t_first is None or time.monotonic() - t_first < args.sim_seconds):
                rclpy.spin_once(bench, timeout_sec=0.01)
                if got["diagnostics"] and t_first is None:
                    t_first = time.monotonic()
        finally:
            _stop(sim)
            for s in subs:
                bench.destroy_subscription(s)
        values = lambda key: [float(v.value) for arr in got["diagnostics"] for st in arr.status  # noqa: E731
                              if st.name == "pcckit: simulated robot" for v in st.values if v.key == key]
        rtf, overall = values("real_time_factor"), values("real_time_factor_overall")
        out = {"seed": seed, "watching_the_tip": watch_tip,
               "real_time_factor_median": float(np.median(rtf[2:])) if len(rtf) > 2 else None,
               "real_time_factor_overall": overall[-1] if overall else None,
               "goal_real_time_factor": GOALS["real_time_factor"]}
        if watch_tip:
            stamp = lambda m: round(m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec, 4)  # noqa: E731
            targets = {stamp(m): m.point for m in got["target"]}
            t_last = max(targets) if targets else 0.0
            err = [math.dist((m.pose.position.x, m.pose.position.y, m.pose.position.z), (q.x, q.y, q.z))
                   for m in got["tip"] if (q := targets.get(stamp(m))) is not None and stamp(m) > t_last - 8.0]
            out.update({"tip_rms_error_mm": float(np.sqrt(np.mean(np.square(err)))) * 1e3 if err else None,
                        "scored_pairs": len(err)})
        return out

    bench.create_subscription(DiagnosticArray, "/diagnostics", lambda m: got["diagnostics"].append(m), 10)
    runs = [sim_run(seed, watch) for seed in (0, 20261220) for watch in (False, True)]
    result["sim"] = {"command": "pcckit ros2 --sim --scenario circle3d --speed 1.3 --controller qp", "runs": runs}
    bench.destroy_node()
    rclpy.shutdown()
    Path(args.out).write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
