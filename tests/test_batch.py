"""Batch API: numpy in and out, equal to one-by-one solves on any thread count, picklable for
process pools, bad input refused."""

import pickle
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from pcckit.solvers import IKSettings, Target, solve_fk, solve_fk_batch, solve_ik, solve_ik_batch
from pcckit.results import InputError
from pcckit.geometry import rotation_to_quaternion, to_bending

from conftest import arr


def targets(fns, n, seed=0, near_straight=0.2):
    rng = np.random.default_rng(seed)
    us, P, Q = [], [], []
    for k in range(n):
        a = np.pi / 2 * np.sqrt(rng.uniform(0, 1, 3)) if rng.uniform() > near_straight else rng.uniform(0, 1e-3, 3)
        u = to_bending(np.column_stack([a, rng.uniform(-np.pi, np.pi, 3)]))
        p, R = fns.tip_pose(u)
        us.append(u)
        P.append(arr(p).ravel())
        Q.append(rotation_to_quaternion(arr(R)))
    return np.array(us), np.array(P), np.array(Q)


def test_ik_batch_equals_one_by_one_on_any_thread_count(model, fns):
    _, P, Q = targets(fns, 600)
    ref = [solve_ik(model, Target.from_values(p, q), backend="c") for p, q in zip(P, Q)]
    for threads in (1, 2, 3):
        res = solve_ik_batch(model, P, Q, threads=threads)
        assert len(res) == 600 and res.u.shape == (600, 6) and res.sections.shape == (600, 3, 2)
        for i, s in enumerate(ref):
            assert res.converged[i] == s.converged and res.iterations[i] == s.iterations
            np.testing.assert_array_equal(res.u[i], s.u)
            assert res.position_error[i] == s.position_error and res.orientation_error[i] == s.orientation_error
            assert res.solution(i).to_json() == s.to_json()
    assert res.converged.mean() >= 0.999
    assert res.records() == [res.solution(i).to_json() for i in range(len(res))]  # the CLI's JSON objects
    # independent check: the reported tip pose is the forward kinematics of the configuration
    for i in range(0, 600, 37):
        p, R = fns.tip_pose(res.u[i])
        np.testing.assert_allclose(res.tip_position[i], arr(p).ravel(), atol=1e-14)
        np.testing.assert_allclose(res.tip_rotation[i], arr(R), atol=1e-14)
        np.testing.assert_allclose(res.tendon_lengths[i], arr(fns.tendon_lengths(res.u[i])[0]).ravel(), atol=1e-14)
    np.testing.assert_allclose(res.position_error, np.linalg.norm(res.tip_position - P, axis=1), rtol=4e-16, atol=0)


def test_position_only_batch_and_python_backend(model, fns):
    _, P, Q = targets(fns, 40, seed=1)
    c = solve_ik_batch(model, P, threads=2)
    py = solve_ik_batch(model, P, backend="python")
    assert c.converged.all() and py.converged.all() and np.isnan(c.orientation_error).all()
    assert np.all(c.position_error <= 1e-9) and np.all(py.position_error <= 1e-9)
    pose = solve_ik_batch(model, P[:10], Q[:10], backend="python")
    np.testing.assert_allclose(pose.u, solve_ik_batch(model, P[:10], Q[:10]).u, atol=1e-10)


def test_fk_batch_equals_one_by_one(model, fns):
    us, _, _ = targets(fns, 500, seed=2)
    imu = np.array([arr(fns.imu_roll_pitch(u)).reshape(3, 2) for u in us])
    res = solve_fk_batch(model, imu, threads=2)
    for i in range(0, 500, 7):
        s = solve_fk(model, imu[i], backend="c")
        np.testing.assert_array_equal(res.u[i], s.u)
        assert res.solution(i).to_json() == s.to_json()
    assert res.converged.all() and not res.beyond_max_bending.any()
    assert res.records(list(range(1, 501))) == [{**res.solution(i).to_json(), "line": i + 1} for i in range(500)]
    np.testing.assert_allclose(res.u, us, atol=1e-9)
    py = solve_fk_batch(model, imu[:20], backend="python")
    np.testing.assert_allclose(py.u, res.u[:20], atol=1e-10)


