"""pcckit calibrate, collect and simulate --log end to end: the data format, bad data refused before
the solve (exit 2, the line named), the report, and the calibrated model file loaded back."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest
import tomllib

from pcckit.calibration.calibrate import read_samples
from pcckit.sim.simulate import APPROACH_TIME
from pcckit.model import load_model
from pcckit.geometry.rotations import quaternion_to_rotation
from pcckit.model.robot import shipped_model_path

from test_calibration import synthetic


def run(*args):
    return subprocess.run([sys.executable, "-m", "pcckit.cli", *args], capture_output=True, text=True)


def write_lines(path, samples, keys=("imu", "tip_position")):
    with open(path, "w") as f:
        for s in samples:
            obj = {"imu": s.imu.tolist()}
            if "tip_position" in keys and s.tip_position is not None:
                obj["tip_position"] = s.tip_position.tolist()
            if "tendon_lengths" in keys and s.tendon_lengths is not None:
                obj["tendon_lengths"] = s.tendon_lengths.tolist()
            f.write(json.dumps(obj) + "\n")


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    model = load_model("hku-triple")
    samples, _, truth = synthetic(model, seed=11, count=150, yaw_1=0.0)
    path = tmp_path_factory.mktemp("cal") / "samples.jsonl"
    write_lines(path, samples)
    return path, truth


def test_calibrate_writes_a_model_that_loads_back(data, tmp_path):
    path, truth = data
    out = tmp_path / "calibrated.toml"
    res = run("calibrate", "--data", str(path), "--out", str(out), "--json")
    assert res.returncode == 0, res.stderr
    report = json.loads(res.stdout)
    assert report["converged"] and report["out"] == str(out) and report["samples"] == 150
    params = {p["name"]: p for p in report["parameters"]}
    assert params["imu_1_yaw"]["held"] and params["imu_1_yaw"]["std_error"] is None
    assert any("tracker_rotation_z" in d for d in report["identifiability"]["unidentifiable"])
    for i in range(3):  # within 4 standard errors of the truth
        p = params[f"length_{i + 1}"]
        assert abs(p["estimate"] - truth[i]) < 4 * p["std_error"]
    assert report["residuals"]["after"]["tip_rms"] < 2e-4 < report["residuals"]["before"]["tip_rms"]
    assert report["fk_tip_error"]["after"]["rms"] < 0.2 * report["fk_tip_error"]["before"]["rms"]
    # the file: calibrated values in, every other key and the comments kept
    model = load_model(out)
    for i, s in enumerate(model.sections):
        assert s.length == params[f"length_{i + 1}"]["estimate"]
        assert s.imu_mounting_rpy == tuple(params[f"imu_{i + 1}_{a}"]["estimate"] for a in ("roll", "pitch", "yaw"))
    assert model.tracker.position == tuple(params[f"tracker_{a}"]["estimate"] for a in "xyz")
    assert np.allclose(model.tracker.quaternion, report["tracker_quaternion"])
    nominal = load_model("hku-triple")
    assert model.plant == nominal.plant and model.control == nominal.control and model.mechanics == nominal.mechanics
    assert [s.tendon_angles_deg for s in model.sections] == [s.tendon_angles_deg for s in nominal.sections]
    text = out.read_text()
    assert "# Rod statics (pcckit statics" in text and text.startswith("# calibrated by pcckit calibrate")
    raw = tomllib.loads(text)
    assert set(raw) == set(tomllib.loads(shipped_model_path().read_text())) | {"tracker"}


def test_calibrate_text_report(data):
    path, _ = data
    res = run("calibrate", "--data", str(path), "--params", "lengths,imu_mounting,tracker")
    assert res.returncode == 0, res.stderr
    for words in ("tip vs tracker, RMS [mm]", "std error", "held at nominal: imu_1_yaw",
                  "not determined by the data", "FK (IMUs alone) tip"):
        assert words in res.stdout


@pytest.mark.parametrize("line, words", [
    ('{"imu": [[0.1, 0.2], [0.1, 0.2]]}', "3 [roll, pitch] pairs"),
    ('{"imu": [[0.1, 0.2], [0.1, 0.2], [0.1, NaN]]}', "invalid JSON"),
    ('{"imu": [[0.1, 0.2], [0.1, 0.2], [0.1, 1e999]]}', "infinity"),
    ('{"imu": [[0.1, 0.2], [0.1, 0.2], [0.1, 0.2]], "tip": [0, 0, 0]}', "unknown key 'tip'"),
    ('{"tip_position": [0, 0, 0.3]}', "missing key 'imu'"),
    ('{"imu": [[0.1, 0.2], [0.1, 0.2], [0.1, 0.2]], "tip_position": [0, 0]}', "'tip_position' must be a list of 3"),
    ('{"imu": [[0.1, 0.2], [0.1, 0.2], [0.1, 0.2]], "tendon_lengths": [0.1]}', "'tendon_lengths' must be a list of 9"),
    ('{"imu": [[0.1, 0.2], [0.1, 0.2], [0.1, 7.0]]}', "[-pi, pi]"),
    ('[1, 2]', "expected a JSON object"),
])
def test_bad_data_lines_are_named(data, tmp_path, line, words):
    path, _ = data
    bad = tmp_path / "bad.jsonl"
    lines = path.read_text().splitlines()
    bad.write_text("\n".join(lines[:4] + [line] + lines[4:]) + "\n")
    out = tmp_path / "never.toml"
    res = run("calibrate", "--data", str(bad), "--out", str(out))
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert "line 5" in res.stderr and words in res.stderr, res.stderr
    assert not out.exists()


def test_insufficient_data_is_refused(tmp_path):
    model = load_model("hku-triple")
    samples, _, _ = synthetic(model, seed=2, count=30)
    imu_only = tmp_path / "imu.jsonl"
    write_lines(imu_only, samples, keys=("imu",))
    res = run("calibrate", "--data", str(imu_only))
    assert res.returncode == 2 and "needs samples with tip_position" in res.stderr
    res = run("calibrate", "--data", str(imu_only), "--params", "tendons")
    assert res.returncode == 2 and "needs samples with tendon_lengths" in res.stderr
    few = tmp_path / "few.jsonl"
    write_lines(few, samples[:5])
    res = run("calibrate", "--data", str(few))
    assert res.returncode == 2 and "record at least 12 tracked poses" in res.stderr
    res = run("calibrate", "--data", str(few), "--params", "lengths,stiffness")
    assert res.returncode == 2 and "unknown parameter group 'stiffness'" in res.stderr
    res = run("calibrate", "--data", str(tmp_path / "missing.jsonl"))
    assert res.returncode == 2 and "cannot read" in res.stderr


def test_out_may_not_overwrite_the_nominal_model(data, tmp_path):
    path, _ = data
    nominal = tmp_path / "robot.toml"
    text = shipped_model_path().read_text()
    nominal.write_text(text)
    res = run("calibrate", "--model", str(nominal), "--data", str(path), "--out", str(nominal))
    assert res.returncode == 2 and "is the model file" in res.stderr and "destroy the input" in res.stderr
    assert nominal.read_text() == text


def test_collect_on_the_pcc_plant_recovers_its_tracker(tmp_path):
    """collect holds poses on the PCC plant (the model itself) seen by a tracker placed as the
    [plant] table says; calibrate finds that frame and keeps the true lengths."""
    text = shipped_model_path().read_text().replace(
        "[plant]\n", "[plant]\ntracker_position = [0.03, -0.02, 0.45]\n"
                     "tracker_quaternion = [0.9961946980917455, 0.0, 0.0, 0.08715574274765817]\n", 1)
    model_path = tmp_path / "robot.toml"
    model_path.write_text(text)
    samples = tmp_path / "samples.jsonl"
    res = run("collect", "--model", str(model_path), "--out", str(samples), "--poses", "150", "--json")
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout)["samples"] == 150
    model = load_model(model_path)
    lines = read_samples(model, samples)
    assert len(lines) == 150 and all(s.tendon_lengths is not None and s.tip_position is not None for s in lines)
    res = run("calibrate", "--model", str(model_path), "--data", str(samples), "--json")
    assert res.returncode == 0, res.stderr
    report = json.loads(res.stdout)
    p = {q["name"]: q for q in report["parameters"]}
    for a, v in zip("xyz", (0.03, -0.02, 0.45)):
        assert abs(p[f"tracker_{a}"]["estimate"] - v) < 5 * p[f"tracker_{a}"]["std_error"] + 2e-4
    for i in range(3):
        assert abs(p[f"length_{i + 1}"]["estimate"] - 0.12) < 5 * p[f"length_{i + 1}"]["std_error"] + 2e-4
    # the tracker's yaw (20 deg... here 10 deg about z) up to the base-z gauge: its x, y tilt is zero
    R = quaternion_to_rotation(report["tracker_quaternion"])
    assert abs(math.degrees(math.atan2(R[1, 0], R[0, 0])) - 10.0) < 1.0
    assert np.abs(R[2, :2]).max() < 2e-3


def test_simulate_log_writes_samples(tmp_path):
    log = tmp_path / "run.jsonl"
    res = run("simulate", "--scenario", "circle3d", "--duration", "1", "--log", str(log), "--log-every", "0.05",
              "--json")
    assert res.returncode == 0, res.stderr
    metrics = json.loads(res.stdout)
    samples = read_samples(load_model(), log)
    assert len(samples) == metrics["log_samples"]
    steps = round((metrics["duration_s"] + APPROACH_TIME) / 0.001)  # scored time plus the approach
    assert abs(len(samples) - steps // 50) <= 1
    res = run("simulate", "--scenario", "circle3d", "--duration", "1", "--log", str(tmp_path / "x.csv"))
    assert res.returncode == 2 and "--log" in res.stderr


def test_a_model_that_does_not_fit_is_reported(data, tmp_path):
    """Data the model cannot explain to the sensors' noise (a fifth of the tracked positions 5 mm
    off) is not converged: a warning naming the residuals' size, exit 1, no file; clean data gets
    none."""
    path, _ = data
    clean = json.loads(run("calibrate", "--data", str(path), "--json").stdout)
    assert clean["warnings"] == [] and 0.8 < clean["noise_ratio"] < 1.25
    model = load_model("hku-triple")
    samples, _, _ = synthetic(model, seed=12, count=150, yaw_1=0.0, outliers=0.2)
    bad = tmp_path / "outliers.jsonl"
    write_lines(bad, samples)
    out = tmp_path / "never.toml"
    res = run("calibrate", "--data", str(bad), "--out", str(out))
    assert res.returncode == 1 and "warning: the residuals are" in res.stdout and "--loss huber" in res.stdout
    assert "no model file written" in res.stdout and not out.exists()


def test_hold_keeps_named_parameters_at_nominal(data):
    path, truth = data
    res = run("calibrate", "--data", str(path), "--hold", "length_2,tracker_x", "--json")
    # the synthetic robot's length_2 and tracker_x are not the nominal ones: held there, the model
    # cannot explain the data to the noise, so the fit is not converged (the report still shows it)
    assert res.returncode == 1, res.stderr
    report = json.loads(res.stdout)
    assert not report["converged"] and report["noise_ratio"] > 3 and report["out"] is None
    p = {q["name"]: q for q in report["parameters"]}
    assert p["length_2"]["held"] and p["length_2"]["estimate"] == 0.12 and p["length_2"]["std_error"] is None
    assert p["tracker_x"]["held"] and p["tracker_x"]["estimate"] == 0.0
    assert {"length_2", "tracker_x", "imu_1_yaw"} == set(report["identifiability"]["held"])
    assert not p["length_1"]["held"] and p["length_1"]["std_error"] > 0
    res = run("calibrate", "--data", str(path), "--hold", "pitch_radius_1")
    assert res.returncode == 2 and "--hold: 'pitch_radius_1' is not a parameter" in res.stderr
