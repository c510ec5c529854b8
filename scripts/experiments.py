#!/usr/bin/env python3
"""The paper's experiments in simulation: Figs. 6 (FK), 7 (IK), 8 (tracking) and 9 (3D circle).

Writes one PNG per experiment and one JSON file of metrics per figure into --out, and the
results table docs/experiments.md (paper figure, paper number, our PID, our OSQP).

    python scripts/experiments.py [--figs 6 7 8 9] [--out docs/experiments] [--quick]

--quick shortens every run (for smoke tests); the committed results are from a full run.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from pcckit.runtime.clib import load  # noqa: E402
from pcckit.runtime.fk import solve_fk  # noqa: E402
from pcckit.runtime.geometry import rotation_angle_between, to_bending  # noqa: E402
from pcckit.runtime.ik import IKSettings, Target  # noqa: E402
from pcckit.runtime.lm import levenberg_marquardt  # noqa: E402
from pcckit.runtime.simulate import scenarios, simulate  # noqa: E402
from pcckit.symbolic import load_model, model_functions  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
STEP_SIZES = (0.0015, 0.0115, 0.0515, 0.1015)
CIRCLE_AMPLITUDES = (0.698, 1.047, 1.396)
FK_RATE = 1000.0          # Hz: FK runs once per control period
FK_PAPER_ITERATIONS = 50  # Algorithm 1 iterations per period, warm-started


def attitude_error(fns, u, target):
    """max over disks and axes of |angle_d - angle| (the paper's e_i), rad."""
    rp = np.asarray(fns.imu_roll_pitch(u), float).ravel()
    d = np.asarray(target, float) - rp
    return float(np.max(np.abs(np.arctan2(np.sin(d), np.cos(d)))))


# ---- Fig. 6: FK ---------------------------------------------------------------------------------

def fig6(model, out: Path, quick: bool) -> dict:
    fns = model_functions(model)
    lib = load(model, "double")
    rng = np.random.default_rng(6)
    results = {}
    # (a) an arbitrary attitude set, from the straight configuration
    u_true = to_bending(np.column_stack([[0.5, 0.7, 0.4], [0.3, 2.0, -1.2]]))
    target = np.asarray(fns.imu_roll_pitch(u_true), float).ravel()
    errs, u = [], None
    n_iter = 200 if quick else 3000
    for k in range(n_iter):
        sol = solve_fk(model, target.reshape(-1, 2), "paper-gd", tol=0.0, max_iter=1, start=u)
        u = sol.u
        errs.append(attitude_error(fns, u, target))
    errs = np.array(errs)
    below = np.nonzero(errs < 0.01)[0]
    ours = lib.fk(target)
    results["arbitrary"] = {
        "paper_gd_iterations_to_0.01_rad": int(below[0] + 1) if len(below) else None,
        "paper_gd_time_to_0.01_rad_s": float((below[0] + 1) / (FK_RATE * FK_PAPER_ITERATIONS)) if len(below) else None,
        "paper_gd_final_error_rad": float(errs[-1]),
        "ours_error_rad": attitude_error(fns, ours.u, target),
        "ours_iterations": ours.iterations,
    }
    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    axes[0].semilogy(np.arange(1, n_iter + 1), errs, label="Algorithm 1 (eps = 0.05)")
    axes[0].axhline(max(results["arbitrary"]["ours_error_rad"], 1e-16), color="C1", label="ours (closed form)")
    axes[0].set_xlabel("iteration")
    axes[0].set_ylabel("max attitude error (rad)")
    axes[0].set_title("(a) arbitrary attitude set")
    axes[0].legend(fontsize=8)

    def track(name, attitudes, ax, title):
        T = attitudes.shape[0]
        e_paper, e_ours, u = np.zeros(T), np.zeros(T), None
        for k in range(T):
            sol = solve_fk(model, attitudes[k].reshape(-1, 2), "paper-gd", tol=0.0, max_iter=FK_PAPER_ITERATIONS,
                           start=u)
            u = sol.u
            e_paper[k] = attitude_error(fns, u, attitudes[k])
            st, uc = lib.fk_raw(attitudes[k])
            e_ours[k] = attitude_error(fns, uc, attitudes[k])
        t = np.arange(T) / FK_RATE
        settled = t >= 0.5
        ax.semilogy(t, np.maximum(e_paper, 1e-17), label=f"Algorithm 1, {FK_PAPER_ITERATIONS} it./period")
        ax.semilogy(t, np.maximum(e_ours, 1e-17), label="ours")
        ax.set_xlabel("t (s)")
        ax.set_title(title)
        ax.legend(fontsize=8)
        results[name] = {"paper_gd_max_error_after_0.5s_rad": float(e_paper[settled].max()),
                         "paper_gd_median_error_after_0.5s_rad": float(np.median(e_paper[settled])),
                         "ours_max_error_rad": float(e_ours.max())}

    T = int((1.0 if quick else 2 * math.pi) * FK_RATE)
    t = np.arange(T) / FK_RATE
    # (b) a swing in a vertical plane: every disk pitches back and forth
    swing = np.zeros((T, 6))
    for i, a in enumerate((0.3, 0.6, 0.9)):
        swing[:, 2 * i + 1] = a * np.sin(t)
    track("swing", swing, axes[1], "(b) swing in a vertical plane")
    # (c) circular attitudes [a_k cos t, a_k sin t]
    circ = np.zeros((T, 6))
    for i, a in enumerate(CIRCLE_AMPLITUDES):
        circ[:, 2 * i], circ[:, 2 * i + 1] = a * np.cos(t), a * np.sin(t)
    track("circle", circ, axes[2], "(c) circular attitudes a = 0.698, 1.047, 1.396")
    fig.tight_layout()
    fig.savefig(out / "fig6_fk.png", dpi=110)
    plt.close(fig)
    return results


# ---- Fig. 7: IK ---------------------------------------------------------------------------------

def _gd_history(fns, xi0, p_d, R_d, mu, n):
    xi = np.array(xi0, float)
    hist = []
    for _ in range(n):
        e, J = (np.asarray(x, float) for x in fns.ik_paper(xi, p_d, R_d))
        u = to_bending(xi.reshape(-1, 2))
        p, R = fns.tip_pose(u)
        hist.append((np.linalg.norm(np.asarray(p, float).ravel() - p_d), rotation_angle_between(np.asarray(R, float), R_d)))
        xi = xi - mu * (J.T @ e.ravel())
    return np.array(hist)


def _lm_history(model, fns, p_d, R_d):
    hist = []

    def evaluate(u):
        r, A, g = fns.ik_pose_normal(u, p_d, R_d)
        return np.asarray(r, float).ravel(), np.asarray(A, float), np.asarray(g, float).ravel()

    def done(u, r):
        p, R = fns.tip_pose(u)
        hist.append((np.linalg.norm(np.asarray(p, float).ravel() - p_d), rotation_angle_between(np.asarray(R, float), R_d)))
        return hist[-1][0] <= 1e-9 and hist[-1][1] <= 1e-9

    levenberg_marquardt(evaluate, np.zeros(model.n_config), done, 60, np.array(model.max_bending),
                        lambda_init=IKSettings().lambda_init)
    return np.array(hist)


def fig7(model, out: Path, quick: bool) -> dict:
    fns = model_functions(model)
    n = 100 if quick else 400
    cases = {
        "2d": to_bending(np.column_stack([[0.4, 0.3, 0.2], [0.0, 0.0, 0.0]])),
        "3d": to_bending(np.column_stack([[0.6, 0.5, 0.7], [0.3, 2.0, -1.5]])),
    }
    results = {}
    fig, axes = plt.subplots(2, 3, figsize=(14, 7), sharex=True)
    xi0 = np.zeros(model.n_config)
    xi0[0::2] = 1e-6  # the paper's parametrisation is singular exactly at alpha = 0
    for col, (name, u_t) in enumerate(cases.items()):
        p, R = (np.asarray(x, float) for x in fns.tip_pose(u_t))
        p = p.ravel()
        p0 = np.asarray(fns.tip_pose(np.zeros(model.n_config))[0], float).ravel()
        e0 = (np.linalg.norm(p0 - p), rotation_angle_between(np.eye(3), R))
        row = {}
        for mu in STEP_SIZES:
            h = _gd_history(fns, xi0, p, R, mu, n)
            axes[0, col].plot(h[:, 0] / e0[0], label=f"step {mu}")
            axes[1, col].plot(h[:, 1] / e0[1], label=f"step {mu}")
            row[f"paper_gd_step_{mu}"] = {"final_position_error_rate": float(h[-1, 0] / e0[0]),
                                         "final_orientation_error_rate": float(h[-1, 1] / e0[1])}
        lm = _lm_history(model, fns, p, R)
        axes[0, col].plot(lm[:, 0] / e0[0], "k", lw=2, label="ours (LM)")
        axes[1, col].plot(lm[:, 1] / e0[1], "k", lw=2, label="ours (LM)")
        row["ours_lm_iterations"] = len(lm) - 1
        row["ours_final_position_error_m"] = float(lm[-1, 0])
        results[name] = row
        axes[0, col].set_title(f"({'ab'[col]}) {name.upper()} pose change")
    # (c) four poses from the vertical, mu = 0.0515
    row = {}
    for k, beta in enumerate((0.0, math.pi / 2, math.pi, -math.pi / 2)):
        u_t = to_bending(np.column_stack([[0.5, 0.4, 0.3], [beta] * 3]))
        p, R = (np.asarray(x, float) for x in fns.tip_pose(u_t))
        p = p.ravel()
        p0 = np.asarray(fns.tip_pose(np.zeros(model.n_config))[0], float).ravel()
        e0 = (np.linalg.norm(p0 - p), rotation_angle_between(np.eye(3), R))
        h = _gd_history(fns, xi0, p, R, 0.0515, n)
        axes[0, 2].plot(h[:, 0] / e0[0], label=f"pose {k + 1}")
        axes[1, 2].plot(h[:, 1] / e0[1], label=f"pose {k + 1}")
        lm = _lm_history(model, fns, p, R)
        row[f"pose_{k + 1}"] = {"paper_gd_position_error_rate_at_250": float(h[min(249, n - 1), 0] / e0[0]),
                                "paper_gd_orientation_error_rate_at_250": float(h[min(249, n - 1), 1] / e0[1]),
                                "ours_lm_iterations": len(lm) - 1}
    results["four_poses"] = row
    axes[0, 2].set_title("(c) four poses from the vertical, step 0.0515")
    axes[0, 0].set_ylabel("position error / initial")
    axes[1, 0].set_ylabel("orientation error / initial")
    for ax in axes.ravel():
        ax.set_yscale("log")
        ax.legend(fontsize=7)
    for ax in axes[1]:
        ax.set_xlabel("iteration")
    fig.tight_layout()
    fig.savefig(out / "fig7_ik.png", dpi=110)
    plt.close(fig)
    return results


# ---- Figs. 8 and 9: closed loop ----------------------------------------------------------------------

def _tracking_plot(runs, path: Path, title: str):
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4.5))
    first = runs[0]
    s = first.scored
    d = first.desired
    vertical = np.ptp(d[s, 1]) < 1e-9
    i, j = (0, 2) if vertical else (0, 1)
    ax1.plot(d[s, i], d[s, j], "k--", label="desired")
    for k, r in enumerate(runs):
        m = r.metrics()
        ax1.plot(r.actual[s, i], r.actual[s, j], f"C{k}", lw=1, label=f"{r.controller} tip")
        ax2.plot(r.t[s], np.linalg.norm(r.actual - r.desired, axis=1)[s] * 1e3, f"C{k}",
                 label=f"{r.controller}: RMS {m['rms_tip_error'] * 1e3:.2f} mm, {m['limit_violations']} violations")
    ax1.set_xlabel("x (m)")
    ax1.set_ylabel("z (m)" if vertical else "y (m)")
    ax1.set_aspect("equal", adjustable="datalim")
    ax1.legend(fontsize=8)
    ax1.set_title(title, fontsize=9)
    ax2.set_xlabel("t (s)")
    ax2.set_ylabel("tip error (mm)")
    ax2.set_yscale("log")
    ax2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def fig8(model, out: Path, quick: bool) -> dict:
    results = {}
    sc = scenarios()
    for name in ("triangle", "rectangle", "hku", "irregular-block", "double-triangle", "circle"):
        runs = [simulate(model, name, c, duration=2.0 if quick else None) for c in ("pid", "osqp")]
        results[name] = {r.controller: r.metrics() for r in runs}
        _tracking_plot(runs, out / f"fig8_{name}.png", sc[name].description)
        print(f"  fig 8 {name}: " + ", ".join(f"{c} RMS {m['rms_tip_error'] * 1e3:.2f} mm"
                                              for c, m in results[name].items()), flush=True)
    return results


