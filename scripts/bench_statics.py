#!/usr/bin/env python3
"""Benchmark: rod statics (disks and cosserat; Python/CasADi and generated C) on tdcr-modeling's
example robot.

Cases: a path through tension space (up to 5 N on one or two tendons per section) with tip forces
up to 0.15 N per axis, each case a small change from the last, as a simulation steps through them.
Each is solved cold (from straight), warm (from the previous case's solution) and, in C, warm with
the Jacobian's factorisation kept between solves (``reuse_jacobian``, what the simulated plant
does). Medians and maxima of the wall time per solve, Newton steps and Jacobians, and the share
that converged, side by side in one run.

Every row for the usual seed of the path (5) and one never used while developing (20261220).

    python scripts/bench_statics.py [--cases 200] [--python-cases 20] [--seeds 5,20261220] [--out docs/bench/statics.json]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from pcckit.solvers.statics import c_statics, solve_statics
from pcckit.model import load_model
from pcckit.symbolic.mechanics import METHODS
from pcckit.symbolic.statics import statics_model


def cases(model, n: int, seed: int = 5):
    rng = np.random.default_rng(seed)
    tau, force = np.zeros(model.n_tendons), np.zeros(3)
    out = []
    for _ in range(n):
        tau = np.clip(tau + rng.normal(0, 0.1, tau.size) * (rng.random(tau.size) < 0.5), 0, 5)
        force = np.clip(force + rng.normal(0, 0.01, 3), -0.15, 0.15)
        out.append((tau.copy(), force.copy()))
    return out


def summarise(times, steps, jacobians, ok) -> dict:
    return {"cases": len(times), "converged_rate": float(np.mean(ok)),
            "time_ms_median": 1e3 * float(np.median(times)), "time_ms_max": 1e3 * float(np.max(times)),
            "newton_steps_median": float(np.median(steps)), "newton_steps_max": int(max(steps)),
            "jacobians_median": float(np.median(jacobians)) if jacobians else None}


def run_python(model, method, todo, mode):
    times, steps, ok, start = [], [], [], None
    for tau, force in todo:
        t1 = time.perf_counter()
        # the solver alone, as the C rows time it (the stability check after a solve is left out)
        r = solve_statics(model, tau, force, method=method, start=start if mode == "warm" else None,
                          check_stability=False)
        times.append(time.perf_counter() - t1)
        steps.append(r.iterations)
        ok.append(r.converged)
        start = r.strains if r.converged else None
    return summarise(times, steps, [], ok)


def run_c(model, method, todo, mode):
    cs = c_statics(model)
    work = cs.new_work()
    straight = statics_model(model, method).strain_start
    x = straight.copy()
    zero = np.zeros(3)
    times, steps, jacs, ok = [], [], [], []
    for tau, force in todo:
        if mode == "cold":
            x = straight.copy()
        t1 = time.perf_counter()
        info = cs.solve_raw(method, tau, force, zero, x, reuse_jacobian=(mode == "warm, Jacobian kept"), work=work)
        times.append(time.perf_counter() - t1)
        steps.append(info.iterations)
        jacs.append(info.jacobians)
        ok.append(info.status == 0)
        if info.status != 0:
            x = straight.copy()
    return summarise(times, steps, jacs, ok)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=200)
    ap.add_argument("--python-cases", type=int, default=20, help="the Python backend is slow: fewer cases")
    ap.add_argument("--seeds", default="5,20261220", help="the usual seed first, then fresh ones")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    model = load_model("rao2021-two-section")
    seeds = [int(x) for x in args.seeds.split(",")]
    build = {}
    for method in METHODS:
        t0 = time.perf_counter()
        statics_model(model, method)
        build[method] = time.perf_counter() - t0
    t0 = time.perf_counter()
    c_statics(model)
    build["c_library"] = time.perf_counter() - t0
    rows = []
    for seed in seeds:
        todo = cases(model, args.cases, seed)
        for method in METHODS:
            for mode in ("cold", "warm"):
                rows.append({"seed": seed, "method": method, "backend": "python", "start": mode,
                             **run_python(model, method, todo[:args.python_cases], mode)})
            for mode in ("cold", "warm", "warm, Jacobian kept"):
                rows.append({"seed": seed, "method": method, "backend": "c", "start": mode,
                             **run_c(model, method, todo, mode)})
    print("| seed | method | backend | start | cases | converged | Newton steps median / max | Jacobians median "
          "| time per solve median / max |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        jac = "" if r["jacobians_median"] is None else f"{r['jacobians_median']:.0f}"
        print(f"| {r['seed']} | {r['method']} | {r['backend']} | {r['start']} | {r['cases']} | {100 * r['converged_rate']:.1f} % "
              f"| {r['newton_steps_median']:.0f} / {r['newton_steps_max']} | {jac} "
              f"| {r['time_ms_median']:.2f} / {r['time_ms_max']:.2f} ms |")
    print("(build: " + ", ".join(f"{k} {v:.2f} s" for k, v in build.items()) + "; the C library once per model)")
    if args.out:
        args.out.write_text(json.dumps({"model": model.name, "seeds": seeds, "build_s": build, "rows": rows}, indent=1) + "\n")


if __name__ == "__main__":
    main()
