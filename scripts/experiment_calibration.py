#!/usr/bin/env python3
"""Calibration on the realistic plant: the `disks` Cosserat-rod robot with mismatch and gravity.

1. `collect` holds 200 static poses on the plant (its own lengths, pitch radii, tendon angles, IMU
   mountings, stiffness, slack and a payload perturbed as `simulate --mismatch`; the tracker frame of
   the experiment's [plant] table) and records IMUs, tracker and encoders.
2. `calibrate` fits section lengths, IMU mountings and the tracker frame of the nominal model.
3. On 100 held-out poses (another seed), FK from the IMUs alone with the nominal and the calibrated
   model, mapped into the tracker frame by each model's [tracker], is compared with the tracker.
4. Closed loop: the Fig. 9 circle (QP controller) on the same plant, with the nominal and the
   calibrated model in the controllers.

Writes docs/experiments/calibration.json and prints a Markdown summary.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import tomlkit

from pcckit.runtime.calibrate import calibrate, calibrated_model_text, read_samples
from pcckit.runtime.collect import collect
from pcckit.runtime.fk import solve_fk
from pcckit.runtime.rod_plant import Mismatch
from pcckit.runtime.simulate import simulate
from pcckit.symbolic import load_model, model_functions, shipped_model_path
from pcckit.symbolic.calibration import quaternion_matrix

ROOT = Path(__file__).resolve().parents[1]
#: the experiment's tracker: 0.4 m from the base, turned 20 deg about z and 5 deg about x
TRACKER_POSITION = [0.05, -0.02, 0.40]
TRACKER_RPY_DEG = (5.0, 0.0, 20.0)


def tracker_quaternion():
    r, p, y = (math.radians(a) for a in TRACKER_RPY_DEG)
    cr, sr, cp, sp, cy, sy = (math.cos(r / 2), math.sin(r / 2), math.cos(p / 2), math.sin(p / 2), math.cos(y / 2),
                              math.sin(y / 2))
    return [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy]


def fk_tracker_errors(model, lines) -> np.ndarray:
    """|FK tip (IMUs alone) in the tracker frame of the model's [tracker] - the tracker| per line."""
    fns = model_functions(model)
    R, t = quaternion_matrix(model.tracker.quaternion), np.array(model.tracker.position)
    out = []
    for line in lines:
        sol = solve_fk(model, np.array(line["imu"]).ravel())
        tip = np.asarray(fns.tip_pose(sol.u)[0], float).ravel()
        out.append(float(np.linalg.norm(R @ tip + t - np.array(line["tip_position"]))))
    return np.array(out)


def stats(e) -> dict:
    return {"rms": float(np.sqrt(np.mean(e ** 2))), "median": float(np.median(e)), "max": float(e.max())}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=200)
    ap.add_argument("--held-out", type=int, default=100)
    ap.add_argument("--duration", type=float, default=None, help="Fig. 9 circle: score only the first S seconds")
    ap.add_argument("--out", default=str(ROOT / "docs" / "experiments" / "calibration.json"))
    ap.add_argument("--work", default="/tmp/pcckit-calibration-experiment")
    args = ap.parse_args()
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    # the nominal model, with the experiment's tracker in its [plant] table (the truth the data carries)
    doc = tomlkit.parse(shipped_model_path("hku-triple").read_text())
    doc["plant"]["tracker_position"] = TRACKER_POSITION
    doc["plant"]["tracker_quaternion"] = tracker_quaternion()
    nominal_path = work / "nominal.toml"
    nominal_path.write_text(tomlkit.dumps(doc))
    nominal = load_model(nominal_path)
    mismatch = Mismatch()
    t0 = time.perf_counter()
    train, skipped = collect(nominal, args.poses, "disks", mismatch, seed=1)
    held, skipped_held = collect(nominal, args.held_out, "disks", mismatch, seed=2)
    t_collect = time.perf_counter() - t0
    data = work / "train.jsonl"
    data.write_text("".join(json.dumps(x) + "\n" for x in train))
    samples = read_samples(nominal, data)
    report = calibrate(nominal, samples)
    cal_path = work / "calibrated.toml"
    cal_path.write_text(calibrated_model_text(nominal_path.read_text(), report, str(data)))
    calibrated = load_model(cal_path)
    e_nom, e_cal = fk_tracker_errors(nominal, held), fk_tracker_errors(calibrated, held)
    # the truth of the parameters the calibration sees (the plant's own, from the mismatch)
    from pcckit.runtime.rod_plant import mismatched

    true_model, true_mounts = mismatched(nominal, mismatch)
    truth = {f"length_{i + 1}": s.length for i, s in enumerate(true_model.sections)}
    for name, p in zip(("x", "y", "z"), TRACKER_POSITION):
        truth[f"tracker_{name}"] = p
    out = {"poses": len(train), "held_out": len(held), "skipped": skipped + skipped_held,
           "collect_seconds": t_collect, "calibration": report.to_json(), "truth": truth,
           "fk_tracker_error": {"nominal": stats(e_nom), "calibrated": stats(e_cal)}}
    loops = {}
    for label, model in (("nominal", nominal), ("calibrated", calibrated)):
        res = simulate(model, "circle3d", "qp", plant="disks", mismatch=mismatch, plant_model=nominal,
                       duration=args.duration)
        loops[label] = res.metrics()
    out["circle3d_qp"] = {k: {m: v[m] for m in ("rms_tip_error", "max_tip_error", "fk_rms_tip_error")}
                          for k, v in loops.items()}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1) + "\n")
    fk = out["fk_tracker_error"]
    print(f"## Calibration on the disks plant with mismatch ({len(train)} poses, {len(held)} held out)\n")
    print("| | nominal model | calibrated model | ratio |\n|---|---:|---:|---:|")
    for key in ("rms", "median", "max"):
        a, b = fk["nominal"][key], fk["calibrated"][key]
        print(f"| FK tip error vs tracker, {key} (mm) | {a * 1e3:.2f} | {b * 1e3:.2f} | {b / a:.2f} |")
    c = out["circle3d_qp"]
    for key in ("rms_tip_error", "max_tip_error", "fk_rms_tip_error"):
        a, b = c["nominal"][key], c["calibrated"][key]
        print(f"| Fig. 9 circle (QP), {key} (mm) | {a * 1e3:.2f} | {b * 1e3:.2f} | {b / a:.2f} |")
    print(f"\ncalibration: {report.result.status}, {report.result.iterations} iterations, {report.seconds:.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
