#!/usr/bin/env python3
"""Benchmark: IK and FK solvers of pcckit.solvers on the same random reachable targets, one run.

Targets are tip poses of random configurations within the bending bounds (alpha uniform in the
disk |u_i| <= max_bending, 10 % of them near-straight with alpha in [1e-8, 1e-2]), each solved
from the straight start. They reach the solvers as users give them: JSON lines
{"position", "quaternion"} whose quaternions scipy made from the rotation matrices, read back by
the CLI's own line parser (`json_targets`). Success is the ``converged`` flag; the outcomes
"nearest" and "failed" are counted apart. Every figure is given for the usual seed (1) and for
a seed never used while developing (20261220).

    python scripts/bench_kinematics.py [--n 10000] [--ipopt-n N] [--paper-n N] [--seeds 1,20261220] [--out docs/bench/kinematics.json]
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time

import numpy as np

from pcckit.solvers.fk import solve_fk
from pcckit.geometry import rotation_to_quaternion, to_bending
from pcckit.solvers.ik import IPOPT_ACCEPTABLE_TOL, IPOPT_TOL, IKSettings, Target, solve_ik, solve_ik_paper_batch
from pcckit.symbolic.paper_constants import MU as PAPER_MU
from pcckit.model import load_model
from pcckit.symbolic import model_functions

SUCCESS_TOL = 1e-6  # FK tilt only; IK success is the converged flag
#: the usual seed, and one never used while developing the solvers
SEEDS = (1, 20261220)


def json_lines(fns, configs) -> list[bytes]:
    """The tip poses of ``configs`` as IK batch lines, written as another tool would: the quaternion
    by scipy (x, y, z, w reordered to w, x, y, z), the numbers by the json module."""
    import json as _json

    from scipy.spatial.transform import Rotation

    out = []
    for u in configs:
        p, R = fns.tip_pose(u)
        x, y, z, w = Rotation.from_matrix(np.asarray(R, float)).as_quat()
        out.append(_json.dumps({"position": np.asarray(p, float).ravel().tolist(),
                                "quaternion": [float(w), float(x), float(y), float(z)]}).encode())
    return out


def json_targets(lines) -> list[Target]:
    """IK batch lines parsed as `pcckit ik --batch` parses them."""
    from pcckit.cli.batch import _decode_line, _target_of_line

    return [_target_of_line(_decode_line(line)) for line in lines]


def random_configs(model, n, rng, near_straight=0.1):
    radii = np.array(model.max_bending)
    k = model.n_sections
    alpha = radii * np.sqrt(rng.uniform(0, 1, (n, k)))
    m = int(near_straight * n)
    alpha[:m] = 10 ** rng.uniform(-8, -2, (m, k))
    beta = rng.uniform(-math.pi, math.pi, (n, k))
    return np.array([to_bending(np.column_stack([a, b])) for a, b in zip(alpha, beta)])


def near_straight_configs(model, n, rng, alpha_max=1e-3):
    """Configurations with every alpha_i uniform in [0, alpha_max] (near the singular straight pose)."""
    k = model.n_sections
    alpha = rng.uniform(0, alpha_max, (n, k))
    beta = rng.uniform(-math.pi, math.pi, (n, k))
    return np.array([to_bending(np.column_stack([a, b])) for a, b in zip(alpha, beta)])


def summarise(name, sols, seconds):
    it = np.array([s.iterations for s in sols])
    return {
        "solver": name,
        "targets": len(sols),
        "success_rate": float(np.mean([s.converged for s in sols])),
        "nearest_rate": float(np.mean([s.status == "nearest" for s in sols])),
        "failed_rate": float(np.mean([s.status == "failed" for s in sols])),
        "iterations_median": float(np.median(it)),
        "iterations_p99": float(np.percentile(it, 99)),
        "time_per_solve_s": seconds / len(sols),
        "median_position_error": float(np.median([s.position_error for s in sols])),
    }


def ik_rows(model, fns, args, seed):
    """The IK rows of one seed: LM on random and near-straight targets, Algorithm 2 and IPOPT."""
    rows = []
    configs = random_configs(model, args.n, np.random.default_rng(seed))
    targets = json_targets(json_lines(fns, configs))
    sols, times = timed_each(lambda t: solve_ik(model, t, "lm"), targets)
    row = summarise("lm", sols, times.sum())
    row["time_median_s"], row["time_p99_s"] = float(np.median(times)), float(np.percentile(times, 99))
    row["restarts_max"] = int(max(s.restarts for s in sols))
    rows.append(row)
    print(f"seed {seed}: lm done: {row['success_rate']:.4%}", file=sys.stderr)

    near = json_targets(json_lines(fns, near_straight_configs(model, args.near_n, np.random.default_rng(seed + 1))))
    sols, times = timed_each(lambda t: solve_ik(model, t, "lm"), near)
    row = summarise("lm, near straight", sols, times.sum())
    row["time_median_s"] = float(np.median(times))
    rows.append(row)

    # Algorithm 2: outcomes over the subset in one vectorised run; its time per solve from solving
    # the first targets one at a time, as LM's is (one solve against one solve)
    psub = targets[:: max(len(targets) // (args.paper_n or args.n), 1)][: args.paper_n or args.n]  # evenly spaced
    paper = solve_ik_paper_batch(model, psub, IKSettings())
    _, times = timed_each(lambda t: solve_ik(model, t, "paper-gd"), psub[: args.paper_time_n])
    rows.append(summarise("paper-gd", paper, float(np.mean(times)) * len(paper)))
    rows[-1]["time_median_s"] = float(np.median(times))
    rows[-1]["timed_targets"] = len(times)
    rows[-1]["note"] = (f"outcomes of {len(paper)} targets (vectorised run); time per solve from {len(times)} of them "
                        f"solved one at a time; {IKSettings().paper_max_iter}-iteration budget, mu = {PAPER_MU}, "
                        "translation in decimetres (the paper's unit)")
    print("paper-gd done", file=sys.stderr)

    # IPOPT on an evenly spaced subset (the same share of near-straight targets as the whole set),
    # as its users would set it, and at its most accurate (tol 1e-20, no acceptable termination)
    n_ip = args.ipopt_n or args.n
    subset = targets[:: max(len(targets) // n_ip, 1)][:n_ip]
    import pcckit.solvers.ik as ik

    for name, tol, acceptable in (("ipopt", IPOPT_TOL, IPOPT_ACCEPTABLE_TOL), ("ipopt, tol 1e-20", 1e-20, None)):
        ik.IPOPT_TOL, ik.IPOPT_ACCEPTABLE_TOL = tol, acceptable
        ik._ipopt_solver.cache_clear()
        sols, times = timed_each(lambda t: solve_ik(model, t, "ipopt"), subset)
        row = summarise(name, sols, times.sum())
        row["time_median_s"], row["time_p99_s"] = float(np.median(times)), float(np.percentile(times, 99))
        row["restarts_max"] = int(max(s.restarts for s in sols))
        row["note"] = (f"tol {tol:g}, " + (f"acceptable_tol {acceptable:g}" if acceptable else "acceptable termination off")
                       + f"; the straight start, then LM's restart rows (up to {IKSettings().max_restarts}) until converged;"
                       " every k-th target")
        rows.append(row)
    ik.IPOPT_TOL, ik.IPOPT_ACCEPTABLE_TOL = IPOPT_TOL, IPOPT_ACCEPTABLE_TOL
    ik._ipopt_solver.cache_clear()
    print("ipopt done", file=sys.stderr)
    lm = rows[0]
    for r in rows:
        r["seed"] = seed
        r["time_ratio_vs_lm"] = r["time_per_solve_s"] / lm["time_per_solve_s"]
    return rows


def timed_each(fn, items):
    out, times = [], []
    for x in items:
        t = time.perf_counter()
        out.append(fn(x))
        times.append(time.perf_counter() - t)
    return out, np.array(times)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10000)
    ap.add_argument("--ipopt-n", type=int, default=None, help="IPOPT on the first N targets (default: all)")
    ap.add_argument("--paper-n", type=int, default=None, help="paper Algorithm 2 IK on the first N targets (default: all)")
    ap.add_argument("--paper-time-n", type=int, default=20,
                    help="Algorithm 2 IK solved one at a time on the first N targets, for its time per solve")
    ap.add_argument("--fk-paper-n", type=int, default=200, help="paper Algorithm 1 FK on the first N readings")
    ap.add_argument("--near-n", type=int, default=10000, help="near-straight targets (alpha_i in [0, 1e-3])")
    ap.add_argument("--seeds", default=",".join(map(str, SEEDS)),
                    help="comma-separated seeds: the usual one first (FK uses it), then fresh ones")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()

    model = load_model()
    fns = model_functions(model)
    seeds = [int(x) for x in args.seeds.split(",")]
    rows = []
    for seed in seeds:
        rows += ik_rows(model, fns, args, seed)
    # FK on simulated IMU readings of the same configurations, every seed
    fk_rows = []
    for seed in seeds:
        configs = random_configs(model, args.n, np.random.default_rng(seed))
        readings = [np.asarray(fns.imu_roll_pitch(u), float).ravel() for u in configs]
        for name, items in (("exact", readings), ("paper-gd", readings[: args.fk_paper_n])):
            sols, times = timed_each(lambda r: solve_fk(model, r, solver=name), items)
            tilt = np.array([s.orientation_error for s in sols])
            cfg_err = np.array([np.max(np.abs(s.u - u)) for s, u in zip(sols, configs)])
            fk_rows.append({
                "seed": seed,
                "solver": name,
                "readings": len(items),
                "tilt_error_max_rad": float(tilt.max()),
                "tilt_success_rate": float(np.mean(tilt <= SUCCESS_TOL)),
                "config_error_median": float(np.median(cfg_err)),
                "config_error_p99": float(np.percentile(cfg_err, 99)),
                "iterations_median": float(np.median([s.iterations for s in sols])),
                "time_median_s": float(np.median(times)),
            })

    result = {
        "machine": platform.platform(),
        "python": platform.python_version(),
        "targets": args.n,
        "seeds": seeds,
        "target_input": "JSON lines (scipy quaternions) through the CLI's line parser",
        "success": "the converged flag",
        "fk_success_tolerance": SUCCESS_TOL,
        "ik": rows,
        "fk": fk_rows,
    }
    print("| seed | IK solver | targets | converged | nearest | failed | iterations median | p99 | time per solve | vs lm |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['seed']} | {r['solver']} | {r['targets']} | {r['success_rate']:.2%} | {r['nearest_rate']:.2%} | "
              f"{r['failed_rate']:.2%} | {r['iterations_median']:.0f} | "
              f"{r['iterations_p99']:.0f} | {r['time_per_solve_s'] * 1e3:.2f} ms | {r['time_ratio_vs_lm']:.1f}x |")
    print()
    print("| seed | FK solver | readings | tilt error max | config error median | p99 | iterations median | time median |")
    print("|---|---|---|---|---|---|---|---|")
    for r in fk_rows:
        print(f"| {r['seed']} | {r['solver']} | {r['readings']} | {r['tilt_error_max_rad']:.1e} | {r['config_error_median']:.1e} | "
              f"{r['config_error_p99']:.1e} | {r['iterations_median']:.0f} | {r['time_median_s'] * 1e6:.0f} us |")
    if args.out:
        with open(args.out, "w") as f:
            json.dump(result, f, indent=1)


if __name__ == "__main__":
    main()
