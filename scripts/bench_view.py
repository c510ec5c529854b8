#!/usr/bin/env python3
"""Benchmark: pcckit view on the shipped robot with one browser connected (headless chromium).

- interactor latency, server side: from a target event (as a gizmo drag sends it) to the desired
  shape's scene update sent, over --events targets moving along a path (warm IK each);
- the live simulation's real-time factor over --seconds of wall time.

    python scripts/bench_view.py [--events 500] [--seconds 10] [--out docs/bench/view.json]
"""

from __future__ import annotations

import argparse
import json
import socket
import time
from pathlib import Path

import numpy as np

from pcckit.runtime.geometry import quaternion_to_rotation, rotation_to_quaternion
from pcckit.runtime.view import Viewer
from pcckit.symbolic import load_model


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--events", type=int, default=500)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    from playwright.sync_api import sync_playwright

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    viewer = Viewer(load_model(), "osqp", port=port)
    url = viewer.start()
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path="/usr/bin/chromium",
                                    args=["--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--no-sandbox"])
        page = browser.new_page(viewport={"width": 1280, "height": 800})
        page.goto(url)
        page.wait_for_selector("canvas", timeout=60000)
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
        browser.close()
    viewer.stop()
    lat = np.array(latency) * 1e3
    row = {"events": args.events, "latency_ms_median": float(np.median(lat)), "latency_ms_p99": float(np.percentile(lat, 99)),
           "latency_ms_max": float(lat.max()), "real_time_factor": rtf, "seconds": args.seconds}
    print(f"| interactor event to scene update (server side), {args.events} events | median {row['latency_ms_median']:.2f} ms, "
          f"p99 {row['latency_ms_p99']:.2f} ms, max {row['latency_ms_max']:.2f} ms |")
    print(f"| live simulation with one browser connected, {args.seconds:.0f} s | real-time factor {rtf:.3f} |")
    if args.out:
        args.out.write_text(json.dumps(row, indent=1) + "\n")


if __name__ == "__main__":
    main()
