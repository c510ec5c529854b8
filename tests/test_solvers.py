"""FK and IK round trips: configuration -> IMU / tip pose -> solver -> same configuration / pose."""

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from pcckit.results import InputError
from pcckit.solvers.fk import solve_fk
from pcckit.geometry import (gravity_from_roll_pitch, quaternion_to_rotation, rotation_to_quaternion,
                             to_bending)
from pcckit.solvers.ik import IKSettings, Target, solve_ik
from pcckit.model import load_model
from pcckit.symbolic import model_functions

from conftest import arr

alpha = st.one_of(st.floats(0, math.pi / 2), st.floats(0, 1e-6), st.just(0.0))
beta = st.floats(-math.pi, math.pi)
config = st.lists(st.tuples(alpha, beta), min_size=3, max_size=3)


def observability(fns, u):
    """Smallest singular value of d(gravity directions)/du: how well IMU data determines u."""
    J = arr(fns.fk_residual(u, np.zeros(9))[1])
    return float(np.linalg.svd(J, compute_uv=False)[-1])


@given(config)
@settings(max_examples=200, deadline=None)
def test_fk_round_trip(model, fns, ab):
    u = to_bending(ab)
    rp = arr(fns.imu_roll_pitch(u)).ravel()
    sol = solve_fk(model, rp)
    assert sol.converged
    # the fitted configuration reproduces the readings exactly (compared as tilt directions:
    # roll is undefined at pitch = +-90 degrees)
    np.testing.assert_allclose(arr(fns.imu_gravity(sol.u)).ravel(), gravity_from_roll_pitch(rp), atol=1e-12)
    # and is the configuration itself wherever the readings determine it
    # (a bend about the gravity direction is invisible to an accelerometer)
    assume(observability(fns, u) > 1e-3)
    np.testing.assert_allclose(sol.u, u, atol=1e-9)
    assert np.all(sol.sections[:, 0] >= 0)


def test_fk_straight_and_paper_baseline(model, fns):
    # the shipped robot hangs from its base: straight, every IMU senses -g = -z, a roll of pi
    sol = solve_fk(model, [np.pi, 0.0] * 3)
    assert sol.converged and np.max(np.abs(sol.u)) < 1e-15
    u = to_bending([[0.4, 0.3], [0.2, -1.0], [0.6, 2.0]])
    rp = arr(fns.imu_roll_pitch(u)).ravel()
    paper = solve_fk(model, rp, solver="paper-gd", tol=1e-10)
    # Algorithm 1 is linear-rate gradient descent: close after its budget, not to 1e-10
    assert paper.iterations == 5000 and paper.orientation_error < 1e-4
    np.testing.assert_allclose(paper.u, u, atol=1e-3)
    # continuing from where it stopped keeps descending towards the exact answer
    warm = solve_fk(model, rp, solver="paper-gd", tol=1e-10, start=paper.u)
    assert warm.residual < 0.1 * paper.residual
    assert np.linalg.norm(warm.u - u) < np.linalg.norm(paper.u - u)


def test_fk_noisy_data_is_least_squares(model, fns):
    rng = np.random.default_rng(3)
    u = to_bending([[0.5, 0.3], [0.4, -1.0], [0.7, 2.0]])
    readings = arr(fns.imu_roll_pitch(u)).ravel() + rng.normal(0, 0.01, (8, 6))  # 8 noisy readings
    sol = solve_fk(model, readings)
    assert sol.converged and sol.residual > 1e-3

    def cost(x):
        return sum(np.sum(arr(fns.fk_residual(x, gravity_from_roll_pitch(r))[0]) ** 2) for r in readings)

    # stationary, and no nearby configuration fits the readings better
    c0 = cost(sol.u)
    assert abs(c0 - sol.residual**2) < 1e-12
    for _ in range(20):
        assert cost(sol.u + rng.normal(0, 1e-3, 6)) >= c0
    # averaging 8 readings lands nearer the truth than the noise of one
    assert np.linalg.norm(sol.u - u) < 0.02


@pytest.mark.parametrize("bad", [[0.1] * 5, [0.1, math.nan, 0, 0, 0, 0], [math.inf] * 6])
def test_fk_bad_input(model, bad):
    with pytest.raises(InputError):
        solve_fk(model, bad)


within_bounds = st.lists(st.tuples(st.floats(0, math.pi / 2), beta), min_size=3, max_size=3)


@given(within_bounds)
@settings(max_examples=60, deadline=None)
def test_ik_pose_round_trip(model, fns, ab):
    u = to_bending(ab)
    p, R = fns.tip_pose(u)
    target = Target.from_values(arr(p).ravel(), rotation_to_quaternion(arr(R)))
    sol = solve_ik(model, target)
    assert sol.converged, sol.message
    assert sol.position_error <= 1e-9 and sol.orientation_error <= 1e-9
    assert np.all(sol.sections[:, 0] <= math.pi / 2 + 1e-12) and np.all(sol.sections[:, 0] >= 0)
    p2, R2 = fns.tip_pose(sol.u)
    np.testing.assert_allclose(arr(p2).ravel(), arr(p).ravel(), atol=1e-9)
    np.testing.assert_allclose(arr(R2), arr(R), atol=1e-8)


#: the target on which the position round trip first found position-only IK stalled on the bending
#: bound (before a step that would leave a bound outwards was held in every mode, not only 6-DOF):
#: section 1 bent 0.0005 rad short of its bound towards beta 0, the others straight
AT_THE_BOUND = [(1.5703125, 0.0), (0.0, 0.0), (0.0, 0.0)]