def test_fk_batch_flags_readings_beyond_the_bounds_as_one_by_one(model, fns):
    """Readings of configurations bent past max_bending (every third, in one or two sections) are
    not converged, with the same sections named in the batch, one by one and on the Python backend."""
    rng = np.random.default_rng(4)
    amax = np.array(model.max_bending)
    a = amax * rng.uniform(0.1, 0.9, (90, 3))
    over = np.zeros((90, 3), bool)
    over[::3, 1] = True
    over[::6, 2] = True
    a[over] = np.broadcast_to(amax, a.shape)[over] * rng.uniform(1.05, 1.3, over.sum())
    us = [to_bending(np.column_stack([a[i], rng.uniform(-np.pi, np.pi, 3)])) for i in range(90)]
    imu = np.array([arr(fns.imu_roll_pitch(u)).reshape(3, 2) for u in us])
    res = solve_fk_batch(model, imu, threads=3)
    np.testing.assert_array_equal(res.beyond_max_bending, over)
    np.testing.assert_array_equal(res.converged, ~over.any(axis=1))
    py = solve_fk_batch(model, imu, backend="python")
    np.testing.assert_array_equal(py.beyond_max_bending, over)
    for i in range(90):
        assert res.solution(i).to_json() == solve_fk(model, imu[i], backend="c").to_json()
        assert res.messages[i] == py.messages[i]


def test_bad_batches_are_refused(model):
    P = np.tile([0.1, 0.05, 0.3], (5, 1))
    for bad, msg in [(np.zeros((5, 2)), "shape"), (np.where(np.eye(5, 3) > 0, np.nan, P), "row 0"),
                     (P * [1, 1, 1e7], "row 0"), ("abc", "numbers")]:
        with pytest.raises(InputError, match=msg):
            solve_ik_batch(model, bad)
    with pytest.raises(InputError, match="4 quaternions"):
        solve_ik_batch(model, P, np.tile([1.0, 0, 0, 0], (4, 1)))
    with pytest.raises(InputError, match="zero length"):
        solve_ik_batch(model, P, np.zeros((5, 4)))
    with pytest.raises(InputError, match="threads"):
        solve_ik_batch(model, P, threads=0)
    with pytest.raises(InputError, match="shape"):
        solve_fk_batch(model, np.zeros((3, 4)))
    assert len(solve_ik_batch(model, np.zeros((0, 3)))) == 0


def _solve_chunk(args):
    model, P, Q, settings = args
    return solve_ik_batch(model, P, Q, settings=settings, threads=1)


def test_model_settings_and_results_pickle_for_process_pools(model, fns):
    _, P, Q = targets(fns, 64, seed=3)
    settings = IKSettings(position_tol=1e-8)
    assert pickle.loads(pickle.dumps(model)) == model and pickle.loads(pickle.dumps(settings)) == settings
    local = solve_ik_batch(model, P, Q, settings=settings)
    with ProcessPoolExecutor(2) as ex:
        parts = list(ex.map(_solve_chunk, [(model, P[:32], Q[:32], settings), (model, P[32:], Q[32:], settings)]))
    np.testing.assert_array_equal(np.vstack([parts[0].u, parts[1].u]), local.u)
    assert pickle.loads(pickle.dumps(local)).converged.tolist() == local.converged.tolist()


def test_quaternions_become_the_same_rotations_in_c_and_numpy(model):
    """The batch turns quaternions into rotations in C (without the GIL): bit for bit the numpy
    reference that one-by-one solves use, for unnormalised quaternions of any scale."""
    from pcckit.native.clib import load
    from pcckit.geometry.rotations import quaternions_to_rotations

    lib = load(model, "double")
    rng = np.random.default_rng(11)
    Q = np.ascontiguousarray(rng.normal(size=(5000, 4)) * 10.0 ** rng.uniform(-3, 3, (5000, 1)))
    R = np.empty(9 * len(Q))
    lib.lib.pcc_quaternions_to_rotations(len(Q), lib._ptr(Q), lib._ptr(R))
    expected = quaternions_to_rotations(Q)
    np.testing.assert_array_equal(R.reshape(-1, 3, 3).transpose(0, 2, 1), expected)
    np.testing.assert_allclose(expected @ expected.transpose(0, 2, 1), np.broadcast_to(np.eye(3), expected.shape),
                               atol=1e-14)


def test_parts_run_once_each_on_every_thread_and_errors_stop_the_rest():
    """The batch's thread split: every part once, the results in order, the caller's thread and
    the helpers all taking parts; after an error no part starts, and the error is raised."""
    import threading

    from pcckit.solvers.batch import Split
    from pcckit.native.parallel import parallel as _parallel

    first = threading.Barrier(3, timeout=30)  # the first three parts wait for one another: three threads
    idents, lock = {}, threading.Lock()

    def square(i):
        if i < 3:
            first.wait()
        with lock:
            idents[i] = threading.get_ident()
        return i * i

    assert _parallel(square, Split(list(range(50)), 3)) == [i * i for i in range(50)]
    assert sorted(idents) == list(range(50)) and len({idents[i] for i in range(3)}) == 3
    assert threading.get_ident() in idents.values()

    started = []

    def fails_at_5(i):
        started.append(i)
        if i == 5:
            raise ValueError("part 5 failed")
        return i

    with pytest.raises(ValueError, match="part 5 failed"):
        _parallel(fails_at_5, Split(list(range(10000)), 2))
    assert 5 in started and len(started) < 10000
