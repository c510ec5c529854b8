"""The command line: good and bad input, JSON schema, batch mode, exit codes."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from pcckit.cli import main
from pcckit.geometry import rotation_to_quaternion, to_bending

from conftest import arr

KEYS = {"converged", "iterations", "position_error", "orientation_error", "sections", "tendon_lengths", "tip", "residual"}


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def pose(fns, ab):
    p, R = fns.tip_pose(to_bending(ab))
    return list(arr(p).ravel()), list(rotation_to_quaternion(arr(R)))


def test_ik_pose_json(capsys, fns):
    p, q = pose(fns, [[0.5, 1.0], [0.3, -0.5], [0.8, 2.5]])
    code, out, err = run(capsys, "ik", "--position", *map(str, p), "--quaternion", *map(str, q), "--json")
    assert code == 0 and err == ""
    res = json.loads(out)
    assert KEYS <= res.keys() and res["converged"] is True
    assert res["position_error"] < 1e-9 and res["orientation_error"] < 1e-9
    np.testing.assert_allclose(res["tip"]["position"], p, atol=1e-9)
    assert len(res["sections"]) == 3 and len(res["tendon_lengths"]) == 9
    fwd = fns.tip_pose(to_bending([[s["alpha"], s["beta"]] for s in res["sections"]]))[0]
    np.testing.assert_allclose(arr(fwd).ravel(), p, atol=1e-9)


def test_ik_non_unit_quaternion_is_normalised(capsys, fns):
    p, q = pose(fns, [[0.5, 1.0], [0.3, -0.5], [0.8, 2.5]])
    code, out, _ = run(capsys, "ik", "--position", *map(str, p), "--quaternion", *[str(3 * x) for x in q], "--json")
    assert code == 0 and json.loads(out)["orientation_error"] < 1e-9


def test_ik_text_output(capsys):
    code, out, _ = run(capsys, "ik", "--position", "0.1", "0.05", "0.3")
    assert code == 0 and "converged" in out and "position error" in out


@pytest.mark.parametrize("backend", ["python", "c"])
def test_ik_unreachable_exit_1(capsys, backend):
    """Beyond the 0.36 m robot, straight up: not converged, and the best effort (straight up) is the
    nearest reachable pose, a stationary point (exit 3), with the reason, the same on both backends.
    A target within 0.36 m that the bounds keep out of reach (scipy's bounded least squares from 400
    random starts gets no closer than the solvers) is not reached within the budget: exit 1 and
    the general reason."""
    code, out, _ = run(capsys, "ik", "--position", "0", "0", "0.5", "--backend", backend, "--json")
    res = json.loads(out)
    assert code == 3 and res["converged"] is False and abs(res["position_error"] - 0.14) < 1e-9
    assert res["status"] == "nearest" and res["stationarity"] <= 1e-6
    assert res["message"].endswith("the target is 0.5 m from the base, beyond the robot's length of 0.36 m")
    code, out, _ = run(capsys, "ik", "--position", "0", "0", "0.3", "--quaternion", "1", "0", "0", "0",
                       "--backend", backend, "--json")  # needs bending past the bounds
    res = json.loads(out)
    assert code == 1 and res["converged"] is False and res["position_error"] > 1e-3 and res["status"] == "failed"
    assert res["message"] == ("target not reached: the iteration budget ran out before a solution or a stationary "
                              "point; it may lie outside the workspace or the bending bounds")


@pytest.mark.parametrize(
    "argv, msg",
    [
        (["ik", "--position", "1", "2"], "expected 3"),
        (["ik", "--position", "0", "nan", "0.3"], "finite"),
        (["ik", "--position", "0", "inf", "0.3"], "finite"),
        (["ik", "--position", "0", "0", "0.3", "--quaternion", "0", "0", "0", "0"], "zero length"),
        (["ik", "--position", "0", "0", "x"], "invalid float"),
        (["ik"], "needs --position"),
        (["ik", "--position", "0", "0", "0.3", "--model", "/nonexistent.toml"], "cannot read"),
        (["ik", "--position", "0", "0", "0.3", "--solver", "magic"], "invalid choice"),
        (["fk", "--imu", "0.1", "0.2"], "expected 6"),
        (["fk", "--imu", "0.1", "0.2", "0", "0", "0", "nan"], "finite"),
        (["fk"], "needs --imu"),
    ],
)
def test_bad_input_one_line_exit_2(capsys, argv, msg):
    code, out, err = run(capsys, *argv)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("pcckit: error:") and msg in err


def test_fk_json(capsys, fns):
    u = to_bending([[0.4, 0.1], [0.7, -2.0], [0.2, 1.0]])
    rp = arr(fns.imu_roll_pitch(u)).ravel()
    code, out, _ = run(capsys, "fk", "--imu", *map(str, rp), "--json")
    res = json.loads(out)
    assert code == 0 and KEYS <= res.keys() and res["residual"] < 1e-12
    np.testing.assert_allclose(to_bending([[s["alpha"], s["beta"]] for s in res["sections"]]), u, atol=1e-9)
    np.testing.assert_allclose(res["tip"]["position"], arr(fns.tip_pose(u)[0]).ravel(), atol=1e-9)


def test_ik_batch_keeps_order_and_reports_bad_lines(capsys, tmp_path, fns):
    p1, q1 = pose(fns, [[0.5, 1.0], [0.3, -0.5], [0.8, 2.5]])
    p2, _ = pose(fns, [[0.2, 0.0], [0.9, 1.5], [0.1, -1.0]])
    lines = [
        json.dumps({"position": p1, "quaternion": q1}),
        "",
        json.dumps({"position": p2}),
        "{not json",
        json.dumps({"position": [0, 0]}),
        json.dumps({"position": p2, "colour": 1}),
    ]
    f = tmp_path / "targets.jsonl"
    f.write_text("\n".join(lines) + "\n")
    code, out, err = run(capsys, "ik", "--batch", str(f), "--json")
    recs = [json.loads(x) for x in out.splitlines()]
    assert code == 2
    assert [r["line"] for r in recs] == [1, 2, 3, 4, 5, 6]  # every line answered, blank ones too
    assert recs[1] == {"line": 2, "skipped": "blank line"}
    assert recs[0]["converged"] and recs[2]["converged"] and recs[2]["orientation_error"] is None
    np.testing.assert_allclose(recs[2]["tip"]["position"], p2, atol=1e-9)
    assert "error" in recs[3] and "bad JSON" in recs[3]["error"]
    assert f"{f}:4:" in err and f"{f}:5:" in err and f"{f}:6:" in err and ":1:" not in err


def test_fk_batch(capsys, tmp_path, fns):
    rows = []
    us = [to_bending([[0.1 * k, 0.3 * k], [0.2, -0.1 * k], [0.05 * k, 1.0]]) for k in range(1, 5)]
    for u in us:
        rp = arr(fns.imu_roll_pitch(u)).reshape(-1, 2)
        rows.append(json.dumps({"imu": rp.tolist()}))
    f = tmp_path / "imu.jsonl"
    f.write_text("\n".join(rows))
    code, out, _ = run(capsys, "fk", "--batch", str(f), "--json")
    assert code == 0
    for line, u in zip(out.splitlines(), us):
        res = json.loads(line)
        np.testing.assert_allclose(to_bending([[s["alpha"], s["beta"]] for s in res["sections"]]), u, atol=1e-9)


def test_batch_unreadable_file(capsys, tmp_path):
    code, out, err = run(capsys, "fk", "--batch", str(tmp_path / "missing.jsonl"), "--json")
    assert code == 2 and "cannot read" in err and err.count("\n") == 1


def test_check_jacobians_passes(capsys):
    code, out, _ = run(capsys, "check-jacobians", "--points", "10", "--json")
    res = json.loads(out)
    assert code == 0 and res["ok"]
    names = {f["name"] for f in res["functions"]}
    assert {"fk_residual", "ik_pose_residual", "ik_position_residual", "tendon_lengths", "ik_paper"} <= names
    assert all(f["max_rel_error"] < 1e-6 for f in res["functions"])


def test_check_jacobians_catches_a_wrong_jacobian(model):
    """The checker is not vacuous: a Jacobian off by 1e-4 in one entry is reported."""
    from pcckit.solvers.jacobian_check import check_jacobians
    from pcckit.symbolic import model_functions

    f = model_functions(model).tendon_lengths

    def wrong(u):
        l, J = f(u)
        J = arr(J)
        J[0, 0] += 1e-4
        return l, J

    reports = {r.name: r for r in check_jacobians(model, count=3, evaluators={"tendon_lengths": wrong})}
    assert not reports["tendon_lengths"].ok and reports["fk_residual"].ok


def test_model_show(capsys, tmp_path):
    code, out, _ = run(capsys, "model", "show", "--json")
    res = json.loads(out)
    assert code == 0 and res["name"] == "hku-triple" and res["n_sections"] == 3
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n[[sections]]\nlength = 0\npitch_radius = 0.01\ntendon_angles_deg = [0, 180]\nmax_bending = 1\n')
    code, out, err = run(capsys, "model", "show", "--model", str(bad))
    assert code == 2 and "sections[0].length" in err and str(bad) in err


def test_console_script_no_traceback():
    proc = subprocess.run([sys.executable, "-m", "pcckit.cli", "fk", "--imu", "nan"], capture_output=True, text=True)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr and proc.stderr.startswith("pcckit: error:")


def test_generate_check_and_out(capsys, tmp_path):
    code, out, _ = run(capsys, "generate", "--check")
    assert code == 0 and "up to date" in out
    code, out, _ = run(capsys, "generate", "--out", str(tmp_path), "--precision", "float")
    assert code == 0 and (tmp_path / "pcc_functions_float.c").exists() and not (tmp_path / "pcc_functions_double.c").exists()
    code, _, err = run(capsys, "generate", "--check", "--out", str(tmp_path))
    assert code == 1 and "pcc_functions_double.c" in err


def test_backend_c_matches_python(capsys, tmp_path, fns):
    p, q = pose(fns, [[0.5, 1.0], [0.3, -0.5], [0.8, 2.5]])
    argv = ["ik", "--position", *map(str, p), "--quaternion", *map(str, q), "--json"]
    _, py_out, _ = run(capsys, *argv)
    code, c_out, _ = run(capsys, *argv, "--backend", "c")
    py, c = json.loads(py_out), json.loads(c_out)
    assert code == 0 and c["converged"] and c["iterations"] == py["iterations"]
    for a, b in zip(py["sections"], c["sections"]):
        assert abs(a["alpha"] - b["alpha"]) < 1e-10 and abs(a["beta"] - b["beta"]) < 1e-10
    f = tmp_path / "t.jsonl"
    f.write_text(json.dumps({"position": p, "quaternion": q}) + "\n" + "[1]\n" + json.dumps({"position": p}) + "\n")
    code, out, err = run(capsys, "ik", "--batch", str(f), "--json", "--backend", "c")
    recs = [json.loads(x) for x in out.splitlines()]
    assert code == 2 and [r["line"] for r in recs] == [1, 2, 3] and "error" in recs[1] and recs[2]["converged"]
    assert f"{f}:2:" in err
    code, out, _ = run(capsys, "check-jacobians", "--backend", "c", "--points", "4", "--json")
    assert code == 0 and json.loads(out)["ok"]
    code, _, err = run(capsys, "fk", "--imu", "0", "0", "0", "0", "0", "nan", "--backend", "c")
    assert code == 2 and "finite" in err


@pytest.mark.parametrize("kind", ["ik", "fk"])
def test_batch_chunks_at_once_equal_line_by_line(capsys, tmp_path, fns, monkeypatch, kind):
    """Chunks of valid lines are parsed, checked and encoded at once (cli._fast_parse); the output
    is byte for byte that of the line-by-line path, on chunks that take either path (a chunk with
    a bad, a blank or an integer-valued line goes line by line) and across chunk boundaries."""
    from pcckit.cli import batch as cli

    monkeypatch.setattr(cli, "CHUNK", 7)
    monkeypatch.setenv("PCCKIT_BATCH_WORKERS", "0")  # in this process: the parse calls are counted here
    f = _mixed_batch(tmp_path, fns, kind)
    fast = run(capsys, kind, "--batch", str(f), "--json", "--backend", "c")
    calls = []
    original = cli._fast_parse
    monkeypatch.setattr(cli, "_fast_parse", lambda *a: calls.append(original(*a) is not None))
    slow = run(capsys, kind, "--batch", str(f), "--json", "--backend", "c")
    assert calls.count(True) >= 2 and calls.count(False) >= 2  # both paths taken
    assert fast == slow and fast[0] == 2
    assert [json.loads(x)["line"] for x in fast[1].splitlines()] == list(range(1, 31))


@pytest.mark.parametrize("kind", ["ik", "fk"])
def test_batch_worker_processes_answer_as_this_process(capsys, tmp_path, fns, monkeypatch, kind):
    """Chunks answered by forked worker processes: stdout, stderr and exit status byte for byte
    those of the in-process pipeline, with chunks of both paths, in order."""
    from pcckit.cli import batch as cli

    monkeypatch.setattr(cli, "CHUNK", 5)
    f = _mixed_batch(tmp_path, fns, kind)
    out = {}
    for workers in ("0", "3"):
        monkeypatch.setenv("PCCKIT_BATCH_WORKERS", workers)
        out[workers] = run(capsys, kind, "--batch", str(f), "--json", "--backend", "c")
    assert out["3"] == out["0"] and out["0"][0] == 2 and out["0"][2].count("pcckit: error:") == 1
    monkeypatch.setenv("PCCKIT_BATCH_WORKERS", "many")
    code, _, err = run(capsys, kind, "--batch", str(f), "--json", "--backend", "c")
    assert code == 2 and "PCCKIT_BATCH_WORKERS" in err and "Traceback" not in err


def _mixed_batch(tmp_path, fns, kind):
    """30 lines: valid ones, a blank, an integer-valued and a bad one, in different chunks."""
    rng = np.random.default_rng(4)
    lines = []
    for k in range(30):
        ab = [[rng.uniform(0, 1.2), rng.uniform(-3, 3)] for _ in range(3)]
        if kind == "ik":
            p, q = pose(fns, ab)
            lines.append(json.dumps({"position": p, "quaternion": q} if k < 20 else {"position": p}))
        else:
            lines.append(json.dumps({"imu": arr(fns.imu_roll_pitch(to_bending(ab))).reshape(-1, 2).tolist()}))
    lines[9] = ""  # chunk 2: blank
    lines[16] = json.dumps({"position": [0, 0, 0.3], "quaternion": [1, 0, 0, 0]} if kind == "ik" else
                           {"imu": [[0, 0], [0, 0], [0, 0]]})  # chunk 3: integers, valid
    lines[24] = '{"position": [true, 0, 0.3]}' if kind == "ik" else '{"imu": [[0, 0], [0, 0]]}'  # chunk 4: bad
    f = tmp_path / "batch.jsonl"
    f.write_text("\n".join(lines) + "\n")
    return f
