"""Calibrating the tendon routing from encoders on data the project's own plants record
(`pcckit collect`): the encoders read the path minus the tendon's stretch, so the encoder model
has a zero per tendon and, with logged tensions, the stretch; slack tendons are left out. A fit
that does not explain the data, or that IPOPT only reached at an acceptable level, is not
converged: exit 1, no model file."""

import json
import subprocess
import sys

import pytest

from pcckit.cli import main
from pcckit.model import load_model

PARAMS = "lengths,imu_mounting,tracker,tendons"


def run(*args):
    return subprocess.run([sys.executable, "-m", "pcckit.cli", *args], capture_output=True, text=True)


def _collect(tmp_path_factory, plant: str, poses: int):
    """`pcckit collect` poses from the plant, as a user records them."""
    path = tmp_path_factory.mktemp("enc") / f"{plant}.jsonl"
    res = run("collect", "--out", str(path), "--poses", str(poses), "--plant", plant, "--json")
    assert res.returncode == 0, res.stderr
    return path


@pytest.fixture(scope="module")
def pcc_data(tmp_path_factory):
    return _collect(tmp_path_factory, "pcc", 200)


def _report(path, tmp_path, *extra):
    out = tmp_path / "calibrated.toml"
    res = run("calibrate", "--data", str(path), "--params", PARAMS, "--out", str(out), "--json", *extra)
    return res, json.loads(res.stdout), out


def test_pitch_radii_from_the_pcc_plant_within_three_standard_errors(pcc_data, tmp_path):
    model = load_model("hku-triple")  # the plant's robot: the true radii are the model file's 12 mm
    res, rep, out = _report(pcc_data, tmp_path)
    assert res.returncode == 0 and rep["converged"] and rep["status"] == "Solve_Succeeded", rep["warnings"]
    assert rep["noise_ratio"] < 1.5 and rep["residuals"]["after"]["imu_rms"] < 2e-3
    p = {q["name"]: q for q in rep["parameters"]}
    for i, sec in enumerate(model.sections):
        r = p[f"pitch_radius_{i + 1}"]
        assert abs(r["estimate"] - sec.pitch_radius) < 3 * r["std_error"], r
        L = p[f"length_{i + 1}"]
        assert abs(L["estimate"] - sec.length) < 3 * L["std_error"], L
    assert out.exists() and load_model(out).sections[0].pitch_radius == pytest.approx(p["pitch_radius_1"]["estimate"])


def test_without_logged_tensions_the_stretch_is_unmodelled_and_not_converged(pcc_data, tmp_path):
    stripped = tmp_path / "no_tensions.jsonl"
    with open(pcc_data) as f, open(stripped, "w") as g:
        for line in f:
            obj = json.loads(line)
            obj.pop("tensions")
            g.write(json.dumps(obj) + "\n")
    res, rep, out = _report(stripped, tmp_path)
    assert res.returncode == 1 and not rep["converged"] and rep["noise_ratio"] > 3 and rep["out"] is None
    assert any("sensor noise" in w for w in rep["warnings"]) and not out.exists()


@pytest.fixture(scope="module")
def disks_data(tmp_path_factory):
    return _collect(tmp_path_factory, "disks", 100)


def test_rod_plant_data_the_pcc_model_cannot_explain_is_not_converged(disks_data, tmp_path):
    """On the rod plant the hanging robot's shapes are not PCC (gravity, discrete disks): the fit is
    far from the noise (IMU residuals of about 20 mrad), reported as such, and no file is written."""
    res, rep, out = _report(disks_data, tmp_path)
    assert res.returncode == 1 and not rep["converged"] and rep["noise_ratio"] > 3 and not out.exists()


#: a nominal model whose pitch radii are off the rod plant's (the shipped robot's 12 mm)
WRONG_RADII = (0.0124, 0.0117, 0.01225)


def _nominal_with_wrong_radii(tmp_path):
    import tomlkit

    from pcckit.model.robot import shipped_model_path

    doc = tomlkit.parse(shipped_model_path("hku-triple").read_text())
    for sec, r in zip(doc["sections"], WRONG_RADII):
        sec["pitch_radius"] = r
    path = tmp_path / "nominal.toml"
    path.write_text(tomlkit.dumps(doc))
    return path


