#!/usr/bin/env python3
"""Benchmark: from a model change to running code - the generated statics' size and compile times,
the statics' solve times against the unrolled reference, and the first C answers of an edited model.

In one run, on this machine:

- **Size and compile time** of hku-triple's pcc_statics_functions.c as committed (the loops of
  pcckit.symbolic.statics) and as the unrolled graphs generate it (pcckit.symbolic.mechanics,
  generated here into a temporary folder): gcc and clang at -O2 (the statics library's flags,
  pcckit.native.cbuild.STATICS_CFLAGS), the unrolled file at -O1 as it was built before; the
  median of --compile-runs compiles of the loops file, the unrolled one compiled once. A compile
  that runs past --compile-timeout is stopped and reported as such.
- **Solve times**: scripts/bench_statics.py's cases (tdcr-modeling's example robot, seed 5 and one
  never tuned on), every case in C cold, warm and warm with the Jacobian kept, and the first
  --python-cases in Python, for the loops (C at -O2) and the unrolled reference (C at -O1, as
  built before), each case by both in turn; the ratio is loops / unrolled.
- **First use**: a copy of hku-triple with one section 5 mm longer, in a fresh cache folder
  (PCCKIT_CACHE), run as a user runs it: `pcckit ik --backend c` (generation and the C library;
  no statics) and `pcckit statics --backend c` (generation and the statics library), wall time of
  the whole command, --first-use-runs times each.

    python scripts/bench_build.py [--cases 200] [--python-cases 10] [--first-use-runs 3] [--out docs/bench/build.json]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_statics import cases, summarise  # noqa: E402

from pcckit.codegen.manifest import default_output_dir  # noqa: E402
from pcckit.codegen.statics import generate_statics  # noqa: E402
from pcckit.model import load_model  # noqa: E402
from pcckit.native.cbuild import STATICS_CFLAGS, c_runtime_dir, compiler, statics_sources  # noqa: E402
from pcckit.solvers.statics import CStatics, _solve  # noqa: E402
from pcckit.symbolic.mechanics import METHODS, cosserat_statics_unrolled, disks_statics_unrolled  # noqa: E402
from pcckit.symbolic.statics import statics_model  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
UNROLLED = {"disks": disks_statics_unrolled, "cosserat": cosserat_statics_unrolled}
OLD_CFLAGS = [f if f != "-O2" else "-O1" for f in STATICS_CFLAGS]  # the statics library's flags before the loops


def compile_time(cc: str, flags, src: Path, timeout: float) -> float | None:
    """Seconds to compile ``src`` to an object, or None when stopped at ``timeout``."""
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        try:
            subprocess.run([cc, *flags, "-c", str(src), "-o", str(Path(tmp) / "x.o")], check=True, timeout=timeout,
                           capture_output=True)
        except subprocess.TimeoutExpired:
            return None
        return time.perf_counter() - t0


def statics_library(gen: Path, flags, out: Path) -> Path:
    """The statics library of the generated folder ``gen``, built with the C build's compiler."""
    lib = out / "libpcckit_statics.so"
    subprocess.run([*compiler()[0], *flags, "-shared", "-I", str(c_runtime_dir() / "include"), "-I", str(gen),
                    str(statics_sources()[0]), str(gen / "pcc_statics_functions.c"), "-o", str(lib), "-lm"], check=True)
    return lib


