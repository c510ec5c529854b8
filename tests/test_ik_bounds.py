"""The IK's bounded worst case: near-straight targets converge fast under the default settings,
restarts follow the start table's nearest tip poses identically in C and Python, an attempt run
into the bounds is given up early, a slowly converging one goes on with geodesic acceleration,
and the max_total_iter cap returns the best configuration so far, never a false `converged`."""

import numpy as np

from pcckit.solvers import IKSettings, solve_ik_batch
from pcckit.geometry import rotation_angles, rotation_to_quaternion, to_bending
from pcckit.solvers.lm import levenberg_marquardt, sections_on_bound
from pcckit.symbolic.functions import ORIENTATION_WEIGHT, ik_start_features, ik_start_table, restart_rows
from pcckit.symbolic.lm_constants import CLOSE_COST, EXTEND_ITER, IK_MU_INIT, PINNED_COST, PINNED_ITER, PINNED_SECTIONS

from conftest import arr


def poses(fns, us):
    P, Q, R = [], [], []
    for u in us:
        p, r = fns.tip_pose(u)
        P.append(arr(p).ravel())
        R.append(arr(r))
        Q.append(rotation_to_quaternion(arr(r)))
    return np.array(P), np.array(Q), np.array(R)


def configs(rng, n, low, high):
    a = rng.uniform(low, high, (n, 3))
    return np.array([to_bending(np.column_stack([ai, rng.uniform(-np.pi, np.pi, 3)])) for ai in a])


def test_near_straight_targets_converge_fast_on_both_backends(model, fns):
    rng = np.random.default_rng(11)
    us = configs(rng, 2000, 0.0, 1e-3)
    us[:5] = 0.0  # the straight pose itself
    P, Q, R = poses(fns, us)
    c = solve_ik_batch(model, P, Q, threads=2)
    assert c.converged.all()
    assert np.median(c.iterations) <= 15 and c.iterations.max() <= 20
    # independent check: the configuration's forward kinematics reaches the target
    assert np.all(c.position_error <= 1e-9) and np.all(c.orientation_error <= 1e-9)
    np.testing.assert_array_less(rotation_angles(c.tip_rotation, R), 1e-9)
    py = solve_ik_batch(model, P[:60], Q[:60], backend="python")
    assert py.converged.all()
    np.testing.assert_array_equal(py.iterations, c.iterations[:60])
    np.testing.assert_allclose(py.u, c.u[:60], atol=1e-10)


def test_restarts_follow_the_nearest_start_poses_in_both_backends(model, fns):
    table = ik_start_table(model)
    features = ik_start_features(model, table)
    # the features are the weighted residual's terms: a row's cost is |r|^2 of eq. (10) at that row
    p, R = fns.tip_pose(table[3])
    np.testing.assert_allclose(features[3, :3], arr(p).ravel() / model.total_length, rtol=1e-15)
    np.testing.assert_allclose(features[3, 3:], ORIENTATION_WEIGHT * arr(R).ravel(order="F"), rtol=1e-15)
    pd, Rd = arr(fns.tip_pose(table[7])[0]).ravel(), arr(fns.tip_pose(table[7])[1])
    rows = restart_rows(model, features, pd, Rd)
    assert rows[0] == 7 and sorted(rows) == list(range(len(table)))  # nearest first; each row once
    r = arr(fns.ik_pose_residual(table[rows[1]], pd, Rd)[0]).ravel()
    costs = [float(np.sum(arr(fns.ik_pose_residual(u, pd, Rd)[0]) ** 2)) for u in table]
    assert abs(float(r @ r) - sorted(costs)[1]) <= 1e-12  # restart 2 is the second nearest
    # targets whose first attempt fails: the same restarts, steps and result in C and Python
    rng = np.random.default_rng(5)
    us = configs(rng, 3000, 0.9, 1.55)
    P, Q, _ = poses(fns, us)
    c = solve_ik_batch(model, P, Q, threads=2)
    hard = np.flatnonzero(c.restarts > 0)[:25]
    assert len(hard) >= 10
    py = solve_ik_batch(model, P[hard], Q[hard], backend="python")
    np.testing.assert_array_equal(py.restarts, c.restarts[hard])
    np.testing.assert_array_equal(py.iterations, c.iterations[hard])
    np.testing.assert_array_equal(py.converged, c.converged[hard])
    np.testing.assert_allclose(py.u, c.u[hard], atol=1e-9)
    assert c.converged.mean() >= 0.999
    # the worst case is bounded by the budget: 13 attempts of 20 steps, one attempt's 20 more, a polish of 80
    s = IKSettings()
    assert c.iterations.max() <= (s.max_restarts + 1 + EXTEND_ITER) * s.max_iter + 4 * s.max_iter


