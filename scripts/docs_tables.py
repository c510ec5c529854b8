"""The tables of the docs, made from the benchmark and experiment results (docs/bench/*.json,
docs/experiments/*.json) and never typed by hand.

A table's place in a page is a block between two comments that name it:

    <!-- table: kinematics-ik -->
    ... (written by this script)
    <!-- end table -->

`python scripts/docs_tables.py` rewrites every block in README.md and docs/*.md, and
docs/experiments.md whole (scripts/experiments.py's table writer, from the JSON alone);
``--check`` writes nothing and fails, naming them, when a committed table differs from its JSON
(as ``pcckit generate --check`` does for C). After re-running a benchmark, run this script.

    python scripts/docs_tables.py [--check]
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BENCH = ROOT / "docs" / "bench"
EXPERIMENTS = ROOT / "docs" / "experiments"
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
BLOCK = re.compile(r"(<!-- table: ([\w-]+) -->\n)(.*?)(<!-- end table -->)", re.S)


def _load(name: str):
    return json.loads((BENCH / f"{name}.json").read_text())


def _table(header: list[str], rows: list[list]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join("" if c is None else str(c) for c in row) + " |" for row in rows]
    return "\n".join(out) + "\n"


def _pct(x) -> str:
    return f"{100 * x:.2f} %"


def _g(x, digits=3) -> str:
    return f"{x:.{digits}g}"


def _time(seconds: float) -> str:
    if seconds >= 1:
        return f"{seconds:.2f} s"
    if seconds >= 1e-3:
        return f"{seconds * 1e3:.2f} ms"
    return f"{seconds * 1e6:.2f} us"


def kinematics_ik():
    d = _load("kinematics")
    return _table(["seed", "IK solver", "targets", "converged", "nearest", "failed", "iterations median / p99",
                   "time per solve", "vs lm"],
                  [[r["seed"], r["solver"], r["targets"], _pct(r["success_rate"]), _pct(r["nearest_rate"]),
                    _pct(r["failed_rate"]), f"{r['iterations_median']:.0f} / {r['iterations_p99']:.0f}",
                    _time(r["time_per_solve_s"]), f"{r['time_ratio_vs_lm']:.1f}x"] for r in d["ik"]])


def kinematics_fk():
    d = _load("kinematics")
    return _table(["seed", "FK solver", "readings", "tilt error max (rad)", "configuration error median / p99",
                   "iterations median", "time median"],
                  [[r["seed"], r["solver"], r["readings"], f"{r['tilt_error_max_rad']:.1e}",
                    f"{r['config_error_median']:.1e} / {r['config_error_p99']:.1e}", f"{r['iterations_median']:.0f}",
                    _time(r["time_median_s"])] for r in d["fk"]])


def outcomes():
    rows = []
    for r in _load("outcomes")["runs"]:
        nearest = (f"{r['nearest_position_error_max']:.1e} m, {r['nearest_orientation_error_max']:.1e} rad, "
                   f"{r['nearest_stationarity_max']:.1e}") if r["nearest"] else ""
        rows.append([r["seed"], r["targets_kind"], r["digits"], r["solved"], r["nearest"], r["failed"],
                     f"{r['iterations_median']:.0f} / {r['iterations_p99']:.0f} / {r['iterations_max']}", nearest,
                     r["exit_code"]])
    return _table(["seed", "targets", "digits", "solved", "nearest", "failed", "trial steps median / p99 / max",
                   "nearest: max errors, stationarity", "exit"], rows)


def c_runtime():
    d = _load("c")
    rows = []
    for name, r in d["c"].items():
        iters = f"{r['ik_iterations_median']:.0f} / {r['ik_iterations_p99']:.0f}" + (
            f" / {r['ik_iterations_max']:.0f}" if "ik_iterations_max" in r else "")
        t = f"{r['ik_time_median_us']:.2f}" + (
            f" / {r['ik_time_p99_us']:.1f} / {r['ik_time_max_us']:.0f}" if "ik_time_p99_us" in r else "") + " us"
        fk = f"{r['fk_time_median_us']:.3f} / {r['fk_time_p99_us']:.3f} us" if "fk_time_median_us" in r else ""
        rows.append([f"C LM ({name})", r["targets"], f"{_pct(r['ik_converged_rate'])} ({_pct(r['ik_nearest_rate'])})",
                     iters, t, fk])
    for name, r in d["ipopt"].items():
        rows.append([f"IPOPT (CasADi, Python), {name}", r["targets"], _pct(r["success_rate"]), "",
                     f"{r['time_median_us']:.0f} us ({r['ratio_vs_python_lm_median']:.1f}x the Python LM's "
                     f"{r['python_lm_time_median_us']:.0f} us)", ""])
    for name, r in d["paper_gd_c"].items():
        rows.append([f"Algorithm 2 (C), {name}", r["targets"], _pct(r["success_rate"]), f"{r['iterations_median']:.0f}",
                     f"{r['time_median_us']:.0f} us ({r['ratio_vs_c_lm_median']:.0f}x the C LM median)", ""])
    return _table(["solver", "targets", "IK converged (nearest)", "iterations median / p99 / max",
                   "IK time median / p99 / max", "FK time median / p99"], rows)


def redundant():
    return _table(["settings", "seed", "targets", "converged", "trial steps median / p99"],
                  [[r["settings"], r["seed"], r["targets"], _pct(r["converged_rate"]),
                    f"{r['iterations_median']:.0f} / {r['iterations_p99']:.0f}"] for r in _load("redundant")["rows"].values()])


def batch():
    d = _load("batch")
    ik, fk, mem = d["ik_batch_api"], d["fk_batch_api"], d["ik_cli_memory"]
    fresh = d["ik_batch_api_fresh_seed"]
    near = [d[k] for k in ("near_straight_c_seed_2026", "near_straight_c_seed_20261220",
                           "near_straight_python_seed_2026", "near_straight_python_seed_20261220")]
    rows = [
        [f"`solve_ik_batch`, {ik['targets']:,} 6-DOF targets, 1 thread", f"{ik['per_s_1_thread']:,.0f} targets/s",
         "300,000/s: " + ("met" if ik["per_s_1_thread"] >= 3e5 else "not met")],
        ["the same on 2 threads", f"{ik['per_s_2_threads']:,.0f}/s ({ik['speedup_2_threads']:.2f}x)",
         "1.8x: " + ("met" if ik["speedup_2_threads"] >= 1.8 else "not met")],
        ["the C solver alone (`pcc_ik_solve_batch`), 1 thread; 2 threads",
         f"{ik['c_solver_alone_per_s']:,.0f}/s; {ik['c_solver_alone_per_s_2_threads']:,.0f}/s "
         f"({ik['c_solver_alone_speedup_2_threads']:.2f}x)", ""],
        [f"`solve_fk_batch`, {fk['targets']:,} readings, 1 thread; 2 threads",
         f"{fk['per_s_1_thread']:,.0f}/s; {fk['per_s_2_threads']:,.0f}/s ({fk['speedup_2_threads']:.2f}x)", ""],
    ]
    for kind in ("ik", "fk"):
        c = d[f"{kind}_cli"]
        rows.append([f"`pcckit {kind} --batch --backend c --json`, {c['lines']:,} lines, start-up excluded",
                     f"{c['lines_per_s']:,.0f} lines/s", "50,000/s: " + ("met" if c["lines_per_s"] >= 5e4 else "not met")])
    rows.append([f"peak memory of `pcckit ik --batch`, {' / '.join(f'{n:,}' for n in mem['lines'])} lines",
                 " / ".join(f"{kb / 1024:.0f} MB" for kb in mem["peak_rss_kb"]), "flat"])
    rows.append([f"outcomes of the {ik['targets']:,} targets, seed 2026 / {fresh['seed']}",
                 f"converged {_pct(ik['converged_rate'])} / {_pct(fresh['converged_rate'])}, trial steps median "
                 f"{ik['iterations_median']:.0f}, p99 {ik['iterations_p99']:.0f}", "99.99 %"])
    rows.append(["near-straight targets (every alpha_i in [0, 1e-3]), C and Python, both seeds",
                 f"{min(r['converged_rate'] for r in near) * 100:.2f}-{max(r['converged_rate'] for r in near) * 100:.2f} "
                 f"% converged (the rest `nearest`), trial steps median {max(r['iterations_median'] for r in near):.0f}, "
                 f"p99 {max(r['iterations_p99'] for r in near):.0f}, max {max(r['iterations_max'] for r in near)}",
                 "99.99 %, median <= 15"])
    return _table(["measurement", "measured", "goal"], rows)


def firmware():
    d = _load("firmware")
    budget = 180_000
    share = lambda n: f"{100 * n / budget:.1f} %"  # noqa: E731
    rows = [
        [f"FK solve, median (max) over {d['vectors']} readings",
         f"{d['fk_instructions']:,.0f} ({d['fk_instructions_max']:,.0f}) instructions", "<= 5,000"],
        [f"IK solve from the straight pose, median (max) over {d['vectors']} targets",
         f"{d['ik_instructions']:,.0f} ({d['ik_instructions_max']:,.0f}) instructions", "<= 30,000 (<= 200,000)"],
        ["1 kHz step with the tendon-length P controller: FK + warm IK (capped at "
         f"{d['step_ik_cap']} trial steps) + controller, median (max)",
         f"{d['step_instructions']:,.0f} ({d['step_instructions_max']:,.0f}) = {share(d['step_instructions'])} "
         f"({share(d['step_instructions_max'])}) of 1 ms at 180 MHz", "< 20 %"],
    ]
    if "qp_step_instructions" in d:
        rows += [
            ["**1 kHz step with the exact QP controller** (`pcc_qp_step`): FK + warm IK + QP, median (max)",
             f"{d['qp_step_instructions']:,.0f} ({d['qp_step_instructions_max']:,.0f}) = "
             f"{share(d['qp_step_instructions'])} ({share(d['qp_step_instructions_max'])})", "<= 20 % (36,000)"],
            ["exact QP controller alone per period, median (max)",
             f"{d['qp_instructions']:,.0f} ({d['qp_instructions_max']:,.0f}); {d['qp_iterations_median']:.0f} "
             f"(max {d['qp_iterations_max']}) active-set steps; within {d['qp_max_error_vs_pc_vmax']:.1e} v_max "
             "of the PC's double controller", "<= 12 %; 1e-5 v_max"],
            ["the same QP by OSQP (`pcc_osqp_step`), for comparison",
             f"{d['osqp_instructions']:,.0f} ({d['osqp_instructions_max']:,.0f}); {d['osqp_iterations_median']:.0f} "
             f"OSQP iterations; within {d['osqp_max_error_vs_pc_vmax']:.1e} v_max of the PC's OSQP", ""],
            *([["FK filter (`pcc_fkf_step`) per tick, median (max); its worst difference to the PC's double filter",
                f"{d['fk_filter_instructions']:,.0f} ({d['fk_filter_instructions_max']:,.0f}); "
                f"{d['fk_filter_max_error_vs_pc']['u']:.1e} rad, {d['fk_filter_max_error_vs_pc']['du']:.1e} rad/s, "
                f"covariance diagonal {d['fk_filter_max_error_vs_pc']['P']:.1e} relative", "<= 25,000"],
               ["**1 kHz step with the QP and the FK filter**: FK + filter + warm IK + QP, median (max)",
                f"{d['qp_filter_step_instructions']:,.0f} ({d['qp_filter_step_instructions_max']:,.0f}) = "
                f"{share(d['qp_filter_step_instructions'])} ({share(d['qp_filter_step_instructions_max'])})",
                "<= 36,000"]] if "fk_filter_instructions" in d else []),
            ["flash, STM32F427 firmware (its solvers)", f"{d['flash_bytes']:,} B ({d['solver_flash_bytes']:,} B)", ""],
            ["flash / static RAM with the exact QP (with OSQP as well)",
             f"{d['qp_firmware_flash_bytes']:,} / {d['qp_firmware_ram_bytes']:,} B "
             f"({d['osqp_firmware_flash_bytes']:,} / {d['osqp_firmware_ram_bytes']:,} B)", ""],
            ["RAM, static (.data + .bss); stack high-water mark (largest frame)",
             f"{d['ram_bytes']:,} B; {d['stack_bytes']:,} B ({d['stack_frame_max_bytes']:,} B)", ""],
            ["worst FK tilt error / configuration difference to the PC double solvers",
             f"{d['fk_max_tilt_error_rad']:.1e} rad / {d['ik_max_config_error_vs_pc_rad']:.1e} rad", "float32"],
            ["software double-precision calls in the solver and controller objects", d["double_helper_calls"], "0"],
        ]
    else:
        rows.append(["flash, whole STM32F427 firmware", f"{d['flash_bytes']:,} B", ""])
    return _table(["quantity", "measured", "goal"], rows)


def statics():
    d = _load("statics")
    rows = [[r["seed"], r["method"], r["backend"], r["start"], r["cases"], _pct(r["converged_rate"]),
             f"{r['newton_steps_median']:.0f} / {r['newton_steps_max']}",
             "" if r["jacobians_median"] is None else f"{r['jacobians_median']:.0f}",
             f"{r['time_ms_median']:.2f} / {r['time_ms_max']:.2f} ms"] for r in d["rows"]]
    return _table(["seed", "method", "backend", "start", "cases", "converged", "Newton steps median / max",
                   "Jacobians median", "time per solve median / max"], rows)


def build_compile():
    d = _load("build")["compile"]

    def secs(r, key):
        if key not in r:
            return "not installed"
        return f"> {d['timeout_s']:.0f} s (stopped)" if r[key] is None else f"{r[key]:.1f} s"

    rows = [[r["form"], f"{r['bytes'] / 1e3:.0f} KB", r.get("runs", 1), secs(r, "gcc_O2_s"), secs(r, "clang_O2_s"),
             secs(r, "gcc_O1_s")] for r in d["rows"]]
    return _table([f"{d['model']} {d['file']}", "size", "compiles (median of)", "gcc -O2", "clang -O2", "gcc -O1"],
                  rows)


def build_solve():
    d = _load("build")["solve"]
    rows = [[r["seed"], r["method"], r["backend"], r["start"], r["loops"]["cases"],
             f"{_pct(r['loops']['converged_rate'])} / {_pct(r['unrolled']['converged_rate'])}",
             f"{r['loops']['time_ms_median']:.2f} ms", f"{r['unrolled']['time_ms_median']:.2f} ms", f"{r['ratio']:.2f}"]
            for r in d["rows"]]
    return _table(["seed", "method", "backend", "start", "cases", "converged: loops / unrolled",
                   "loops, median", "unrolled, median", "ratio"], rows)


def build_first_use():
    d = _load("build")["first_use"]
    goals = {"ik": 5.0, "statics": 30.0}
    rows = []
    for r in d:
        goal = goals[r["command"].split()[1]]
        rows.append([f"`{r['command']} --model edited.toml`", r["runs"], f"{r['time_s_median']:.1f} s",
                     f"{r['time_s_max']:.1f} s", f"<= {goal:.0f} s: " + ("met" if r["time_s_max"] <= goal else "not met")])
    return _table(["first command on an edited model, fresh cache", "runs", "median", "max", "goal"], rows)


def calibration():
    d = _load("calibration")
    return _table(["samples", "seed", "converged", "noise ratio", "IPOPT iterations", "whole median (max)",
                   "solve again, median"],
                  [[r["samples"], r["seed"], "yes" if r["converged"] else "no", f"{r['noise_ratio']:.3f}",
                    r["ipopt_iterations"], f"{r['whole_median_s']:.2f} s ({r['whole_max_s']:.2f} s)",
                    f"{r['solve_again_median_s']:.2f} s"] for r in d["rows"]])


def rod_calibration():
    d = _load("rod_calibration")
    rows = []
    for r in d["runs"]:
        radii = ", ".join(f"{p['estimate_m'] * 1e3:.4f}" for p in r["pitch_radii"])
        off = ", ".join(f"{p['off_in_se']:.2f}" for p in r["pitch_radii"])
        rows.append([r["seed"], "yes" if r["converged"] else "no", f"{r['noise_ratio']:.3f}", radii, off,
                     f"{r['encoder_rms_m'] * 1e6:.1f} um", f"{r['imu_rms_rad'] * 1e3:.2f} mrad",
                     f"{r['tip_rms_m'] * 1e3:.2f} mm", f"{r['seconds']:.1f} s"])
    return _table(["collect seed", "converged", "noise ratio", "pitch radii (mm)", "off by (SE)", "encoder RMS",
                   "IMU RMS", "tip RMS", "time"], rows)


def calibration_experiment():
    d = json.loads((EXPERIMENTS / "calibration.json").read_text())
    true = ", ".join(f"{x * 1e3:.1f}" for x in d["true_lengths"])
    rows = []
    for case, c in d["cases"].items():
        figures = [("held-out FK tip vs tracker, rms (mm)", c["fk_tracker_error"], "rms"),
                   ("held-out FK tip vs tracker, max (mm)", c["fk_tracker_error"], "max"),
                   ("held-out FK tip vs true tip, base frame, rms (mm)", c["fk_base_error"], "rms"),
                   ("Fig. 9 circle (QP), RMS tip error (mm)", c["circle3d_qp"], "rms_tip_error")]
        for label, fig, key in figures:
            a, b = fig["nominal"][key], fig["calibrated"][key]
            rows.append([case, label, f"{a * 1e3:.2f}", f"{b * 1e3:.2f}", f"{b / a:.2f}"])
        lengths = {p["name"]: p for p in c["calibration"]["parameters"] if p["group"] == "lengths"}
        if lengths:
            rows.append([case, f"section lengths (mm; true {true})",
                         ", ".join(f"{p['nominal'] * 1e3:.0f}" for p in lengths.values()),
                         ", ".join(f"{p['estimate'] * 1e3:.1f}" for p in lengths.values()), ""])
    return _table(["case", "figure", "nominal model", "calibrated model", "ratio"], rows)


def record():
    return _table(["scenario", "seed", "simulate", "with --record", "added", "file"],
                  [[r["scenario"], r["seed"], f"{r['simulate_s']:.2f} s", f"{r['simulate_record_s']:.2f} s",
                    f"{100 * r['added_fraction']:+.0f} %", f"{r['mcap_bytes'] / 1e6:.1f} MB"] for r in _load("record")])


def view():
    return _table(["seed", "events", "rate", "latency median / p99 / max", "real-time factor"],
                  [[r["seed"], r["events"], f"{r['event_rate_hz']:.0f} Hz",
                    f"{r['latency_ms_median']:.2f} / {r['latency_ms_p99']:.2f} / {r['latency_ms_max']:.2f} ms",
                    f"{r['real_time_factor']:.4f}"] for r in _load("view")])


def startup():
    d = _load("startup")
    return _table(["backend", f"revision {d['baseline']}", "current", "ratio", "floor (the imports alone)", "goal"],
                  [[r["backend"], f"{r['baseline_median_s']:.3f} s", f"{r['current_median_s']:.3f} s",
                    f"{r['ratio']:.2f}", f"{r['floor_median_s']:.3f} s (`{r['floor']}`)",
                    f"<= {r['goal_s']} s: " + ("met" if r["met"] else "not met")] for r in d["startup"]])


def ros2():
    d = _load("ros2")
    met = lambda ok: "met" if ok else "not met"  # noqa: E731
    e, i, g, m = d["echo_floor"], d["imu_to_estimate"], d["target_to_desired"], d["memory"]

    def row(what, r, goal=None):
        a, b = r["in_to_out"], r["round_trip"]
        rounds = ", ".join(f"{x:.2f}" for x in r.get("in_to_out_p99_ms_per_round", []))
        return [what, f"{a['median_ms']:.2f}", f"{a['p99_ms']:.2f}", rounds, f"{a['max_ms']:.2f}", f"{b['median_ms']:.2f}",
                f"{b['p99_ms']:.2f}", "" if goal is None else f"in to out p99 <= {goal} ms: {met(a['p99_ms'] <= goal)}"]

    out = _table(["message in, answer out (ms)", "in to out: median", "p99", "p99 of each round", "max",
                  "round trip: median", "p99", "goal"],
                 [row(f"the floor: an Imu to a bare rclpy node, a JointState out ({e['samples']} times)", e),
                  row(f"IMU set in, configuration/estimated out ({i['samples']} sets)", i, i["goal_in_to_out_p99_ms"]),
                  row(f"target in, configuration/desired out ({g['samples']} targets)", g, g["goal_in_to_out_p99_ms"])])
    out += "\n" + _table(["node memory", "after 10 %", "after all", "growth"],
                         [[f"{m['messages']:,} IMU messages at {m['rate_hz']:.0f} Hz",
                           f"{m['after_10_percent_kb'] / 1024:.1f} MB", f"{m['after_all_kb'] / 1024:.1f} MB",
                           f"{m['growth_kb']} KB"]])
    keep = d["sim"]["keeps_pace_at"]
    out += "\n" + _table(["`" + d["sim"]["command"] + "`, seed", "this process takes",
                          "real-time factor: median of 1 s windows", "worst window", "stalls > 50 ms", "tip RMS error",
                          f"goal: keeps pace (median >= {keep})"],
                         [[r["seed"], "every output of both" if r["taken_here"] == "everything" else r["taken_here"],
                           *(f"{v:.3f}" if v is not None else "no whole window"
                             for v in (r["real_time_factor_median"], r["real_time_factor_worst"])), r["stalls"],
                           f"{r['tip_rms_error_mm']:.2f} mm" if r.get("tip_rms_error_mm") is not None else "",
                           met((r["real_time_factor_median"] or 0.0) >= keep)] for r in d["sim"]["runs"]])
    return out


def estimation():
    d = _load("estimation")
    goal = d["goals"]["tip_ratio"]
    band = d["goals"]["nees_in_band"]
    rows = []
    for r in d["runs"]:
        f, e = r["fk"], r["ekf"]
        rows.append([r["plant"], r["seed"], f"{f['estimate_rms_tip_error_mm']:.3f} mm", f"{e['estimate_rms_tip_error_mm']:.3f} mm",
                     f"{r['tip_ratio']:.2f} (<= {goal}: {'met' if r['tip_ratio'] <= goal else 'not met'})",
                     f"{e['nees_in_band']:.1%} (>= {band:.0%}: {'met' if e['nees_in_band'] >= band else 'not met'})",
                     f"{f['rms_tip_error_mm']:.3f} / {e['rms_tip_error_mm']:.3f} mm", f"{e['period_median_ms']:.2f} ms"])
    out = _table(["plant", "seed", "estimated tip, FK", "EKF", "EKF / FK", "tip NEES in its 95 % band",
                  "loop's tip error on FK / on the EKF", "EKF loop period (Python, median)"], rows)
    u = d.get("update_time")
    if u:
        out += "\n" + _table(["one update (median, the call from Python included)", "time", "Python / this"],
                             [[name, f"{u[name]['median_ms']:.3f} ms",
                               f"{u[name]['python_over_this']:.2f}" if "python_over_this" in u[name] else ""]
                              for name in ("python", "c double", "c float")])
    return out


def estimation_goals():
    d = _load("estimation_goals")
    g, summ = d["goals"], d["summary"]
    met = lambda ok: "met" if ok else "not met"  # noqa: E731
    names = {"fk": "FK", "fkf": "FK filter", "ekf": "EKF (PCC)"}
    rows = []
    for e in ("fk", "fkf", "ekf"):
        s = summ[e]
        ratio = "" if e == "fk" else (f"{s['tip_ratio_median']:.2f} (max {s['tip_ratio_max']:.2f}; <= {g['tip_ratio']}: "
                                      f"{met(s['tip_ratio_max'] <= g['tip_ratio'])})")
        band = (f"{s['nees_in_band_pooled']:.1%} (>= {g['nees_in_band']:.0%}: "
                f"{met(s['nees_in_band_pooled'] >= g['nees_in_band'])})") if "nees_in_band_pooled" in s else "no tip covariance"
        rows.append([names[e], f"{s['estimate_rms_tip_error_mm_median']:.2f} mm (max {s['estimate_rms_tip_error_mm_max']:.2f})",
                     ratio, band, f"{s['loop_rms_tip_error_mm_median']:.2f} mm (max {s['loop_rms_tip_error_mm_max']:.2f}; "
                     f"<= {g['loop_rms_mm']} mm: {met(s['loop_rms_tip_error_mm_max'] <= g['loop_rms_mm'])})"])
    out = _table([f"over {len(d['seeds'])} seeds", "estimated tip to true tip, RMS: median", "/ FK's, same run",
                  "tip NEES in its 95 % band, pooled", "loop's tip error, RMS: median"], rows)
    f = summ["fk"]
    if "pcc_fit_own_geometry_rms_mm_median" in f:
        out += "\n" + _table(["what limits a PCC estimate (median over the seeds)", "true tip to the fitted arcs' tip, RMS"],
                             [["the arcs that fit the true shape's section ends best, in the plant's own geometry",
                               f"{f['pcc_fit_own_geometry_rms_mm_median']:.2f} mm"],
                              ["the same arcs in the model file's geometry (what a model-based estimator can reach)",
                               f"{f['pcc_fit_model_geometry_rms_mm_median']:.2f} mm"]])
    return out


def rod_estimation(name_of_file: str = "rod_estimation"):
    d = _load(name_of_file)
    g, summ = d["goals"], d["summary"]
    met = lambda ok: "met" if ok else "not met"  # noqa: E731
    rows, limits, reference = [], [], []
    for name, s in summ.items():
        if name == "rod_loop":
            continue
        if name.startswith("imu+encoders, "):
            fx, fy = s["force_rmse_of_range_xy_median"]
            limits.append([name.split(", ", 1)[1], f"{s['tip_ratio_median']:.2f} (max {s['tip_ratio_max']:.2f})",
                           f"x {fx:.1%}, y {fy:.1%}"])
            continue
        goal_f = g["force_rmse_of_range_tensions"] if name.startswith("tensions") else g["force_rmse_of_range_imu"]
        fx, fy = s["force_rmse_of_range_xy_median"]
        fn = s["force_rmse_n_median"]
        rows.append([name, f"{s['estimate_rms_tip_error_mm_median']:.2f} mm (FK {s['fk_rms_tip_error_mm_median']:.2f})",
                     f"{s['tip_ratio_median']:.2f} (max {s['tip_ratio_max']:.2f}; seed 20261221: {s['tip_ratio_untuned_seed']:.2f}; "
                     f"<= {g['tip_ratio']} on {s['seeds_tip_ratio_met']} of {len(d['seeds'])} seeds)",
                     f"x {fx:.1%}, y {fy:.1%} of 0.6 N (<= {goal_f:.0%}: {met(max(fx, fy) <= goal_f)}); z {fn[2]:.3f} N",
                     f"tip {s['tip_nees_in_band_pooled']:.1%}, force {s['force_nees_in_band_pooled']:.1%} (>= "
                     f"{g['nees_in_band']:.0%}: {met(min(s['tip_nees_in_band_pooled'], s['force_nees_in_band_pooled']) >= g['nees_in_band'])})",
                     f"{s['c_update_ms']['median']:.2f} ms (<= {g['update_ms_c']:g} ms: "
                     f"{met(s['c_update_ms']['median'] <= g['update_ms_c'])}); p90 {s['c_update_ms']['p90']:.2f}, "
                     f"mean {s['c_update_ms']['mean']:.2f}, max {s['c_update_ms']['max']:.1f} ms; called from Python "
                     f"{s['update_ms_median_in_python']:.2f} ms",
                     f"{s['not_converged_updates']} / {s['failed_updates']} of {s['updates']}"])
        ref = s["python_reference"]
        rx, ry = ref["force_rmse_of_range_xy_median"]
        reference.append([name, f"{ref['estimate_rms_tip_error_mm_median']:.2f} mm", f"{ref['tip_ratio_median']:.2f}",
                          f"x {rx:.1%}, y {ry:.1%}"])
    out = _table([f"rod estimator (C), {len(d['seeds'])} seeds", "estimated tip to true tip, RMS: median",
                  "/ FK's, same periods: median", "tip force RMSE, median", "NEES in the 95 % band, pooled",
                  "one update, C program (median)", "updates not converged / failed"], rows)
    out += "\n" + _table(["the Python reference (exact Jacobians), same readings", "tip RMS: median", "/ FK's: median",
                           "tip force RMSE of the range, median"], reference)
    if "rod_loop" in summ:
        r = summ["rod_loop"]
        out += "\n" + _table(["the QP's loop, RMS tip error against the target (median over the seeds)", "FK", "rod estimator"],
                              [["loop", f"{r['fk_loop_rms_tip_error_mm_median']:.2f} mm",
                                f"{r['loop_rms_tip_error_mm_median']:.2f} mm (max {r['loop_rms_tip_error_mm_max']:.2f}; "
                                f"seed 20261221: {r['loop_rms_tip_error_mm_untuned_seed']:.2f}; <= {g['loop_rms_mm']} mm on "
                                f"{r['seeds_met']} of {len(d['seeds'])} seeds)"],
                               ["its estimate of the tip, RMS error", "", f"{r['estimate_rms_tip_error_mm_median']:.2f} mm"]])
    if limits:
        out += "\n" + _table(["IMUs and encoders alone, no offsets, the estimator given", "/ FK's tip error: median",
                               "tip force RMSE of the range, median"], limits)
    return out


def rod_estimation_calibrated():
    d = _load("rod_estimation_calibrated")
    ref = _load("rod_estimation")["summary"]
    n = len(d["seeds"])
    rows = []

    def fit(s):
        return (f"{s['seeds_run']} of {n}" + (f" (on {s['seeds_skipped']} the plant held too few poses)" if s["seeds_skipped"] else "")
                + f"; the fit's noise ratio {s['calibration_noise_ratio_median']:.2f}; tip ratio <= 0.4 on "
                  f"{s['seeds_tip_ratio_met']}; seed 20261221: {s['tip_ratio_untuned_seed']:.2f}")

    cases = [("IMUs and encoders, the model file (nominal), offsets held by their prior", ref["imu+encoders"], ""),
             ("IMUs and encoders, the plant's own mountings and routing (given, not calibrated)",
              ref["imu+encoders, the plant's mountings and routing"], "")]
    for key, label in (("imu+encoders, calibrated", "IMUs and encoders"), ("tensions, calibrated", "with tensions")):
        if key in d["summary"]:
            cases.append((f"{label}, calibrated on the plant's poses (lengths, mountings, tracker, routing, mechanics)",
                          d["summary"][key], fit(d["summary"][key])))
    for name, r, extra in cases:
        fx, fy = r["force_rmse_of_range_xy_median"]
        rows.append([name, f"{r['tip_ratio_median']:.2f} (max {r['tip_ratio_max']:.2f})", f"x {fx:.1%}, y {fy:.1%}",
                     f"tip {r['tip_nees_in_band_pooled']:.1%}, force {r['force_nees_in_band_pooled']:.1%}", extra])
    return _table(["the estimator's readings and model", "/ FK's tip error: median",
                   "tip force RMSE of the range, median", "NEES in the 95 % band, pooled", "seeds run; the calibration's fit (median)"], rows)


def rod_loop_true_tip():
    d = _load("rod_loop_true_tip")
    c, goal, n = d["for_comparison"], d["goal_loop_rms_mm"], len(d["seeds"])
    on_estimate = _load("rod_estimation")["summary"]["rod_loop"]
    rows = [["the rod estimate (measured tensions), steps+sine", f"{c['loop_on_rod_estimate_mm_median']:.2f} mm",
             f"{on_estimate['seeds_met']} of {len(_load('rod_estimation')['seeds'])}", "", "docs/bench/rod_estimation.json"]]
    for name, s in d["summary"].items():
        nearer = s.get("seeds_where_the_rod_estimate_loop_is_nearer")
        rows.append([name, f"{s['loop_rms_tip_error_mm_median']:.2f} mm (min {s['loop_rms_tip_error_mm_min']:.2f}, "
                           f"max {s['loop_rms_tip_error_mm_max']:.2f}; seed 20261221: "
                           f"{s['loop_rms_tip_error_mm_untuned_seed']:.2f})", f"{s['seeds_met']} of {n}",
                     "" if nearer is None else f"{nearer} of {s['seeds_compared_with_the_rod_estimate']}",
                     "docs/bench/rod_loop_true_tip.json"])
    return _table(["the QP's loop (simulate --estimator rod) with its tip offset from", "RMS tip error, median",
                   f"seeds <= {goal:g} mm", "seeds where the loop on the rod estimate is nearer", "from"], rows)


def headline():
    """The README's summary: one row per area, each figure from its results file."""
    k, c, b, f = _load("kinematics"), _load("c"), _load("batch"), _load("firmware")
    lm = next(r for r in k["ik"] if r["solver"] == "lm" and r["seed"] == 1)
    gd = next(r for r in k["ik"] if r["solver"] == "paper-gd" and r["seed"] == 1)
    cd = c["c"]["double, seed 1"]
    rows = [
        ["IK, Python (CasADi), 6-DOF, seed 1", f"{_pct(lm['success_rate'])} converged, {_time(lm['time_per_solve_s'])} "
         f"per solve; the paper's Algorithm 2: {_pct(gd['success_rate'])}", "docs/bench/kinematics.json"],
        ["IK / FK, C double, seed 1", f"{_pct(cd['ik_converged_rate'])} converged, median {cd['ik_time_median_us']:.2f} us "
         f"(p99 {cd['ik_time_p99_us']:.1f} us); FK {cd['fk_time_median_us']:.2f} us", "docs/bench/c.json"],
        ["batch IK, C, 1 thread", f"{b['ik_batch_api']['per_s_1_thread']:,.0f} targets/s", "docs/bench/batch.json"],
        ["firmware, Cortex-M4F float32", f"FK {f['fk_instructions']:,.0f}, IK {f['ik_instructions']:,.0f} instructions (medians)"
         + (f"; 1 kHz step with the QP {f['qp_step_instructions_max']:,.0f} worst case" if "qp_step_instructions_max" in f else ""),
         "docs/bench/firmware.json"],
    ]
    fig9 = json.loads((EXPERIMENTS / "fig9.json").read_text())
    if "1.30" in fig9 and isinstance(fig9["1.30"], dict):
        r = fig9["1.30"]
        qp = r.get("qp", {}).get("rms_tip_error") if isinstance(r.get("qp"), dict) else None
        if qp is not None:
            rows.append(["Fig. 9 circle at 1.3 rad/s, QP controller, PCC plant", f"{qp * 1e3:.2f} mm RMS tip error",
                         "docs/experiments/fig9.json"])
    return _table(["what", "measured", "from"], rows)


