"""IMU mounting (`imu_mounting_rpy`) and the [tracker] table, honoured by FK on both backends, the
controllers' attitude space, the simulated IMUs and the generated C; checked against rotations
built independently with scipy."""

import dataclasses
import re
import shutil
import json
import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pcckit.native.clib import load
from pcckit.solvers.fk import solve_fk
from pcckit.geometry import to_bending
from pcckit.model import ModelError, load_model, parse_model
from pcckit.symbolic import model_functions

from conftest import arr

SECTION = {"length": 0.1, "pitch_radius": 0.01, "tendon_angles_deg": [0, 120, 240], "max_bending": 1.5}
MOUNTS = [[0.03, -0.02, 0.4], [-0.05, 0.04, -1.1], [0.02, 0.01, 2.5]]


def mounted_sections():
    """hku-triple's sections (so the Fig. 9 circle is in reach) with the IMUs mounted as MOUNTS."""
    return [{"length": 0.12, "pitch_radius": 0.012, "tendon_angles_deg": [a, a + 120, a + 240], "max_bending": 1.5,
             "imu_mounting_rpy": m} for a, m in zip((0, 40, 80), MOUNTS)]


def mounted_model():
    return parse_model({"name": "mounted", "sections": mounted_sections()})


def readings(model, u):
    """(roll, pitch) of R_disk Rz(yaw) Ry(pitch) Rx(roll), the rotation composed by scipy."""
    R = arr(model_functions(model).disk_poses(u)[1])
    out = []
    for i, (r, p, y) in enumerate(MOUNTS):
        Ri = R[:, 3 * i:3 * i + 3] @ Rotation.from_euler("ZYX", [y, p, r]).as_matrix()
        g = Ri[2]
        out += [np.arctan2(g[1], g[2]), np.arctan2(-g[0], np.hypot(g[1], g[2]))]
    return np.array(out)


def test_mounting_parses_and_joins_the_hash_only_when_not_straight():
    plain = parse_model({"name": "m", "sections": [SECTION] * 3})
    zero = parse_model({"name": "m", "sections": [{**SECTION, "imu_mounting_rpy": [0, 0, 0]}] * 3})
    assert plain.content_sha256 == zero.content_sha256 and not zero.has_imu_mounting
    model = mounted_model()
    assert model.has_imu_mounting and model.content_sha256 != plain.content_sha256
    M = np.array(model.imu_mountings[1]).reshape(3, 3)
    assert np.allclose(M, Rotation.from_euler("ZYX", MOUNTS[1][::-1]).as_matrix(), atol=1e-15)


@pytest.mark.parametrize("value, words", [
    ([0, 0], "3 finite numbers"), ("x", "3 finite numbers"), ([0, 0, float("nan")], "finite"),
    ([0, 4.0, 0], "[-pi, pi]"),
])
def test_bad_mounting_is_refused_by_key(value, words):
    with pytest.raises(ModelError) as exc:
        parse_model({"name": "m", "sections": [{**SECTION, "imu_mounting_rpy": value}]})
    assert "sections[0].imu_mounting_rpy" in str(exc.value) and words in str(exc.value)


def test_tracker_table_parses_and_stays_out_of_the_hash():
    plain = parse_model({"name": "m", "sections": [SECTION] * 2})
    q = Rotation.from_euler("z", 0.3).as_quat(scalar_first=True).tolist()
    t = parse_model({"name": "m", "sections": [SECTION] * 2, "tracker": {"position": [0.1, 0.2, 0.3], "quaternion": q}})
    assert t.tracker.position == (0.1, 0.2, 0.3) and np.allclose(t.tracker.quaternion, q)
    assert t.content_sha256 == plain.content_sha256
    for bad, words in [({"quaternion": [1, 0, 0, 0.5]}, "unit quaternion"), ({"position": [1, 2]}, "3 finite"),
                       ({"scale": 1}, "unknown key 'scale'")]:
        with pytest.raises(ModelError, match="tracker") as exc:
            parse_model({"name": "m", "sections": [SECTION], "tracker": bad})
        assert words in str(exc.value)
    with pytest.raises(ModelError, match="plant.tracker_quaternion"):
        parse_model({"name": "m", "sections": [SECTION], "plant": {"tracker_quaternion": [0, 0, 0, 0]}})


def test_predicted_readings_include_the_mounting():
    model = mounted_model()
    u = to_bending([[0.5, 0.3], [0.8, -2.0], [0.3, 1.2]])
    assert np.allclose(arr(model_functions(model).imu_roll_pitch(u)).ravel(), readings(model, u), atol=1e-13)


@pytest.mark.parametrize("backend", ["python", "c"])
def test_fk_undoes_the_mounting(backend):
    """Readings of mounted IMUs give back the configuration; the model without the mounting
    does not."""
    model = mounted_model()
    rng = np.random.default_rng(3)
    for _ in range(10):
        u = to_bending(np.column_stack([rng.uniform(0.05, 1.4, 3), rng.uniform(-np.pi, np.pi, 3)]))
        sol = solve_fk(model, readings(model, u), backend=backend)
        assert sol.converged and np.abs(sol.u - u).max() < 1e-9
    plain = dataclasses.replace(model, sections=tuple(dataclasses.replace(s, imu_mounting_rpy=(0, 0, 0))
                                                      for s in model.sections))
    assert np.abs(solve_fk(plain, readings(model, u), backend=backend).u - u).max() > 1e-2