# configurations (bending vectors) whose targets the straight start handles badly
PINNED = [-1.0224994196918444, 0.8916284321137272, -0.49223698014617606, 1.4389445736348825,
          -0.8178417019783202, 0.4547691346061594]  # every section bent near its bound
VALLEY = [-0.3551053643991161, 0.15194251540715376, -1.1656849418226252, 0.9845753985224347,
          -0.3505039057165689, 0.16093090498850693]  # sections 1 and 3 alike: a long curved valley
SLOW = [1.1727970564380177, 0.36110582319432794, -0.357447762195551, 1.435074783593239,
        1.2446865886827412, 0.35766540609338165]


def first_attempt(model, fns, u_true, **kw):
    """The IK's first attempt at u_true's tip pose from the straight start, in Python."""
    p, R = (arr(x) for x in fns.tip_pose(u_true))
    p = p.ravel()
    ptol = IKSettings().position_tol / model.total_length

    def evaluate(u):
        r, A, g = fns.ik_pose_normal(u, p, R)
        return arr(r).ravel(), arr(A), arr(g).ravel()

    def done(u, r):
        return np.linalg.norm(r[:3]) <= ptol and np.linalg.norm(r[3:]) <= IKSettings().orientation_tol

    return levenberg_marquardt(evaluate, np.zeros(6), done, IKSettings().max_iter, np.array(model.max_bending),
                               lambda_init=IK_MU_INIT, scaled=True, **kw), p, R


def test_attempt_run_into_the_bounds_is_given_up_early(model, fns):
    out, p, R = first_attempt(model, fns, PINNED, abandon=True)
    assert out.status == "max_iter" and out.iterations == PINNED_ITER
    assert sections_on_bound(out.u, model.max_bending) >= PINNED_SECTIONS
    assert 0.5 * float(out.r @ out.r) > PINNED_COST
    # left alone it stays there: no lower cost after all its steps
    rest, _, _ = first_attempt(model, fns, PINNED, abandon=False)
    assert rest.iterations > PINNED_ITER and rest.status != "done"
    assert float(rest.r @ rest.r) > 0.99 * float(out.r @ out.r)
    # both backends give it up there and solve it from the start table
    q = rotation_to_quaternion(R)
    c = solve_ik_batch(model, p[None], q[None])
    py = solve_ik_batch(model, p[None], q[None], backend="python")
    assert c.converged.all() and c.restarts[0] >= 1
    np.testing.assert_array_equal(py.iterations, c.iterations)
    np.testing.assert_array_equal(py.restarts, c.restarts)


def test_geodesic_acceleration_is_the_second_directional_derivative(fns):
    rng = np.random.default_rng(3)
    for _ in range(5):
        u, v = rng.uniform(-1.2, 1.2, 6), rng.normal(size=6)
        h = arr(fns.ik_pose_accel(u, v)).ravel()
        z3, z33 = np.zeros(3), np.zeros((3, 3))

        def second_difference(e):
            r = [arr(fns.ik_pose_residual(u + x * v, z3, z33)[0]).ravel() for x in (-e, 0.0, e)]
            return (r[0] - 2 * r[1] + r[2]) / e ** 2

        rvv = (4 * second_difference(1e-3) - second_difference(2e-3)) / 3  # Richardson: error O(e^4)
        J = arr(fns.ik_pose_residual(u, z3, z33)[1])
        np.testing.assert_allclose(h, J.T @ rvv, rtol=1e-6, atol=1e-7 * np.abs(h).max())


