#!/usr/bin/env python3
"""Benchmark: batch solving through the numpy API and the CLI, on the shipped robot.

In one run, side by side (medians of --repeats runs, the timed calls interleaved; the machine is
shared):
- solve_ik_batch / solve_fk_batch (C backend) on 1 and 2 threads: targets per second and the ratio;
- the C solver alone on the same IK targets (pcc_ik_solve_batch, no Python), on 1 thread and on 2
  (the API's slices and threads): what the API reaches of it, and what two cores give this machine;
- `pcckit ik --batch` / `pcckit fk --batch` (C backend, JSON out) end to end, start-up excluded:
  (N - 1) / (time of N lines - time of 1 line);
- peak memory (max RSS) of `pcckit ik --batch` on N and 10 N lines (streaming keeps it flat);
- near-straight targets (every alpha_i uniform in [0, 1e-3]): success, trial steps, both backends.

Quaternions are scipy's (another tool's), reordered to (w, x, y, z). Throughput and memory are
measured on the usual seed's targets (2026); the outcomes (converged, trial steps) are given for it
and for a seed never used while developing (20261220).

    python scripts/bench_batch.py [--n 100000] [--repeats 3] [--out docs/bench/batch.json]
"""

from __future__ import annotations

import argparse
import ctypes
import json
import math
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_kinematics import random_configs  # noqa: E402

from pcckit.solvers import solve_fk_batch, solve_ik_batch  # noqa: E402
from pcckit.native.parallel import parallel as _parallel
from pcckit.solvers.batch import _split
from pcckit.native.clib import load  # noqa: E402
from pcckit.model import load_model
from pcckit.symbolic import model_functions  # noqa: E402


def poses(model, U):
    fns = model_functions(model)
    n = len(U)
    p, R = fns.tip_pose.map(n)(U.T)
    return np.asarray(p).T, np.asarray(R).reshape(3, n, 3).transpose(1, 0, 2)


def median_times(fns, repeats):
    """Median wall times of fns, run in turn in every repeat (interleaved: the machine's swings
    weigh on all of them alike)."""
    times = [[] for _ in fns]
    for _ in range(repeats):
        for fn, ts in zip(fns, times):
            t = time.perf_counter()
            fn()
            ts.append(time.perf_counter() - t)
    return [float(np.median(ts)) for ts in times]


def cli_time(args, repeats):
    """Median wall time and peak RSS (KB) of a pcckit command."""
    times, rss = [], 0
    for _ in range(repeats):
        t = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "pcckit.cli", *args], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
        times.append(time.perf_counter() - t)
        if proc.returncode not in (0, 1):
            raise SystemExit(f"pcckit {' '.join(args)} failed with {proc.returncode}")
        rss = max(rss, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)
    return float(np.median(times)), rss


