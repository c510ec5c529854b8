"""The estimation goals' runs: FK, the FK filter and the shape's EKF closing the QP controller's
loop on the disks rod plant with --mismatch (its draw changing with the seed), the model's
gravity and the steps+sine tip load, over SEEDS seeds (the usual 0 among them).

Per run (simulate's metrics over the scored circle, circle3d at 1.3 rad/s):
- the RMS distance from the estimated configuration's tip to the true tip;
- its ratio to FK's on the same run (the same seed: the same plant, noise and load);
- for the EKF, how often the tip's NEES lies in its 95 % chi-square band (3 degrees of freedom);
- the loop's own RMS tip error against the target;
- what limits any estimator on the PCC model: the RMS distance from the true tip to the tip of the
  arcs that fit the true shape's section ends best (pcc_fit), in the plant's own geometry and in
  the model file's.

The goals (issue 29): tip RMS <= 0.4 x FK's; NEES in band on >= 90 % of the steps, pooled; the
loop <= 1.0 mm RMS. No estimator here estimates the tip force.

    python scripts/bench_estimation_goals.py [--seeds 20] [--seconds 3] [--out docs/bench/estimation_goals.json]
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
ESTIMATORS = ("fk", "fkf", "ekf")
CHI2_3_95 = (0.2158, 9.348)
GOALS = {"tip_ratio": 0.4, "nees_in_band": 0.9, "loop_rms_mm": 1.0}
LOAD = "steps+sine"


def run(model, estimator: str, seed: int, seconds: float) -> dict:
    from pcckit.sim.rod_plant import Mismatch
    from pcckit.sim.simulate import simulate

    t0 = time.perf_counter()
    res = simulate(model, "circle3d", "qp", speed=1.3, seed=seed, duration=seconds, plant="disks",
                   mismatch=Mismatch(seed=seed), estimator=estimator, load=LOAD, record=estimator in ("fk", "ekf"))
    m = res.metrics()
    out = {"estimator": estimator, "seed": seed, "estimate_rms_tip_error_mm": m["estimate_rms_tip_error"] * 1e3,
           "loop_rms_tip_error_mm": m["rms_tip_error"] * 1e3, "status": m.get("status", "ok"),
           "wall_s": time.perf_counter() - t0}
    if estimator == "fk":  # what limits any PCC estimate: the arcs that fit the true shape best
        from pcckit.sim.rod_plant import mismatched
        from pcckit.symbolic import model_functions
        from pcckit.symbolic.evaluator import Evaluator

        true = mismatched(model, Mismatch(seed=seed))[0]
        fit = res.log["u_true"][res.scored]  # the PCC fit of the true shape's section ends, in its own geometry
        actual = res.actual[res.scored]
        for key, m_ in (("pcc_fit_own_geometry_rms_mm", true), ("pcc_fit_model_geometry_rms_mm", model)):
            tip = Evaluator(model_functions(m_).tip_pose)
            err = [np.linalg.norm(tip(u)[0].ravel() - a) for u, a in zip(fit, actual)]
            out[key] = float(np.sqrt(np.mean(np.square(err)))) * 1e3
    if estimator == "ekf":
        e = (res.estimated - res.actual)[res.scored]
        P = res.log["tip_covariance"][res.scored].reshape(-1, 6, 6)[:, :3, :3]
        q = np.einsum("ki,ki->k", e, np.linalg.solve(P, e[..., None])[..., 0])
        out["nees_in_band"] = float(np.mean((q > CHI2_3_95[0]) & (q < CHI2_3_95[1])))
        out["nees_steps"] = int(len(q))
        out["unconverged_updates"] = int(m.get("estimator_unconverged", 0))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--seconds", type=float, default=3.0, help="scored seconds of each run")
    ap.add_argument("--out", default=str(ROOT / "docs" / "bench" / "estimation_goals.json"))
    args = ap.parse_args()
    from pcckit.model import load_model

    model = load_model(None)
    seeds = list(range(args.seeds - 1)) + [20261221]  # 0 .. seeds-2 and one never tuned on
    runs = []
    for seed in seeds:
        row = {e: run(model, e, seed, args.seconds) for e in ESTIMATORS}
        fk = row["fk"]["estimate_rms_tip_error_mm"]
        for e in ESTIMATORS:
            row[e]["tip_ratio"] = row[e]["estimate_rms_tip_error_mm"] / fk
        runs.append({"seed": seed, **row})
        print(json.dumps(runs[-1]), file=sys.stderr, flush=True)

    def pooled(e, key):
        return [r[e][key] for r in runs]

    summary = {}
    for e in ESTIMATORS:
        est, loop = np.array(pooled(e, "estimate_rms_tip_error_mm")), np.array(pooled(e, "loop_rms_tip_error_mm"))
        summary[e] = {"estimate_rms_tip_error_mm_median": float(np.median(est)),
                      "estimate_rms_tip_error_mm_max": float(est.max()),
                      "tip_ratio_median": float(np.median(pooled(e, "tip_ratio"))),
                      "tip_ratio_max": float(np.max(pooled(e, "tip_ratio"))),
                      "loop_rms_tip_error_mm_median": float(np.median(loop)),
                      "loop_rms_tip_error_mm_max": float(loop.max()),
                      "runs_not_ok": int(sum(r[e]["status"] != "ok" for r in runs))}
    for key in ("pcc_fit_own_geometry_rms_mm", "pcc_fit_model_geometry_rms_mm"):
        summary["fk"][key + "_median"] = float(np.median(pooled("fk", key)))
    band = [(r["ekf"]["nees_in_band"], r["ekf"]["nees_steps"]) for r in runs]
    summary["ekf"]["nees_in_band_pooled"] = float(sum(b * n for b, n in band) / sum(n for _, n in band))
    result = {"model": model.name, "machine": {"cpus": os.cpu_count(), "python": sys.version.split()[0]},
              "scenario": f"circle3d at 1.3 rad/s, qp controller, disks plant with --mismatch (seeded), gravity, "
                          f"--load {LOAD}", "seeds": seeds, "goals": GOALS, "tip_force_estimated": False,
              "summary": summary, "runs": runs}
    Path(args.out).write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