def test_pitch_radii_from_the_rod_plant_within_three_standard_errors(disks_data, tmp_path):
    """--shape disks: every sample's shape is the rod's equilibrium under its logged tensions, so the
    encoders, IMUs and tracker are explained to their noise and the routing comes out at the rod
    plant's, from a nominal model 0.25 to 0.4 mm off it."""
    true = load_model("hku-triple")
    nominal = _nominal_with_wrong_radii(tmp_path)
    out = tmp_path / "calibrated.toml"
    res = run("calibrate", "--model", str(nominal), "--data", str(disks_data), "--shape", "disks", "--params",
              "imu_mounting,tracker,tendons", "--out", str(out), "--json")
    rep = json.loads(res.stdout)
    assert res.returncode == 0 and rep["converged"] and rep["shape"] == "disks", (rep["warnings"], res.stderr)
    assert rep["noise_ratio"] < 1.5 and rep["residuals"]["after"]["imu_rms"] < 2e-3
    assert rep["residuals"]["after"]["encoder_rms"] < 2 * true.plant.encoder_noise
    p = {q["name"]: q for q in rep["parameters"]}
    for i, sec in enumerate(true.sections):
        r = p[f"pitch_radius_{i + 1}"]
        assert abs(r["estimate"] - sec.pitch_radius) < 3 * r["std_error"], r
        assert abs(r["nominal"] - sec.pitch_radius) > 100 * r["std_error"], r  # it had to move
    for j in range(true.n_tendons):  # every tendon's own angle (the plant's are the model file's)
        a = p[f"tendon_angle_offset_{j + 1}"]
        assert abs(a["estimate"]) < 3 * a["std_error"], a
    assert out.exists() and load_model(out).sections[1].pitch_radius == pytest.approx(p["pitch_radius_2"]["estimate"])


def test_the_rod_shape_needs_tensions_and_mechanics(disks_data, tmp_path):
    stripped = tmp_path / "no_tensions.jsonl"
    lines = disks_data.read_text().splitlines()
    obj = json.loads(lines[3])
    obj.pop("tensions")
    stripped.write_text("\n".join(lines[:3] + [json.dumps(obj)] + lines[4:]) + "\n")
    import tomlkit

    from pcckit.model.robot import shipped_model_path

    doc = tomlkit.parse(shipped_model_path("hku-triple").read_text())
    del doc["mechanics"]
    bare = tmp_path / "no_mechanics.toml"
    bare.write_text(tomlkit.dumps(doc))
    cases = [
        (("--data", str(stripped), "--params", "tendons"), "sample 4 has no tensions"),
        (("--data", str(disks_data), "--params", "tendons,mechanics", "--shape", "pcc"),
         "--params mechanics (the tendons' stiffness and the tip mass) needs the rod's statics"),
        (("--data", str(disks_data), "--params", "tendons", "--loss", "huber"), "--loss l2 only"),
        (("--data", str(disks_data), "--params", "tendons", "--model", str(bare)), "has no [mechanics] table"),
        (("--data", str(disks_data), "--params", "tendons", "--shape", "rod"), "unknown shape 'rod'"),
    ]
    for args, message in cases:
        res = run("calibrate", "--shape", "disks", *args)
        assert res.returncode == 2 and message in res.stderr and len(res.stderr.strip().splitlines()) == 1, res.stderr


def test_an_acceptable_level_is_not_converged(pcc_data, tmp_path, monkeypatch, capsys):
    from pcckit.calibration.pcc import Calibration

    real = Calibration.solve

    def acceptable(self, *a, **kw):
        out = real(self, *a, **kw)
        out.status = "Solved_To_Acceptable_Level"
        return out

    monkeypatch.setattr(Calibration, "solve", acceptable)
    out = tmp_path / "calibrated.toml"
    assert main(["calibrate", "--data", str(pcc_data), "--params", PARAMS, "--out", str(out), "--json"]) == 1
    rep = json.loads(capsys.readouterr().out)
    assert not rep["converged"] and rep["out"] is None and not out.exists()
    assert any("Solved_To_Acceptable_Level" in w for w in rep["warnings"])