def child_peak_rss(args) -> int:
    """Peak RSS (KB) of one run, measured by GNU time (getrusage of children is a running maximum)."""
    out = subprocess.run(["/usr/bin/time", "-f", "%M", sys.executable, "-m", "pcckit.cli", *args],
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    return int(out.stderr.strip().splitlines()[-1])


SEEDS = (2026, 20261220)  # the usual seed, and one never used while developing


def scipy_quaternions(R):
    """(w, x, y, z) of the rotations as scipy makes them: what another tool's file would hold."""
    from scipy.spatial.transform import Rotation

    xyzw = Rotation.from_matrix(R).as_quat()
    return np.column_stack([xyzw[:, 3], xyzw[:, :3]])


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=100000)
    ap.add_argument("--near-n", type=int, default=10000)
    ap.add_argument("--near-python-n", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    model = load_model()
    rng = np.random.default_rng(SEEDS[0])
    U = random_configs(model, args.n, rng)
    P, R = poses(model, U)
    Q = scipy_quaternions(R)
    imu = np.asarray(model_functions(model).imu_roll_pitch.map(args.n)(U.T)).T.reshape(args.n, -1)
    solve_ik_batch(model, P[:10], Q[:10])  # build and load the library outside the timings

    # the C solver alone on the same rows: pcc_ik_solve_batch calls, no Python around them; on two
    # threads, on the API's slices (ctypes releases the GIL): what two cores give this machine
    lib = load(model, "double")
    settings, works = lib._c_settings("lm", None), [lib.new_work()]
    p_c, R_c = lib._arr(P), lib._arr(R.transpose(0, 2, 1))  # rotations column-major, as the API passes them
    u_c, _, _, _, infos = lib._outputs(args.n)

    def c_rows(work, a, b):
        lib.lib.pcc_ik_solve_batch(lib._model_ptr, ctypes.byref(settings), work, b - a, lib._ptr_at(p_c, 3 * a),
                                   lib._ptr_at(R_c, 9 * a), lib._ptr_at(u_c, lib.nu * a), lib._info_at(infos, a))

    slices = _split(args.n, 2)  # the API's slices, taken in turn by two threads (rows differ in cost)

    def c_alone(threads):
        if threads == 1:
            return c_rows(works[0], 0, args.n)
        _parallel(lambda sl: c_rows(lib.new_work(), sl.start, sl.stop), slices)  # the API's threads

    rows = {}
    ik = lambda t: solve_ik_batch(model, P, Q, threads=t)  # noqa: E731
    t1, t2, c1, c2 = median_times([lambda: ik(1), lambda: ik(2), lambda: c_alone(1), lambda: c_alone(2)], args.repeats)
    rows["ik_batch_api"] = {"targets": args.n, "per_s_1_thread": args.n / t1, "per_s_2_threads": args.n / t2,
                            "speedup_2_threads": t1 / t2, "c_solver_alone_per_s": args.n / c1,
                            "c_solver_alone_per_s_2_threads": args.n / c2, "c_solver_alone_speedup_2_threads": c1 / c2,
                            "api_share_of_c_speed": c1 / t1}
    fk = lambda t: solve_fk_batch(model, imu, threads=t)  # noqa: E731
    t1, t2 = median_times([lambda: fk(1), lambda: fk(2)], args.repeats)
    rows["fk_batch_api"] = {"targets": args.n, "per_s_1_thread": args.n / t1, "per_s_2_threads": args.n / t2,
                            "speedup_2_threads": t1 / t2}
    res = solve_ik_batch(model, P, Q)
    rows["ik_batch_api"].update(converged_rate=float(res.converged.mean()),
                                iterations_median=float(np.median(res.iterations)),
                                iterations_p99=float(np.percentile(res.iterations, 99)))

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        ik_lines = [json.dumps({"position": p.tolist(), "quaternion": q.tolist()}) for p, q in zip(P, Q)]
        fk_lines = [json.dumps({"imu": a.reshape(-1, 2).tolist()}) for a in imu]
        for kind, lines in (("ik", ik_lines), ("fk", fk_lines)):
            big, one = tmp / f"{kind}.jsonl", tmp / f"{kind}1.jsonl"
            big.write_text("\n".join(lines) + "\n")
            one.write_text(lines[0] + "\n")
            t_one, _ = cli_time([kind, "--batch", str(one), "--json", "--backend", "c"], args.repeats)
            t_big, _ = cli_time([kind, "--batch", str(big), "--json", "--backend", "c"], args.repeats)
            rows[f"{kind}_cli"] = {"lines": args.n, "seconds": t_big, "startup_seconds": t_one,
                                   "lines_per_s": (args.n - 1) / (t_big - t_one)}
        ten = tmp / "ik10.jsonl"
        with open(ten, "w") as fh:
            for _ in range(10):
                fh.write("\n".join(ik_lines) + "\n")
        rss_n = child_peak_rss(["ik", "--batch", str(tmp / "ik.jsonl"), "--json", "--backend", "c"])
        rss_10n = child_peak_rss(["ik", "--batch", str(ten), "--json", "--backend", "c"])
        rows["ik_cli_memory"] = {"lines": [args.n, 10 * args.n], "peak_rss_kb": [rss_n, rss_10n],
                                 "extra_kb_per_line_beyond_n": (rss_10n - rss_n) / (9 * args.n)}

    # the outcomes on a fresh seed's targets too
    rng_fresh = np.random.default_rng(SEEDS[1])
    Pf, Rf = poses(model, random_configs(model, args.n, rng_fresh))
    res = solve_ik_batch(model, Pf, scipy_quaternions(Rf))
    rows["ik_batch_api_fresh_seed"] = {"seed": SEEDS[1], "targets": args.n, "converged_rate": float(res.converged.mean()),
                                       "iterations_median": float(np.median(res.iterations)),
                                       "iterations_p99": float(np.percentile(res.iterations, 99))}
    # near-straight targets: every alpha_i uniform in [0, 1e-3]
    k = model.n_sections
    for seed, gen in ((SEEDS[0], rng), (SEEDS[1], rng_fresh)):
        alpha = gen.uniform(0, 1e-3, (args.near_n, k))
        beta = gen.uniform(-math.pi, math.pi, (args.near_n, k))
        Un = np.stack([alpha * np.sin(beta), alpha * np.cos(beta)], axis=2).reshape(args.near_n, -1)
        Pn, Rn = poses(model, Un)
        Qn = scipy_quaternions(Rn)
        for backend, n in (("c", args.near_n), ("python", args.near_python_n)):
            r = solve_ik_batch(model, Pn[:n], Qn[:n], backend=backend)
            rows[f"near_straight_{backend}_seed_{seed}"] = {
                "seed": seed, "targets": n, "converged_rate": float(r.converged.mean()),
                "nearest_rate": float(np.mean(r.status == 2)),
                "iterations_median": float(np.median(r.iterations)),
                "iterations_p99": float(np.percentile(r.iterations, 99)), "iterations_max": int(r.iterations.max())}

    print("| measurement | result |\n|---|---|")
    for kind in ("ik", "fk"):
        b = rows[f"{kind}_batch_api"]
        print(f"| {kind.upper()} batch API, {b['targets']} targets | {b['per_s_1_thread']:,.0f}/s on 1 thread, "
              f"{b['per_s_2_threads']:,.0f}/s on 2 ({b['speedup_2_threads']:.2f}x) |")
    b = rows["ik_batch_api"]
    print(f"| C solver alone (pcc_ik_solve_batch, no Python), same targets | {b['c_solver_alone_per_s']:,.0f}/s on 1 thread "
          f"(the API reaches {100 * b['api_share_of_c_speed']:.0f} % of it), {b['c_solver_alone_per_s_2_threads']:,.0f}/s "
          f"on 2 ({b['c_solver_alone_speedup_2_threads']:.2f}x) |")
    for kind in ("ik", "fk"):
        c = rows[f"{kind}_cli"]
        print(f"| `pcckit {kind} --batch --backend c --json`, {c['lines']} lines | {c['lines_per_s']:,.0f} lines/s "
              f"(start-up {c['startup_seconds']:.2f} s excluded) |")
    mem = rows["ik_cli_memory"]
    print(f"| peak RSS of `pcckit ik --batch` on {mem['lines'][0]:,} / {mem['lines'][1]:,} lines | "
          f"{mem['peak_rss_kb'][0] / 1024:.0f} / {mem['peak_rss_kb'][1] / 1024:.0f} MB |")
    b = rows["ik_batch_api_fresh_seed"]
    print(f"| IK batch API, fresh seed {b['seed']}, {b['targets']} targets | converged {100 * b['converged_rate']:.3f} %, "
          f"trial steps median {b['iterations_median']:.0f}, p99 {b['iterations_p99']:.0f} |")
    for key in (k for k in rows if k.startswith("near_straight_")):
        r = rows[key]
        backend = key.split("_")[2]
        print(f"| near straight (alpha_i in [0, 1e-3]), {backend}, seed {r['seed']}, {r['targets']} targets | converged "
              f"{100 * r['converged_rate']:.2f} %, trial steps median {r['iterations_median']:.0f}, "
              f"p99 {r['iterations_p99']:.0f}, max {r['iterations_max']} |")
    if args.out:
        args.out.write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
