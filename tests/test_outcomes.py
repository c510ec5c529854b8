"""IK outcomes: "solved", "nearest" (a stationary point of the pose error: the nearest reachable
pose found) and "failed", on both backends and through the CLI, with their exit codes. The
expectations are independent of the solver: targets from scipy rotations, stationarity checked by
central differences of the residual."""

import json
import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pcckit.solvers import IKSettings, Target, solve_ik, solve_ik_batch
from pcckit.geometry import to_bending

from conftest import arr


def _near_straight(fns, n, seed, tilt=3e-8):
    """Near-straight tip poses (every alpha_i in [0, 1e-3]) whose quaternions, made by scipy, carry a
    rotation error of ``tilt`` rad about a random axis: a hair off the reachable set."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        u = to_bending(np.column_stack([rng.uniform(0, 1e-3, 3), rng.uniform(-np.pi, np.pi, 3)]))
        p, R = fns.tip_pose(u)
        axis = rng.normal(size=3)
        rot = Rotation.from_rotvec(tilt * axis / np.linalg.norm(axis)) * Rotation.from_matrix(arr(R))
        x, y, z, w = rot.as_quat()
        out.append((arr(p).ravel().tolist(), [float(w), float(x), float(y), float(z)]))
    return out


def _fd_stationarity(fns, u, target):
    """|J^T r| / (|J|_F |r|) with J by central differences of the eq. (10) residual."""
    def res(x):
        return arr(fns.ik_pose_residual(x, target.position, target.rotation)[0]).ravel()

    h = 1e-6
    J = np.column_stack([(res(u + h * e) - res(u - h * e)) / (2 * h) for e in np.eye(len(u))])
    r = res(u)
    return float(np.linalg.norm(J.T @ r) / (np.linalg.norm(J) * np.linalg.norm(r)))


@pytest.mark.parametrize("backend", ["python", "c"])
def test_a_hair_off_the_reachable_set_is_nearest_not_failed(model, fns, backend):
    targets = _near_straight(fns, 24, seed=7)
    statuses = []
    for p, q in targets:
        t = Target.from_values(p, q)
        s = solve_ik(model, t, backend=backend)
        statuses.append(s.status)
        assert s.status in ("solved", "nearest"), (s.status, s.message)
        assert s.converged == (s.status == "solved")
        if s.status == "nearest":
            assert s.position_error < 1e-7 and s.orientation_error < 1e-7
            assert "nearest reachable" in s.message and "workspace" not in s.message and "reach:" not in s.message
            assert s.stationarity <= 1e-6
            assert _fd_stationarity(fns, s.u, t) < 1e-5  # stationary by an independent measure
            assert s.to_json()["status"] == "nearest" and s.to_json()["stationarity"] == s.stationarity
            assert s.iterations <= 40  # the stuck first attempt ends the solve: no restarts that find it again
    assert "nearest" in statuses  # the case is exercised


def test_both_backends_give_the_same_outcomes(model, fns):
    targets = _near_straight(fns, 16, seed=8)
    P = np.array([p for p, _ in targets])
    Q = np.array([q for _, q in targets])
    c = solve_ik_batch(model, P, Q, backend="c")
    py = solve_ik_batch(model, P, Q, backend="python")
    assert c.outcome == py.outcome
    np.testing.assert_array_equal(c.iterations, py.iterations)
    np.testing.assert_array_equal(c.status, py.status)


@pytest.mark.parametrize("backend", ["python", "c"])
def test_a_budget_cut_solve_is_failed_not_nearest(model, fns, backend):
    u = to_bending(np.array([[1.0, 0.3], [1.2, 2.0], [0.9, -1.0]]))
    p, R = fns.tip_pose(u)
    t = Target(arr(p).ravel(), arr(R))
    s = solve_ik(model, t, backend=backend, settings=IKSettings(max_total_iter=3))
    assert s.status == "failed" and not s.converged
    assert _fd_stationarity(fns, s.u, t) > 1e-3  # far from stationary by the independent measure
    assert s.stationarity > 1e-3


@pytest.mark.parametrize("backend", ["python", "c"])
def test_far_target_is_failed_and_out_of_reach(model, backend):
    s = solve_ik(model, Target.from_values([0.3, 0.3, 0.0], [1, 0, 0, 0]), backend=backend)
    assert s.status == "failed" and "out of reach" in s.message


def run(*args, stdin=None):
    return subprocess.run([sys.executable, "-m", "pcckit.cli", *args], capture_output=True, text=True,
                          input=stdin)


@pytest.mark.parametrize("backend", ["python", "c"])
def test_cli_exit_codes_of_the_outcomes(fns, tmp_path, backend):
    targets = _near_straight(fns, 24, seed=7)
    lines = [json.dumps({"position": p, "quaternion": q}) for p, q in targets]
    path = tmp_path / "near.jsonl"
    path.write_text("\n".join(lines) + "\n")
    res = run("ik", "--batch", str(path), "--json", "--backend", backend)
    recs = [json.loads(x) for x in res.stdout.splitlines()]
    assert {r["status"] for r in recs} == {"solved", "nearest"}
    assert res.returncode == 3, res.stderr  # the worst outcome: a nearest reachable pose
    nearest = next(i for i, r in enumerate(recs) if r["status"] == "nearest")
    p, q = targets[nearest]
    one = run("ik", "--position", *map(repr, p), "--quaternion", *map(repr, q), "--backend", backend)
    assert one.returncode == 3 and "nearest reachable" in one.stdout
    path.write_text("\n".join(lines + [json.dumps({"position": [0.3, 0.3, 0.0], "quaternion": [1, 0, 0, 0]})]) + "\n")
    res = run("ik", "--batch", str(path), "--json", "--backend", backend)
    assert res.returncode == 1 and json.loads(res.stdout.splitlines()[-1])["status"] == "failed"
    path.write_text("\n".join(lines[:1] + ["{}"]) + "\n")
    assert run("ik", "--batch", str(path), "--json", "--backend", backend).returncode == 2


def test_rounded_targets_are_never_called_out_of_reach_when_matched(fns, tmp_path):
    """Near-straight poses rounded to 6 significant digits, as a file written by another tool: every
    pose matched to 1e-6 is solved or nearest, and none is said to be beyond the robot's length."""
    rng = np.random.default_rng(12)
    lines = []
    for _ in range(40):
        u = to_bending(np.column_stack([rng.uniform(0, 1e-3, 3), rng.uniform(-np.pi, np.pi, 3)]))
        p, R = fns.tip_pose(u)
        x, y, z, w = Rotation.from_matrix(arr(R)).as_quat()
        lines.append(json.dumps({"position": [float(f"{v:.6g}") for v in arr(p).ravel()],
                                 "quaternion": [float(f"{v:.6g}") for v in (w, x, y, z)]}))
    path = tmp_path / "rounded.jsonl"
    path.write_text("\n".join(lines) + "\n")
    res = run("ik", "--batch", str(path), "--json", "--backend", "c")
    recs = [json.loads(x) for x in res.stdout.splitlines()]
    assert len(recs) == 40
    for r in recs:
        if r["position_error"] <= 1e-6 and r["orientation_error"] <= 1e-6:
            assert r["status"] in ("solved", "nearest"), r
            assert "out of reach" not in r.get("message", "")
