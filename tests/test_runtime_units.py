"""The C runtime's units (runtime/src/pcc_<unit>.c, one internal header): pcckit.c compiles them as
one translation unit; each also compiles on its own, with gcc and clang under -Werror, and a
program linked from the separate units prints what the one-unit build prints."""

import re
import shutil
import subprocess
from pathlib import Path

import pytest

from pcckit.native.cbuild import CFLAGS, SOLVER_UNITS

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "runtime" / "src"
GEN = ROOT / "generated" / "hku-triple"
COMPILERS = [cc for cc in ("gcc", "clang") if shutil.which(cc)]


def test_pcckit_c_includes_every_unit_once_in_order():
    included = re.findall(r'^#include "pcc_(\w+)\.c"', (SRC / "pcckit.c").read_text(), re.M)
    assert tuple(included) == SOLVER_UNITS
    on_disk = {p.stem[len("pcc_"):] for p in SRC.glob("pcc_*.c")} - {"control", "statics", "rod_est"}  # the statics library's
    assert on_disk == set(SOLVER_UNITS)


def _flags(precision, lanes):
    defs = ["-DPCC_WITH_OSQP=0", f"-DPCC_WITH_LANES={lanes}"] + (["-DPCC_FLOAT"] if precision == "float" else [])
    return [*CFLAGS, *defs, "-I", str(ROOT / "runtime" / "include"), "-I", str(GEN)]


def _program(cc, tmp, precision, lanes, units):
    """The runtime's example program, its solver built from ``units`` (compiled one by one)."""
    flags = _flags(precision, lanes)
    objs = []
    extra = [GEN / f"pcc_lanes_{precision}.c"] if lanes else []
    for src in [*units, SRC / "pcc_control.c", GEN / f"pcc_functions_{precision}.c", *extra,
                ROOT / "runtime" / "examples" / "example.c"]:
        obj = tmp / f"{src.stem}.o"
        proc = subprocess.run([cc, *flags, "-c", str(src), "-o", str(obj)], capture_output=True, text=True)
        assert proc.returncode == 0, f"{cc} {src.name}: {proc.stderr[-3000:]}"
        objs.append(str(obj))
    exe = tmp / "example"
    subprocess.run([cc, *objs, "-o", str(exe), "-lm"], check=True)
    return subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout


@pytest.mark.parametrize("cc", COMPILERS)
@pytest.mark.parametrize("precision, lanes", [("double", 1), ("float", 0)])
def test_separate_units_build_the_same_program(tmp_path, cc, precision, lanes):
    (tmp_path / "one").mkdir()
    (tmp_path / "units").mkdir()
    one = _program(cc, tmp_path / "one", precision, lanes, [SRC / "pcckit.c"])
    units = _program(cc, tmp_path / "units", precision, lanes, [SRC / f"pcc_{u}.c" for u in SOLVER_UNITS])
    assert "IK status 0" in one and "FK status 0" in one
    assert units == one
