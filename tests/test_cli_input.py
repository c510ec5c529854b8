"""Every bad input answered, on both backends: one line on stderr, exit 2, never a traceback;
batch output aligned with its input; FK's converged flag and bounds."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pcckit.cli import main
from pcckit.solvers.fk import solve_fk
from pcckit.geometry import rotation_to_quaternion, to_bending

from conftest import arr

BACKENDS = ["python", "c"]


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def cli(*argv, stdout=subprocess.PIPE, env=None):
    return subprocess.run([sys.executable, "-m", "pcckit.cli", *argv], stdout=stdout, stderr=subprocess.PIPE,
                          text=True, env={**os.environ, **(env or {})}, timeout=600)


def good_ik_line(fns):
    p, R = fns.tip_pose(to_bending([[0.5, 1.0], [0.3, -0.5], [0.8, 2.5]]))
    return json.dumps({"position": list(arr(p).ravel()), "quaternion": list(rotation_to_quaternion(arr(R)))})


def good_fk_line(fns, k=1):
    rp = arr(fns.imu_roll_pitch(to_bending([[0.4, 0.1], [0.7, -2.0], [0.2, 1.0]]))).reshape(-1, 2)
    return json.dumps({"imu": np.vstack([rp] * k).tolist()})


@pytest.mark.parametrize("backend", BACKENDS)
def test_hostile_batch_lines_are_each_their_own_error(capsys, tmp_path, fns, backend):
    good = good_ik_line(fns).encode()
    lines = [
        good,
        b'{"position": [' + b"1" * 400 + b', 0, 0.3]}',
        b'{"position": [' + b"1" * 5001 + b', 0, 0.3]}',
        b"[" * 100000 + b"]" * 100000,
        b'{"position": [0.1, 0.05, 0.3]}\xff',
        b'{"position": [0.1, 0.05,\x0b 0.3]}',
        b'{"position": [0.1, 0.05, 0.3]}\x0c',
        b'{"position": [0.1, 0.05,\x1c 0.3]}',
        b'{"position": [0.1, 0.05, 0.3]}\xc2\x85',
        b'{"position": [0.1, 0.05, 0.3]}\xe2\x80\xa8',
        b"",
        b"   ",
        b'{"position": [2e6, 0, 0.3]}',
        b'{"position": [0.1, 0.05, 0.3], "quaternion": [1e300, 0, 0, 0]}',
        b'{"position": [0.1, 0.05, 0.3], "quaternion": [0, 0, 0, 0]}',
        b'{"position": [NaN, 0, 0.3]}',
        b'{"position": [1e999, 0, 0.3]}',
        b'{"position": [true, 0, 0.3]}',
        good,
    ]
    f = tmp_path / "batch.jsonl"
    f.write_bytes(b"\n".join(lines) + b"\n")
    code, out, err = run(capsys, "ik", "--batch", str(f), "--json", "--backend", backend)
    recs = [json.loads(x) for x in out.splitlines()]
    assert code == 2 and len(recs) == len(lines)
    assert [r["line"] for r in recs] == list(range(1, len(lines) + 1))
    assert recs[0]["converged"] and recs[-1]["converged"] and recs[0]["sections"] == recs[-1]["sections"]
    for k in range(1, 10):
        assert "error" in recs[k], (k, recs[k])
    assert recs[10] == {"line": 11, "skipped": "blank line"} and recs[11] == {"line": 12, "skipped": "blank line"}
    for k in range(12, 18):
        assert "error" in recs[k], (k, recs[k])
    assert "1e+06" in recs[12]["error"] and "1e+06" in recs[13]["error"]
    assert "Traceback" not in err and len(err.splitlines()) == 15
    assert all(line.startswith(f"pcckit: error: {f}:") for line in err.splitlines())


def test_both_backends_answer_bad_lines_alike(capsys, tmp_path, fns):
    f = tmp_path / "batch.jsonl"
    f.write_bytes(b'{"position": [2e6, 0, 0.3]}\n{"position": [0, 0]}\n\xfe\n{"imu": []}\n{"position": [1, 2, 3]}\x0b\n')
    answers = [run(capsys, "ik", "--batch", str(f), "--json", "--backend", b)[1:] for b in BACKENDS]
    assert answers[0] == answers[1]
    pi = 3.141592653589793
    g = tmp_path / "fk.jsonl"
    g.write_text(json.dumps({"imu": [[0, 0]] * 3 + [[pi, 0]] * 3}) + "\n"  # two readings that cancel out
                 + json.dumps({"imu": [[0, 0]] * 3 + [[0, 3e6]] * 3}) + "\n" + '{"imu": [[0, 0], [0]]}\n')
    answers = [run(capsys, "fk", "--batch", str(g), "--json", "--backend", b)[1:] for b in BACKENDS]
    assert answers[0] == answers[1] and "cancel out" in answers[0][0]


@pytest.mark.parametrize("backend", BACKENDS)
def test_range_limit_on_the_command_line(capsys, backend):
    for argv in (["ik", "--position", "1e7", "0", "0.3"], ["fk", "--imu", "0", "0", "0", "0", "0", "2e6"]):
        code, out, err = run(capsys, *argv, "--backend", backend)
        assert code == 2 and out == "" and "1e+06" in err and err.count("\n") == 1


@pytest.mark.parametrize("backend", BACKENDS)
def test_fk_batch_with_several_readings_and_mixed_shapes(capsys, tmp_path, fns, backend):
    rng = np.random.default_rng(2)
    u = to_bending([[0.4, 0.1], [0.7, -2.0], [0.2, 1.0]])
    rp = arr(fns.imu_roll_pitch(u)).ravel()
    noisy = [rp + rng.normal(0, 2e-3, 6) for _ in range(4)]
    lines = [good_fk_line(fns), json.dumps({"imu": np.array(noisy).reshape(-1, 2).tolist()}),
             json.dumps({"imu": [[0.1, 0.2], [0.0, 0.1]]}), good_fk_line(fns, 2), "{}", good_fk_line(fns)]
    f = tmp_path / "fk.jsonl"
    f.write_text("\n".join(lines) + "\n")
    code, out, err = run(capsys, "fk", "--batch", str(f), "--json", "--backend", backend)
    recs = [json.loads(x) for x in out.splitlines()]
    assert code == 2 and [r["line"] for r in recs] == [1, 2, 3, 4, 5, 6]
    assert "error" in recs[2] and "expected 6 IMU values" in recs[2]["error"] and "error" in recs[4]
    joint = solve_fk(fns.model, np.array(noisy))
    assert recs[1]["converged"] and not recs[1]["beyond_max_bending"]
    np.testing.assert_allclose(to_bending([[s["alpha"], s["beta"]] for s in recs[1]["sections"]]), joint.u, atol=1e-9)
    np.testing.assert_allclose(recs[1]["residual"], joint.residual, rtol=1e-9)
    assert recs[0]["sections"] == recs[5]["sections"]
    sec = lambda r: [[s["alpha"], s["beta"]] for s in r["sections"]]  # noqa: E731
    np.testing.assert_allclose(sec(recs[3]), sec(recs[0]), atol=1e-12)  # two equal readings: the same fit
    assert recs[3]["residual"] < 1e-12 and recs[1]["residual"] > 1e-3


def test_joint_fk_is_the_least_squares_fit_of_all_readings(fns):
    """The joint fit minimises the summed squared tilt residual of every reading: no nearby
    configuration does better (checked by perturbation), on both backends."""
    rng = np.random.default_rng(4)
    u = to_bending([[0.6, 0.3], [0.4, -1.0], [0.9, 2.0]])
    rp = arr(fns.imu_roll_pitch(u)).ravel()
    readings = np.array([rp + rng.normal(0, 5e-3, 6) for _ in range(6)])
    from pcckit.geometry import gravity_from_roll_pitch

    samples = np.array([gravity_from_roll_pitch(r.reshape(-1, 2)) for r in readings])

    def cost(x):
        return float(np.sum((arr(fns.imu_gravity(x)).ravel()[None, :] - samples) ** 2))

    for backend in BACKENDS:
        sol = solve_fk(fns.model, readings, backend=backend)
        assert sol.converged and abs(sol.residual - np.sqrt(cost(sol.u))) < 1e-12
        for _ in range(30):
            assert cost(sol.u + rng.normal(0, 1e-4, 6)) >= cost(sol.u) - 1e-15


@pytest.mark.parametrize("backend", BACKENDS)
def test_fk_beyond_max_bending_is_flagged_not_converged(capsys, fns, backend):
    u = to_bending([[2.0, 0.3], [0.4, -1.0], [0.2, 2.0]])  # section 1 beyond pi/2
    rp = arr(fns.imu_roll_pitch(u)).ravel()
    code, out, err = run(capsys, "fk", "--imu", *map(str, rp), "--json", "--backend", backend)
    res = json.loads(out)
    assert code == 1 and res["converged"] is False and res["beyond_max_bending"] == [1]
    assert abs(res["sections"][0]["alpha"] - 2.0) < 1e-9 and res["residual"] < 1e-12
    code, out, _ = run(capsys, "fk", "--imu", *map(str, arr(fns.imu_roll_pitch(u * 0.5)).ravel()), "--json",
                       "--backend", backend)
    assert code == 0 and json.loads(out)["beyond_max_bending"] == []


@settings(max_examples=60, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(lines=st.lists(st.one_of(
    st.binary(max_size=60).map(lambda b: b.replace(b"\n", b"")),
    st.sampled_from([b"", b'{"position": [0.1, 0.05, 0.3]}', b'{"imu": [[0, 0], [0, 0], [0, 0]]}', b"{}", b"[]",
                     b'{"position": [1e400, 0, 0]}', b"\x00", b"\xff\xfe", b"\r"]),
    st.text(max_size=30).map(lambda t: t.replace("\n", "").encode("utf-8"))), max_size=8),
       kind=st.sampled_from(["ik", "fk"]), backend=st.sampled_from(BACKENDS))
def test_random_byte_lines_one_answer_each(capsys, tmp_path, lines, kind, backend):
    f = tmp_path / "random.jsonl"
    f.write_bytes(b"\n".join(lines) + (b"\n" if lines else b""))
    code, out, err = run(capsys, kind, "--batch", str(f), "--json", "--backend", backend)
    recs = [json.loads(x) for x in out.splitlines()]
    assert code in (0, 1, 2) and "Traceback" not in err
    assert [r["line"] for r in recs] == list(range(1, len(lines) + 1))


def test_cache_and_compiler_failures_are_one_line(tmp_path):
    other = tmp_path / "other.toml"
    other.write_text('name = "other"\n[[sections]]\nlength = 0.1\npitch_radius = 0.01\n'
                     'tendon_angles_deg = [0, 120, 240]\nmax_bending = 1.5\n')
    a_file = tmp_path / "file"
    a_file.write_text("x")
    argv = ["ik", "--position", "0", "0.02", "0.09", "--backend", "c", "--model", str(other)]
    cases = [
        ({"PCCKIT_CACHE": str(a_file)}, "cache folder"),
        ({"PCCKIT_CACHE": "/proc/pcckit-cache"}, "cache folder"),
        ({"PCCKIT_CACHE": str(tmp_path / "c1"), "CC": str(tmp_path / "no-such-cc")}, "not found"),
        ({"PCCKIT_CACHE": str(tmp_path / "c2"), "CC": "false"}, "does not work"),
        ({"PCCKIT_CACHE": str(tmp_path / "c3"), "CC": f"gcc -include {tmp_path}/missing.h"}, "missing.h"),
    ]
    for env, expected in cases:
        proc = cli(*argv, env=env)
        assert proc.returncode == 2 and proc.stdout == "", (env, proc.stderr)
        assert proc.stderr.count("\n") == 1 and expected in proc.stderr and "cmake" not in proc.stderr, proc.stderr
    assert a_file.read_text() == "x"


def test_simulate_and_check_jacobians_refuse_bad_options(tmp_path):
    (tmp_path / "plots.png").mkdir()
    for argv, expected in [
        (["simulate", "--scenario", "circle", "--duration", "0.0004"], "one control period"),
        (["simulate", "--scenario", "circle", "--seed", "-3"], "--seed"),
        (["simulate", "--scenario", "circle", "--plot", str(tmp_path / "out.txt")], "unsupported file type"),
        (["simulate", "--scenario", "circle", "--plot", "/proc/pcckit.png"], "cannot write"),
        (["simulate", "--scenario", "circle", "--plot", str(tmp_path / "plots.png")], "is a folder"),
        (["check-jacobians", "--seed", "-1"], "--seed"),
        (["check-jacobians", "--points", "0"], "--points"),
    ]:
        proc = cli(*argv)
        assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and expected in proc.stderr, (argv, proc.stderr)
    assert [p.name for p in tmp_path.iterdir()] == ["plots.png"]


@pytest.mark.parametrize("key, value", [("substeps", 100000000), ("time_step", 1e-9), ("time_step", 5.0)])
def test_plant_values_that_would_hang_are_refused(tmp_path, key, value):
    model = tmp_path / "robot.toml"
    model.write_text('name = "robot"\n[[sections]]\nlength = 0.1\npitch_radius = 0.01\n'
                     f'tendon_angles_deg = [0, 120, 240]\nmax_bending = 1.5\n[plant]\n{key} = {value}\n')
    proc = cli("simulate", "--scenario", "circle", "--model", str(model))
    assert proc.returncode == 2 and f"plant.{key}" in proc.stderr and proc.stderr.count("\n") == 1


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="no /dev/full")
@pytest.mark.parametrize("argv", [["ik", "--position", "0.1", "0.05", "0.3", "--json"], ["model", "show"],
                                  ["ik", "--position", "0.1", "0.05", "0.3", "--backend", "c"]])
def test_full_device_is_one_line_exit_2(argv):
    with open("/dev/full", "w") as full:
        proc = cli(*argv, stdout=full)
    assert proc.returncode == 2 and proc.stderr == "pcckit: error: cannot write output: No space left on device\n"
