"""How long `pcckit ik` takes from the shell, beside an earlier revision's code, in one run.

Each command is what a user types, ``pcckit ik --position 0.1 0.05 0.3 --json``, run as a fresh
process (``python -m <the CLI module>``), with the Python backend and with the C backend on a
cached library (a first run, untimed, builds or finds it; both revisions get a fresh cache of their
own). The runs of the two revisions alternate, so that the machine's load falls on both alike; the
medians and their ratio are reported, with the slowest imports of ``import pcckit.cli`` from
``python -X importtime``. The baseline revision runs from a `git archive` of it, its packages laid
out as its own pyproject.toml maps them.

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


def baseline_tree(rev: str, where: Path) -> tuple[Path, str]:
    """(a folder to put first on PYTHONPATH so that ``pcckit`` is revision ``rev``'s, its CLI module)."""
    archive = where / "rev.tar"
    subprocess.run(["git", "-C", str(ROOT), "archive", "-o", str(archive), rev], check=True)
    src = where / "src"
    src.mkdir()
    with tarfile.open(archive) as t:
        t.extractall(src, filter="data")
    shim = where / "shim"
    if (src / "pcckit" / "__init__.py").exists():  # already the one-folder layout
        return src, "pcckit.cli"
    (shim / "pcckit").mkdir(parents=True)
    (shim / "pcckit" / "__init__.py").write_text("")  # a regular package: found before an installed pcckit
    for name, folder in (("symbolic", "symbolic"), ("codegen", "codegen"), ("runtime", "runtime/python")):
        (shim / "pcckit" / name).symlink_to(src / folder, target_is_directory=True)
    return shim, "pcckit.runtime.cli"


def timed(cmd, env) -> float:
    t0 = time.perf_counter()
    # from a neutral folder: python -m puts the working directory first on sys.path
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=env["PCCKIT_CACHE"] + "-cwd")
    dt = time.perf_counter() - t0
    if res.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)}: exit {res.returncode}: {res.stderr.strip()[-400:]}")
    return dt


def import_breakdown(env, module: str, top: int = 12) -> list[dict]:
    res = subprocess.run([sys.executable, "-X", "importtime", "-c", f"import {module}"], env=env,
                         capture_output=True, text=True, check=True, cwd=env["PCCKIT_CACHE"] + "-cwd")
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
    ap.add_argument("--runs", type=int, default=15)
    ap.add_argument("--out", default=str(ROOT / "docs" / "bench" / "startup.json"))
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        base_path, base_module = baseline_tree(args.baseline, tmp)
        envs = {}
        for label, path, module in (("baseline", base_path, base_module), ("current", ROOT, "pcckit.cli")):
            env = dict(os.environ, PYTHONPATH=str(path), PCCKIT_CACHE=str(tmp / f"cache-{label}"))
            (tmp / f"cache-{label}-cwd").mkdir()
            env.pop("PCCKIT_BATCH_WORKERS", None)
            envs[label] = (env, module)
        times = {(label, backend): [] for label in envs for backend in ("python", "c")}
        for label, (env, module) in envs.items():  # warm: the C library built or found, files in the page cache
            for backend in ("python", "c"):
                timed([sys.executable, "-m", module, *COMMAND, "--backend", backend], env)
        for _ in range(args.runs):
            for backend in ("python", "c"):
                for label, (env, module) in envs.items():
                    times[(label, backend)].append(timed([sys.executable, "-m", module, *COMMAND, "--backend", backend],
                                                         env))
        breakdown = import_breakdown(envs["current"][0], "pcckit.cli")
    rows = []
    for backend in ("python", "c"):
        b = statistics.median(times[("baseline", backend)])
        c = statistics.median(times[("current", backend)])
        rows.append({"backend": backend, "baseline_median_s": b, "current_median_s": c, "ratio": c / b,
                     "current_min_s": min(times[("current", backend)]), "goal_s": GOAL_S, "met": c <= GOAL_S})
    out = {"command": "pcckit " + " ".join(COMMAND) + " --backend {python,c}", "runs": args.runs,
           "baseline": args.baseline, "machine": {"cpus": os.cpu_count(), "python": platform.python_version()},
           "startup": rows, "import_pcckit_cli_slowest": breakdown}
    Path(args.out).write_text(json.dumps(out, indent=2) + "\n")
    print(f"{'backend':8s} {'baseline':>10s} {'current':>10s} {'ratio':>7s}   goal <= {GOAL_S} s")
    for r in rows:
        print(f"{r['backend']:8s} {r['baseline_median_s']:10.3f} {r['current_median_s']:10.3f} {r['ratio']:7.2f}   "
              f"{'met' if r['met'] else 'not met'}")
    print("slowest imports of pcckit.cli (cumulative ms):")
    for r in breakdown[:8]:
        print(f"  {r['cumulative_ms']:8.1f}  {r['module']}")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
