"""Position-only IK at the bending bound (tests/test_solvers.py, test_ik_reaches_targets_at_the_bending_bound):
how often the C runtime's IK (from straight, 12 restarts) fails on targets that need one section
bent to within a given distance of its bound.

For each distance d, 40 targets: one section (of the three, in a random order) bent to
max_bending - d towards a random direction, one bent up to 0.3 rad or straight (every other
target), one straight; the target is that configuration's tip position (position-only IK). A
failure is a status other than solved. Seed 0 and a seed never tuned on (20261221).

    python scripts/bench_ik_bound_band.py [--out docs/bench/ik_bound_band.json]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
DISTANCES = (0.0, 0.0003, 0.0008, 0.0028, 0.0058, 0.0108)
TARGETS = 40


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "docs" / "bench" / "ik_bound_band.json"))
    args = ap.parse_args()
    from pcckit.geometry import to_bending
    from pcckit.model import load_model
    from pcckit.native.clib import load

    model = load_model(None)
    lib = load(model, "double")
    settings = lib._settings(0, max_restarts=12)
    bound = float(model.sections[0].max_bending)
    out = {"model": model.name, "targets_per_distance": TARGETS, "solver": "C double, from straight, 12 restarts",
           "runs": []}
    for seed in (0, 20261221):
        rng = np.random.default_rng(seed)
        for d in DISTANCES:
            failed, errors = 0, []
            for k in range(TARGETS):
                ab = [(bound - d, rng.uniform(-np.pi, np.pi)), (rng.uniform(0, 0.3) * (k % 2), rng.uniform(-np.pi, np.pi)),
                      (0.0, 0.0)]
                ab = [ab[i] for i in rng.permutation(3)]
                p = lib.maps(to_bending(ab))[0]
                st, u, _ = lib.ik_raw(p, None, np.zeros(model.n_config), settings)
                if st != 0:
                    failed += 1
                    errors.append(float(np.linalg.norm(lib.maps(u)[0] - p)))
            out["runs"].append({"seed": seed, "distance_rad": d, "failed": failed,
                                "failed_position_error_m_max": max(errors) if errors else None})
            print(seed, d, failed, max(errors) if errors else "")
    Path(args.out).write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
