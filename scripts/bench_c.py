#!/usr/bin/env python3
"""Benchmark: the generated C solvers (double and float) on the core benchmark's targets.

Builds runtime/ with CMake (Release) for both precisions, times every IK and FK solve in C
(best of 5 repeats per target, the machine is shared), and in the same run times IPOPT on a
subset against pcckit's LM, both through Python, and the paper's Algorithm 2 (C, PCC_ALG_PAPER,
translation in decimetres) against the C LM, one solve at a time.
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

from pcckit.native.clib import load  # noqa: E402
from pcckit.solvers.ik import IPOPT_ACCEPTABLE_TOL, IPOPT_TOL, Target, solve_ik  # noqa: E402
from pcckit.model import load_model
from pcckit.symbolic import model_functions  # noqa: E402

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
    targets_of = {}  # seed -> its random targets, as the C benchmark reads them

    def bench_input(configs, seed=None):
        lines = [str(len(configs))]
        for u, t in zip(configs, json_targets(json_lines(fns, configs))):
            rp = np.asarray(fns.imu_roll_pitch(u), float).ravel()
            if seed is not None:
                targets_of.setdefault(seed, []).append(t)
            lines.append(" ".join(repr(float(x)) for x in np.concatenate([t.position, t.rotation.ravel(order="F"), rp])))
        return "\n".join(lines) + "\n"

    inputs = []
    for seed in seeds:
        inputs.append((seed, bench_input(random_configs(model, args.n, np.random.default_rng(seed)), seed),
                       bench_input(near_straight_configs(model, args.near_n, np.random.default_rng(seed + 1)))))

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

    # the same run, like with like: IPOPT (through CasADi's Python interface) against pcckit's LM
    # through Python on the same targets, and Algorithm 2 in C against the C LM, one solve at a time
    ipopt, paper_rows = {}, {}
    lib = load(model, "double")
    for seed in seeds:
        sub = targets_of[seed][:: max(args.n // args.ipopt_n, 1)][: args.ipopt_n]  # the whole set's share of near-straight ones
        t_ip, t_lm, ok, ok_lm = [], [], 0, 0
        for t in sub:
            t0 = time.perf_counter()
            ok += solve_ik(model, t, "ipopt").converged
            t_ip.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            ok_lm += solve_ik(model, t, "lm").converged
            t_lm.append(time.perf_counter() - t0)
        ipopt[f"seed {seed}"] = {"targets": len(sub), "success_rate": ok / len(sub),
                                 "time_median_us": float(np.median(t_ip) * 1e6),
                                 "python_lm_success_rate": ok_lm / len(sub),
                                 "python_lm_time_median_us": float(np.median(t_lm) * 1e6),
                                 "ratio_vs_python_lm_median": float(np.median(t_ip) / np.median(t_lm)),
                                 "settings": f"tol {IPOPT_TOL:g}, acceptable_tol {IPOPT_ACCEPTABLE_TOL:g}, LM's "
                                             "start and restart rows"}
        sub = targets_of[seed][:: max(args.n // args.paper_n, 1)][: args.paper_n]
        times, sols = [], []
        for t in sub:
            t0 = time.perf_counter()
            sols.append(lib.ik(t, "paper-gd"))
            times.append(time.perf_counter() - t0)
        base = rows[f"double, seed {seed}"]["ik_time_median_us"]
        paper_rows[f"seed {seed}"] = {
            "targets": len(sub), "success_rate": float(np.mean([s.converged for s in sols])),
            "time_median_us": float(np.median(times) * 1e6),
            "iterations_median": float(np.median([s.iterations for s in sols])),
            "ratio_vs_c_lm_median": float(np.median(times) * 1e6 / base),
            "note": "one solve at a time through the ctypes binding (the C LM's times are in C): the ratio "
                    "favours the C LM by the call's overhead, about 1 us"}
    result = {"seeds": seeds, "target_input": "JSON lines (scipy quaternions) through the CLI's line parser",
              "success": "C status PCC_OK (the converged flag)", "c": rows, "ipopt": ipopt, "paper_gd_c": paper_rows}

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
    for tag, r in ipopt.items():
        print(f"| IPOPT (CasADi, Python), {tag} | {r['targets']} | {r['success_rate']:.2%} | | {r['time_median_us']:.0f} us "
              f"({r['ratio_vs_python_lm_median']:.1f}x the Python LM's {r['python_lm_time_median_us']:.0f} us) | |")
    for tag, r in paper_rows.items():
        print(f"| Algorithm 2 (C), {tag} | {r['targets']} | {r['success_rate']:.2%} | {r['iterations_median']:.0f} | "
              f"{r['time_median_us']:.0f} us ({r['ratio_vs_c_lm_median']:.0f}x the C LM median) | |")
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
