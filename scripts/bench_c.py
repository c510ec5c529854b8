#!/usr/bin/env python3
"""Benchmark: the generated C solvers (double and float) on the core benchmark's targets.

Builds runtime/ with CMake (Release) for both precisions, times every IK and FK solve in C
(best of 5 repeats per target, the machine is shared), and in the same run times IPOPT and the
paper's Algorithm 2 (C, PCC_ALG_PAPER) on a subset, reported as ratios to the C LM median.
Targets are JSON lines with scipy's quaternions, read by the CLI's line parser
(bench_kinematics.json_targets); success is the C status PCC_OK (the converged flag), and
PCC_NEAREST is counted apart. Every row is given for the usual seed and a fresh one.

    python scripts/bench_c.py [--n 10000] [--ipopt-n 300] [--paper-n 300] [--seeds 1,20261220] [--out docs/bench/c.json]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_kinematics import (SEEDS, json_lines, json_targets, near_straight_configs,  # noqa: E402
                              random_configs)

from pcckit.runtime.clib import load  # noqa: E402
from pcckit.runtime.ik import Target, solve_ik  # noqa: E402
from pcckit.symbolic import load_model, model_functions  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def build(tmp: Path, precision: str) -> Path:
    b = tmp / precision
    flag = "ON" if precision == "float" else "OFF"
    subprocess.run(["cmake", "-S", str(ROOT / "runtime"), "-B", str(b), "-DCMAKE_BUILD_TYPE=Release",
                    f"-DPCC_FLOAT={flag}"], check=True, capture_output=True)
    subprocess.run(["cmake", "--build", str(b), "-j2", "--target", "pcckit_bench"], check=True, capture_output=True)
    return b / "pcckit_bench"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10000)
    ap.add_argument("--ipopt-n", type=int, default=300)
    ap.add_argument("--paper-n", type=int, default=300)
    ap.add_argument("--near-n", type=int, default=10000, help="near-straight targets (alpha_i in [0, 1e-3])")
    ap.add_argument("--seeds", default=",".join(map(str, SEEDS)), help="the usual seed first, then fresh ones")
    ap.add_argument("--out")
    args = ap.parse_args()

    model = load_model()
    fns = model_functions(model)
    seeds = [int(x) for x in args.seeds.split(",")]
    targets = []

    def bench_input(configs, keep):
        lines = [str(len(configs))]
        for u, t in zip(configs, json_targets(json_lines(fns, configs))):
            rp = np.asarray(fns.imu_roll_pitch(u), float).ravel()
            if keep:
                targets.append(t)
            lines.append(" ".join(repr(float(x)) for x in np.concatenate([t.position, t.rotation.ravel(order="F"), rp])))
        return "\n".join(lines) + "\n"

    inputs = []
    for k, seed in enumerate(seeds):
        inputs.append((seed, bench_input(random_configs(model, args.n, np.random.default_rng(seed)), k == 0),
                       bench_input(near_straight_configs(model, args.near_n, np.random.default_rng(seed + 1)), False)))

    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        for precision in ("double", "float"):
            exe = build(Path(tmp), precision)
            for seed, data, near_data in inputs:
                tag = f"{precision}, seed {seed}"
                out = subprocess.run([str(exe), "repeat"], input=near_data, capture_output=True, text=True,
                                     check=True).stdout
                a = np.array([[float(x) for x in line.split()] for line in out.splitlines()])
                rows[f"{tag}, near straight"] = {
                    "targets": len(a), "ik_converged_rate": float(np.mean(a[:, 0] == 0)),
                    "ik_nearest_rate": float(np.mean(a[:, 0] == 2)),
                    "ik_iterations_median": float(np.median(a[:, 1])),
                    "ik_iterations_p99": float(np.percentile(a[:, 1], 99)),
                    "ik_time_median_us": float(np.median(a[:, 2]) / 1e3)}
                out = subprocess.run([str(exe), "repeat"], input=data, capture_output=True, text=True, check=True).stdout
                a = np.array([[float(x) for x in line.split()] for line in out.splitlines()])
                rows[tag] = {
                    "targets": len(a),
                    "ik_converged_rate": float(np.mean(a[:, 0] == 0)),
                    "ik_nearest_rate": float(np.mean(a[:, 0] == 2)),
                    "ik_iterations_median": float(np.median(a[:, 1])),
                    "ik_iterations_p99": float(np.percentile(a[:, 1], 99)),
                    "ik_time_median_us": float(np.median(a[:, 2]) / 1e3),
                    "ik_time_p99_us": float(np.percentile(a[:, 2], 99) / 1e3),
                    "ik_time_max_us": float(a[:, 2].max() / 1e3),
                    "ik_iterations_max": float(a[:, 1].max()),
                    "ik_restarted_rate": float(np.mean(a[:, 8] > 0)),
                    "fk_time_median_us": float(np.median(a[:, 6]) / 1e3),
                    "fk_time_p99_us": float(np.percentile(a[:, 6], 99) / 1e3),
                    "fk_tilt_error_max_rad": float(a[:, 7].max()),
                    "fk_converged_rate": float(np.mean(a[:, 5] == 0)),
                }
                print(tag, rows[tag], file=sys.stderr)

    # the same run: IPOPT (Python/CasADi) and Algorithm 2 (C) on subsets
    sub = targets[: args.ipopt_n]
    times = []
    ok = 0
    for t in sub:
        t0 = time.perf_counter()
        s = solve_ik(model, t, "ipopt")
        times.append(time.perf_counter() - t0)
        ok += s.converged
    ipopt = {"targets": len(sub), "success_rate": ok / len(sub), "time_median_us": float(np.median(times) * 1e6)}
    lib = load(model, "double")
    sub = targets[: args.paper_n]
    t0 = time.perf_counter()
    paper = lib.ik_batch(sub, "paper-gd")
    dt = (time.perf_counter() - t0) / len(sub)
    paper_row = {"targets": len(sub), "success_rate": float(np.mean([s.converged for s in paper])),
                 "time_mean_us": dt * 1e6, "iterations_median": float(np.median([s.iterations for s in paper]))}
    base = rows[f"double, seed {seeds[0]}"]["ik_time_median_us"]
    ipopt["ratio_vs_c_lm_median"] = ipopt["time_median_us"] / base
    paper_row["ratio_vs_c_lm_median"] = paper_row["time_mean_us"] / base
    result = {"seeds": seeds, "target_input": "JSON lines (scipy quaternions) through the CLI's line parser",
              "success": "C status PCC_OK (the converged flag)", "c": rows, "ipopt": ipopt, "paper_gd_c": paper_row}

    print("| solver | targets | IK converged (nearest) | iterations median / p99 / max | IK time median / p99 / max | FK time median / p99 |")
    print("|---|---|---|---|---|---|")
    for prec, r in rows.items():
        if "near" in prec:
            print(f"| C LM ({prec}) | {r['targets']} | {r['ik_converged_rate']:.2%} ({r['ik_nearest_rate']:.2%}) | "
                  f"{r['ik_iterations_median']:.0f} / {r['ik_iterations_p99']:.0f} | {r['ik_time_median_us']:.2f} us | |")
            continue
        print(f"| C LM ({prec}) | {r['targets']} | {r['ik_converged_rate']:.2%} ({r['ik_nearest_rate']:.2%}) | {r['ik_iterations_median']:.0f} / "
              f"{r['ik_iterations_p99']:.0f} / {r['ik_iterations_max']:.0f} | {r['ik_time_median_us']:.2f} / "
              f"{r['ik_time_p99_us']:.1f} / {r['ik_time_max_us']:.0f} us | "
              f"{r['fk_time_median_us']:.3f} / {r['fk_time_p99_us']:.3f} us |")
    print(f"| IPOPT (CasADi) | {ipopt['targets']} | {ipopt['success_rate']:.2%} | | {ipopt['time_median_us']:.0f} us "
          f"({ipopt['ratio_vs_c_lm_median']:.0f}x) | |")
    print(f"| Algorithm 2 (C) | {paper_row['targets']} | {paper_row['success_rate']:.2%} | {paper_row['iterations_median']:.0f} | "
          f"{paper_row['time_mean_us']:.0f} us mean ({paper_row['ratio_vs_c_lm_median']:.0f}x) | |")
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
