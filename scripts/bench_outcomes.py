#!/usr/bin/env python3
"""Benchmark: IK outcomes on targets as other tools write them, through the CLI itself.

Near-straight tip poses (every alpha_i in [0, 1e-3]) and random ones, their quaternions by scipy,
written to a JSONL file at full precision and rounded to 6 significant digits, and answered by
`pcckit ik --batch --backend c --json` in a subprocess. Counted per file: the outcomes (solved,
nearest, failed), the trial steps, and the errors of the nearest answers; for the usual seed and
for one never used while developing.

    python scripts/bench_outcomes.py [--n 2000] [--seeds 1,20261220] [--out docs/bench/outcomes.json]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_kinematics import SEEDS, near_straight_configs, random_configs  # noqa: E402

from pcckit.model import load_model
from pcckit.symbolic import model_functions  # noqa: E402


def lines(fns, configs, digits):
    out = []
    for u in configs:
        p, R = fns.tip_pose(u)
        x, y, z, w = Rotation.from_matrix(np.asarray(R, float)).as_quat()
        vals = [np.asarray(p, float).ravel().tolist(), [float(w), float(x), float(y), float(z)]]
        if digits:
            vals = [[float(f"{v:.{digits}g}") for v in vs] for vs in vals]
        out.append(json.dumps({"position": vals[0], "quaternion": vals[1]}))
    return out


def answer(text: str):
    with tempfile.NamedTemporaryFile("w", suffix=".jsonl", delete=False) as f:
        f.write(text)
    proc = subprocess.run([sys.executable, "-m", "pcckit.cli", "ik", "--batch", f.name, "--backend", "c",
                           "--json"], capture_output=True, text=True)
    Path(f.name).unlink()
    return proc.returncode, [json.loads(x) for x in proc.stdout.splitlines()]


def summarise(recs):
    st = [r["status"] for r in recs]
    it = np.array([r["iterations"] for r in recs])
    near = [r for r in recs if r["status"] == "nearest"]
    return {
        "targets": len(recs),
        "solved": st.count("solved"), "nearest": st.count("nearest"), "failed": st.count("failed"),
        "iterations_median": float(np.median(it)), "iterations_p99": float(np.percentile(it, 99)),
        "iterations_max": int(it.max()),
        "nearest_position_error_max": max((r["position_error"] for r in near), default=None),
        "nearest_orientation_error_max": max((r["orientation_error"] for r in near), default=None),
        "nearest_stationarity_max": max((r["stationarity"] for r in near), default=None),
        "messages_naming_the_workspace_below_1e-6": sum(
            1 for r in recs if "workspace" in r.get("message", "") and r["position_error"] < 1e-6),
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--seeds", default=",".join(map(str, SEEDS)))
    ap.add_argument("--out")
    args = ap.parse_args()
    model = load_model()
    fns = model_functions(model)
    rows = []
    for seed in (int(s) for s in args.seeds.split(",")):
        for kind, make in (("near straight", near_straight_configs), ("random", random_configs)):
            configs = make(model, args.n, np.random.default_rng(seed))
            for digits in (0, 6):
                code, recs = answer("\n".join(lines(fns, configs, digits)) + "\n")
                row = {"seed": seed, "targets_kind": kind, "digits": digits or "full", "exit_code": code,
                       **summarise(recs)}
                rows.append(row)
                print(json.dumps(row), file=sys.stderr)
    print("| seed | targets | digits | solved | nearest | failed | trial steps median / p99 / max | nearest: max error (m, rad), stationarity | exit |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        near = ("" if r["nearest"] == 0 else f"{r['nearest_position_error_max']:.1e}, "
                f"{r['nearest_orientation_error_max']:.1e}, {r['nearest_stationarity_max']:.1e}")
        print(f"| {r['seed']} | {r['targets_kind']} | {r['digits']} | {r['solved']} | {r['nearest']} | {r['failed']} | "
              f"{r['iterations_median']:.0f} / {r['iterations_p99']:.0f} / {r['iterations_max']} | {near} | "
              f"{r['exit_code']} |")
    if args.out:
        Path(args.out).write_text(json.dumps({"runs": rows}, indent=1))


if __name__ == "__main__":
    main()
