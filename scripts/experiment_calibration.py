#!/usr/bin/env python3
"""Calibration on the realistic plant: the `disks` Cosserat-rod robot with mismatch and gravity.

1. `collect` holds 200 static poses on the plant (its own lengths, pitch radii, tendon angles, IMU
   mountings, stiffness, slack and a payload perturbed as `simulate --mismatch`; the tracker frame of
   the experiment's [plant] table), bending each section up to 0.3 max_bending, and records IMUs,
   tracker and encoders.
2. `calibrate` fits the nominal model: (a) lengths and IMU mountings, the tracker frame known (the
   nominal [tracker] is the true one, as measured from markers on the base); (b) lengths, IMU
   mountings and the tracker frame, from a nominal [tracker] 2 cm and 2 deg off.
3. On 100 held-out poses (another seed), FK from the IMUs alone with the nominal and each calibrated
   model, mapped into the tracker frame by that model's [tracker], is compared with the tracker; and
   in the base frame with the true tip.
4. Closed loop: the Fig. 9 circle (QP controller) on the same plant with each model in the
   controllers.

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

from pcckit.calibration.calibrate import calibrate, calibrated_model_text, read_samples
from pcckit.sim.collect import collect
from pcckit.solvers.fk import solve_fk
from pcckit.sim.rod_plant import Mismatch
from pcckit.sim.simulate import simulate
from pcckit.model import load_model
from pcckit.symbolic import model_functions
from pcckit.geometry import rotation_to_quaternion
from pcckit.geometry import euler_zyx
from pcckit.model.robot import shipped_model_path
from pcckit.geometry.rotations import quaternion_to_rotation

ROOT = Path(__file__).resolve().parents[1]
#: the experiment's tracker: 0.4 m from the base, turned 20 deg about z and 5 deg about x
TRACKER_POSITION = [0.05, -0.02, 0.40]
TRACKER_RPY_DEG = (5.0, 0.0, 20.0)


def rpy_quaternion(roll_deg: float, pitch_deg: float, yaw_deg: float) -> list[float]:
    """(w, x, y, z) of Rz(yaw) Ry(pitch) Rx(roll)."""
    R = euler_zyx(*(math.radians(a) for a in (roll_deg, pitch_deg, yaw_deg)))
    return rotation_to_quaternion(R).tolist()


def tracker_quaternion():
    return rpy_quaternion(*TRACKER_RPY_DEG)


def fk_tracker_errors(model, lines) -> np.ndarray:
    """|FK tip (IMUs alone) in the tracker frame of the model's [tracker] - the tracker| per line."""
    fns = model_functions(model)
    R, t = quaternion_to_rotation(model.tracker.quaternion), np.array(model.tracker.position)
    out = []
    for line in lines:
        sol = solve_fk(model, np.array(line["imu"]).ravel())
        tip = np.asarray(fns.tip_pose(sol.u)[0], float).ravel()
        out.append(float(np.linalg.norm(R @ tip + t - np.array(line["tip_position"]))))
    return np.array(out)


def stats(e) -> dict:
    return {"rms": float(np.sqrt(np.mean(e ** 2))), "median": float(np.median(e)), "max": float(e.max())}


def base_errors(model, lines, R_true, t_true) -> np.ndarray:
    """|FK tip (IMUs alone) - the true tip| in the base frame, per line (the tracker read back through
    its true frame)."""
    fns = model_functions(model)
    out = []
    for line in lines:
        sol = solve_fk(model, np.array(line["imu"]).ravel())
        tip = np.asarray(fns.tip_pose(sol.u)[0], float).ravel()
        out.append(float(np.linalg.norm(tip - R_true.T @ (np.array(line["tip_position"]) - t_true))))
    return np.array(out)


