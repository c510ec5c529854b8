"""Hardening: no command destroys its own input, whatever name, symlink or hard link it goes by."""

import os
import shutil
import subprocess
import sys

import pytest

from pcckit.symbolic.model import shipped_model_path


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "pcckit.runtime.cli", *args], capture_output=True, text=True, cwd=cwd)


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
