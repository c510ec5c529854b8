"""The rod-model estimator's goal runs (issue 29): the tip and the tip force estimated on the
rod's own statics (pcckit.solvers.rod_estimate), beside FK on the same runs.

Each seed runs `simulate` as bench_estimation_goals.py runs it: circle3d at 1.3 rad/s, the QP
controller closing the loop on FK, the disks rod plant with --mismatch (its draw changing with the
seed), the model's gravity and the steps+sine tip load (up to 0.3 N). The run's accelerometers,
encoders and tensions (with the model's tension noise added, as load cells would read them) are
then given to the rod estimator (the C update, pcc_rod_est.h), every EVERY-th period (offline, at
1000 / EVERY Hz), in two set-ups:

- ``tensions``: accelerometers, encoders and measured tensions; the tendons' free-length offsets
  are states;
- ``imu+encoders``: accelerometers and encoders alone; the offsets are states held by their prior;
- with ``--setups "imu+encoders, calibrated;tensions, calibrated"``
  (docs/bench/rod_estimation_calibrated.json): the IMUs and encoders alone (no offsets), and the
  same with the measured tensions, on the model file calibrated on the plant's own static poses
  as a user calibrates it (`calibrated_model`); their model errors are the calibration's fit's
  (its residuals), not the mismatch's tolerances;
- with ``--setups "tensions+tracker;imu+encoders+tracker"`` (docs/bench/rod_estimation_tracker.json):
  the same with a tip tracker's position too (the plant's tip with the model's tracker_noise per
  axis, at each update), the sections' length errors then states.

The estimator's model is the model file's (the nominal geometry); its model errors are the
mismatch's own tolerances (`rod_tolerances`: its uniform draws' standard deviations, the IMUs
turned by up to 1 degree about each axis, twice that for the geometry's share, the lengths by up
to 2 %, and 0.5 N in the measured tensions). Each seed is also run closing the loop on the rod
estimator (`simulate --estimator rod`: FK every period, the IK's target moved by the rod
estimate's tip less the PCC model's, at 50 Hz); its loop error has the goal <= 1.0 mm.
The true tip force is the load plus the weight of the tip mass the estimator's model does not
hold: the mismatch's payload (20 g) on the model file, none on the plant's whole robot, and the
calibration's leftover on a calibrated model (it calibrates the tip mass).

What limits the IMUs and encoders alone is measured by two more set-ups without offsets: the
estimator given the plant's own IMU mountings and tendon routing (what the rod calibration
calibrates), and given the plant's whole robot.

Per run: the RMS tip error of the estimate and of FK (at the same periods), their ratio (goal
<= 0.4); each axis's tip-force RMSE (goal: <= 10 % of the load's range with tensions, <= 20 %
without; the range is 0.6 N along x and y; along z, the robot's own axis, the load is zero and
the axis is the least observable); the NEES of the tip and of the force in their 95 % chi-square
bands (goal >= 90 %, pooled); the update's wall time (median; goal <= 1 ms in C), measured by
runtime/examples/rod_est_replay.c (a C program running the estimator on the same readings, one
process per seed, the two cores shared), with the time of the same update called from Python
beside it. The Python reference (pcckit.solvers.rod_estimate.RodEstimator, exact Jacobians at
every iterate) runs on the same readings in the first two set-ups, its figures beside the C's.

    python scripts/bench_rod_estimation.py [--seeds 20] [--every 20] [--out docs/bench/rod_estimation.json]
    python scripts/bench_rod_estimation.py --setups "tensions+tracker;imu+encoders+tracker" --no-loop \
        --out docs/bench/rod_estimation_tracker.json
    python scripts/bench_rod_estimation.py --setups "imu+encoders, calibrated;tensions, calibrated" --no-loop \
        --out docs/bench/rod_estimation_calibrated.json
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one process per core: no BLAS threads on top

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
CHI2_3_95 = (0.2158, 9.348)
GOALS = {"tip_ratio": 0.4, "force_rmse_of_range_tensions": 0.10, "force_rmse_of_range_imu": 0.20,
         "nees_in_band": 0.9, "update_ms_c": 1.0, "loop_rms_mm": 1.0}
LOAD = "steps+sine"
SETUPS = {  # the model errors: the mismatch's tolerances (rod_tolerances), added in run()
    "tensions": {"measure_tensions": True, "settings": {}, "reference": True},
    "imu+encoders": {"measure_tensions": False, "estimate_offsets": True, "reference": True,
                     "settings": {"initial_offset": 5e-4, "offset_walk": 1e-8, "force_walk": 0.1}},
    # what limits the IMUs and encoders: the estimator given parts of the plant's own robot, no offsets
    "imu+encoders, the plant's mountings and routing": {"measure_tensions": False, "estimate_offsets": False,
                                                        "known": "mountings+routing", "settings": {"force_walk": 0.1}},
    "imu+encoders, the plant's whole robot": {"measure_tensions": False, "estimate_offsets": False,
                                              "known": "robot", "settings": {"force_walk": 0.1}},
    # the user's path to the mountings and routing: the model file calibrated on the plant's own poses
    "imu+encoders, calibrated": {"measure_tensions": False, "estimate_offsets": False, "known": "calibrated",
                                 "settings": {"force_walk": 0.1}},
    "tensions, calibrated": {"measure_tensions": True, "known": "calibrated", "settings": {}},
    # with a tip tracker (the model's tracker_noise per axis): the sections' length errors are states
    "tensions+tracker": {"measure_tensions": True, "measure_tip": True, "settings": {}, "reference": True},
    "imu+encoders+tracker": {"measure_tensions": False, "estimate_offsets": True, "measure_tip": True,
                             "reference": True,
                             "settings": {"initial_offset": 5e-4, "offset_walk": 1e-8, "force_walk": 0.1}},
}
#: the set-ups run by default (--setups picks others): the tracker's are in a file of their own
DEFAULT_SETUPS = ("tensions", "imu+encoders", "imu+encoders, the plant's mountings and routing",
                  "imu+encoders, the plant's whole robot")


def known_model(model, mismatch, known: str | None):
    """The estimator's model: the model file's, or with the plant's IMU mountings and tendon routing
    (what the rod calibration, pcckit calibrate --shape disks, calibrates), or the plant's whole robot
    (its lengths, stiffness, slack and payload too)."""
    import dataclasses

    from scipy.spatial.transform import Rotation

    from pcckit.sim.rod_plant import mismatched

    if known is None:
        return model
    true, mounts = mismatched(model, mismatch)

    def rpy(M):  # the model's mounting is Rz(yaw) Ry(pitch) Rx(roll)
        yaw, pitch, roll = Rotation.from_matrix(M).as_euler("ZYX")
        return (float(roll), float(pitch), float(yaw))

    base = true if known == "robot" else model
    sections = tuple(dataclasses.replace(s, imu_mounting_rpy=rpy(M), pitch_radius=t.pitch_radius,
                                         tendon_angles_deg=t.tendon_angles_deg)
                     for s, t, M in zip(base.sections, true.sections, mounts))
    return dataclasses.replace(base, name=f"{model.name}-{known}-{mismatch.seed}", sections=sections)


#: calibrated_model: the static poses held, the fewest whose equilibria must be found (else the
#: seed's calibrated set-up is skipped, and says so), and the parameter groups calibrated
CALIBRATION_POSES, CALIBRATION_MIN, CALIBRATION_GROUPS = 100, 30, ("lengths", "imu_mounting", "tracker", "tendons",
                                                                    "mechanics")


def calibrated_model(model, mismatch):
    """The model file calibrated on the mismatched plant's own static poses, as a user calibrates
    before estimating: `pcckit collect --plant disks` (CALIBRATION_POSES poses with tensions,
    encoders and the tracked tip, from this seed's robot) then `pcckit calibrate --shape disks
    --params lengths,imu_mounting,tracker,tendons,mechanics` (its sections' lengths, its mountings,
    its tracker, its pitch radii and every tendon's angle, its encoders' zeros, its tendons'
    stiffness and its tip mass), written into the model file and loaded back: (that model, the
    fit's noise ratio (its residuals' RMS over the sensors' noise: about 1 at a good fit), the
    model errors its fit leaves for the estimator), or (None, the number of poses held, None) when
    fewer than CALIBRATION_MIN poses found an equilibrium."""
    import dataclasses
    import tempfile

    import orjson

    from pcckit.calibration.calibrate import calibrate, calibrated_model_text, check_sufficient, parse_sample
    from pcckit.model import load_model, shipped_model_path
    from pcckit.sim.collect import collect

    lines, _ = collect(model, CALIBRATION_POSES, "disks", mismatch, mismatch.seed)
    if len(lines) < CALIBRATION_MIN:
        return None, len(lines), None
    samples = [parse_sample(model, json.loads(orjson.dumps(line, option=orjson.OPT_SERIALIZE_NUMPY))) for line in lines]
    check_sufficient(model, samples, CALIBRATION_GROUPS, "calibration", shape="disks")
    report = calibrate(model, samples, groups=CALIBRATION_GROUPS, shape="disks")
    text = calibrated_model_text(shipped_model_path(model.name).read_text(), report, f"seed {mismatch.seed}")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "calibrated.toml"
        path.write_text(text)
        calibrated = load_model(str(path))
    # the calibrated model's own errors, from its fit (what the user has): the IMU residuals (rad)
    # for the attitudes, the tracked tip's over the robot's length for the lengths, the tensions'
    # (never below the load cells' noise)
    res = report.result.residuals_after
    tolerances = {"attitude_error": res["imu_rms"], "length_error": res["tip_rms"] / sum(s.length for s in model.sections),
                  "tension_noise": max(res["tension_rms"], model.plant.tension_noise)}
    return (dataclasses.replace(calibrated, name=f"{model.name}-calibrated-{mismatch.seed}"), float(report.noise_ratio),
            tolerances)


def lag_settings(model, every, response_time) -> dict:
    """The estimator's response time and force-rate walk: the rod plant's shape follows its motors
    and its load one plant period late (pcckit.sim.rod_plant, PLANT_DIVIDER control periods; a step
    test of a robot measures it), unless ``response_time`` (s) says otherwise (0: the quasi-static
    estimator, no rate state). The rate's walk comes from the load scenario before any run: the
    sine's peak force acceleration, 0.3 N (2 pi 0.25 Hz)^2 = 0.74 N/s^2, squared, times the update
    period (the steps are the force's own walk)."""
    from pcckit.sim.rod_plant import LOAD_AMPLITUDE, LOAD_SINE_HZ, PLANT_DIVIDER

    t = PLANT_DIVIDER * model.plant.time_step if response_time is None else response_time
    dt = every * model.plant.time_step
    peak = LOAD_AMPLITUDE * (2 * np.pi * LOAD_SINE_HZ) ** 2  # N/s^2
    return {"response_time": t, "force_rate_walk": peak ** 2 * dt} if t > 0 else {}


def _times(seconds) -> dict:
    """Median, 90th percentile, mean and maximum of update times (s), in ms."""
    t = np.asarray(seconds) * 1e3
    return {"median": float(np.median(t)), "p90": float(np.percentile(t, 90)), "mean": float(np.mean(t)),
            "max": float(np.max(t)), "updates": int(t.size)}


def _in_band(q) -> float:
    q = np.asarray(q)
    return float(np.mean((q > CHI2_3_95[0]) & (q < CHI2_3_95[1])))


def replay_binary(folder: Path) -> Path:
    """runtime/examples/rod_est_replay.c built against the model's generated statics, with the C
    statics' compiler and flags (pcckit.native.cbuild)."""
    import subprocess

    from pcckit.model import load_model
    from pcckit.native.cbuild import STATICS_CFLAGS, c_runtime_dir, compiler, generated_dir, statics_sources

    model = load_model(None)
    gen, out = generated_dir(model, "statics"), folder / "rod_est_replay"
    subprocess.run([*compiler()[0], *[f for f in STATICS_CFLAGS if f != "-fPIC"], "-I", str(c_runtime_dir() / "include"),
                    "-I", str(gen), str(c_runtime_dir() / "examples" / "rod_est_replay.c"),
                    *(str(p) for p in statics_sources() if p.suffix == ".c"), str(gen / "pcc_statics_functions.c"),
                    "-o", str(out), "-lm"], check=True)
    return out


def c_update_times(binary, readings, dt, setup, settings) -> tuple[list[float], list[list[float]]]:
    """The replay's update times (s) on these readings (rows of accelerometers, encoders and, with
    tensions, tensions), and its (fx, fy, fz, tip) per row."""
    import subprocess
    import tempfile

    with tempfile.NamedTemporaryFile(suffix=".bin") as f:
        np.ascontiguousarray(readings, "<f8").tofile(f.name)
        flags = (["tensions"] if setup["measure_tensions"] else []) + \
            (["offsets"] if setup.get("estimate_offsets", setup["measure_tensions"]) else []) + \
            (["tip"] if setup.get("measure_tip") else [])
        names = ("accel_noise", "attitude_error", "length_error", "tension_noise", "force_walk", "offset_walk",
                 "initial_force", "initial_offset", "step_tol", "tracker_noise", "response_time", "force_rate_walk",
                 "max_iterations", "refactor_every")
        out = subprocess.run([str(binary), f.name, repr(dt), *flags, *(f"{k}={getattr(settings, k)!r}" for k in names)],
                             check=True, capture_output=True, text=True).stdout.split("\n")
    rows = [line.split() for line in out if line.strip()]
    return [int(r[3]) * 1e-9 for r in rows], [[float(v) for v in r[4:10]] for r in rows]


def run(args) -> dict:
    seed, seconds, every, closed_loop, limits, binary, names, response_time = args
    from pcckit.model import load_model
    from pcckit.sim.rod_plant import LOAD_AMPLITUDE, Mismatch, mismatched
    from pcckit.sim.simulate import simulate
    from pcckit.solvers.rod_estimate import CRodEstimator, RodEstimator, rod_tolerances
    from pcckit.symbolic.rod_estimation import RodEstimatorSettings

    model = load_model(None)
    mis = Mismatch(seed=seed)
    res = simulate(model, "circle3d", "qp", speed=1.3, seed=seed, duration=seconds, plant="disks", mismatch=mis,
                   estimator="fk", load=LOAD, record=True)
    log = res.log
    true_tip_mass = model.mechanics.tip_mass + mis.payload
    out = {"seed": seed}
    calibration = None  # this seed's calibrated model, made once for the set-ups that take it
    for name, setup in SETUPS.items():
        if name not in names or (setup.get("known") and not limits):
            continue
        noise_ratio = None
        if setup.get("known") == "calibrated":
            calibration = calibration or calibrated_model(model, mis)
            m_est, noise_ratio, tolerances = calibration
            if m_est is None:
                out[name] = {"skipped": f"the plant's equilibrium found at {noise_ratio} of {CALIBRATION_POSES} poses"}
                continue
        else:
            m_est, tolerances = known_model(model, mis, setup.get("known")), rod_tolerances(mis)
        # the weight of the tip mass the estimator's model does not hold: to it, a tip load
        payload = (true_tip_mass - m_est.mechanics.tip_mass) * np.asarray(model.gravity, float)
        settings = RodEstimatorSettings.for_model(m_est, **tolerances, **setup["settings"],
                                                  **lag_settings(model, every, response_time))
        kw = {"measure_tensions": setup["measure_tensions"], "estimate_offsets": setup.get("estimate_offsets"),
              "measure_tip": bool(setup.get("measure_tip"))}
        est = CRodEstimator(m_est, settings, **kw)  # the figures are the C update's
        reference = RodEstimator(m_est, settings, **kw) if setup.get("reference") else None  # Python's, beside them
        for e in (est, reference):
            if e is not None:
                e.home(log["encoder"][0])
        rng = np.random.default_rng((seed, 29))  # the load cells' noise
        tracker = np.random.default_rng((seed, 31))  # the tip tracker's
        tip_err, fk_err, f_err, q_tip, q_force, walls, status, ref_err, rows, forces = [], [], [], [], [], [], {}, [], [], []
        dt = every * model.plant.time_step
        for k in range(0, len(res.actual), every):
            tensions = log["tension"][k] + rng.normal(0.0, model.plant.tension_noise, model.n_tendons) \
                if setup["measure_tensions"] else None
            tip = res.actual[k] + tracker.normal(0.0, model.plant.tracker_noise, 3) if setup.get("measure_tip") else None
            reading = (log["imu_accel"][k].reshape(-1, 3), log["encoder"][k], tensions)
            rows.append(np.concatenate([np.ravel(v) for v in (*reading, tip) if v is not None]))
            e = est.step(*reading, dt=dt, tip=tip)
            walls.append(est.update_seconds)
            forces.append(e.tip_force)
            status[e.status] = status.get(e.status, 0) + 1
            if reference is not None:
                ref = reference.step(*reading, dt=dt, tip=tip)
                if res.scored[k]:
                    ref_err.append((ref.tip_position - res.actual[k], ref.tip_force - log["tip_force"][k] - payload))
            if not res.scored[k]:
                continue
            a = e.tip_position - res.actual[k]
            f = e.tip_force - log["tip_force"][k] - payload
            tip_err.append(a)
            fk_err.append(res.estimated[k] - res.actual[k])
            f_err.append(f)
            q_tip.append(float(a @ np.linalg.solve(e.tip_covariance, a)))
            q_force.append(float(f @ np.linalg.solve(e.force_covariance, f)))
        rms = lambda v: float(np.sqrt(np.mean(np.sum(np.square(v), axis=1))))  # noqa: E731
        f_axis = np.sqrt(np.mean(np.square(f_err), axis=0))
        out[name] = {"estimate_rms_tip_error_mm": rms(tip_err) * 1e3, "fk_rms_tip_error_mm": rms(fk_err) * 1e3,
                     "tip_ratio": rms(tip_err) / rms(fk_err), "force_rmse_n": f_axis.tolist(),
                     "force_rmse_of_range_xy": (f_axis[:2] / (2 * LOAD_AMPLITUDE)).tolist(),
                     "tip_nees_in_band": _in_band(q_tip), "force_nees_in_band": _in_band(q_force), "steps": len(q_tip),
                     "q_tip": q_tip, "q_force": q_force, "update_ms_median_in_python": float(np.median(walls)) * 1e3,
                     "updates": len(walls), "status": status,
                     **({"calibration_noise_ratio": noise_ratio} if noise_ratio is not None else {})}
        if setup.get("known") == "calibrated":  # the calibrated sections' lengths against the plant's
            plant_model, _ = mismatched(model, mis)
            out[name]["calibrated_length_error_mm"] = [(a.length - b.length) * 1e3 for a, b in
                                                       zip(m_est.sections, plant_model.sections)]
        if m_est is model:  # the C program's own times, on the same readings (the model's generated statics)
            times, c_out = c_update_times(binary, rows, dt, setup, settings)
            out[name]["c_update_s"] = times
            # the program's forces are the library's of this run (the same C on the same readings)
            out[name]["c_program_force_difference_n"] = float(np.max(np.abs(np.array(c_out)[:, :3] - np.array(forces))))
        if ref_err:
            ra = np.array([a for a, _ in ref_err])
            rf = np.array([f for _, f in ref_err])
            out[name]["python_reference"] = {
                "estimate_rms_tip_error_mm": rms(ra) * 1e3, "tip_ratio": rms(ra) / rms(fk_err),
                "force_rmse_of_range_xy": (np.sqrt(np.mean(np.square(rf), axis=0))[:2] / (2 * LOAD_AMPLITUDE)).tolist()}
    out["loop_rms_tip_error_mm"] = res.metrics()["rms_tip_error"] * 1e3
    if closed_loop:  # the same run, the IK's target corrected by the rod estimator's tip (simulate --estimator rod)
        rod = simulate(model, "circle3d", "qp", speed=1.3, seed=seed, duration=seconds, plant="disks", mismatch=mis,
                       estimator="rod", load=LOAD)
        m = rod.metrics()
        out["rod_loop"] = {"loop_rms_tip_error_mm": m["rms_tip_error"] * 1e3,
                           "estimate_rms_tip_error_mm": m["estimate_rms_tip_error"] * 1e3,
                           "ik_failures": int(m["ik_failures"]), "estimator_unconverged": int(m.get("estimator_unconverged", 0)),
                           "estimator_failed": int(m.get("estimator_failed", 0))}
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--seconds", type=float, default=3.0, help="scored seconds of each run")
    ap.add_argument("--every", type=int, default=20, help="the estimator runs every this many control periods")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--no-loop", action="store_true", help="leave out the runs closing the loop on the rod estimator")
    ap.add_argument("--no-limits", action="store_true",
                    help="leave out the runs given parts of the plant's own robot (each builds its own C statics)")
    ap.add_argument("--response-time", type=float, default=None,
                    help="the estimator's response time (s; default the rod plant's period, 0: quasi-static)")
    ap.add_argument("--setups", default=";".join(DEFAULT_SETUPS),
                    help=f"separated by semicolons (the names hold commas), of: {'; '.join(SETUPS)}")
    ap.add_argument("--out", default=str(ROOT / "docs" / "bench" / "rod_estimation.json"))
    args = ap.parse_args()
    names = tuple(n.strip() for n in args.setups.split(";"))
    if not set(names) <= set(SETUPS):
        ap.error(f"--setups: unknown set-up(s) {sorted(set(names) - set(SETUPS))}")
    from pcckit.model import load_model

    if args.response_time is not None:
        from pcckit.symbolic.rod_estimation import RodEstimatorSettings

        try:  # the estimator's own check
            RodEstimatorSettings(response_time=args.response_time).check()
        except ValueError as exc:
            ap.error(f"--response-time: {exc}")
    model = load_model(None)
    seeds = list(range(args.seeds - 1)) + [20261221]  # 0 .. seeds-2 and one never tuned on
    t0 = time.perf_counter()
    import tempfile

    with tempfile.TemporaryDirectory() as tmp, ProcessPoolExecutor(args.jobs) as ex:
        binary = replay_binary(Path(tmp))
        runs = list(ex.map(run, [(s, args.seconds, args.every, not args.no_loop, not args.no_limits, binary, names,
                                  args.response_time)
                                 for s in seeds]))
    summary = {}
    for name in SETUPS:
        rows = [r[name] for r in runs if name in r and "skipped" not in r[name]]
        if not rows:
            continue
        untuned = next((r[name] for r in runs if r["seed"] == seeds[-1] and name in r and "skipped" not in r[name]),
                       None)
        ratio = np.array([r["tip_ratio"] for r in rows])
        f = np.array([r["force_rmse_n"] for r in rows])
        fr = np.array([r["force_rmse_of_range_xy"] for r in rows])
        pooled = {what: np.array(sum((r[f"q_{what}"] for r in rows), [])) for what in ("tip", "force")}
        summary[name] = {
            "estimate_rms_tip_error_mm_median": float(np.median([r["estimate_rms_tip_error_mm"] for r in rows])),
            "fk_rms_tip_error_mm_median": float(np.median([r["fk_rms_tip_error_mm"] for r in rows])),
            "tip_ratio_median": float(np.median(ratio)), "tip_ratio_max": float(ratio.max()),
            "tip_ratio_untuned_seed": None if untuned is None else float(untuned["tip_ratio"]),
            "seeds_run": len(rows), "seeds_skipped": int(sum(name in r and "skipped" in r[name] for r in runs)),
            "seeds_tip_ratio_met": int(np.sum(ratio <= GOALS["tip_ratio"])),
            "force_rmse_n_median": np.median(f, axis=0).tolist(), "force_rmse_n_max": f.max(axis=0).tolist(),
            "force_rmse_of_range_xy_median": np.median(fr, axis=0).tolist(),
            "tip_nees_in_band_pooled": _in_band(pooled["tip"]),
            "force_nees_in_band_pooled": _in_band(pooled["force"]),
            # out of the band, which side: below, a covariance too large; above, too small
            **{f"{what}_nees_below_and_above_band_pooled": [float(np.mean(q < CHI2_3_95[0])),
                                                             float(np.mean(q > CHI2_3_95[1]))]
               for what, q in pooled.items()},
            "update_ms_median_in_python": float(np.median([r["update_ms_median_in_python"] for r in rows])),
            **({"c_update_ms": _times([t for r in rows for t in r["c_update_s"]]),
                "c_program_force_difference_n_max": float(max(r["c_program_force_difference_n"] for r in rows))}
               if "c_update_s" in rows[0] else {}),
            **({"python_reference": {
                "tip_ratio_median": float(np.median([r["python_reference"]["tip_ratio"] for r in rows])),
                "estimate_rms_tip_error_mm_median": float(np.median(
                    [r["python_reference"]["estimate_rms_tip_error_mm"] for r in rows])),
                "force_rmse_of_range_xy_median": np.median(
                    [r["python_reference"]["force_rmse_of_range_xy"] for r in rows], axis=0).tolist()}}
               if "python_reference" in rows[0] else {}),
            **({"calibration_noise_ratio_median": float(np.median([r["calibration_noise_ratio"] for r in rows]))}
               if "calibration_noise_ratio" in rows[0] else {}),
            **({"calibrated_length_error_mm_max": float(np.max(np.abs([r["calibrated_length_error_mm"] for r in rows])))}
               if "calibrated_length_error_mm" in rows[0] else {}),
            "not_converged_updates": int(sum(r["status"].get("not converged", 0) for r in rows)),
            "failed_updates": int(sum(r["status"].get("failed", 0) for r in rows)),
            "updates": int(sum(r["updates"] for r in rows))}
    if not args.no_loop:
        loop = np.array([r["rod_loop"]["loop_rms_tip_error_mm"] for r in runs])
        fk_loop = np.array([r["loop_rms_tip_error_mm"] for r in runs])
        summary["rod_loop"] = {"loop_rms_tip_error_mm_median": float(np.median(loop)),
                               "loop_rms_tip_error_mm_max": float(loop.max()),
                               "loop_rms_tip_error_mm_untuned_seed": float(loop[-1]),
                               "fk_loop_rms_tip_error_mm_median": float(np.median(fk_loop)),
                               "estimate_rms_tip_error_mm_median": float(np.median(
                                   [r["rod_loop"]["estimate_rms_tip_error_mm"] for r in runs])),
                               "seeds_met": int(np.sum(loop <= GOALS["loop_rms_mm"]))}
    for r in runs:  # the per-step NEES values are pooled above; the file keeps the runs' figures
        for name in SETUPS:
            if name not in r:
                continue
            r[name].pop("q_tip", None)
            r[name].pop("q_force", None)
            r[name].pop("c_update_s", None)
    result = {"model": model.name, "machine": {"cpus": os.cpu_count(), "python": sys.version.split()[0]},
              "scenario": f"circle3d at 1.3 rad/s, qp controller on FK, disks plant with --mismatch (seeded), gravity, "
                          f"--load {LOAD}; the rod estimator offline every {args.every} periods",
              "seeds": seeds, "goals": GOALS,
              "setups": {k: {kk: vv for kk, vv in v.items()} for k, v in SETUPS.items() if k in names},
              "estimator_lag": lag_settings(model, args.every, args.response_time),
              "wall_s": time.perf_counter() - t0, "summary": summary, "runs": runs}
    Path(args.out).write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