def run_c(libs: dict, model, method, todo, mode) -> dict:
    """Every case solved by each library in turn (the order alternating from case to case), so that
    the machine's noise falls on both alike; a summary per library."""
    straight = statics_model(model, method).strain_start
    zero = np.zeros(3)
    state = {f: {"work": cs.new_work(), "x": straight.copy(), "times": [], "steps": [], "jacs": [], "ok": []}
             for f, cs in libs.items()}
    for k, (tau, force) in enumerate(todo):
        for f in (list(libs) if k % 2 == 0 else list(libs)[::-1]):
            st = state[f]
            if mode == "cold":
                st["x"] = straight.copy()
            t1 = time.perf_counter()
            info = libs[f].solve_raw(method, tau, force, zero, st["x"], reuse_jacobian=(mode == "warm, Jacobian kept"),
                                     work=st["work"])
            st["times"].append(time.perf_counter() - t1)
            st["steps"].append(info.iterations)
            st["jacs"].append(info.jacobians)
            st["ok"].append(info.status == 0)
            if info.status != 0:
                st["x"] = straight.copy()
    return {f: summarise(st["times"], st["steps"], st["jacs"], st["ok"]) for f, st in state.items()}


def run_python(forms: dict, todo, mode) -> dict:
    """As run_c, for the Python solver on each form's CasADi functions."""
    zero = np.zeros(3)
    state = {f: {"start": None, "times": [], "steps": [], "ok": []} for f in forms}
    for k, (tau, force) in enumerate(todo):
        for f in (list(forms) if k % 2 == 0 else list(forms)[::-1]):
            S, st = forms[f], state[f]
            warm = st["start"] is not None and mode == "warm"
            x = np.array(st["start"] if warm else S.strain_start, float)
            t1 = time.perf_counter()
            x, it, norm, run = _solve(S, x, warm, list(tau), force, zero, 1e-9, 50)
            st["times"].append(time.perf_counter() - t1)
            st["steps"].append(it)
            st["ok"].append(run == 0)
            st["start"] = x if run == 0 else None
    return {f: summarise(st["times"], st["steps"], [], st["ok"]) for f, st in state.items()}


def first_use(command, model_file: Path, runs: int) -> dict:
    times = []
    for _ in range(runs):
        with tempfile.TemporaryDirectory() as cache:
            env = dict(os.environ, PCCKIT_CACHE=cache)
            t0 = time.perf_counter()
            proc = subprocess.run([sys.executable, "-m", "pcckit.cli", *command, "--model", str(model_file)],
                                  env=env, capture_output=True, text=True)
            times.append(time.perf_counter() - t0)
            if proc.returncode != 0:
                raise SystemExit(f"{' '.join(command)}: exit {proc.returncode}: {proc.stderr.strip()[-500:]}")
    return {"command": "pcckit " + " ".join(command), "runs": runs, "time_s_median": float(np.median(times)),
            "time_s_max": float(np.max(times)), "times_s": times}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=200)
    ap.add_argument("--python-cases", type=int, default=10)
    ap.add_argument("--seeds", default="5,20261220", help="the usual seed first, then fresh ones")
    ap.add_argument("--first-use-runs", type=int, default=3)
    ap.add_argument("--compile-timeout", type=float, default=120.0)
    ap.add_argument("--compile-runs", type=int, default=3, help="compiles of the loops file, the median kept "
                    "(the unrolled file: once)")
    ap.add_argument("--parts", default="compile,solve,first-use", help="a subset, for a quick look (no --out)")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    parts = set(args.parts.split(","))
    if args.out and parts != {"compile", "solve", "first-use"}:
        ap.error("--out records a whole run: leave --parts out")
    report: dict = {"machine_cores": os.cpu_count()}

    # size and compile times of hku-triple's statics
    hku = load_model("hku-triple")
    if "compile" in parts:
        compile_part(report, hku, args)
    if "solve" in parts:
        solve_part(report, args)
    if "first-use" in parts:
        first_use_part(report, args)
    if args.out:
        args.out.write_text(json.dumps(report, indent=1) + "\n")