def fig9(model, out: Path, quick: bool) -> dict:
    results = {}
    for w in (0.52, 1.30, 2.61):
        runs = [simulate(model, "circle3d", c, speed=w, duration=2.0 if quick else None) for c in ("pid", "osqp")]
        results[f"{w:.2f}"] = {r.controller: r.metrics() for r in runs}
        _tracking_plot(runs, out / f"fig9_circle3d_{w:.2f}.png", scenarios(w)["circle3d"].description)
        print(f"  fig 9 {w} rad/s: " + ", ".join(f"{c} RMS {m['rms_tip_error'] * 1e3:.2f} mm, "
                                                 f"{m['limit_violations']} violations"
                                                 for c, m in results[f'{w:.2f}'].items()), flush=True)
    return results


# ---- the results table ------------------------------------------------------------------------

def _mm(x):
    return "-" if x is None else f"{x * 1e3:.2f} mm"


def write_table(all_results: dict, path: Path) -> None:
    lines = [
        "# The paper's experiments in simulation",
        "",
        "Written by `python scripts/experiments.py` from the JSON files beside the figures in",
        "`docs/experiments/`. The paper's numbers are from its hardware (Figs. 8, 9) or its own",
        "simulation (Figs. 6, 7); ours are from pcckit's plant simulator with the shipped robot",
        "(`hku-triple`, plant and gains from its model file), IMU noise 1 mrad and bias up to 2 mrad",
        "per axis. Tip errors are those of the simulated robot's true tip; RMS after a 1.5 s approach.",
        "Limit violations count motor commands (per motor and period) beyond the velocity limit or",
        "the acceleration limit.",
        "",
    ]
    f6, f7, f8, f9 = (all_results.get(k) for k in ("fig6", "fig7", "fig8", "fig9"))
    if f6:
        a = f6["arbitrary"]
        lines += [
            "## Fig. 6: forward kinematics",
            "",
            "| experiment | paper | Algorithm 1 (ours, eps = 0.05) | our closed-form FK |",
            "|---|---|---|---|",
            f"| (a) arbitrary attitudes | < 0.01 rad within 0.04 s | {a['paper_gd_iterations_to_0.01_rad']} iterations "
            f"to 0.01 rad | {a['ours_error_rad']:.1e} rad, {a['ours_iterations']} refinement iterations |",
            f"| (b) vertical swing | < 0.002 rad | max {f6['swing']['paper_gd_max_error_after_0.5s_rad']:.4f} rad "
            f"({FK_PAPER_ITERATIONS} it./period) | max {f6['swing']['ours_max_error_rad']:.1e} rad |",
            f"| (c) circular attitudes | ~0.002 rad, peak 0.03 rad | median "
            f"{f6['circle']['paper_gd_median_error_after_0.5s_rad']:.4f}, max "
            f"{f6['circle']['paper_gd_max_error_after_0.5s_rad']:.4f} rad | max {f6['circle']['ours_max_error_rad']:.1e} rad |",
            "",
        ]
    if f7:
        lines += [
            "## Fig. 7: inverse kinematics (error rate = error / initial error)",
            "",
            "| experiment | paper (step 0.0515) | Algorithm 2, step 0.0515, after 400 it. (position / orientation) | our LM |",
            "|---|---|---|---|",
        ]
        for name, paper in (("2d", "~0 at iteration ~100"), ("3d", "~0 at iteration ~200")):
            r = f7[name]["paper_gd_step_0.0515"]
            lines.append(f"| ({'a' if name == '2d' else 'b'}) {name.upper()} pose change | {paper} | "
                         f"{r['final_position_error_rate']:.2e} / {r['final_orientation_error_rate']:.2e} | "
                         f"{f7[name]['ours_lm_iterations']} iterations to 1e-9 |")
        fp = f7["four_poses"]
        worst = max(max(v["paper_gd_position_error_rate_at_250"], v["paper_gd_orientation_error_rate_at_250"])
                    for v in fp.values())
        lines += [f"| (c) four poses from the vertical | <= 0.15 at 0.25 s | worst {worst:.3f} after 250 it. | "
                  f"{max(v['ours_lm_iterations'] for v in fp.values())} iterations at most |", ""]
    def tracking(title, first_col, rows):
        out = [title, "", f"| {first_col} | paper (hardware) | our PID cascade | our OSQP controller |", "|---|---|---|---|"]
        for label, paper, m in rows:
            cells = [f"{_mm(m[c]['rms_tip_error'])} / {_mm(m[c]['max_tip_error'])}, {m[c]['limit_violations']}, "
                     f"{m[c]['slack_tendon_steps']}" for c in ("pid", "osqp")]
            out.append(f"| {label} | {paper} | {cells[0]} | {cells[1]} |")
        return out + [""]

    if f8:
        lines += tracking("## Fig. 8: trajectory tracking (RMS / max tip error, limit violations, slack tendon-periods)",
                          "trajectory", [(name, "< 20 mm", m) for name, m in f8.items()])
    if f9:
        paper = {"0.52": "25 mm", "1.30": "276 mm", "2.61": "340 mm"}
        lines += tracking("## Fig. 9: 3D circle, read in decimetres: radius 27 mm at 0.33 m height (RMS / max tip "
                          "error, limit violations, slack tendon-periods)", "speed",
                          [(f"{w} rad/s", paper[w], m) for w, m in f9.items()])
    lines += [
        "## Notes",
        "",
        "- Fig. 6: Algorithm 1 works in the paper's (alpha, beta). From the exactly straight pose a bend",
        "  about an axis orthogonal to the initial beta is a saddle of that parametrisation, which is why",
        "  it hardly starts the pitch-only swing of (b) and needs thousands of iterations for (a). The",
        "  closed-form FK is exact to rounding every period, whatever the attitudes.",
        "- Fig. 7: lengths in metres. The position part of eq. (10) is then small beside the rotation",
        "  part, so gradient descent corrects the orientation first and the position slowly; the paper",
        "  gives no units for its simulation. Error rate = error / initial error. Poses 2 and 4 of (c)",
        "  lie orthogonal to the initial beta and start at the saddle.",
        "- PID limit violations: IMU noise reaches the motor commands through the attitude-rate",
        "  feedback, and command changes beyond a_max dt = 0.5 mm/s per period count as violations (the",
        "  simulated drivers clip them). The cascade does not regulate tendon pretension: with the 5 N",
        "  pretension, bending moments let tendons go slack (`slack_tendon_steps` in the JSON); the QP",
        "  raises each section's common-mode tension until its loosest tendon is at the pretension.",
        "- The remaining OSQP error (0.4 mm) is mostly the IMU bias: FK from biased attitudes puts the",
        "  estimated tip about that far from the true one (`fk_rms_tip_error`).",
        "",
    ]
    path.write_text("\n".join(lines))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--figs", nargs="+", type=int, default=[6, 7, 8, 9], choices=[6, 7, 8, 9])
    ap.add_argument("--out", default=str(ROOT / "docs" / "experiments"))
    ap.add_argument("--table", default=str(ROOT / "docs" / "experiments.md"))
    ap.add_argument("--quick", action="store_true", help="short runs (smoke test)")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    model = load_model()
    results = {}
    for k in ("fig6", "fig7", "fig8", "fig9"):
        f = out / f"{k}.json"
        if f.exists():
            results[k] = json.loads(f.read_text())
    for fig in args.figs:
        t0 = time.perf_counter()
        print(f"Fig. {fig} ...", flush=True)
        res = {6: fig6, 7: fig7, 8: fig8, 9: fig9}[fig](model, out, args.quick)
        results[f"fig{fig}"] = res
        (out / f"fig{fig}.json").write_text(json.dumps(res, indent=1) + "\n")
        print(f"Fig. {fig} done in {time.perf_counter() - t0:.0f} s", flush=True)
    write_table(results, Path(args.table))
    return 0


if __name__ == "__main__":
    sys.exit(main())
