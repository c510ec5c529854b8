"""How long `pcckit ik` takes from the shell, installed in a venv, beside an earlier revision, in one run.

Each revision is installed the way a user installs pcckit, ``pip install <tree>`` into a fresh
venv of its own (bytecode compiled at install, no editable finder, none of this machine's
site-packages), and each command is what a user types, ``pcckit ik --position 0.1 0.05 0.3
--json``, run as a fresh process through the venv's console script, with the Python backend and
with the C backend on a cached library (a first run, untimed, builds or finds it; each revision
has a fresh cache of its own). The runs of the two revisions alternate, so that the machine's
load falls on both alike; the medians and their ratio are reported, beside the floor no pcckit
can go below: the venv's interpreter importing numpy (the C backend's one dependency) and numpy
with CasADi (the Python backend's). The breakdown of the current revision's imports is
``python -X importtime``'s.

    python scripts/bench_startup.py [--baseline REV] [--runs N] [--out docs/bench/startup.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
COMMAND = ["ik", "--position", "0.1", "0.05", "0.3", "--json"]
#: the goal of the issue on the house's layout: each start-up at most this (s, wall)
GOAL_S = 0.35
FLOORS = {"c": "import numpy", "python": "import numpy, casadi"}


def revision_tree(rev: str, where: Path) -> Path:
    """Revision ``rev``'s files, from `git archive`."""
    archive = where / "rev.tar"
    subprocess.run(["git", "-C", str(ROOT), "archive", "-o", str(archive), rev], check=True)
    src = where / "src"
    src.mkdir()
    with tarfile.open(archive) as t:
        t.extractall(src, filter="data")
    return src


def venv_with(tree: Path, where: Path) -> Path:
    """A fresh venv at ``where`` with ``tree`` pip-installed into it; its bin folder."""
    subprocess.run([sys.executable, "-m", "venv", str(where)], check=True)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    subprocess.run([str(where / "bin" / "python"), "-m", "pip", "install", "-q", str(tree)], check=True, env=env)
    return where / "bin"


def timed(cmd, env, cwd) -> float:
    t0 = time.perf_counter()
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=cwd)
    dt = time.perf_counter() - t0
    if res.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)}: exit {res.returncode}: {res.stderr.strip()[-400:]}")
    return dt


def import_breakdown(bin_dir: Path, env, cwd, top: int = 14) -> list[dict]:
    res = subprocess.run([str(bin_dir / "python"), "-X", "importtime", "-m", "pcckit.cli", *COMMAND,
                          "--backend", "python"], env=env, capture_output=True, text=True, check=True, cwd=cwd)
    rows = []
    for line in res.stderr.splitlines():
        parts = line[len("import time:"):].split("|") if line.startswith("import time:") else []
        if len(parts) == 3 and parts[1].strip().isdigit():
            rows.append({"module": parts[2].strip(), "cumulative_ms": int(parts[1]) / 1e3})
    rows.sort(key=lambda r: -r["cumulative_ms"])
    return rows[:top]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", default="c5a8224", help="the revision to compare with (default: the last one "
                                                           "before the package layout)")
    ap.add_argument("--runs", type=int, default=21)
    ap.add_argument("--out", default=str(ROOT / "docs" / "bench" / "startup.json"))
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        (tmp / "base").mkdir()
        bins = {"baseline": venv_with(revision_tree(args.baseline, tmp / "base"), tmp / "venv-baseline"),
                "current": venv_with(ROOT, tmp / "venv-current")}
        envs = {}
        for label in bins:
            env = {k: v for k, v in os.environ.items() if k not in ("PYTHONDONTWRITEBYTECODE", "PYTHONPATH",
                                                                     "PCCKIT_BATCH_WORKERS")}
            env["PCCKIT_CACHE"] = str(tmp / f"cache-{label}")
            envs[label] = env
        cwd = tmp / "cwd"
        cwd.mkdir()
        commands = {(label, backend): [str(bins[label] / "pcckit"), *COMMAND, "--backend", backend]
                    for label in bins for backend in ("python", "c")}
        commands.update({("floor", backend): [str(bins["current"] / "python"), "-c", code]
                         for backend, code in FLOORS.items()})
        envs["floor"] = envs["current"]
        times = {key: [] for key in commands}
        for key, cmd in commands.items():  # warm: the C library built or found, files in the page cache
            timed(cmd, envs[key[0]], cwd)
        for _ in range(args.runs):
            for key, cmd in commands.items():
                times[key].append(timed(cmd, envs[key[0]], cwd))
        breakdown = import_breakdown(bins["current"], envs["current"], cwd)
    rows = []
    for backend in ("python", "c"):
        b = statistics.median(times[("baseline", backend)])
        c = statistics.median(times[("current", backend)])
        rows.append({"backend": backend, "baseline_median_s": b, "current_median_s": c, "ratio": c / b,
                     "current_min_s": min(times[("current", backend)]),
                     "floor": FLOORS[backend], "floor_median_s": statistics.median(times[("floor", backend)]),
                     "goal_s": GOAL_S, "met": c <= GOAL_S})
    out = {"command": "pcckit " + " ".join(COMMAND) + " --backend {python,c}", "install": "pip install into a fresh venv",
           "runs": args.runs, "baseline": args.baseline,
           "machine": {"cpus": os.cpu_count(), "python": platform.python_version()},
           "startup": rows, "slowest_imports_python_backend": breakdown}
    Path(args.out).write_text(json.dumps(out, indent=2) + "\n")
    print(f"{'backend':8s} {'baseline':>10s} {'current':>10s} {'ratio':>7s} {'floor':>8s}   goal <= {GOAL_S} s")
    for r in rows:
        print(f"{r['backend']:8s} {r['baseline_median_s']:10.3f} {r['current_median_s']:10.3f} {r['ratio']:7.2f} "
              f"{r['floor_median_s']:8.3f}   {'met' if r['met'] else 'not met'}")
    print("slowest imports, pcckit ik --backend python (cumulative ms):")
    for r in breakdown[:8]:
        print(f"  {r['cumulative_ms']:8.1f}  {r['module']}")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
