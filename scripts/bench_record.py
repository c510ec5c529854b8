#!/usr/bin/env python3
"""Benchmark: what `--record` adds to `pcckit simulate` (wall time of the whole command, medians
of --repeats runs of each, alternated; the machine is shared).

The run's noise seed: the usual one (0) and one never used while developing (20261220).

    python scripts/bench_record.py [--scenario circle] [--repeats 5] [--seeds 0,20261220] [--out docs/bench/record.json]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def run(args) -> float:
    t = time.perf_counter()
    subprocess.run([sys.executable, "-m", "pcckit.cli", "simulate", *args, "--json"], check=True,
                   stdout=subprocess.DEVNULL)
    return time.perf_counter() - t


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="circle")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seeds", default="0,20261220", help="the usual seed first, then fresh ones")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        mcap = Path(tmp) / "run.mcap"
        run(["--scenario", args.scenario])  # warm: the C library is built and cached
        for seed in (int(x) for x in args.seeds.split(",")):
            base = ["--scenario", args.scenario, "--seed", str(seed)]
            plain, recorded = [], []
            for _ in range(args.repeats):
                plain.append(run(base))
                recorded.append(run(base + ["--record", str(mcap)]))
            row = {"scenario": args.scenario, "seed": seed, "simulate_s": float(np.median(plain)),
                   "simulate_record_s": float(np.median(recorded)), "mcap_bytes": mcap.stat().st_size}
            row["added_fraction"] = row["simulate_record_s"] / row["simulate_s"] - 1
            rows.append(row)
            print(f"| `pcckit simulate --scenario {args.scenario} --seed {seed}` | {row['simulate_s']:.2f} s; with "
                  f"`--record` {row['simulate_record_s']:.2f} s (+{100 * row['added_fraction']:.0f} %), "
                  f"{row['mcap_bytes'] / 1e6:.1f} MB |")
    if args.out:
        args.out.write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