def compile_part(report, hku, args):
    loops_src = default_output_dir(hku) / "pcc_statics_functions.c"
    with tempfile.TemporaryDirectory() as tmp:
        unrolled_dir = Path(tmp) / "unrolled"
        unrolled_dir.mkdir()
        generate_statics(hku, unrolled_dir, unrolled=True)
        unrolled_src = unrolled_dir / "pcc_statics_functions.c"
        flags = STATICS_CFLAGS
        rows = []
        for form, src, runs in (("loops", loops_src, args.compile_runs), ("unrolled", unrolled_src, 1)):
            row = {"form": form, "bytes": src.stat().st_size, "runs": runs}

            def median(cc, fl):
                times = [compile_time(cc, fl, src, args.compile_timeout) for _ in range(runs)]
                return None if None in times else float(np.median(times))

            for cc in ("gcc", "clang"):
                if shutil.which(cc):
                    row[f"{cc}_O2_s"] = median(cc, flags)
            row["gcc_O1_s"] = median("gcc", OLD_CFLAGS)
            rows.append(row)
            print(f"{form}: {row}", flush=True)
        report["compile"] = {"model": hku.name, "file": "pcc_statics_functions.c", "flags_O2": flags,
                             "timeout_s": args.compile_timeout, "rows": rows}



def solve_part(report, args):
    """Solve times: loops (C at -O2) and the unrolled reference (C at -O1, as built before), one run."""
    model = load_model("rao2021-two-section")
    seeds = [int(s) for s in args.seeds.split(",")]
    with tempfile.TemporaryDirectory() as tmp:
        libs = {}
        for form, flags in (("loops", STATICS_CFLAGS), ("unrolled", OLD_CFLAGS)):
            gen = Path(tmp) / form
            gen.mkdir()
            generate_statics(model, gen, unrolled=(form == "unrolled"))
            libs[form] = CStatics(model, statics_library(gen, flags, gen))
        solves = []
        for seed in seeds:
            todo = cases(model, args.cases, seed)
            for method in METHODS:
                S = {"loops": statics_model(model, method), "unrolled": UNROLLED[method](model)}
                for mode in ("cold", "warm"):
                    r = run_python(S, todo[:args.python_cases], mode)
                    solves.append({"seed": seed, "method": method, "backend": "python", "start": mode, **r,
                                   "ratio": r["loops"]["time_ms_median"] / r["unrolled"]["time_ms_median"]})
                for mode in ("cold", "warm", "warm, Jacobian kept"):
                    r = run_c(libs, model, method, todo, mode)
                    solves.append({"seed": seed, "method": method, "backend": "c", "start": mode, **r,
                                   "ratio": r["loops"]["time_ms_median"] / r["unrolled"]["time_ms_median"]})
                for row in solves[-5:]:
                    print(f"seed {seed} {method} {row['backend']} {row['start']}: loops "
                          f"{row['loops']['time_ms_median']:.2f} ms, unrolled {row['unrolled']['time_ms_median']:.2f} ms, "
                          f"ratio {row['ratio']:.2f}; converged {row['loops']['converged_rate']:.2f} / "
                          f"{row['unrolled']['converged_rate']:.2f}", flush=True)
        report["solve"] = {"model": model.name, "seeds": seeds, "rows": solves}



def first_use_part(report, args):
    """The first C answers of an edited model, cold cache."""
    with tempfile.TemporaryDirectory() as tmp:
        text = (ROOT / "pcckit" / "model" / "models" / "hku-triple.toml").read_text()
        edited = text.replace('name = "hku-triple"', 'name = "hku-triple-edited"', 1).replace(
            "length = 0.12", "length = 0.125", 1)
        assert edited != text
        model_file = Path(tmp) / "edited.toml"
        model_file.write_text(edited)
        report["first_use"] = [
            first_use(["ik", "--position", "0.05", "0.02", "0.3", "--backend", "c"], model_file, args.first_use_runs),
            first_use(["statics", "--tensions", *["1"] + ["0"] * 8, "--backend", "c"], model_file, args.first_use_runs),
        ]
        for r in report["first_use"]:
            print(f"{r['command']}: median {r['time_s_median']:.1f} s, max {r['time_s_max']:.1f} s", flush=True)


if __name__ == "__main__":
    main()