def test_tensions_need_encoders_and_must_be_tensions(tmp_path):
    path = tmp_path / "bad.jsonl"
    path.write_text(json.dumps({"imu": [[3.1, 0], [3.1, 0], [3.1, 0]], "tensions": [1] * 9}) + "\n")
    res = run("calibrate", "--data", str(path))
    assert res.returncode == 2 and "'tensions' need 'tendon_lengths'" in res.stderr
    path.write_text(json.dumps({"imu": [[3.1, 0], [3.1, 0], [3.1, 0]], "tendon_lengths": [0.12] * 9,
                                "tensions": [-1] + [1] * 8}) + "\n")
    res = run("calibrate", "--data", str(path))
    assert res.returncode == 2 and "'tensions' must lie in" in res.stderr


def test_no_equilibrium_under_the_logged_tensions_is_not_converged(disks_data, tmp_path):
    """Tensions no rod of the model's mechanics can hold in equilibrium from its start: the samples
    are named, exit 1, no file."""
    path = tmp_path / "absurd.jsonl"
    lines = [json.loads(line) for line in disks_data.read_text().splitlines()[:6]]
    for obj in lines[:2]:
        obj["tensions"] = [t * 2e4 for t in obj["tensions"]]
    path.write_text("".join(json.dumps(obj) + "\n" for obj in lines))
    out = tmp_path / "calibrated.toml"
    res = run("calibrate", "--data", str(path), "--shape", "disks", "--params", "tendons", "--out", str(out), "--json")
    rep = json.loads(res.stdout)
    assert res.returncode == 1 and not rep["converged"] and rep["status"] == "Statics_Failed" and not out.exists()
    assert any("no equilibrium" in w and "2 of 6 samples" in w for w in rep["warnings"]), rep["warnings"][1:]


def test_a_mismatched_robots_lengths_stiffness_and_tip_mass_from_the_rod_plant(tmp_path_factory, tmp_path):
    """`pcckit collect --plant disks --mismatch`: a robot whose sections' lengths, routing (every
    tendon's angle), IMU mountings, tendons' stiffness and slack and tip mass are all off its model
    file's; --shape disks with every group explains its data to the noise and finds its tendons'
    stiffness, its tip mass and its section lengths, each far from the model file's value."""
    from pcckit.sim.rod_plant import Mismatch, mismatched

    true, _ = mismatched(load_model("hku-triple"), Mismatch())  # the robot collect --mismatch holds
    data = tmp_path_factory.mktemp("mis") / "mismatched.jsonl"
    res = run("collect", "--out", str(data), "--poses", "100", "--plant", "disks", "--mismatch", "--json")
    assert res.returncode == 0, res.stderr
    assert len(data.read_text().splitlines()) == 100  # every pose held (the robot homed at its pretension)
    out = tmp_path / "calibrated.toml"
    res = run("calibrate", "--data", str(data), "--shape", "disks", "--params",
              "lengths,imu_mounting,tracker,tendons,mechanics", "--out", str(out), "--json")
    rep = json.loads(res.stdout)
    assert res.returncode == 0 and rep["converged"], (rep["warnings"], res.stderr)
    assert rep["noise_ratio"] < 1.5
    p = {q["name"]: q for q in rep["parameters"]}
    for name, value in (("tendon_stiffness", true.plant.tendon_stiffness), ("tip_mass", true.mechanics.tip_mass)):
        assert abs(p[name]["estimate"] - value) < 4 * p[name]["std_error"], p[name]
        assert abs(p[name]["nominal"] - value) > 4 * p[name]["std_error"], p[name]  # it had to move
    for i, sec in enumerate(true.sections):  # mismatched by up to 2 % (2.4 mm); found to 0.1 mm
        L = p[f"length_{i + 1}"]
        assert abs(L["estimate"] - sec.length) < LENGTH_TOL, (L, sec.length)
    m = load_model(out)
    assert m.plant.tendon_stiffness == pytest.approx(p["tendon_stiffness"]["estimate"])
    assert m.mechanics.tip_mass == pytest.approx(p["tip_mass"]["estimate"])
    assert m.sections[2].length == pytest.approx(p["length_3"]["estimate"])


#: the section lengths' tolerance (m) on a mismatched robot: the encoders' zeros and the lengths
#: are nearly one direction (a length moves every tendon through its section alike), so one
#: encoder zero per such direction is held at its nominal value, the pretension's stretch; the
#: robot's own zero differs from it by its tendon's slack error (up to a quarter of 0.2 mm), which
#: moves the lengths (measured up to 0.05 mm over bench_rod_estimation.py's 20 seeds, 0.04 mm here)
LENGTH_TOL = 0.1e-3
