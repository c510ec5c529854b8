"""The float32 solvers on a Cortex-M4F under QEMU agree with the PC (scripts/firmware-test)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SKIP = 77


@pytest.fixture(scope="module")
def firmware_run():
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "firmware-test"), "--vectors", "24"],
                          capture_output=True, text=True, timeout=1200)
    if proc.returncode == SKIP:
        pytest.skip(proc.stdout.strip().splitlines()[-1])
    return proc


def test_firmware_agrees_with_pc(firmware_run):
    assert firmware_run.returncode == 0, firmware_run.stdout[-3000:] + firmware_run.stderr[-3000:]
    result = json.loads(firmware_run.stdout.strip().splitlines()[-1])
    assert result["mismatches"] == 0 and result["double_helper_calls"] == 0
    for key in ("fk_instructions", "ik_instructions", "flash_bytes", "ram_bytes", "stack_bytes", "max_error_vs_pc"):
        assert result[key] > 0, key
    assert result["instructions_per_tick"] == pytest.approx(40.0)  # 25 MHz SysTick, 1 instruction/ns
    # the float32 exact QP controller on the recorded sequence agrees with the PC's double one
    assert 0 < result["qp_max_error_vs_pc_vmax"] <= 1e-5 and result["qp_step_instructions"] > 0


def test_firmware_test_reports_a_mismatch(tmp_path):
    """A firmware that computes wrong results must make the script fail (here: FK tolerance 0)."""
    script = (ROOT / "scripts" / "firmware-test").read_text()
    broken = script.replace("FK_TILT_TOL = 1e-5", "FK_TILT_TOL = 0.0", 1)
    assert broken != script
    path = tmp_path / "firmware-test"
    path.write_text(broken.replace('ROOT = Path(__file__).resolve().parents[1]', f'ROOT = Path({str(ROOT)!r})', 1))
    proc = subprocess.run([sys.executable, str(path), "--vectors", "6"], capture_output=True, text=True, timeout=1200)
    if proc.returncode == SKIP:
        pytest.skip("toolchain missing")
    assert proc.returncode == 1
    assert "MISMATCH FK vector" in proc.stdout
    assert json.loads(proc.stdout.strip().splitlines()[-1])["mismatches"] > 0
