#!/usr/bin/env python3
"""Calibration speed: `pcckit calibrate`'s work on 200, 1000 and 3000 static samples of the
shipped robot (collected on the PCC plant with a tracker 0.4 m away), median of several runs.

Rows: the whole calibration as the CLI runs it (a fresh `Calibration`: its CasADi functions, the
IPOPT solver, the FK starts, the solves, the covariance and the report's FK errors), and a second
solve on the same object (solver reused), and whether the calibration converged (IPOPT solved it
and the residuals are at the sensors' noise). Every count is collected with its usual seed (the
count) and a fresh one (the count + 20261220). Writes docs/bench/calibration.json.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from pathlib import Path

import casadi as ca
import tomlkit

from pcckit.calibration.calibrate import calibrate, fk_starts, parse_sample
from pcckit.sim.collect import collect
from pcckit.model import load_model
from pcckit.model.robot import shipped_model_path

ROOT = Path(__file__).resolve().parents[1]
FRESH = 20261220  # added to each count: a seed never used while developing


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--counts", type=int, nargs="+", default=[200, 1000, 3000])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", default=str(ROOT / "docs" / "bench" / "calibration.json"))
    ap.add_argument("--work", default="/tmp/pcckit-bench-calibration")
    args = ap.parse_args()
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    doc = tomlkit.parse(shipped_model_path().read_text())
    doc["plant"]["tracker_position"] = [0.05, -0.02, 0.4]
    doc["plant"]["tracker_quaternion"] = [0.9848077530122081, 0.0, 0.0, 0.17364817766693033]
    path = work / "robot.toml"
    path.write_text(tomlkit.dumps(doc))
    model = load_model(path)
    rows = []
    for count, seed in [(c, s) for c in args.counts for s in (c, c + FRESH)]:
        lines, _ = collect(model, count, "pcc", seed=seed)
        samples = [parse_sample(model, x) for x in lines]
        whole, again, iterations = [], [], []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            report = calibrate(model, samples)
            whole.append(time.perf_counter() - t0)
            iterations.append(report.result.iterations)
            starts = fk_starts(model, samples)
            t0 = time.perf_counter()
            report.calibration.solve(samples, start_u=starts)
            again.append(time.perf_counter() - t0)
        rows.append({"samples": count, "seed": seed, "noise_ratio": report.result.noise_ratio, "whole_median_s": statistics.median(whole), "whole_max_s": max(whole),
                     "solve_again_median_s": statistics.median(again), "ipopt_iterations": iterations[0],
                     "converged": report.converged})
        print(f"{count:6d} samples, seed {seed}: converged {report.converged}, whole {rows[-1]['whole_median_s']:.2f} s (max {max(whole):.2f}), "
              f"second solve {rows[-1]['solve_again_median_s']:.2f} s, {iterations[0]} IPOPT iterations")
    out = {"machine": {"python": sys.version.split()[0], "casadi": ca.__version__, "cpu": platform.processor() or
                       platform.machine()}, "repeat": args.repeat, "rows": rows, "goal_1000_samples_s": 5.0}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
