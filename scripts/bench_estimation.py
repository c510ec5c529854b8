"""The iterated EKF (pcckit.solvers.estimate) against FK in simulate's closed loop: the same
scenario, plant and seed, once with each estimator closing the loop.

Per run:
- the RMS distance from the estimated configuration's tip to the true tip, after the approach;
- the loop's own tip error against the target;
- for the EKF, how often the tip's NEES lies in its 95 % chi-square band (3 degrees of freedom),
  its mean, and the loop period's wall time (median).

And one update's time: the Python filter against the C runtime's (double and float) on the same
raw samples.

Runs: the PCC plant (the estimator's own model), and the disks rod plant with --mismatch and the
model's gravity. Each runs with the usual seed (0) and a fresh one never tuned on (20261221).

    python scripts/bench_estimation.py [--seconds 3] [--out docs/bench/estimation.json]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
SEEDS = (0, 20261221)
CHI2_3_95 = (0.2158, 9.348)
GOALS = {"tip_ratio": 0.4, "nees_in_band": 0.9}


def run(model, plant: str, estimator: str, seed: int, seconds: float, speed: float) -> dict:
    from pcckit.sim.rod_plant import Mismatch
    from pcckit.sim.simulate import APPROACH_TIME, ClosedLoop, scenarios, tip_target
    from pcckit.solvers.estimate import nees
    from pcckit.symbolic import model_functions
    from pcckit.symbolic.evaluator import Evaluator

    loop = ClosedLoop(model, "qp", seed=seed, plant=plant, mismatch=Mismatch() if plant != "pcc" else None,
                      estimator=estimator)
    tip_of = Evaluator(model_functions(model).tip_pose)
    target = tip_target(scenarios(speed)["circle3d"], loop.plant.tip_position())
    dt = loop.dt
    est_err, track_err, q, times = [], [], [], []
    for k in range(int(round((APPROACH_TIME + seconds) / dt))):
        p_d = target(k * dt)
        t0 = time.perf_counter()
        loop.step(p_d)
        times.append(time.perf_counter() - t0)
        if k * dt < APPROACH_TIME:
            continue
        true_tip = loop.plant.tip_position()
        tip = tip_of(loop.u_c)[0].ravel()
        est_err.append(np.linalg.norm(tip - true_tip))
        track_err.append(np.linalg.norm(true_tip - p_d))
        if loop.estimate is not None:
            q.append(nees(loop.estimate.tip_position - true_tip, loop.estimate.tip_covariance))
    loop.close()
    rms = lambda e: float(np.sqrt(np.mean(np.square(e))))  # noqa: E731
    out = {"plant": plant + (" --mismatch" if plant != "pcc" else ""), "estimator": estimator, "seed": seed,
           "scored_s": seconds, "estimate_rms_tip_error_mm": rms(est_err) * 1e3, "rms_tip_error_mm": rms(track_err) * 1e3,
           "period_median_ms": float(np.median(times)) * 1e3}
    if q:
        q = np.array(q)
        out.update({"nees_in_band": float(np.mean((q > CHI2_3_95[0]) & (q < CHI2_3_95[1]))),
                    "nees_mean": float(np.mean(q)), "nees_dof": 3,
                    "unconverged_updates": int(loop.counters.get("estimator_unconverged", 0))})
    return out


def update_times(model, speed: float, seconds: float = 1.0, rounds: int = 5) -> dict:
    """One update's wall time (the call from Python included) of the Python filter and of the C
    runtime's (pcc_est_step, double and float) over the same raw samples of the PCC plant: the
    median of each round, alternated, then the median over the rounds."""
    from pcckit.sim.simulate import simulate
    from pcckit.solvers.estimate import CEstimator, Estimator

    lines = simulate(model, "circle3d", "qp", speed=speed, duration=seconds, estimator="ekf", raw_log=True).raw_samples
    makers = {"python": lambda: Estimator(model), "c double": lambda: CEstimator(model),
              "c float": lambda: CEstimator(model, precision="float")}
    medians = {k: [] for k in makers}
    for _ in range(rounds):
        for name, make in makers.items():
            est = make()
            est.home(np.zeros(model.n_config), lines[0]["encoders"])
            t = []
            for line in lines:
                t0 = time.perf_counter()
                est.step(line["accel"], line["gyro"], line["encoders"])
                t.append(time.perf_counter() - t0)
            medians[name].append(float(np.median(t)))
    out = {name: {"median_ms": float(np.median(m)) * 1e3} for name, m in medians.items()}
    for name in ("c double", "c float"):
        out[name]["python_over_this"] = out["python"]["median_ms"] / out[name]["median_ms"]
    return {"updates_per_round": len(lines), "rounds": rounds, **out}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3.0, help="scored seconds of each run")
    ap.add_argument("--speed", type=float, default=1.3, help="circle3d speed (rad/s)")
    ap.add_argument("--out", default=str(ROOT / "docs" / "bench" / "estimation.json"))
    args = ap.parse_args()
    from pcckit.model import load_model

    model = load_model(None)
    runs = []
    for plant in ("pcc", "disks"):
        for seed in SEEDS:
            pair = {e: run(model, plant, e, seed, args.seconds, args.speed) for e in ("fk", "ekf")}
            ratio = pair["ekf"]["estimate_rms_tip_error_mm"] / pair["fk"]["estimate_rms_tip_error_mm"]
            runs.append({"plant": pair["fk"]["plant"], "seed": seed, "fk": pair["fk"], "ekf": pair["ekf"],
                         "tip_ratio": ratio})
            print(json.dumps(runs[-1]), file=sys.stderr)
    result = {"model": model.name, "machine": {"cpus": os.cpu_count(), "python": sys.version.split()[0]},
              "scenario": f"circle3d at {args.speed} rad/s, qp controller", "goals": GOALS, "runs": runs,
              "update_time": update_times(model, args.speed)}
    Path(args.out).write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
