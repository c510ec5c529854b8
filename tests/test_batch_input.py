"""Batch API input: per-row starts, empty batches, complex and bool arrays refused, and one C
library per model content."""

import shutil

import numpy as np
import pytest

from pcckit.results import InputError
from pcckit.solvers import Target, solve_fk_batch, solve_ik, solve_ik_batch
from pcckit.native.clib import load
from pcckit.geometry import rotation_to_quaternion, to_bending
from pcckit.model import load_model
from pcckit.model.robot import shipped_model_path

from conftest import arr


def _targets(fns, n, seed=5):
    rng = np.random.default_rng(seed)
    P, Q, U = [], [], []
    for _ in range(n):
        u = to_bending(np.column_stack([rng.uniform(0.2, 1.2, 3), rng.uniform(-np.pi, np.pi, 3)]))
        p, R = fns.tip_pose(u)
        P.append(arr(p).ravel())
        Q.append(rotation_to_quaternion(arr(R)))
        U.append(u)
    return np.array(P), np.array(Q), np.array(U)


@pytest.mark.parametrize("backend", ["c", "python"])
def test_per_row_starts_are_each_rows_own(model, fns, backend):
    P, Q, U = _targets(fns, 6)
    starts = U + 0.05  # near each row's own solution, different for every row
    res = solve_ik_batch(model, P, Q, backend=backend, start=starts)
    for i in range(len(P)):
        one = solve_ik(model, Target.from_values(P[i], Q[i]), start=starts[i], backend=backend)
        np.testing.assert_array_equal(res.u[i], one.u)
        assert res.iterations[i] == one.iterations
    # row 0's start for every row would give row 0's answer to row 0 only: the rows differ
    first = solve_ik_batch(model, P, Q, backend=backend, start=starts[0])
    assert any(first.iterations[i] != res.iterations[i] or not np.array_equal(first.u[i], res.u[i])
               for i in range(1, len(P)))


def test_start_of_wrong_row_count_is_refused(model, fns):
    P, Q, U = _targets(fns, 4)
    with pytest.raises(InputError, match="one per target"):
        solve_ik_batch(model, P, Q, start=U[:3])


@pytest.mark.parametrize("backend", ["c", "python"])
@pytest.mark.parametrize("shape", [(0, 6), (0, 3, 2)])
def test_empty_fk_batch(model, backend, shape):
    res = solve_fk_batch(model, np.zeros(shape), backend=backend)
    assert len(res) == 0 and res.u.shape == (0, 6) and res.records() == []


@pytest.mark.parametrize("backend", ["c", "python"])
def test_empty_ik_batch(model, backend):
    res = solve_ik_batch(model, np.zeros((0, 3)), np.zeros((0, 4)), backend=backend)
    assert len(res) == 0 and res.u.shape == (0, 6)


@pytest.mark.parametrize("bad", [np.zeros((2, 3), complex) + 0.1, np.ones((2, 3), bool), np.array([["a"] * 3] * 2)])
def test_complex_bool_and_string_arrays_are_refused(model, bad):
    with pytest.raises(InputError, match="real numbers"):
        solve_ik_batch(model, bad)
    imu = np.zeros((2, 6), bad.dtype) if bad.dtype.kind != "U" else np.array([["a"] * 6] * 2)
    with pytest.raises(InputError, match="real numbers"):
        solve_fk_batch(model, imu)


def test_integer_arrays_are_numbers(model):
    ints = solve_fk_batch(model, np.array([[3, 0, -3, 0, 3, 0], [1, 0, 0, 1, 0, 0]]))
    floats = solve_fk_batch(model, np.array([[3.0, 0, -3, 0, 3, 0], [1, 0, 0, 1, 0, 0]]))
    np.testing.assert_array_equal(ints.u, floats.u)


def test_equal_content_from_two_paths_shares_one_library(model, tmp_path):
    copy = tmp_path / "copy.toml"
    shutil.copyfile(shipped_model_path("hku-triple"), copy)
    other = load_model(copy)
    assert other.source != model.source and other.content_sha256 == model.content_sha256
    assert load(other) is load(model)  # one library, one pool of OSQP workspaces
    changed = tmp_path / "changed.toml"
    changed.write_text(copy.read_text().replace("length = 0.12", "length = 0.13", 1))
    assert load_model(changed).content_sha256 != model.content_sha256


@pytest.mark.parametrize("backend", ["c", "python"])
def test_bad_rows_raise_by_default_or_are_marked_invalid(model, fns, backend):
    P, Q, _ = _targets(fns, 5)
    P[1, 0] = np.nan
    Q[3] = 0.0  # zero length
    P[4, 2] = 2e6  # beyond the input limit
    with pytest.raises(InputError):
        solve_ik_batch(model, P, Q, backend=backend)
    res = solve_ik_batch(model, P, Q, backend=backend, invalid="mark")
    assert res.outcome[1] == res.outcome[3] == res.outcome[4] == "invalid"
    assert list(res.status[[1, 3, 4]]) == [-1, -1, -1] and not res.converged[[1, 3, 4]].any()
    assert "NaN" in res.messages[1] and "zero length" in res.messages[3] and "at most" in res.messages[4]
    assert np.isnan(res.u[1]).all() and res.records()[1]["status"] == "invalid"
    for i in (0, 2):  # the good rows: as solved alone
        one = solve_ik(model, Target.from_values(P[i], Q[i]), backend=backend)
        assert res.converged[i] and np.array_equal(res.u[i], one.u)
    imu = np.zeros((3, 6))
    imu[:, 0::2] = np.pi
    imu[1, 2] = np.inf
    fk = solve_fk_batch(model, imu, backend=backend, invalid="mark")
    assert fk.outcome == ["solved", "invalid", "solved"]
    with pytest.raises(InputError, match="'raise' or 'mark'"):
        solve_fk_batch(model, imu, invalid="skip")
