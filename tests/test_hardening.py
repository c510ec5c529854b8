"""Hardening: no command destroys its own input, whatever name, symlink or hard link it goes by."""

import os
import shutil
import subprocess
import sys

import pytest

from pcckit.model.robot import shipped_model_path


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "pcckit.cli", *args], capture_output=True, text=True, cwd=cwd)


@pytest.fixture(scope="module")
def samples(tmp_path_factory):
    path = tmp_path_factory.mktemp("samples") / "samples.jsonl"
    assert run("collect", "--out", str(path), "--poses", "30", "--json").returncode == 0
    return path


def _unchanged(path, before):
    return path.read_bytes() == before


@pytest.mark.parametrize("how", ["copy", "symlink", "hardlink"])
def test_calibrate_never_writes_over_its_data(samples, tmp_path, how):
    data = tmp_path / "d.toml"
    if how == "copy":
        shutil.copyfile(samples, data)
        out = data
    else:
        shutil.copyfile(samples, data)
        out = tmp_path / "out.toml"
        (os.symlink if how == "symlink" else os.link)(data, out)
    before = data.read_bytes()
    res = run("calibrate", "--data", str(data), "--out", str(out))
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and "would destroy the input" in res.stderr
    assert _unchanged(data, before)


def test_calibrate_never_writes_over_its_model(samples, tmp_path):
    model = tmp_path / "robot.toml"
    shutil.copyfile(shipped_model_path("hku-triple"), model)
    link = tmp_path / "link.toml"
    os.symlink(model, link)
    before = model.read_bytes()
    for out in (model, link):
        res = run("calibrate", "--model", str(model), "--data", str(samples), "--out", str(out))
        assert res.returncode == 2 and "is the model file" in res.stderr
    assert _unchanged(model, before)


def test_collect_and_simulate_never_write_over_their_models(tmp_path):
    model = tmp_path / "robot.jsonl"  # a model file under an output's extension
    shutil.copyfile(shipped_model_path("hku-triple"), model)
    before = model.read_bytes()
    res = run("collect", "--model", str(model), "--out", str(model), "--poses", "2")
    assert res.returncode == 2 and "is the model file" in res.stderr
    res = run("simulate", "--model", str(model), "--scenario", "circle", "--duration", "0.01", "--log", str(model))
    assert res.returncode == 2 and "is the model file" in res.stderr
    plant = tmp_path / "plant.jsonl"
    shutil.copyfile(shipped_model_path("hku-triple"), plant)
    res = run("simulate", "--plant-model", str(plant), "--plant", "disks", "--scenario", "circle", "--duration", "0.01",
              "--log", str(plant))
    assert res.returncode == 2 and "--plant-model" in res.stderr
    assert _unchanged(model, before)


def _model_text(**over):
    sec = {"length": "0.12", "pitch_radius": "0.012", "tendon_angles_deg": "[0, 120, 240]", "max_bending": "1.5"}
    sec.update(over)
    return 'name = "limits"\n[[sections]]\n' + "".join(f"{k} = {v}\n" for k, v in sec.items())


@pytest.mark.parametrize("over, key", [
    ({"tendon_angles_deg": "[0, 0, 0]"}, "same angle"), ({"tendon_angles_deg": "[0, 360]"}, "same angle"),
    ({"tendon_angles_deg": "[0, 90]"}, "gap of 270"), ({"tendon_angles_deg": str(list(range(0, 360, 36)))}, "at most 8"),
    ({"length": "1e-9"}, "length"), ({"length": "1e6"}, "length"), ({"pitch_radius": "5"}, "pitch_radius")])
def test_model_limits_are_enforced_in_one_line(tmp_path, over, key):
    p = tmp_path / "m.toml"
    p.write_text(_model_text(**over))
    res = run("model", "show", "--model", str(p))
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and key in res.stderr, res.stderr


def test_too_many_sections_are_refused(tmp_path):
    p = tmp_path / "m.toml"
    sec = "[[sections]]\nlength = 0.1\npitch_radius = 0.01\ntendon_angles_deg = [0, 120, 240]\nmax_bending = 1.5\n"
    p.write_text('name = "long"\n' + sec * 9)
    res = run("ik", "--model", str(p), "--position", "0", "0", "0.5")
    assert res.returncode == 2 and "at most 8 sections" in res.stderr


def test_an_absent_mechanics_table_never_invalidates_a_model(tmp_path):
    """A pitch radius inside the default backbone radius (0.7 mm) is fine without [mechanics]: the
    default of a table the user did not write is not checked; with the table it is."""
    p = tmp_path / "thin.toml"
    p.write_text(_model_text(pitch_radius="0.0005"))
    res = run("ik", "--model", str(p), "--position", "0", "0", "0.12")
    assert res.returncode in (0, 3), res.stderr
    p.write_text(_model_text(pitch_radius="0.0005") + "[mechanics]\nbackbone_radius = 0.0007\n")
    res = run("model", "show", "--model", str(p))
    assert res.returncode == 2 and "backbone_radius" in res.stderr