TABLES = {
    "kinematics-ik": kinematics_ik, "kinematics-fk": kinematics_fk, "outcomes": outcomes, "c-runtime": c_runtime,
    "redundant": redundant, "batch": batch, "firmware": firmware, "statics": statics, "build-compile": build_compile,
    "build-solve": build_solve, "build-first-use": build_first_use, "calibration": calibration,
    "rod-calibration": rod_calibration, "calibration-experiment": calibration_experiment, "record": record, "view": view, "startup": startup, "headline": headline, "ros2": ros2,
    "estimation": estimation, "estimation-goals": estimation_goals, "rod-estimation": rod_estimation,
    "rod-loop-true-tip": rod_loop_true_tip, "rod-estimation-calibrated": rod_estimation_calibrated, "rod-estimation-tracker": lambda: rod_estimation("rod_estimation_tracker"),
}


def render_page(text: str, where: str) -> str:
    def fill(m):
        name = m.group(2)
        if name not in TABLES:
            raise SystemExit(f"{where}: unknown table '{name}' (known: {', '.join(sorted(TABLES))})")
        return m.group(1) + TABLES[name]() + m.group(4)

    return BLOCK.sub(fill, text)


def experiments_page() -> str:
    """docs/experiments.md as scripts/experiments.py writes it from the committed JSON."""
    sys.path.insert(0, str(ROOT / "scripts"))
    from experiments import write_table

    results = {f.stem: json.loads(f.read_text()) for f in sorted(EXPERIMENTS.glob("fig*.json"))}
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "experiments.md"
        write_table(results, out)
        return out.read_text()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="fail on any table that differs from its JSON")
    args = ap.parse_args()
    pages = {p: render_page(p.read_text(), str(p.relative_to(ROOT))) for p in PAGES}
    pages[ROOT / "docs" / "experiments.md"] = experiments_page()
    stale = [p for p, text in pages.items() if p.read_text() != text]
    if args.check:
        if stale:
            print("docs tables differ from their JSON (run python scripts/docs_tables.py): "
                  + ", ".join(str(p.relative_to(ROOT)) for p in stale), file=sys.stderr)
            return 1
        print(f"{len(pages)} pages: every table matches its JSON")
        return 0
    for p in stale:
        p.write_text(pages[p])
        print(f"wrote {p.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
