#!/usr/bin/env python3
"""Reference numbers from tdcr-modeling (Rao et al. 2021, https://github.com/SvenLilge/tdcr-modeling):
its subsegment Cosserat-rod and Cosserat-rod models on its own example robot, built from its
sources and run here; written to docs/references/tdcr-modeling.json with their provenance.

    git clone https://github.com/SvenLilge/tdcr-modeling /tmp/tdcr-modeling   # Eigen 3 and GSL needed
    python scripts/reference_tdcr.py --source /tmp/tdcr-modeling [--repeats 5]

scripts/reference/tdcr_cases.cpp holds the cases (the example of its c++/main.cpp and two with a
tip force) and prints, per case and model, the tip, the model's own success flag and final
residual, and the median time of repeated solves. A case is kept as a reference only where the
model itself says it converged (residual below its own 1e-6 threshold; GSL sums the squared
boundary errors in mixed units); the others are recorded with the reason.
"""

from __future__ import annotations

import argparse
import json
import platform
import shutil
import subprocess
import sys
import tempfile
from datetime import date
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DRIVER = ROOT / "scripts" / "reference" / "tdcr_cases.cpp"
REPOSITORY = "https://github.com/SvenLilge/tdcr-modeling"
FLAGS = ["-O2", "-std=c++17"]
OWN_THRESHOLD = 1e-6  # tdcr-modeling's CosseratRodModel: success when GSL's chi^2 is below this


def _version(cmd):
    try:
        return subprocess.run(cmd, capture_output=True, text=True, check=True).stdout.strip().splitlines()[0]
    except (OSError, subprocess.CalledProcessError, IndexError):
        return None


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--source", required=True, help="a checkout of tdcr-modeling (its c++/ folder is built)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", default=str(ROOT / "docs" / "references" / "tdcr-modeling.json"))
    args = ap.parse_args()
    src = Path(args.source) / "c++"
    if not (src / "src" / "cosseratrodmodel.cpp").is_file():
        print(f"reference_tdcr: {src}: not tdcr-modeling's c++ folder", file=sys.stderr)
        return 2
    commit = _version(["git", "-C", args.source, "rev-parse", "HEAD"])
    cxx = shutil.which("g++") or "c++"
    eigen = next((p for p in ("/usr/include/eigen3", "/usr/local/include/eigen3") if Path(p).is_dir()), None)
    with tempfile.TemporaryDirectory() as tmp:
        exe = Path(tmp) / "tdcr_cases"
        cmd = [cxx, *FLAGS, "-I", str(src / "include")] + (["-I", eigen] if eigen else []) + [
            str(DRIVER), str(src / "src" / "cosseratrodmodel.cpp"), str(src / "src" / "subsegmentcosseratrodmodel.cpp"),
            "-lgsl", "-lgslcblas", "-o", str(exe)]
        subprocess.run(cmd, check=True)
        out = subprocess.run([str(exe), str(args.repeats)], capture_output=True, text=True, check=True).stdout
    cases = [json.loads(line) for line in out.splitlines() if line.strip()]
    for c in cases:
        c["reference"] = bool(c["success"]) and c["residual"] < OWN_THRESHOLD
        if not c["reference"]:
            c["why_not"] = (f"the model's own residual {c['residual']:.2e} is above its convergence threshold "
                            f"{OWN_THRESHOLD:g}: it stopped short of equilibrium")
    result = {
        "source": {"repository": REPOSITORY, "commit": commit, "paper": "Rao, Peyron, Fichera, Renda, Burgner-Kahrs "
                   "and Lilge, 'How to model tendon-driven continuum robots and benchmark modelling performance', "
                   "Frontiers in Robotics and AI, 2021"},
        "produced": {"by": "scripts/reference_tdcr.py with scripts/reference/tdcr_cases.cpp", "date": date.today().isoformat(),
                     "compiler": _version([cxx, "--version"]), "flags": FLAGS,
                     "eigen": _version(["dpkg-query", "-W", "-f=${Version}", "libeigen3-dev"]),
                     "gsl": _version(["dpkg-query", "-W", "-f=${Version}", "libgsl-dev"]),
                     "machine": platform.platform(), "repeats": args.repeats},
        "robot": "its c++/main.cpp example: two segments of 0.2 m, E = 54 GPa, 10 disks each, pitch radius 10 mm, "
                 "backbone radius 0.7 mm, tendons at 90, -30 and 210 deg, no gravity (pcckit: rao2021-two-section)",
        "cases": cases,
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=1) + "\n")
    for c in cases:
        print(f"{c['case']:20s} {c['model']:10s} success {c['success']!s:5s} residual {c['residual']:.1e} "
              f"tip {c['tip']} {c['time_median_s'] * 1e3:.1f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