def with_tracker(text: str, position, quaternion) -> str:
    doc = tomlkit.parse(text)
    table = tomlkit.table()
    table["position"], table["quaternion"] = list(position), list(quaternion)
    doc["tracker"] = table
    return tomlkit.dumps(doc)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=200)
    ap.add_argument("--held-out", type=int, default=100)
    ap.add_argument("--max-bend", type=float, default=0.3)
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
    plant_text = tomlkit.dumps(doc)
    R_true, t_true = quaternion_to_rotation(tracker_quaternion()), np.array(TRACKER_POSITION)
    # (a) the tracker frame known; (b) a rough one: 2 cm along each axis off and turned 2 deg about z
    off = np.array(TRACKER_POSITION) + 0.02
    rough_q = rpy_quaternion(TRACKER_RPY_DEG[0], TRACKER_RPY_DEG[1], TRACKER_RPY_DEG[2] + 2.0)
    cases = {"a": ("tracker known: lengths, imu_mounting", TRACKER_POSITION, tracker_quaternion(),
                   ("lengths", "imu_mounting")),
             "b": ("tracker 2 cm / 2 deg off: lengths, imu_mounting, tracker", off.tolist(), rough_q,
                   ("lengths", "imu_mounting", "tracker"))}
    mismatch = Mismatch()
    t0 = time.perf_counter()
    first = work / "plant.toml"
    first.write_text(plant_text)
    plant_model = load_model(first)
    train, skipped = collect(plant_model, args.poses, "disks", mismatch, seed=1, max_bend=args.max_bend)
    held, skipped_held = collect(plant_model, args.held_out, "disks", mismatch, seed=2, max_bend=args.max_bend)
    t_collect = time.perf_counter() - t0
    data = work / "train.jsonl"
    data.write_text("".join(json.dumps(x) + "\n" for x in train))
    from pcckit.sim.rod_plant import mismatched

    true_model, _ = mismatched(plant_model, mismatch)
    out = {"poses": len(train), "held_out": len(held), "skipped": skipped + skipped_held, "max_bend": args.max_bend,
           "collect_seconds": t_collect, "true_lengths": [s.length for s in true_model.sections],
           "tracker": {"position": TRACKER_POSITION, "quaternion": tracker_quaternion()}, "cases": {}}
    for key, (label, pos, quat, groups) in cases.items():
        nominal_path = work / f"nominal_{key}.toml"
        nominal_path.write_text(with_tracker(plant_text, pos, quat))
        nominal = load_model(nominal_path)
        report = calibrate(nominal, read_samples(nominal, data), groups)
        cal_path = work / f"calibrated_{key}.toml"
        cal_path.write_text(calibrated_model_text(nominal_path.read_text(), report, str(data)))
        calibrated = load_model(cal_path)
        case = {"label": label, "calibration": report.to_json(),
                "fk_tracker_error": {"nominal": stats(fk_tracker_errors(nominal, held)),
                                     "calibrated": stats(fk_tracker_errors(calibrated, held))},
                "fk_base_error": {"nominal": stats(base_errors(nominal, held, R_true, t_true)),
                                  "calibrated": stats(base_errors(calibrated, held, R_true, t_true))}}
        loops = {}
        for name, model in (("nominal", nominal), ("calibrated", calibrated)):
            res = simulate(model, "circle3d", "qp", plant="disks", mismatch=mismatch, plant_model=plant_model,
                           duration=args.duration)
            m = res.metrics()
            loops[name] = {k: m[k] for k in ("rms_tip_error", "max_tip_error", "fk_rms_tip_error",
                                             "slack_tendon_steps")}
        case["circle3d_qp"] = loops
        out["cases"][key] = case
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1) + "\n")
    print(f"## Calibration on the disks plant with mismatch and gravity ({len(train)} poses, {len(held)} held out, "
          f"alpha up to {args.max_bend:g} max_bending)\n")
    print("| case | figure | nominal model | calibrated model | ratio |\n|---|---|---:|---:|---:|")
    for key, case in out["cases"].items():
        rows = [(f"held-out FK tip vs tracker, {s} (mm)", case["fk_tracker_error"], s) for s in ("rms", "max")]
        rows += [(f"held-out FK tip vs true tip, base frame, {s} (mm)", case["fk_base_error"], s) for s in ("rms",)]
        rows += [(f"Fig. 9 circle (QP), {s} (mm)", case["circle3d_qp"], s) for s in ("rms_tip_error",)]
        for label, d, s in rows:
            a, b = d["nominal"][s], d["calibrated"][s]
            print(f"| {key} | {label} | {a * 1e3:.2f} | {b * 1e3:.2f} | {b / a:.2f} |")
        lengths = [p["estimate"] for p in case["calibration"]["parameters"] if p["group"] == "lengths"]
        print(f"| {key} | calibrated lengths (mm) | {', '.join(f'{x * 1e3:.1f}' for x in lengths)} | true "
              f"{', '.join(f'{x * 1e3:.1f}' for x in out['true_lengths'])} | |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
