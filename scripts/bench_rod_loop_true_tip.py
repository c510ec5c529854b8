"""The loop of `simulate --estimator rod` given a perfect tip (issue 29's closed-loop goal, <= 1.0
mm RMS): how much of its error the estimate leaves, and how much the load and the loop itself.

Each seed runs `simulate` as scripts/bench_rod_estimation.py's loop does (circle3d at 1.3 rad/s,
the QP controller, the disks plant with --mismatch drawn from the seed, the model's gravity,
`--estimator rod`: FK every period, the IK's target moved by the tip's offset from the PCC model's
tip of FK's configuration), but the offset is taken from the plant's own tip every period, without
noise or delay: a tip measurement no estimator or tracker gives. The loop is given what the real
system cannot know, so these runs are a reference for the loop's design, not a result of it. Nor
are they a strict lower bound: an offset that follows every move of the tip also feeds the
plant's swings back into the target. Set-ups:

- ``true tip, steps+sine``: the benchmark's load (steps and a slow sine, up to 0.3 N);
- ``true tip, no load``: the same circle without the load;
- ``true tip, steps+sine, motors 5x``: the load, with motors five times as fast (0.1 m/s of tendon
  against the model file's 0.02) and ten times the acceleration (5 m/s^2 against 0.5).

    python scripts/bench_rod_loop_true_tip.py [--seeds 20] [--out docs/bench/rod_loop_true_tip.json]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one process per core

import argparse
import dataclasses
import json
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
GOAL_MM = 1.0
LOAD = "steps+sine"
SETUPS = {"true tip, steps+sine": (LOAD, 1.0), "true tip, no load": (None, 1.0),
          "true tip, steps+sine, motors 5x": (LOAD, 5.0)}


def run(args) -> dict:
    seed, name, seconds = args
    import pcckit.sim.simulate as simulate_module
    from pcckit.model import load_model
    from pcckit.sim.rod_plant import Mismatch

    class TrueTipLoop(simulate_module.ClosedLoop):
        """`simulate --estimator rod`'s loop with the offset taken from the plant's true tip every
        period (the rod estimator is made, and never stepped)."""

        def _rod_update(self, u_c) -> None:
            self.tip_offset = self.plant.tip_position() - self._tip(u_c)[0].ravel()

    simulate_module.ClosedLoop = TrueTipLoop  # this worker process's simulate only
    load, faster = SETUPS[name]
    model = load_model(None)
    if faster != 1.0:
        p = model.plant
        model = dataclasses.replace(model, plant=dataclasses.replace(
            p, motor_max_velocity=p.motor_max_velocity * faster, motor_max_acceleration=p.motor_max_acceleration * 2 * faster))
    t0 = time.perf_counter()
    res = simulate_module.simulate(model, "circle3d", "qp", speed=1.3, seed=seed, duration=seconds, plant="disks",
                                   mismatch=Mismatch(seed=seed), estimator="rod", load=load)
    m = res.metrics()
    return {"seed": seed, "setup": name, "loop_rms_tip_error_mm": m["rms_tip_error"] * 1e3,
            "ik_failures": int(m["ik_failures"]), "wall_s": time.perf_counter() - t0}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--seconds", type=float, default=3.0, help="scored seconds of each run (as bench_rod_estimation.py)")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--out", default=str(ROOT / "docs" / "bench" / "rod_loop_true_tip.json"))
    args = ap.parse_args()
    seeds = list(range(args.seeds - 1)) + [20261221]  # 0 .. seeds-2 and one never tuned on
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.jobs) as ex:
        runs = list(ex.map(run, [(s, name, args.seconds) for name in SETUPS for s in seeds]))
    bench = json.loads((ROOT / "docs" / "bench" / "rod_estimation.json").read_text())
    estimated = bench["summary"].get("rod_loop", {})
    on_estimate = {r["seed"]: r["rod_loop"]["loop_rms_tip_error_mm"] for r in bench["runs"] if "rod_loop" in r}
    summary = {}
    for name in SETUPS:
        mine = [r for r in runs if r["setup"] == name]
        mm = np.array([r["loop_rms_tip_error_mm"] for r in mine])
        summary[name] = {"loop_rms_tip_error_mm_median": float(np.median(mm)), "loop_rms_tip_error_mm_min": float(mm.min()),
                         "loop_rms_tip_error_mm_max": float(mm.max()), "loop_rms_tip_error_mm_untuned_seed": float(mm[-1]),
                         "seeds_met": int(np.sum(mm <= GOAL_MM))}
        if name == "true tip, steps+sine":  # the same seed's loop on the rod estimate (the same load)
            pairs = [(r["loop_rms_tip_error_mm"], on_estimate[r["seed"]]) for r in mine if r["seed"] in on_estimate]
            summary[name]["seeds_compared_with_the_rod_estimate"] = len(pairs)
            summary[name]["seeds_where_the_rod_estimate_loop_is_nearer"] = int(sum(b < a for a, b in pairs))
    out = {"scenario": "circle3d at 1.3 rad/s, qp, disks plant with --mismatch, the model's gravity", "seeds": seeds,
           "seconds_scored": args.seconds, "goal_loop_rms_mm": GOAL_MM, "setups": {k: {"load": v[0], "motors": v[1]}
                                                                                   for k, v in SETUPS.items()},
           "for_comparison": {"from": "docs/bench/rod_estimation.json (its own 20 seeds)",
                              "loop_on_rod_estimate_mm_median": estimated.get("loop_rms_tip_error_mm_median"),
                              "loop_on_fk_mm_median": estimated.get("fk_loop_rms_tip_error_mm_median")},
           "wall_s": time.perf_counter() - t0, "summary": summary, "runs": runs}
    Path(args.out).write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