def test_planar_sections_are_accepted(tmp_path):
    p = tmp_path / "planar.toml"
    p.write_text(_model_text(tendon_angles_deg="[0, 180]"))
    assert run("model", "show", "--model", str(p)).returncode == 0


def test_first_c_use_shows_progress_on_a_terminal_only(tmp_path):
    import pty

    model = tmp_path / "m.toml"
    model.write_text(_model_text(length="0.113"))
    env = {**os.environ, "PCCKIT_CACHE": str(tmp_path / "cache")}
    argv = [sys.executable, "-m", "pcckit.cli", "ik", "--model", str(model), "--position", "0", "0", "0.113",
            "--backend", "c", "--json"]
    master, slave = pty.openpty()
    proc = subprocess.run(argv, stdout=subprocess.PIPE, stderr=slave, env=env)
    os.close(slave)
    shown = os.read(master, 65536).decode()
    os.close(master)
    assert proc.returncode == 0 and "building the double C library of model 'limits'" in shown and "built" in shown
    again = subprocess.run(argv, capture_output=True, text=True, env=env)  # cached, and not a terminal: silent
    assert again.returncode == 0 and again.stderr == ""


def test_model_files_with_a_byte_order_mark_load(tmp_path):
    p = tmp_path / "bom.toml"
    p.write_bytes(b"\xef\xbb\xbf" + _model_text().encode())
    assert run("model", "show", "--model", str(p)).returncode == 0


def test_simulate_reports_the_scored_duration(capsys):
    import json

    from pcckit.cli import main

    for duration in (0.001, 0.1):
        assert main(["simulate", "--scenario", "circle", "--duration", str(duration), "--json"]) == 0
        assert json.loads(capsys.readouterr().out)["duration_s"] == pytest.approx(duration)


def test_calibrate_messages(tmp_path):
    import json

    data = tmp_path / "two.jsonl"
    data.write_text("".join(json.dumps({"imu": [[3.1, 0.1], [3.0, 0.2], [2.9, 0.1]], "tip_position": [0, 0, 0.36]}) + "\n"
                            for _ in range(2)))
    res = run("calibrate", "--data", str(data))
    assert res.returncode == 2 and "2 samples give 6 tracker and encoder equations" in res.stderr
    assert "needs at least two per parameter" in res.stderr
    data.write_text('{"imu": [[3.1, 0.1], [3.0, 0.2], [2.9, NaN]]}\n')
    res = run("calibrate", "--data", str(data))
    assert res.returncode == 2 and "line 1: invalid JSON" in res.stderr and "line 1 column" not in res.stderr


@pytest.mark.parametrize("method", ["disks", "cosserat"])
@pytest.mark.parametrize("backend", ["python", "c"])
def test_a_tendon_at_the_input_limit_has_bounded_cost(method, backend):
    """1e6 N on one tendon: the Newton runs (warm, straight, the loads in quarters) stay within
    their step budgets, and the outcome is reported as what it is, with its exit code."""
    import json

    from pcckit.solvers.statics import CONTINUATION_STEPS

    proc = run("statics", "--json", "--method", method, "--backend", backend, "--tensions", "1e6", *["0"] * 8)
    out = json.loads(proc.stdout)
    assert out["iterations"] <= (2 + CONTINUATION_STEPS) * 50
    if out["converged"]:
        assert proc.returncode == 0 and out["residual"] <= 1e-9
    else:
        assert proc.returncode == 1 and out["status"] in ("max_iter", "step_failed", "singular")


def test_a_plot_that_cannot_be_written_names_plot(tmp_path, monkeypatch, capsys):
    """A full disk under --plot: one line naming --plot, exit 2, and no half-written image."""
    import pcckit.io.atomic as atomic
    from pcckit.cli import main

    real = atomic.temp_beside

    def onto_a_full_disk(path):  # the image's temporary file is /dev/full: every write fails, ENOSPC
        if str(path).endswith(".png"):
            return os.open("/dev/full", os.O_WRONLY), str(tmp_path / ".run.png.tmp")
        return real(path)

    monkeypatch.setattr(atomic, "temp_beside", onto_a_full_disk)
    plot = tmp_path / "run.png"
    assert main(["simulate", "--scenario", "circle", "--duration", "0.01", "--plot", str(plot)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("pcckit: error: --plot:") and "No space left" in err
    assert not plot.exists()


def test_calibrate_prints_no_library_warnings(samples):
    """A good calibration prints its report and nothing of the libraries' (CasADi's FutureWarning
    on numpy functions of its values came from a check before the solve)."""
    res = run("calibrate", "--data", str(samples))
    assert res.returncode in (0, 1) and "Warning" not in res.stderr, res.stderr