def test_slow_attempt_goes_on_with_geodesic_acceleration(model, fns):
    steps = EXTEND_ITER * IKSettings().max_iter
    cut, p, R = first_attempt(model, fns, VALLEY, abandon=True)
    assert cut.status == "max_iter" and 0.5 * float(cut.r @ cut.r) < CLOSE_COST  # close, yet not done

    def accel(u, du):
        return arr(fns.ik_pose_accel(u, du)).ravel()

    fast, _, _ = first_attempt(model, fns, VALLEY, abandon=True, extend=(steps, accel))
    plain, _, _ = first_attempt(model, fns, VALLEY, abandon=True, extend=(steps, lambda u, du: np.zeros(6)))
    assert fast.status == "done" and fast.extended and fast.iterations < IKSettings().max_iter + steps
    assert plain.status == "max_iter" and plain.extended  # the same steps without the acceleration crawl on
    np.testing.assert_allclose(fast.u, VALLEY, atol=1e-7)
    # both backends, and the C batch's lanes, take the same steps to the same result
    us = np.array([VALLEY, SLOW, PINNED])
    P, Q, _ = poses(fns, us)
    c = solve_ik_batch(model, P, Q)
    py = solve_ik_batch(model, P, Q, backend="python")
    assert c.converged.all() and c.iterations[0] == fast.iterations and c.restarts[0] == 0
    np.testing.assert_array_equal(py.iterations, c.iterations)
    np.testing.assert_array_equal(py.restarts, c.restarts)
    np.testing.assert_allclose(py.u, c.u, atol=1e-9)
    one = [solve_ik_batch(model, P[k:k + 1], Q[k:k + 1]) for k in range(len(us))]  # one row: no lanes
    np.testing.assert_array_equal([s.iterations[0] for s in one], c.iterations)
    np.testing.assert_array_equal(np.array([s.u[0] for s in one]), c.u)


def test_iteration_cap_returns_the_best_so_far(model, fns):
    rng = np.random.default_rng(8)
    us = configs(rng, 200, 0.5, 1.5)
    P, Q, _ = poses(fns, us)
    free = solve_ik_batch(model, P, Q)
    for cap in (1, 3, 12):
        s = IKSettings(max_total_iter=cap)
        c = solve_ik_batch(model, P, Q, settings=s)
        assert c.iterations.max() <= cap
        # converged exactly where the free solve converged within the cap, with the same result
        quick = free.converged & (free.iterations <= cap)
        np.testing.assert_array_equal(c.converged, quick)
        np.testing.assert_array_equal(c.u[quick], free.u[quick])
        # a capped, unconverged answer is recomputed from its configuration and says so
        miss = ~c.converged
        assert np.all((c.position_error[miss] > 1e-9) | (c.orientation_error[miss] > 1e-9))
        np.testing.assert_allclose(c.position_error, np.linalg.norm(c.tip_position - P, axis=1), atol=0)
        py = solve_ik_batch(model, P[:8], Q[:8], settings=s, backend="python")
        np.testing.assert_array_equal(py.iterations, c.iterations[:8])
        np.testing.assert_allclose(py.u, c.u[:8], atol=1e-9)
    # the cap continues across calls as the firmware loop does: warm starts reach a target that the
    # first attempt reaches (a far jump into another basin needs restarts, so an uncapped solve)
    k = int(np.flatnonzero((free.restarts == 0) & (free.iterations > 6))[0])
    u = np.zeros(6)
    for _ in range(30):
        r = solve_ik_batch(model, P[k:k + 1], Q[k:k + 1], settings=IKSettings(max_total_iter=3),
                           start=u)
        u = r.u[0]
        if r.converged[0]:
            break
    assert r.converged[0] and r.position_error[0] <= 1e-9


def test_a_step_out_of_an_active_bound_is_held(model):
    from pcckit.solvers.lm import hold_bounds

    rng = np.random.default_rng(4)
    radii = np.array(model.max_bending)
    M = rng.normal(size=(12, 6))
    A = M.T @ M
    u = rng.uniform(-0.5, 0.5, 6)
    u[:2] = radii[0] * np.array([0.6, 0.8])  # section 1 on its bound
    n = u[:2] / np.linalg.norm(u[:2])
    g = -(A + 1e-3 * np.eye(6)) @ np.concatenate([0.3 * n, rng.normal(size=4) * 0.1])  # plain step: outwards
    du = -np.linalg.solve(A + 1e-3 * np.eye(6), g)
    assert du[:2] @ n > 0.1
    held = hold_bounds(u, du, A, g, 1e-3, radii)
    assert abs(held[:2] @ n) < 1e-2 * (du[:2] @ n)  # the radial direction held
    assert g @ held < 0  # still a descent direction of the model
    # inside the bound, or a step inwards: unchanged
    inside = u.copy()
    inside[:2] *= 0.9
    np.testing.assert_array_equal(hold_bounds(inside, du, A, g, 1e-3, radii), du)
    np.testing.assert_array_equal(hold_bounds(u, -du, A, -g, 1e-3, radii), -du)