def test_float_c_fk_undoes_the_mounting():
    model = mounted_model()
    u = to_bending([[0.6, 0.2], [0.9, -1.0], [0.4, 2.2]])
    sol = load(model, "float").fk(readings(model, u)[None, :], "exact")
    assert np.abs(sol.u - u).max() < 5e-4


def test_generated_header_carries_the_mounting(tmp_path):
    from pcckit.codegen.generate import generate

    model = mounted_model()
    generate(model, tmp_path)
    header = (tmp_path / "pcc_model.h").read_text()
    assert "#define PCC_IMU_MOUNTED 1" in header
    line = next(x for x in header.splitlines() if x.startswith("#define PCC_IMU_MOUNTING "))
    values = [float(v.strip().strip("PCC_R()")) for v in line.split("{")[1].rstrip("}").split(",")]
    assert np.allclose(values, np.array(model.imu_mountings).ravel(), rtol=0, atol=1e-17)


def test_simulated_pid_tracking_with_mounted_imus(tmp_path):
    """The whole loop on the mounted model (its C library shared with the FK tests): the plant's
    IMUs read through their mounting (yaws up to 2.5 rad), FK and the PID attitude loop undo it, and
    the tip follows the Fig. 9 circle within 3 mm (1.4 mm when measured; the same robot mounted
    straight tracks to 1.2 mm), the FK estimate within 2 mm of the true tip."""
    text = "".join(f"[[sections]]\nlength = {s['length']}\npitch_radius = {s['pitch_radius']}\n"
                   f"tendon_angles_deg = {s['tendon_angles_deg']}\nmax_bending = 1.5\n"
                   f"imu_mounting_rpy = {s['imu_mounting_rpy']}\n" for s in mounted_sections())
    path = tmp_path / "mounted.toml"
    path.write_text('name = "mounted"\n' + text)
    assert load_model(path).content_sha256 == mounted_model().content_sha256
    out = subprocess.run([sys.executable, "-m", "pcckit.cli", "simulate", "--model", str(path),
                          "--scenario", "circle3d", "--controller", "pid", "--duration", "3", "--json"],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    assert report["rms_tip_error"] < 3e-3 and report["fk_rms_tip_error"] < 2e-3, report


def test_model_show_prints_mounting_and_tracker(tmp_path):
    text = "".join(f"[[sections]]\nlength = 0.1\npitch_radius = 0.01\ntendon_angles_deg = [0, 120, 240]\n"
                   f"max_bending = 1.5\nimu_mounting_rpy = {m}\n" for m in MOUNTS)
    path = tmp_path / "m.toml"
    path.write_text('name = "shown"\n' + text + "[tracker]\nposition = [0.1, 0.0, 0.4]\nquaternion = [1, 0, 0, 0]\n"
                    "[plant]\ntracker_position = [0.1, 0.0, 0.4]\n")
    out = subprocess.run([sys.executable, "-m", "pcckit.cli", "model", "show", "--model", str(path)],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "IMU mounting" in out.stdout and "22.9183" in out.stdout  # 0.4 rad
    assert "[tracker] position 0.1, 0, 0.4" in out.stdout and "tracker_position = [0.1, 0, 0.4]" in out.stdout
    js = json.loads(subprocess.run([sys.executable, "-m", "pcckit.cli", "model", "show", "--model", str(path),
                                    "--json"], capture_output=True, text=True).stdout)
    assert js["sections"][0]["imu_mounting_rpy"] == MOUNTS[0] and js["tracker"]["position"] == [0.1, 0.0, 0.4]


@pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None, reason="needs arm-none-eabi-gcc (scripts/firmware-test "
                                                                      "installs it)")
def test_mounted_model_builds_for_the_firmware_in_single_precision(tmp_path):
    """The firmware's flags on the mounted model's generated C: Cortex-M4F, float, -Wdouble-promotion
    -Werror, and no software double-precision helper in the object (the mounting path included)."""
    from pcckit.codegen.generate import generate
    from pcckit.native.clib import RUNTIME_INCLUDE, RUNTIME_SRC

    gen = tmp_path / "gen"
    generate(mounted_model(), gen, ("float",))
    assert "#define PCC_IMU_MOUNTED 1" in (gen / "pcc_model.h").read_text()
    flags = ["-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard", "-O3", "-std=c99", "-pedantic",
             "-Wall", "-Wextra", "-Werror", "-Wdouble-promotion", "-fno-math-errno", "-DPCC_FLOAT",
             "-DPCC_WITH_PAPER=0", "-I", str(RUNTIME_INCLUDE), "-I", str(gen)]
    obj = tmp_path / "pcckit.o"
    proc = subprocess.run(["arm-none-eabi-gcc", *flags, "-c", str(RUNTIME_SRC), "-o", str(obj)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    undefined = subprocess.run(["arm-none-eabi-nm", "-u", str(obj)], capture_output=True, text=True).stdout
    assert not re.search(r"__aeabi_(d\w+|f2d|d2f)\b", undefined), undefined
