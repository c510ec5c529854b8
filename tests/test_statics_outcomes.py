"""Statics outcomes: a failed or non-finite Newton step is a failure with its own status on both
backends, every accepted input gets an answer (or one line and exit 2), buckled equilibria are
called unstable (against Euler's critical load, an exact formula), nothing but JSON reaches stdout
in --json mode, and the rod plant marks a run whose shapes did not converge."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from pcckit.cli import main
from pcckit.results import InputError
from pcckit.solvers.statics import solve_statics
from pcckit.model import ModelError, load_model
from pcckit.model.limits import INPUT_LIMIT, MECHANICS_BOUNDS
from pcckit.symbolic.statics import statics_model
from pcckit.model.robot import shipped_model_path

BACKENDS = ["python", "c"]


def run(*args):
    return subprocess.run([sys.executable, "-m", "pcckit.cli", *args], capture_output=True, text=True)


@pytest.fixture(scope="module")
def rao():
    return load_model("rao2021-two-section")


def euler_load(model) -> float:
    """pi^2 E I / (4 L^2): the critical axial load of a clamped-free column."""
    m = model.mechanics
    return math.pi ** 2 * m.youngs_modulus * m.second_moment / (4 * model.total_length ** 2)


@pytest.mark.parametrize("backend", BACKENDS)
def test_columns_beyond_euler_load_are_unstable(rao, backend):
    P = euler_load(rao)  # 0.157 N for Rao's rod
    assert 0.1 < P < 0.2
    below = solve_statics(rao, [0] * 6, [1e-6, 0, -0.5 * P], backend=backend)
    assert below.converged and below.status == "solved" and below.stable is True
    for k in (2.0, 6.0):
        above = solve_statics(rao, [0] * 6, [1e-6, 0, -k * P], backend=backend)
        assert above.converged and above.status == "unstable" and above.stable is False, k
        assert above.compliance_min_eig < -1e-3
        assert "unstable" in above.to_json()["message"]
    # physically: under a small lateral push the stable column gives way along it, the buckled one against it
    assert below.tip_position[0] > 0 > solve_statics(rao, [0] * 6, [1e-6, 0, -6 * P], backend=backend).tip_position[0]
    pulled = solve_statics(rao, [0] * 6, [1e-6, 0, 50 * P], backend=backend)  # in tension: stable
    assert pulled.status == "solved" and pulled.stable


def test_unstable_exit_code_and_json(rao):
    res = run("statics", "--model", "rao2021-two-section", "--tensions", *["0"] * 6, "--tip-force", "1e-6", "0", "-1",
              "--json")
    rec = json.loads(res.stdout)
    assert res.returncode == 4 and rec["status"] == "unstable" and rec["stable"] is False and rec["converged"]


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_failed_step_is_a_failure_and_never_accepted(rao, backend):
    """A load the rod cannot carry: no Newton step lowers the imbalance. The result says so, and its
    imbalance, recomputed independently from the returned strains, is the reported one: the last
    tiny trial that raised it was not taken."""
    res = solve_statics(rao, [100, 0, 0, 0, 0, 0], backend=backend)
    assert not res.converged and res.status == "step_failed"
    S = statics_model(rao, "disks")
    r = np.asarray(S.balance(res.strains, [100, 0, 0, 0, 0, 0], np.zeros(3), np.zeros(3))[0], float).ravel()
    assert float(np.max(np.abs(r))) == pytest.approx(res.residual, rel=1e-9)
    straight = np.asarray(S.balance(S.strain_start, [100, 0, 0, 0, 0, 0], np.zeros(3), np.zeros(3))[0], float)
    assert np.linalg.norm(r) < np.linalg.norm(straight)  # the kept iterate is better than where it began
    assert "message" in res.to_json()


def test_both_backends_give_the_same_outcomes(rao):
    for case in (([100, 0, 0, 0, 0, 0], (0, 0, 0), (0, 0, 0)), ([0] * 6, (1e6, 0, 0), (0, 0, 0)),
                 ([0] * 6, (3e3, 1e3, 0), (0, 0, 0)), ([4, 0, 0, 0, 2, 0], (0, 0, 0), (0, 0, 0)),
                 ([0] * 6, (1e-6, 0, -1), (0, 0, 0))):
        a, b = (solve_statics(rao, *case, backend=be) for be in BACKENDS)
        assert a.status == b.status and a.iterations == b.iterations, case
        assert a.residual == pytest.approx(b.residual, rel=1e-6)


@pytest.mark.parametrize("backend", BACKENDS)
def test_nan_norm_never_counts_as_converged_and_stdout_stays_json(tmp_path, backend):
    path = tmp_path / "f.jsonl"
    path.write_text('{"tensions":[0,0,0,0,0,0,0,0,0],"tip_force":[0,0,1e6]}\n{"tensions":[1,0,0,0,0,0,0,0,0]}\n'
                    '{"tensions":[0,0,0,0,0,0,0,0,0],"tip_moment":[1e6,0,0]}\n{"tensions":[2,0,0,0,0,0,0,0,0]}\n')
    res = run("statics", "--batch", str(path), "--json", "--backend", backend)
    lines = res.stdout.splitlines()
    recs = [json.loads(x) for x in lines]  # nothing but JSON on stdout
    assert len(recs) == 4 and [r["line"] for r in recs] == [1, 2, 3, 4]
    assert "Traceback" not in res.stderr and res.stderr.strip() == ""
    assert recs[1]["status"] == "solved" and recs[3]["status"] == "solved"
    assert recs[2]["converged"] is False and recs[2]["status"] in ("step_failed", "singular", "max_iter")
    assert res.returncode == 1


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("load", [{"tip_force": [1e6, 0, 0]}, {"tip_force": [0, 0, -1e6]},
                                  {"tip_moment": [0, 0, 1e6]}, {"tip_force": [-1e6, 1e6, 1e6]}])
def test_extreme_loads_get_an_answer(rao, tmp_path, backend, load):
    path = tmp_path / "x.jsonl"
    path.write_text(json.dumps({"tensions": [0] * 6, **load}) + "\n")
    res = run("statics", "--model", "rao2021-two-section", "--batch", str(path), "--json", "--backend", backend)
    rec = json.loads(res.stdout)
    assert res.returncode in (0, 1, 4) and "Traceback" not in res.stderr and res.stderr.strip() == ""
    assert rec["status"] in ("solved", "unstable", "undetermined", "step_failed", "singular", "max_iter")


def _with_mechanics(tmp_path, key, value):
    import re

    head, tail = shipped_model_path("hku-triple").read_text().split("[mechanics]\n")
    tail, rest = tail.split("\n\n", 1)  # the [mechanics] table alone
    if re.search(rf"^{key} = ", tail, re.M):
        tail = re.sub(rf"^{key} = [^\n#]*", f"{key} = {value}", tail, flags=re.M)
    else:
        tail = f"{key} = {value}\n" + tail
    text = head + "[mechanics]\n" + tail + "\n\n" + rest
    p = tmp_path / f"{key}.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize("key, value", [("youngs_modulus", "1e-300"), ("backbone_radius", "1e-100"),
                                        ("disk_mass", "1e300"), ("gravity", "[0.0, 0.0, 1e300]"),
                                        ("tip_mass", "1e9"), ("backbone_density", "1e12")])
def test_extreme_mechanics_are_refused_in_one_line(tmp_path, key, value):
    p = _with_mechanics(tmp_path, key, value)
    with pytest.raises(ModelError, match=key):
        load_model(p)
    res = run("statics", "--model", str(p), "--tensions", *["0"] * 9)
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and "Traceback" not in res.stderr


@pytest.mark.parametrize("key", sorted(MECHANICS_BOUNDS))
def test_mechanics_at_their_bounds_get_an_answer(tmp_path, key):
    for value in MECHANICS_BOUNDS[key]:
        if key == "backbone_radius" and value > 0.01:
            continue  # must stay inside the tendons (pitch radius 12 mm)
        p = _with_mechanics(tmp_path, key, repr(float(value)))
        m = load_model(p)
        res = solve_statics(m, [1.0] + [0.0] * 8)
        assert res.status in ("solved", "unstable", "undetermined", "step_failed", "singular", "max_iter")


def test_the_backends_agree_on_a_model_without_mechanics(tmp_path):
    text = shipped_model_path("hku-triple").read_text()
    p = tmp_path / "bare.toml"
    p.write_text(text[:text.index("# Rod statics")])
    out = [run("statics", "--model", str(p), "--tensions", *["1"] * 9, "--backend", be) for be in BACKENDS]
    assert [o.returncode for o in out] == [2, 2]
    assert out[0].stderr == out[1].stderr and "[mechanics]" in out[0].stderr
    with pytest.raises(InputError, match=r"\[mechanics\]"):
        solve_statics(load_model(p), [1] * 9)


def test_input_limit_is_generated_and_checked(rao):
    from pathlib import Path

    from pcckit.solvers.statics import c_statics

    header = (Path(__file__).resolve().parents[1] / "generated" / "hku-triple" / "pcc_statics_model.h").read_text()
    assert f"#define PCC_ST_INPUT_LIMIT {INPUT_LIMIT!r}" in header
    assert c_statics(rao).lib.pcc_statics_input_limit() == INPUT_LIMIT
    with pytest.raises(InputError):
        solve_statics(rao, [0] * 6, [2 * INPUT_LIMIT, 0, 0], backend="c")


def test_the_rod_plant_marks_a_run_whose_shapes_did_not_converge(monkeypatch, capsys):
    from pcckit.solvers.statics import CStatics

    real = CStatics.solve_stretch_raw
    calls = {"n": 0}

    def flaky(self, *a, **kw):
        info = real(self, *a, **kw)
        calls["n"] += 1
        if calls["n"] == 40:  # one period's equilibrium "fails"
            info.status = 1
        return info

    monkeypatch.setattr(CStatics, "solve_stretch_raw", flaky)
    code = main(["simulate", "--scenario", "circle", "--duration", "0.05", "--plant", "disks", "--json"])
    rec = json.loads(capsys.readouterr().out)
    assert code == 1 and rec["status"] == "plant_unconverged" and rec["plant_solve_failures"] == 1
    assert "did not converge" in rec["message"]
    monkeypatch.setattr(CStatics, "solve_stretch_raw", real)
    assert main(["simulate", "--scenario", "circle", "--duration", "0.05", "--plant", "disks", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["status"] == "ok"