@given(st.lists(st.tuples(st.floats(0, math.pi / 2), beta), min_size=3, max_size=3))
@settings(max_examples=40, deadline=None)
def test_ik_position_round_trip(model, fns, ab):
    u = to_bending(ab)
    p = arr(fns.tip_pose(u)[0]).ravel()
    sol = solve_ik(model, Target.from_values(p))
    assert sol.converged and sol.position_error <= 1e-9 and sol.orientation_error is None


@pytest.mark.parametrize("backend", ["python", "c"])
def test_ik_reaches_targets_at_the_bending_bound(model, fns, backend):
    """Position-only targets that need a section at, or within 1 mrad of, its full bend: where the
    projection onto the bound used to bend an outward step into a stall (failed on 13 to 30 % of
    such targets: scripts/bench_ik_bound_band.py). Both implementations, with default settings;
    each answer's tip is checked on the model's own map."""
    rng = np.random.default_rng(5)
    bound = float(model.sections[0].max_bending)
    configs = [AT_THE_BOUND]
    for k in range(11):
        ab = [(bound - (0.0, 0.0003, 0.0008)[k % 3], rng.uniform(-math.pi, math.pi)),
              (rng.uniform(0, 0.3) * (k % 2), rng.uniform(-math.pi, math.pi)), (0.0, 0.0)]
        configs.append([ab[i] for i in rng.permutation(3)])
    for ab in configs:
        p = arr(fns.tip_pose(to_bending(ab))[0]).ravel()
        sol = solve_ik(model, Target.from_values(p), backend=backend)
        assert sol.converged and sol.status == "solved", (ab, sol.status, sol.position_error)
        assert np.linalg.norm(arr(fns.tip_pose(sol.u)[0]).ravel() - p) <= 1e-9


def test_ik_position_redundancy_resolves_towards_start(model, fns):
    start = to_bending([[0.3, 0.5], [0.3, 0.5], [0.3, 0.5]])
    p = arr(fns.tip_pose(start)[0]).ravel() + np.array([0.005, -0.003, 0.0])
    near = solve_ik(model, Target.from_values(p), start=start)
    straight = solve_ik(model, Target.from_values(p))
    assert near.converged and straight.converged
    assert np.linalg.norm(near.u - start) < 0.1
    # a different start gives a different (also valid) redundant solution
    assert np.linalg.norm(near.u - start) < np.linalg.norm(straight.u - start)


def test_ik_unreachable_returns_best_effort(model):
    sol = solve_ik(model, Target.from_values([0.0, 0.0, 0.5]))  # beyond the 0.36 m robot
    assert not sol.converged and np.all(np.isfinite(sol.u))
    assert abs(sol.position_error - 0.14) < 1e-6  # straight up is the closest the robot gets
    assert sol.message


def test_ik_ipopt_reference_agrees(model, fns):
    u = to_bending([[0.9, 0.3], [0.5, -1.0], [1.2, 2.0]])
    p, R = fns.tip_pose(u)
    t = Target.from_values(arr(p).ravel(), rotation_to_quaternion(arr(R)))
    sol = solve_ik(model, t, solver="ipopt")
    assert sol.converged and sol.position_error <= 1e-9 and sol.orientation_error <= 1e-9
    pos = solve_ik(model, Target.from_values(arr(p).ravel()), solver="ipopt")
    assert pos.converged and pos.position_error <= 1e-9
    # an unreachable target: every start tried, the best kept, and said to be no solution
    far = solve_ik(model, Target.from_values([0.0, 0.0, 0.5]), solver="ipopt")
    assert not far.converged and far.restarts == IKSettings().max_restarts and far.position_error > 0.1


def test_ik_paper_baseline_moves_towards_target(model, fns):
    u = to_bending([[0.3, 0.3], [0.2, 0.3], [0.1, 0.3]])  # planar, the paper's easy case
    p, R = fns.tip_pose(u)
    t = Target.from_values(arr(p).ravel(), rotation_to_quaternion(arr(R)))
    sol = solve_ik(model, t, solver="paper-gd")
    start_err = np.linalg.norm(arr(p).ravel() - [0, 0, 0.36])
    assert sol.position_error < 0.05 * start_err
    assert np.all(sol.sections[:, 0] >= 0)


@pytest.mark.parametrize(
    "pos, quat, msg",
    [([0, 0], None, "3 position"), ([0, math.nan, 0], None, "finite"), ([0, 0, 0.3], [0, 0, 0, 0], "zero length"),
     ([0, 0, 0.3], [1, 0, 0], "4 quaternion"), ([0, 0, 0.3], [1, math.inf, 0, 0], "finite")],
)
def test_ik_bad_input(pos, quat, msg):
    with pytest.raises(InputError, match=msg):
        Target.from_values(pos, quat)


def test_quaternion_normalised_and_round_trip():
    q = np.array([2.0, 0.4, -0.2, 1.0])
    R = quaternion_to_rotation(q)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-15)
    np.testing.assert_allclose(rotation_to_quaternion(R), q / np.linalg.norm(q), atol=1e-15)


def test_two_and_four_section_models(tmp_path):
    for n in (2, 4):
        text = 'name = "n{0}"\n'.format(n) + "".join(
            f"[[sections]]\nlength = {0.1 + 0.01 * i}\npitch_radius = 0.01\ntendon_angles_deg = [0, 120, 240]\nmax_bending = 1.2\n"
            for i in range(n)
        )
        path = tmp_path / f"n{n}.toml"
        path.write_text(text)
        m = load_model(path)
        f = model_functions(m)
        u = to_bending(np.column_stack([np.linspace(0.2, 0.8, n), np.linspace(-2, 2, n)]))
        rp = arr(f.imu_roll_pitch(u)).ravel()
        np.testing.assert_allclose(solve_fk(m, rp).u, u, atol=1e-9)
        p = arr(f.tip_pose(u)[0]).ravel()
        assert solve_ik(m, Target.from_values(p)).converged
