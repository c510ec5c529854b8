#!/usr/bin/env python3
"""Benchmark: IK success on a redundant robot (4 sections, 4 tendons each; C backend, double)
under the default settings and under longer attempts, on random reachable 6-DOF targets given as
JSON lines with scipy's quaternions and read by the CLI's line parser; success is the converged
flag. Every row for the usual seed (4) and one never used while developing (20261220).

    python scripts/bench_redundant.py [--n 2000] [--seeds 4,20261220] [--out docs/bench/redundant.json]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
from pathlib import Path

import numpy as np


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--seeds", default="4,20261220", help="the usual seed first, then fresh ones")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_kinematics import json_lines, json_targets
    tmp = Path(tempfile.mkdtemp(prefix="pcckit-redundant-"))
    os.environ.setdefault("PCCKIT_CACHE", str(tmp / "cache"))
    from pcckit.native.clib import CLibrary
    from pcckit.geometry import to_bending
    from pcckit.model import load_model
    from pcckit.symbolic import model_functions

    n = 4
    path = tmp / "robot4.toml"
    path.write_text('name = "robot4"\n' + "".join(
        f"[[sections]]\nlength = {0.08 + 0.02 * i}\npitch_radius = 0.01\ntendon_angles_deg = [0, 90, 180, 270]\n"
        "max_bending = 1.3\n" for i in range(n)))
    model = load_model(path)
    fns, lib = model_functions(model), CLibrary(model, "double")
    rows = {}
    print("| settings | seed | targets | converged | trial steps median / p99 |")
    print("|---|---|---|---|---|")
    for seed in (int(x) for x in args.seeds.split(",")):
        rng = np.random.default_rng(seed)
        configs = [to_bending(np.column_stack([1.3 * np.sqrt(rng.uniform(0, 1, n)), rng.uniform(-np.pi, np.pi, n)]))
                   for _ in range(args.n)]
        targets = json_targets(json_lines(fns, configs))
        for name, kw in (("defaults", {}), ("max_iter=60, max_restarts=24", {"max_iter": 60, "max_restarts": 24})):
            sols = [lib.ik(t, **kw) for t in targets]
            ok = sum(s.converged for s in sols)
            steps = [s.iterations for s in sols]
            rows[f"{name}, seed {seed}"] = {
                "settings": name, "seed": seed, "targets": args.n, "converged_rate": ok / args.n,
                "nearest_rate": sum(s.status == "nearest" for s in sols) / args.n,
                "iterations_median": float(np.median(steps)), "iterations_p99": float(np.percentile(steps, 99))}
            print(f"| {name} | {seed} | {args.n} | {100 * ok / args.n:.2f} % | {np.median(steps):.0f} / "
                  f"{np.percentile(steps, 99):.0f} |")
    if args.out:
        args.out.write_text(json.dumps({"model": "4 sections x 4 tendons, 0.08-0.14 m",
                                             "target_input": "JSON lines (scipy quaternions) through the CLI's line parser",
                                             "success": "the converged flag", "rows": rows}, indent=1) + "\n")


if __name__ == "__main__":
    main()
