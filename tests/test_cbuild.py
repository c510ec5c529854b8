"""CMake build of the C runtime (static, shared, example) and a sanitizer run of the C solvers."""

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from pcckit.geometry import to_bending

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.skipif(shutil.which("cmake") is None, reason="cmake not installed")


def cmake_build(tmp_path, *options):
    b = tmp_path / "build"
    subprocess.run(["cmake", "-S", str(ROOT / "runtime"), "-B", str(b), *options], check=True, capture_output=True)
    proc = subprocess.run(["cmake", "--build", str(b), "-j2"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return b


@pytest.mark.parametrize("float_", ["OFF", "ON"])
def test_cmake_static_shared_example(tmp_path, float_):
    b = cmake_build(tmp_path, f"-DPCC_FLOAT={float_}")
    prec = "float" if float_ == "ON" else "double"
    assert (b / f"libpcckit_{prec}.a").exists() and (b / f"libpcckit_{prec}.so").exists()
    out = subprocess.run([str(b / "pcckit_example")], capture_output=True, text=True, check=True).stdout
    assert "IK status 0" in out and "FK status 0" in out


def test_sanitizers_on_solvers(tmp_path, fns):
    """Address + undefined-behaviour sanitizers over IK/FK on random, straight and unreachable inputs."""
    b = cmake_build(tmp_path, "-DPCC_SANITIZE=ON", "-DCMAKE_BUILD_TYPE=Debug")
    rng = np.random.default_rng(4)
    rows = []
    for k in range(40):
        a = np.pi / 2 * rng.uniform(0, 1, 3) if k else np.zeros(3)
        u = to_bending(np.column_stack([a, rng.uniform(-np.pi, np.pi, 3)]))
        p, R = fns.tip_pose(u)
        rp = np.asarray(fns.imu_roll_pitch(u)).ravel()
        rows.append(np.concatenate([np.asarray(p).ravel(), np.asarray(R).ravel(order="F"), rp]))
    rows.append(np.concatenate([[0, 0, 1.0], np.eye(3).ravel(), np.zeros(6)]))  # unreachable: straight is nearest
    rows.append(np.concatenate([[np.nan, 0, 0.3], np.eye(3).ravel(), [np.inf] + [0] * 5]))  # invalid
    data = f"{len(rows)}\n" + "\n".join(" ".join(repr(float(x)) for x in r) for r in rows) + "\n"
    proc = subprocess.run([str(b / "pcckit_bench")], input=data, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "runtime error" not in proc.stderr and "AddressSanitizer" not in proc.stderr
    status = [int(line.split()[0]) for line in proc.stdout.splitlines()]
    assert status[:40] == [0] * 40 and status[40] == 2 and status[41] == -1  # PCC_NEAREST, PCC_ERR_INPUT


@pytest.mark.skipif(shutil.which("clang") is None, reason="clang not installed")
def test_libfuzzer_solvers_briefly(tmp_path):
    """Arbitrary bytes into the C IK/FK entry points under ASan/UBSan, built with the lanes (a
    solve's later restarts run in them): no crash, no NaN output."""
    gen = ROOT / "generated" / "hku-triple"
    exe = tmp_path / "fuzz"
    build = subprocess.run(
        ["clang", "-O1", "-g", "-fsanitize=fuzzer,address,undefined", "-fno-sanitize-recover=all",
         "-DPCC_WITH_LANES=1", "-I", str(ROOT / "runtime" / "include"), "-I", str(gen),
         str(ROOT / "runtime" / "fuzz" / "fuzz_solvers.c"), str(ROOT / "runtime" / "src" / "pcckit.c"),
         str(gen / "pcc_functions_double.c"), str(gen / "pcc_lanes_double.c"), "-lm", "-o", str(exe)],
        capture_output=True, text=True)
    if build.returncode and "fuzzer" in build.stderr and "cannot find" in build.stderr:
        pytest.skip("clang has no libFuzzer runtime")
    assert build.returncode == 0, build.stderr[-3000:]
    proc = subprocess.run([str(exe), "-max_total_time=10", "-seed=1", f"-artifact_prefix={tmp_path}/"],
                          capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "Done" in proc.stderr


@pytest.mark.skipif(shutil.which("clang") is None, reason="clang not installed")
def test_libfuzzer_controllers_briefly(tmp_path):
    """Arbitrary bytes into the PID cascade and the OSQP QP under ASan/UBSan: no crash, no NaN,
    QP commands within the velocity limit."""
    gen = ROOT / "generated" / "hku-triple"
    qp_src = sorted((gen / "qp" / "src").glob("*.c")) + [gen / "qp_double" / "pccqp_workspace.c"]
    inc = ["-I", str(gen / "qp_double"), "-I", str(gen / "qp" / "inc" / "public"), "-I", str(gen / "qp" / "inc" / "private")]
    exe = tmp_path / "fuzz_control"
    build = subprocess.run(
        ["clang", "-O1", "-g", "-w", "-fsanitize=fuzzer,address,undefined", "-fno-sanitize-recover=all",
         "-I", str(ROOT / "runtime" / "include"), "-I", str(gen), *inc,
         str(ROOT / "runtime" / "fuzz" / "fuzz_control.c"), str(ROOT / "runtime" / "src" / "pcckit.c"),
         str(ROOT / "runtime" / "src" / "pcc_control.c"), str(gen / "pcc_functions_double.c"), *map(str, qp_src),
         "-lm", "-o", str(exe)],
        capture_output=True, text=True)
    if build.returncode and "fuzzer" in build.stderr and "cannot find" in build.stderr:
        pytest.skip("clang has no libFuzzer runtime")
    assert build.returncode == 0, build.stderr[-3000:]
    proc = subprocess.run([str(exe), "-max_total_time=10", "-seed=1", f"-artifact_prefix={tmp_path}/"],
                          capture_output=True, text=True, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "Done" in proc.stderr
