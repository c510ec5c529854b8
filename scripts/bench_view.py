#!/usr/bin/env python3
"""Benchmark: pcckit view on the shipped robot with one browser connected (headless chromium).

- interactor latency, server side: from a target event (as a gizmo drag sends it) to the desired
  shape's scene update sent, over --events targets moving along a path (warm IK each), at --rate
  events per second (a browser sends one per animation frame) while the simulation runs;
- the live simulation's real-time factor over --seconds of wall time.

The simulation's noise seed: the usual one (0) and one never used while developing (20261220), a
run each.

    python scripts/bench_view.py [--events 500] [--seconds 10] [--seeds 0,20261220] [--out docs/bench/view.json]
"""

from __future__ import annotations

import argparse
import json
import socket
import time
from pathlib import Path

import numpy as np

from pcckit.geometry import quaternion_to_rotation, rotation_to_quaternion
from pcckit.viz.view import Viewer
from pcckit.model import load_model


BROWSER = """
import sys
from playwright.sync_api import sync_playwright
with sync_playwright() as p:
    b = p.chromium.launch(executable_path="/usr/bin/chromium",
                          args=["--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--no-sandbox"])
    page = b.new_page(viewport={"width": int(sys.argv[2]), "height": int(sys.argv[3])})
    page.goto(sys.argv[1])
    page.wait_for_selector("canvas", timeout=60000)
    print("ready", flush=True)
    sys.stdin.read()  # until the benchmark closes the pipe
    b.close()
"""


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--events", type=int, default=500)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--width", type=int, default=1280, help="browser viewport")
    ap.add_argument("--height", type=int, default=800)
    ap.add_argument("--pin", action=argparse.BooleanOptionalAction, default=True,
                    help="the browser on the last core, the server on the others (software WebGL needs a core)")
    ap.add_argument("--rate", type=float, default=60.0, help="drag events per second (a browser sends one per frame)")
    ap.add_argument("--seeds", default="0,20261220", help="the usual seed first, then fresh ones")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    rows = [one_run(args, int(seed)) for seed in args.seeds.split(",")]
    if args.out:
        args.out.write_text(json.dumps(rows, indent=1) + "\n")


def one_run(args, seed: int) -> dict:
    import os
    import subprocess
    import sys

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    # The browser runs in a process of its own, as a user's does. Headless chromium renders WebGL in
    # software (SwiftShader) and takes a core for it; with --pin (and 2+ cores) it gets the last
    # core and the server the others, as a browser rendering on a GPU would leave them.
    cpus = sorted(os.sched_getaffinity(0))
    pin = args.pin and len(cpus) > 1
    if pin:
        os.sched_setaffinity(0, cpus[:-1])  # before the server's threads start: they inherit it
    viewer = Viewer(load_model(), "qp", port=port, seed=seed)
    url = viewer.start()
    browser = subprocess.Popen([sys.executable, "-c", BROWSER, url, str(args.width), str(args.height)],
                               stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                               preexec_fn=(lambda: os.sched_setaffinity(0, cpus[-1:])) if pin else None)
    try:
        if browser.stdout.readline().strip() != "ready":
            raise SystemExit("bench_view: the browser did not load the page")
        time.sleep(2)
        sim0, wall0 = viewer.state()["sim_time"], time.perf_counter()
        time.sleep(args.seconds)
        rtf = (viewer.state()["sim_time"] - sim0) / (time.perf_counter() - wall0)
        latency = []
        for k in range(args.events):  # a drag: small moves of position and orientation
            a = 2 * np.pi * k / args.events
            p_k = np.array([0.04 * np.cos(a), 0.04 * np.sin(a), 0.32])
            R_k = quaternion_to_rotation([1.0, 0.1 * np.sin(a), 0.1 * np.cos(a), 0.0])
            viewer.gizmo.position = tuple(p_k)  # what a drag event carries
            viewer.gizmo.wxyz = tuple(rotation_to_quaternion(R_k))
            t0 = time.perf_counter()
            viewer._on_gizmo()  # the gizmo's update callback
            latency.append(time.perf_counter() - t0)
            time.sleep(max(0.0, 1.0 / args.rate - (time.perf_counter() - t0)))
    finally:
        browser.stdin.close()
        browser.wait(timeout=60)
        viewer.stop()
    lat = np.array(latency) * 1e3
    if pin:
        os.sched_setaffinity(0, cpus)
    row = {"seed": seed, "events": args.events, "event_rate_hz": args.rate, "browser_pinned": pin, "latency_ms_median": float(np.median(lat)), "latency_ms_p99": float(np.percentile(lat, 99)),
           "latency_ms_max": float(lat.max()), "real_time_factor": rtf, "seconds": args.seconds}
    print(f"| interactor event to scene update (server side), {args.events} events | median {row['latency_ms_median']:.2f} ms, "
          f"p99 {row['latency_ms_p99']:.2f} ms, max {row['latency_ms_max']:.2f} ms |")
    print(f"| live simulation with one browser connected, {args.seconds:.0f} s, seed {seed} | real-time factor {rtf:.3f} |")
    return row


if __name__ == "__main__":
    main()
