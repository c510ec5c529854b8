#!/usr/bin/env python3
"""The paper's experiments in simulation: Figs. 6 (FK), 7 (IK), 8 (tracking) and 9 (3D circle),
and every tracking scenario on three plants (the PCC model, the disks rod, the disks rod with a
model mismatch and a 20 g payload).

Writes one PNG per experiment and one JSON file of metrics per figure into --out, and the
results table docs/experiments.md (paper figure, paper number, our PID, our QP).

    python scripts/experiments.py [--figs 6 7 8 9 10] [--out docs/experiments] [--quick]

"10" is the plants table (not a figure of the paper).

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

from pcckit.native.clib import load  # noqa: E402
from pcckit.solvers.fk import solve_fk  # noqa: E402
from pcckit.geometry import rotation_angle_between, to_bending  # noqa: E402
from pcckit.solvers.ik import IKSettings, Target  # noqa: E402
from pcckit.solvers.lm import levenberg_marquardt  # noqa: E402
from pcckit.sim.simulate import scenarios, simulate  # noqa: E402
from pcckit.model import load_model
from pcckit.symbolic import model_functions  # noqa: E402
from pcckit.symbolic.paper_constants import MU, STEP_SIZES  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
#: Algorithm 2 on the paper's step-size sweep, with its translation in the paper's decimetres
#: (pcckit.symbolic.paper_constants: the unit its step size was tuned in)
PAPER_TIME_RATE = 1000.0  # Hz: the paper gives no IK loop rate; its only rate is the 1 kHz control loop
FIG7C_RATE_GOAL = 0.15    # the paper's Fig. 7(c): "all error rates drop to <= 0.15 at 0.25 s"
FIG7C_TIME = 0.25         # s
CIRCLE_AMPLITUDES = (0.698, 1.047, 1.396)
FK_RATE = 1000.0          # Hz: FK runs once per control period
FK_PAPER_ITERATIONS = 50  # Algorithm 1 iterations per period, warm-started
#: Algorithms 1 and 2 start here, not at alpha = 0 (a stationary point of their parametrisation):
#: every section bent by START_BEND rad towards a random direction, as noise leaves real hardware
START_BEND = 0.01
CONTROLLERS = ("pid", "qp")
#: the simulations' noise seed (IMU noise and bias, gyroscopes, encoders) and one never used while
#: developing, run beside it for Figs. 8 and 9
SEED, FRESH_SEED = 0, 20261220


def generic_start(model, seed: int):
    """(alpha, beta) pairs (flattened) of the generic start: START_BEND towards random directions."""
    rng = np.random.default_rng(seed)
    xi = np.zeros(model.n_config)
    xi[0::2] = START_BEND
    xi[1::2] = rng.uniform(-math.pi, math.pi, model.n_sections)
    return xi


def attitude_error(fns, u, target):
    """max over disks and axes of |angle_d - angle| (the paper's e_i), rad."""
    rp = np.asarray(fns.imu_roll_pitch(u), float).ravel()
    d = np.asarray(target, float) - rp
    return float(np.max(np.abs(np.arctan2(np.sin(d), np.cos(d)))))


# ---- Fig. 6: FK ---------------------------------------------------------------------------------

def upright(model):
    """The model standing on its base (gravity along -z): the paper's attitudes read (0, 0) when
    the robot is straight, while the shipped robot hangs (its straight reading is a roll of pi)."""
    import dataclasses

    return dataclasses.replace(model, mechanics=dataclasses.replace(model.mechanics, gravity=(0.0, 0.0, -9.81)))


def fig6(model, out: Path, quick: bool) -> dict:
    model = upright(model)
    fns = model_functions(model)
    lib = load(model, "double")
    rng = np.random.default_rng(6)
    results = {}
    # (a) an arbitrary attitude set, from the straight configuration
    u_true = to_bending(np.column_stack([[0.5, 0.7, 0.4], [0.3, 2.0, -1.2]]))
    target = np.asarray(fns.imu_roll_pitch(u_true), float).ravel()
    u0 = to_bending(generic_start(model, 6).reshape(-1, 2))
    errs, u = [], u0
    n_iter = 200 if quick else 3000
    for k in range(n_iter):
        sol = solve_fk(model, target.reshape(-1, 2), "paper-gd", tol=1e-300, max_iter=1, start=u)
        u = sol.u
        errs.append(attitude_error(fns, u, target))
    errs = np.array(errs)
    below = np.nonzero(errs < 0.01)[0]
    ours = lib.fk(target)
    u_fresh, fresh_below = to_bending(generic_start(model, FRESH_SEED).reshape(-1, 2)), None
    for k in range(n_iter):  # the same from a start seed never used while developing
        u_fresh = solve_fk(model, target.reshape(-1, 2), "paper-gd", tol=1e-300, max_iter=1, start=u_fresh).u
        if attitude_error(fns, u_fresh, target) < 0.01:
            fresh_below = k + 1
            break
    results["arbitrary"] = {
        "paper_gd_iterations_to_0.01_rad_fresh_start": fresh_below,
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
        e_paper, e_ours, u = np.zeros(T), np.zeros(T), u0
        for k in range(T):
            sol = solve_fk(model, attitudes[k].reshape(-1, 2), "paper-gd", tol=1e-300, max_iter=FK_PAPER_ITERATIONS,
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


def _paper_iteration_time(model, iterations: int = 2000, repeats: int = 5) -> float:
    """s per Algorithm 2 iteration in the C runtime (median of repeats on one target)."""
    lib = load(model, "double")
    fns = model_functions(model)
    u_t = to_bending(np.column_stack([[0.5, 0.4, 0.3], [0.0] * 3]))
    p, R = (np.asarray(x, float) for x in fns.tip_pose(u_t))
    target = Target(p.ravel(), R)
    settings = IKSettings(position_tol=1e-300, orientation_tol=1e-300, paper_max_iter=iterations)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        sol = lib.ik(target, "paper-gd", None, **vars(settings))
        times.append((time.perf_counter() - t0) / max(sol.iterations, 1))
    return float(np.median(times))


def fig7(model, out: Path, quick: bool) -> dict:
    fns = model_functions(model)
    n = 100 if quick else 400
    cases = {
        "2d": to_bending(np.column_stack([[0.4, 0.3, 0.2], [0.0, 0.0, 0.0]])),
        "3d": to_bending(np.column_stack([[0.6, 0.5, 0.7], [0.3, 2.0, -1.5]])),
    }
    results = {}
    fig, axes = plt.subplots(2, 3, figsize=(14, 7), sharex=True)
    xi0 = generic_start(model, 7)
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
        h = _gd_history(fns, generic_start(model, FRESH_SEED), p, R, MU, n)
        row[f"paper_gd_step_{MU}_fresh_start"] = {"final_position_error_rate": float(h[-1, 0] / e0[0]),
                                                 "final_orientation_error_rate": float(h[-1, 1] / e0[1])}
        lm = _lm_history(model, fns, p, R)
        axes[0, col].plot(lm[:, 0] / e0[0], "k", lw=2, label="ours (LM)")
        axes[1, col].plot(lm[:, 1] / e0[1], "k", lw=2, label="ours (LM)")
        row["ours_lm_iterations"] = len(lm) - 1
        row["ours_final_position_error_m"] = float(lm[-1, 0])
        results[name] = row
        axes[0, col].set_title(f"({'ab'[col]}) {name.upper()} pose change")
    # (c) four poses from the vertical, mu = 0.0515. The paper reads this panel in seconds without
    # giving the IK loop's rate: the iterations each pose needs to bring both error rates to 0.15
    # are given, with the time they take at one iteration per 1 kHz period and in our C.
    row = {}
    per_iteration_s = _paper_iteration_time(model)
    for k, beta in enumerate((0.0, math.pi / 2, math.pi, -math.pi / 2)):
        u_t = to_bending(np.column_stack([[0.5, 0.4, 0.3], [beta] * 3]))
        p, R = (np.asarray(x, float) for x in fns.tip_pose(u_t))
        p = p.ravel()
        p0 = np.asarray(fns.tip_pose(np.zeros(model.n_config))[0], float).ravel()
        e0 = (np.linalg.norm(p0 - p), rotation_angle_between(np.eye(3), R))
        h = _gd_history(fns, xi0, p, R, MU, n)
        rates = np.maximum(h[:, 0] / e0[0], h[:, 1] / e0[1])
        axes[0, 2].plot(np.arange(1, n + 1) / PAPER_TIME_RATE, h[:, 0] / e0[0], label=f"pose {k + 1}")
        axes[1, 2].plot(np.arange(1, n + 1) / PAPER_TIME_RATE, h[:, 1] / e0[1], label=f"pose {k + 1}")
        below = np.nonzero(rates <= FIG7C_RATE_GOAL)[0]
        at = min(int(FIG7C_TIME * PAPER_TIME_RATE), n) - 1
        hf = _gd_history(fns, generic_start(model, FRESH_SEED), p, R, MU, n)
        fresh_rate = float(max(hf[at, 0] / e0[0], hf[at, 1] / e0[1]))
        lm = _lm_history(model, fns, p, R)
        row[f"pose_{k + 1}"] = {
            "paper_gd_position_error_rate_at_0.25s_1kHz": float(h[at, 0] / e0[0]),
            "paper_gd_orientation_error_rate_at_0.25s_1kHz": float(h[at, 1] / e0[1]),
            "paper_gd_iterations_to_0.15": int(below[0] + 1) if len(below) else None,
            "paper_gd_worst_rate_at_0.25s_1kHz_fresh_start": fresh_rate,
            "paper_gd_time_to_0.15_s_1kHz": float((below[0] + 1) / PAPER_TIME_RATE) if len(below) else None,
            "paper_gd_time_to_0.15_s_c": float((below[0] + 1) * per_iteration_s) if len(below) else None,
            "ours_lm_iterations": len(lm) - 1}
    row["paper_gd_c_time_per_iteration_s"] = per_iteration_s
    results["four_poses"] = row
    axes[0, 2].set_title(f"(c) four poses from the vertical, step {MU} (s at 1 kHz)")
    axes[0, 0].set_ylabel("position error / initial")
    axes[1, 0].set_ylabel("orientation error / initial")
    for ax in axes.ravel():
        ax.set_yscale("log")
        ax.legend(fontsize=7)
    for ax in axes[1, :2]:
        ax.set_xlabel("iteration")
    axes[1, 2].set_xlabel("time (s), one iteration per 1 kHz period")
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
        runs = [simulate(model, name, c, duration=2.0 if quick else None, seed=SEED) for c in CONTROLLERS]
        results[name] = {r.controller: r.metrics() for r in runs}
        results[name]["fresh_seed"] = {c: simulate(model, name, c, duration=2.0 if quick else None,
                                                   seed=FRESH_SEED).metrics() for c in CONTROLLERS}
        _tracking_plot(runs, out / f"fig8_{name}.png", sc[name].description)
        print(f"  fig 8 {name}: " + ", ".join(f"{c} RMS {m['rms_tip_error'] * 1e3:.2f} mm"
                                              for c, m in results[name].items() if c in CONTROLLERS), flush=True)
    return results


def fig9(model, out: Path, quick: bool) -> dict:
    results = {}
    for w in (0.52, 1.30, 2.61):
        runs = [simulate(model, "circle3d", c, speed=w, duration=2.0 if quick else None, seed=SEED)
                for c in CONTROLLERS]
        results[f"{w:.2f}"] = {r.controller: r.metrics() for r in runs}
        results[f"{w:.2f}"]["fresh_seed"] = {c: simulate(model, "circle3d", c, speed=w, duration=2.0 if quick else None,
                                                         seed=FRESH_SEED).metrics() for c in CONTROLLERS}
        _tracking_plot(runs, out / f"fig9_circle3d_{w:.2f}.png", scenarios(w)["circle3d"].description)
        print(f"  fig 9 {w} rad/s: " + ", ".join(f"{c} RMS {m['rms_tip_error'] * 1e3:.2f} mm, "
                                                 f"{m['limit_violations']} violations"
                                                 for c, m in results[f'{w:.2f}'].items() if c in CONTROLLERS),
              flush=True)
    return results


# ---- every scenario on three plants --------------------------------------------------------------

PLANTS = (("pcc", "pcc", None), ("disks", "disks", None), ("disks + mismatch", "disks", "mismatch"))


def fig10(model, out: Path, quick: bool) -> dict:
    from pcckit.sim.rod_plant import Mismatch

    results = {}
    names = ("triangle", "rectangle", "hku", "irregular-block", "double-triangle", "circle", "circle3d")
    for name in names:
        results[name] = {}
        for label, plant, mm in PLANTS:
            for c in CONTROLLERS:
                r = simulate(model, name, c, duration=2.0 if quick else None, plant=plant,
                             mismatch=Mismatch() if mm else None, seed=SEED)
                results[name][f"{label} / {c}"] = r.metrics()
                fresh = simulate(model, name, c, duration=2.0 if quick else None, plant=plant,
                                 mismatch=Mismatch() if mm else None, seed=FRESH_SEED)
                results[name].setdefault("fresh_seed", {})[f"{label} / {c}"] = fresh.metrics()
            print(f"  plants {name} {label}: " + ", ".join(
                f"{c} RMS {results[name][f'{label} / {c}']['rms_tip_error'] * 1e3:.2f} mm" for c in CONTROLLERS),
                flush=True)
    shape_plot(model, out / "fig10_shapes.png", quick)
    return results


def shape_plot(model, path: Path, quick: bool) -> None:
    """The true shape of the disks plant with mismatch and payload against the PCC shape the
    controllers estimate from its IMUs (closed-form FK), at instants of the circle3d run."""
    from pcckit.sim.rod_plant import Mismatch
    from pcckit.symbolic.shape import ShapeGeometry
    from pcckit.sim.simulate import APPROACH_TIME, ClosedLoop

    loop = ClosedLoop(model, "qp", plant="disks", mismatch=Mismatch())
    geom = ShapeGeometry(model)
    sc = scenarios()["circle3d"]
    p_home = loop.plant.tip_position()
    times = (APPROACH_TIME, APPROACH_TIME + 1.5, APPROACH_TIME + 3.0) if not quick else (0.5, 1.0, 1.5)
    snaps, k = [], 0
    while len(snaps) < len(times):
        t = k * loop.dt
        if t < APPROACH_TIME:
            s_ = min(t / (APPROACH_TIME - 0.5), 1.0)
            p_d = p_home + s_ * s_ * (3 - 2 * s_) * (sc.path(0.0) - p_home)
        else:
            p_d = sc.path(t - APPROACH_TIME)
        loop.step(p_d)
        k += 1
        if t >= times[len(snaps)]:
            P, _ = loop.plant.frames()
            _, _, _, bb, _ = geom(loop.u_c)
            snaps.append((t, np.vstack([np.zeros(3), P]), np.vstack([bb[:, 0], bb[-1:, 1]]), p_d))
    loop.close()
    fig, axes = plt.subplots(1, 2, figsize=(11, 5))
    for ax, (i, j, lab) in zip(axes, ((0, 2, ("x (m)", "z (m)")), (1, 2, ("y (m)", "z (m)")))):
        for n, (t, disks, pcc, p_d) in enumerate(snaps):
            ax.plot(disks[:, i], disks[:, j], "o-", color=f"C{n}", ms=3, lw=1, label=f"true rod, t = {t:.1f} s")
            ax.plot(pcc[:, i], pcc[:, j], "--", color=f"C{n}", lw=1.5, label=f"PCC estimate (FK), t = {t:.1f} s")
            ax.plot(p_d[i], p_d[j], "x", color=f"C{n}", ms=8)
        ax.set_xlabel(lab[0])
        ax.set_ylabel(lab[1])
        ax.invert_yaxis()  # the robot hangs: z points down
        ax.set_aspect("equal", adjustable="datalim")
    axes[0].legend(fontsize=7)
    fig.suptitle("disks plant with mismatch and a 20 g payload (circle3d, QP): true shape vs PCC estimate; x: target",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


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
    f6, f7, f8, f9, f10 = (all_results.get(k) for k in ("fig6", "fig7", "fig8", "fig9", "fig10"))
    if f6:
        a = f6["arbitrary"]
        lines += [
            "## Fig. 6: forward kinematics",
            "",
            "| experiment | paper | Algorithm 1 (ours, eps = 0.05) | our closed-form FK |",
            "|---|---|---|---|",
            f"| (a) arbitrary attitudes | < 0.01 rad within 0.04 s | {a['paper_gd_iterations_to_0.01_rad']} iterations "
            f"to 0.01 rad ({a.get('paper_gd_iterations_to_0.01_rad_fresh_start')} from the fresh start seed) | "
            f"{a['ours_error_rad']:.1e} rad, {a['ours_iterations']} refinement iterations |",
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
            f"Algorithm 2 runs as the paper's authors ran it: step {MU}, translation in decimetres (the unit its",
            "step size was tuned in: a gradient step scales with the square of the length unit), from the",
            "generic start (every section bent by 0.01 rad towards a random direction). Our LM runs in metres",
            "from the straight start. The paper gives no rate for its IK loop: panel (c) is read at one",
            "Algorithm 2 iteration per 1 kHz control period (its only rate), and the C time is beside it.",
            "",
            f"| experiment | paper (step {MU}) | Algorithm 2, step {MU}, after 400 it. (position / orientation) | our LM |",
            "|---|---|---|---|",
        ]
        for name, paper in (("2d", "~0 at iteration ~100"), ("3d", "~0 at iteration ~200")):
            r = f7[name][f"paper_gd_step_{MU}"]
            fr = f7[name].get(f"paper_gd_step_{MU}_fresh_start")
            fresh = f" (fresh start seed: {fr['final_position_error_rate']:.2e} / {fr['final_orientation_error_rate']:.2e})" if fr else ""
            lines.append(f"| ({'a' if name == '2d' else 'b'}) {name.upper()} pose change | {paper} | "
                         f"{r['final_position_error_rate']:.2e} / {r['final_orientation_error_rate']:.2e}{fresh} | "
                         f"{f7[name]['ours_lm_iterations']} iterations to 1e-9 |")
        fp = {k: v for k, v in f7["four_poses"].items() if k.startswith("pose_")}
        worst = max(max(v["paper_gd_position_error_rate_at_0.25s_1kHz"], v["paper_gd_orientation_error_rate_at_0.25s_1kHz"])
                    for v in fp.values())
        need = [v["paper_gd_iterations_to_0.15"] for v in fp.values()]
        reach = (f"{max(need)} iterations at most to 0.15 ({max(need) / PAPER_TIME_RATE:.3f} s at 1 kHz, "
                 f"{max(v['paper_gd_time_to_0.15_s_c'] for v in fp.values()) * 1e3:.2f} ms in C)"
                 if all(x is not None for x in need) else "not every pose reaches 0.15 within the run")
        worst_fresh = max(v.get("paper_gd_worst_rate_at_0.25s_1kHz_fresh_start", float("nan")) for v in fp.values())
        lines += [f"| (c) four poses from the vertical | <= 0.15 at 0.25 s | worst {worst:.3f} at 0.25 s "
                  f"(250 it. at 1 kHz; {worst_fresh:.3f} from the fresh start seed); {reach} | {max(v['ours_lm_iterations'] for v in fp.values())} iterations at most |",
                  "",
                  "Step-size sweep (the paper's four steps), error rates after the run's last iteration "
                  "(position / orientation):",
                  "",
                  "| step | (a) 2D | (b) 3D |",
                  "|---|---|---|"]
        for mu in STEP_SIZES:
            a, b = f7["2d"][f"paper_gd_step_{mu}"], f7["3d"][f"paper_gd_step_{mu}"]
            lines.append(f"| {mu} | {a['final_position_error_rate']:.2e} / {a['final_orientation_error_rate']:.2e} | "
                         f"{b['final_position_error_rate']:.2e} / {b['final_orientation_error_rate']:.2e} |")
        lines.append("")
    def tracking(title, first_col, rows):
        out = [title, "", f"| {first_col} | paper (hardware) | our PID cascade | our QP controller |", "|---|---|---|---|"]
        for label, paper, m in rows:
            cells = [f"{_mm(m[c]['rms_tip_error'])} / {_mm(m[c]['max_tip_error'])}, {m[c]['limit_violations']}, "
                     f"{m[c]['slack_tendon_steps']}" for c in CONTROLLERS]
            out.append(f"| {label} | {paper} | {cells[0]} | {cells[1]} |")
        fresh = [(label, m["fresh_seed"]) for label, _, m in rows if "fresh_seed" in m]
        if fresh:
            out += ["", f"The same runs with the noise seed {FRESH_SEED} (never used while developing; the table's is "
                    f"{SEED}), RMS / max tip error:", "", f"| {first_col} | our PID cascade | our QP controller |",
                    "|---|---|---|"]
            out += [f"| {label} | " + " | ".join(f"{_mm(m[c]['rms_tip_error'])} / {_mm(m[c]['max_tip_error'])}"
                                                 for c in CONTROLLERS) + " |" for label, m in fresh]
        return out + [""]

    if f8:
        lines += tracking("## Fig. 8: trajectory tracking (RMS / max tip error, limit violations, slack tendon-periods)",
                          "trajectory", [(name, "< 20 mm", m) for name, m in f8.items()])
    if f9:
        paper = {"0.52": "0.025 (2.5 mm)", "1.30": "0.276 (27.6 mm)", "2.61": "0.34 (34 mm)"}
        lines += tracking("## Fig. 9: 3D circle, read in decimetres: radius 27 mm at 0.33 m height (RMS / max tip "
                          "error, limit violations, slack tendon-periods); the paper's errors in the trajectory's "
                          "own unit (dm), in mm in brackets", "speed",
                          [(f"{w} rad/s", paper[w], m) for w, m in f9.items()])
    if f10:
        lines += ["## Every scenario on three plants (RMS / max tip error, limit violations, slack tendon-periods)",
                  "",
                  "Plants: `pcc` is the controllers' own PCC model (as above); `disks` is the Cosserat rod between",
                  "disks (tdcr-modeling's subsegment model) hanging under gravity, with tendons as springs, solved at",
                  "100 Hz; `disks + mismatch` also perturbs the plant's section lengths (2 %), pitch radii (5 %),",
                  "tendon angles (2 deg), IMU mounting (1 deg), tendon stiffness (10 %) and slack (25 %) and adds a",
                  "20 g tip payload (`pcckit simulate --plant disks --mismatch`). The controllers keep the model",
                  "file in every case.",
                  "",
                  "| scenario | " + " | ".join(f"{lab} / {c}" for lab, _, _ in PLANTS for c in CONTROLLERS) + " |",
                  "|---|" + "---|" * (len(PLANTS) * len(CONTROLLERS))]
        for name, runs in f10.items():
            cells = []
            for lab, _, _ in PLANTS:
                for c in CONTROLLERS:
                    m = runs[f"{lab} / {c}"]
                    cells.append(f"{_mm(m['rms_tip_error'])} / {_mm(m['max_tip_error'])}, {m['limit_violations']}, "
                                 f"{m['slack_tendon_steps']}")
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
        if all("fresh_seed" in runs for runs in f10.values()):
            lines += ["", f"The same runs with the noise seed {FRESH_SEED} (never used while developing), RMS tip error:", "",
                      "| scenario | " + " | ".join(f"{lab} / {c}" for lab, _, _ in PLANTS for c in CONTROLLERS) + " |",
                      "|---|" + "---|" * (len(PLANTS) * len(CONTROLLERS))]
            for name, runs in f10.items():
                lines.append(f"| {name} | " + " | ".join(_mm(runs["fresh_seed"][f"{lab} / {c}"]["rms_tip_error"])
                                                         for lab, _, _ in PLANTS for c in CONTROLLERS) + " |")
        lines += ["", "![true shape against the PCC estimate](experiments/fig10_shapes.png)", ""]
    lines += [
        "## Notes",
        "",
        f"- Starts: Algorithms 1 and 2 start from every section bent by {START_BEND} rad towards a random",
        "  direction (seeded), as IMU noise leaves real hardware, not from alpha = 0: there a pitch-only",
        "  reading gives J^T r = 0 in the paper's (alpha, beta), a stationary point it never leaves. The",
        "  closed-form FK needs no start and is exact to rounding every period, whatever the attitudes.",
        "- Fig. 6 runs on the shipped robot standing upright: the paper's attitudes read (0, 0) when the",
        "  robot is straight, while the shipped robot hangs from its base (straight, it reads a roll of pi).",
        "- How each side ran. Fig. 6: Algorithm 1 with the paper's step eps = 0.05 (orientations only: no",
        f"  length unit), {FK_PAPER_ITERATIONS} iterations per 1 kHz period, warm-started (the paper gives no count per",
        "  period); our FK is closed-form. Fig. 7: Algorithm 2 with the paper's steps, its translation",
        "  rows in decimetres (pcckit.symbolic.paper_constants), our LM in metres with its 1e-9 m and rad",
        "  tolerances from the straight start. Figs. 8-10: the paper's numbers are its hardware's; ours",
        "  are the simulated plant's, and both controllers see only what the robot could measure (the",
        "  simulated IMUs, gyroscopes and encoders), never the true shape.",
        "- Fig. 7: in metres the position rows of eq. (10) weigh 100 times less in each gradient step",
        "  than in decimetres, so a step size tuned in decimetres corrects the position far more slowly;",
        "  the table runs Algorithm 2 in the paper's unit. Error rate = error / initial error.",
        f"- Seeds: the simulations use the noise seed {SEED}, and Figs. 8-10 are run again with {FRESH_SEED}, a",
        "  seed never used while developing; Algorithms 1 and 2 start from the start seeds 6 and 7, and again",
        f"  from {FRESH_SEED}.",
        "- Fig. 9: the trajectory [0.27 sin wt, 0.27 cos wt, 3.3 + 0.02 sin wt] only fits the robot in",
        "  decimetres, so the paper's errors (0.025, 0.276, 0.34, printed as metres) are read in the same",
        "  unit: 2.5, 27.6 and 34 mm.",
        "- The PID cascade runs as its authors would: its integrators saturate at what the motors can do",
        "  (and hold while the command is saturated), and its rate feedback is the IMUs' gyroscopes",
        "  (noise 5 mrad/s, bias up to 10 mrad/s). Limit violations remain: attitude noise times K_q",
        "  reaches the commands, and command changes beyond a_max dt = 0.5 mm/s per period count (the",
        "  simulated drivers clip them). The cascade does not regulate tendon pretension: with the 5 N",
        "  pretension, bending moments let tendons go slack (`slack_tendon_steps` in the JSON); the QP",
        "  raises each section's common-mode tension until its loosest tendon is at the pretension.",
        "- The remaining QP error on the PCC plant (0.4 mm) is mostly the IMU bias: FK from biased",
        "  attitudes puts the estimated tip about that far from the true one (`fk_rms_tip_error`). On the",
        "  rod plants the error is what PCC cannot describe (gravity sag, non-constant curvature, the",
        "  mismatch): the controllers track the FK estimate, which is that far from the true tip.",
    ]
    if f10:
        def rms(label, c):
            return [m[f"{label} / {c}"]["rms_tip_error"] for m in f10.values()]

        rod_qp, rod_pid = rms("disks", "qp") + rms("disks + mismatch", "qp"), rms("disks", "pid") + rms("disks + mismatch", "pid")
        mm_qp, mm_pid = rms("disks + mismatch", "qp"), rms("disks + mismatch", "pid")
        ahead = sum(round(b, 5) < round(a, 5) for a, b in zip(mm_qp, mm_pid))
        lines += [
            "- Plants table: on the rod plants the QP's lead over the PID cascade mostly goes",
            f"  ({min(rod_qp) * 1e3:.1f}-{max(rod_qp) * 1e3:.1f} mm against {min(rod_pid) * 1e3:.1f}-{max(rod_pid) * 1e3:.1f} mm RMS; "
            f"with mismatch the cascade is ahead on {ahead} of {len(mm_qp)}",
            "  paths), because both follow the same PCC estimate; the QP still commands within the motor limits.",
            "  The mismatch moves the error either way: its longer or shorter sections shift where the FK puts",
            "  the tip. Where the paper's hardware reports more",
            "  (Fig. 9 at 1.30 and 2.61 rad/s), its error includes dynamics this quasi-static plant does not have.",
        ]
    lines += [
        "",
    ]
    path.write_text("\n".join(lines))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--figs", nargs="+", type=int, default=[6, 7, 8, 9, 10], choices=[6, 7, 8, 9, 10])
    ap.add_argument("--out", default=str(ROOT / "docs" / "experiments"))
    ap.add_argument("--table", default=str(ROOT / "docs" / "experiments.md"))
    ap.add_argument("--quick", action="store_true", help="short runs (smoke test)")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    model = load_model()
    results = {}
    for k in ("fig6", "fig7", "fig8", "fig9", "fig10"):
        f = out / f"{k}.json"
        if f.exists():
            results[k] = json.loads(f.read_text())
    for fig in args.figs:
        t0 = time.perf_counter()
        print(f"Fig. {fig} ...", flush=True)
        res = {6: fig6, 7: fig7, 8: fig8, 9: fig9, 10: fig10}[fig](model, out, args.quick)
        results[f"fig{fig}"] = res
        (out / f"fig{fig}.json").write_text(json.dumps(res, indent=1) + "\n")
        print(f"Fig. {fig} done in {time.perf_counter() - t0:.0f} s", flush=True)
    write_table(results, Path(args.table))
    return 0


if __name__ == "__main__":
    sys.exit(main())
