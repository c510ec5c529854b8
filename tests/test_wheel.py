"""The wheel works on its own: built from the source tree, installed into a fresh virtual
environment, and run from a folder outside the checkout (C backend, generate, simulate)."""

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.skipif(shutil.which("gcc") is None and shutil.which("cc") is None, reason="no C compiler")


def test_wheel_in_a_fresh_venv(tmp_path):
    src = tmp_path / "src"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(".git", "build", "dist", "*.egg-info", "__pycache__",
                                                             ".pytest_cache", ".hypothesis", "*.so", "*.o"))
    dist = tmp_path / "dist"
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "--disable-pip-version-check",
                           "-w", str(dist), str(src)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    [wheel] = dist.glob("pcckit-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    for needed in ("pcckit/native/c/src/pcckit.c", "pcckit/native/c/src/pcc_linalg.h",
                   "pcckit/native/c/include/pcckit.h", "pcckit/generated/hku-triple/pcc_model.h",
                   "pcckit/generated/hku-triple/pcckit-manifest.json", "pcckit/generated/hku-triple/qp/src/osqp_api.c",
                   "pcckit/model/models/hku-triple.toml"):
        assert needed in names, needed

    venv = tmp_path / "venv"
    # the dependencies come from this interpreter's site-packages; pcckit itself only from the wheel
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", str(venv)], check=True)
    py, exe = venv / "bin" / "python", venv / "bin" / "pcckit"
    if sys.prefix != sys.base_prefix:
        # run from a virtual environment: --system-site-packages gives the new one the base
        # interpreter's packages, not this environment's, so this environment's site folders are
        # added as plain paths (their .pth files, an editable pcckit's among them, are not run)
        site_dir = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                                  capture_output=True, text=True, check=True).stdout.strip()
        ours = [p for p in sys.path if p.rstrip("/").endswith("site-packages") and Path(p).is_dir()]
        Path(site_dir, "zz-parent-environment.pth").write_text("".join(f"{p}\n" for p in ours))
    subprocess.run([str(py), "-m", "pip", "install", "--no-deps", "--quiet", "--disable-pip-version-check",
                    str(wheel)], check=True)
    work = tmp_path / "elsewhere"
    work.mkdir()
    env = {**os.environ, "PCCKIT_CACHE": str(tmp_path / "cache")}
    env.pop("PYTHONPATH", None)

    def run(*argv):
        p = subprocess.run([str(exe), *argv], cwd=work, capture_output=True, text=True, env=env, timeout=900)
        assert p.returncode == 0, (argv, p.stderr[-2000:])
        return p.stdout

    where = subprocess.run([str(py), "-c", "import pcckit.native.cbuild as c; print(c.c_runtime_dir())"],
                           cwd=work, capture_output=True, text=True, env=env, check=True).stdout.strip()
    assert where.startswith(str(venv)), where
    ik = json.loads(run("ik", "--position", "0.02632", "0.155354", "0.310723", "--quaternion", "0.963099",
                        "-0.102805", "0.247018", "-0.029211", "--backend", "c", "--json"))
    assert ik["converged"] and ik["solver"] == "lm (C double)" and ik["position_error"] < 1e-9
    # the shipped robot hangs: its IMUs read a roll near pi
    fk = json.loads(run("fk", "--imu", "3.1", "0.05", "-3.1", "0.2", "3.0", "0.1", "--backend", "c", "--json"))
    assert fk["converged"] and fk["residual"] < 1e-12
    out = work / "gen"
    run("generate", "--out", str(out))
    assert (out / "pcc_model.h").exists() and (out / "pcckit-manifest.json").exists()
    sim = json.loads(run("simulate", "--scenario", "circle", "--duration", "0.2", "--json"))
    assert sim["rms_tip_error"] < 0.01 and sim["ik_failures"] == 0
