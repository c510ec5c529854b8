#!/usr/bin/env python3
"""Benchmark: rod statics (the disks model, Python/CasADi) on tdcr-modeling's example robot.

Cases: tensions up to 5 N on one or two tendons per section, as a simulation would step through
them; each solved cold (from straight) and warm (from the previous case's solution). Medians and
maxima of the wall time per solve, Newton steps, and the share that converged.

    python scripts/bench_statics.py [--cases 40] [--out docs/bench/statics.json]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from pcckit.runtime.statics import solve_statics
from pcckit.symbolic import load_model
from pcckit.symbolic.mechanics import disks_statics


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=40)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    model = load_model("rao2021-two-section")
    t0 = time.perf_counter()
    disks_statics(model)
    build = time.perf_counter() - t0
    rng = np.random.default_rng(5)
    # a path through tension space: each case a small change from the last
    base = np.zeros(model.n_tendons)
    cases = []
    for k in range(args.cases):
        base = np.clip(base + rng.normal(0, 0.3, base.size) * (rng.random(base.size) < 0.5), 0, 5)
        cases.append(base.copy())
    rows = {}
    for mode in ("cold", "warm"):
        times, steps, ok, start = [], [], [], None
        for t in cases:
            t1 = time.perf_counter()
            r = solve_statics(model, t, start=start if mode == "warm" else None)
            times.append(time.perf_counter() - t1)
            steps.append(r.iterations)
            ok.append(r.converged)
            start = r.strains if r.converged else None
        rows[mode] = {"cases": len(cases), "converged_rate": float(np.mean(ok)),
                      "time_ms_median": 1e3 * float(np.median(times)), "time_ms_max": 1e3 * float(np.max(times)),
                      "newton_steps_median": float(np.median(steps)), "newton_steps_max": int(max(steps))}
    result = {"model": model.name, "method": "disks (Python, CasADi SX virtual machine)",
              "function_build_s": build, **rows}
    print("| start | cases | converged | Newton steps median / max | time per solve median / max |")
    print("|---|---|---|---|---|")
    for mode in ("cold", "warm"):
        r = rows[mode]
        print(f"| {mode} | {r['cases']} | {100 * r['converged_rate']:.0f} % | {r['newton_steps_median']:.0f} / "
              f"{r['newton_steps_max']} | {r['time_ms_median']:.0f} / {r['time_ms_max']:.0f} ms |")
    print(f"(building the CasADi functions: {build:.1f} s, once per model)")
    if args.out:
        args.out.write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
