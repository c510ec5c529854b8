"""Calibrating the tendon routing on the rod plant with `pcckit calibrate --shape disks`, through the
CLI as a user runs it: `pcckit collect --plant disks` records the poses (the usual seed 0 and the
fresh 20261220), and the calibration starts from a copy of the shipped model whose pitch radii are
0.25 to 0.4 mm off the plant's 12 mm. Reports, per seed, the fit's noise ratio, each pitch radius
with its standard error and its distance from the plant's in standard errors, and the wall time.

    python scripts/bench_rod_calibration.py [--poses 100] [--out docs/bench/rod_calibration.json]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import tomlkit

from pcckit.model import load_model, shipped_model_path

ROOT = Path(__file__).resolve().parent.parent
SEEDS = (0, 20261220)
WRONG_RADII = (0.0124, 0.0117, 0.01225)  # m, the nominal model's: the plant's are the shipped 12 mm
PARAMS = "imu_mounting,tracker,tendons"


def cli(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pcckit.cli", *args], capture_output=True, text=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=100)
    ap.add_argument("--out", default=str(ROOT / "docs" / "bench" / "rod_calibration.json"))
    args = ap.parse_args()
    truth = [s.pitch_radius for s in load_model("hku-triple").sections]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        doc = tomlkit.parse(shipped_model_path("hku-triple").read_text())
        for sec, r in zip(doc["sections"], WRONG_RADII):
            sec["pitch_radius"] = r
        nominal = tmp / "nominal.toml"
        nominal.write_text(tomlkit.dumps(doc))
        for seed in SEEDS:
            data = tmp / f"disks-{seed}.jsonl"
            res = cli("collect", "--out", str(data), "--poses", str(args.poses), "--plant", "disks", "--seed", str(seed),
                      "--json")
            if res.returncode:
                raise SystemExit(f"collect failed: {res.stderr.strip()}")
            res = cli("calibrate", "--model", str(nominal), "--data", str(data), "--shape", "disks", "--params", PARAMS,
                      "--json")
            rep = json.loads(res.stdout)
            p = {q["name"]: q for q in rep["parameters"]}
            radii = []
            for i, true in enumerate(truth):
                q = p[f"pitch_radius_{i + 1}"]
                radii.append({"estimate_m": q["estimate"], "std_error_m": q["std_error"], "true_m": true,
                              "nominal_m": q["nominal"], "off_in_se": (q["estimate"] - true) / q["std_error"]})
            after = rep["residuals"]["after"]
            rows.append({"seed": seed, "exit": res.returncode, "converged": rep["converged"], "status": rep["status"],
                         "noise_ratio": rep["noise_ratio"], "seconds": rep["seconds"], "pitch_radii": radii,
                         "imu_rms_rad": after["imu_rms"], "encoder_rms_m": after["encoder_rms"],
                         "tip_rms_m": after["tip_rms"]})
    out = {"command": f"pcckit calibrate --shape disks --params {PARAMS}", "poses": args.poses,
           "nominal_radii_m": list(WRONG_RADII), "runs": rows}
    Path(args.out).write_text(json.dumps(out, indent=2) + "\n")
    print(f"{'seed':>9s} {'conv':>5s} {'noise':>6s} {'time':>6s}  pitch radii [mm] (off by SE)")
    for r in rows:
        radii = ", ".join(f"{q['estimate_m'] * 1e3:.4f} ({q['off_in_se']:+.2f})" for q in r["pitch_radii"])
        print(f"{r['seed']:9d} {str(r['converged']):>5s} {r['noise_ratio']:6.3f} {r['seconds']:5.1f}s  {radii}")
    print(f"wrote {args.out}")
    return 0 if all(r["converged"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
