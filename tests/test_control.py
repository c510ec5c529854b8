"""Plant, controllers and closed loop: statics, QP against independent solvers, convergence."""

import json
import subprocess
import sys

import numpy as np
import osqp
import pytest
import scipy.sparse as sp
from scipy.linalg import solve_triangular
from scipy.optimize import LinearConstraint, lsq_linear, minimize

from pcckit.codegen.qp import SETTINGS
from hypothesis import given, settings
from hypothesis import strategies as hs

from pcckit.native.clib import load
from pcckit.sim.control import PIDCascade, QPController, solve_box_qp
from pcckit.sim.plant import IMUs, Plant
from pcckit.sim.simulate import Scenario, simulate
from pcckit.model import ModelError, load_model, parse_model
from pcckit.symbolic import model_functions
from pcckit.symbolic.control import QP_PARAMS, qp_functions, qp_parameters, tendon_jacobian

from conftest import arr

SECTION = '[[sections]]\nlength = 0.1\npitch_radius = 0.01\ntendon_angles_deg = [0, 90, 180, 270]\nmax_bending = 1.5\n'


def test_tendon_lengths_by_hand():
    """One section bent by alpha towards +y (u = (0, alpha)): the tendon on the inside of the arc
    (90 deg) runs at radius R - r and is L - r alpha long, the outer one L + r alpha, the two on
    the neutral plane L."""
    import tomllib

    m = parse_model(tomllib.loads('name = "one"\n' + SECTION))
    alpha = 0.5
    lengths = arr(model_functions(m).tendon_lengths(np.array([0.0, alpha]))[0]).ravel()
    np.testing.assert_allclose(lengths, [0.1, 0.1 - 0.01 * alpha, 0.1, 0.1 + 0.01 * alpha], atol=1e-15)


def test_plant_rests_and_balances_forces(model):
    plant = Plant(model)
    for _ in range(300):
        plant.step(np.zeros(model.n_tendons))
    assert np.abs(plant.state.u).max() < 1e-12
    np.testing.assert_allclose(plant.tensions(), model.plant.pretension, rtol=1e-9)
    # pull one tendon of section 1 in by 1 mm: the robot settles where tendon forces and
    # backbone elasticity balance (statics of eq. (11)), and that tendon got shorter
    cmd = np.zeros(model.n_tendons)
    cmd[0] = -0.005
    for _ in range(200):
        plant.step(cmd)
    for _ in range(3000):
        plant.step(np.zeros(model.n_tendons))
    u = plant.state.u
    assert np.abs(plant.state.du).max() < 1e-6
    J = tendon_jacobian(model)
    residual = -J.T @ plant.tensions() - plant.stiffness * u
    assert np.abs(residual).max() < 1e-6 * np.abs(J.T @ plant.tensions()).max() + 1e-9
    assert (J @ u)[0] < -5e-4


def test_plant_period_equals_the_integration_written_out(model):
    """One control period of the plant (a CasADi function of the period) against the module's
    dynamics integrated here in numpy: motors, then semi-implicit Euler, p.substeps times."""
    plant, p = Plant(model), model.plant
    rng = np.random.default_rng(4)
    J, M = tendon_jacobian(model), model.n_tendons
    plant.state.u = rng.uniform(-0.3, 0.3, model.n_config)
    plant.state.du = rng.uniform(-1, 1, model.n_config)
    plant.state.motor_velocity = rng.uniform(-0.01, 0.01, M)
    u, du, enc, v = (np.array(x, float) for x in (plant.state.u, plant.state.du, plant.state.encoder,
                                                   plant.state.motor_velocity))
    command = rng.uniform(-2, 2, M) * p.motor_max_velocity  # some beyond the limit
    target = np.clip(command, -p.motor_max_velocity, p.motor_max_velocity)
    h = p.time_step / p.substeps
    for _ in range(p.substeps):
        accel = np.clip((target - v) / p.motor_time_constant, -p.motor_max_acceleration, p.motor_max_acceleration)
        v = v + h * accel
        enc = enc + h * v
        T = p.tendon_stiffness * np.maximum(plant.l0 + J @ u - enc - p.tendon_slack, 0.0)
        force = -J.T @ T - plant.stiffness * u - p.backbone_damping * du - p.tendon_friction * J.T @ (J @ du)
        du = du + h * force / plant.inertia
        u = u + h * du
    info = plant.step(command)
    for got, want in ((plant.state.u, u), (plant.state.du, du), (plant.state.encoder, enc),
                      (plant.state.motor_velocity, v)):
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(info.tension, plant.tensions(), rtol=1e-12, atol=1e-12)
    assert info.slack == int(np.count_nonzero(info.tension <= 0))


def test_gyro_rates_equal_the_euler_rate_formula(model):
    """The IMUs' roll and pitch rates: the body angular velocity between two readings (from the
    rotation between them, small-angle) turned into Euler-angle rates, checked against a finite
    difference of the roll and pitch themselves."""
    import dataclasses

    from pcckit.geometry import to_bending

    p = dataclasses.replace(model.plant, imu_noise=0.0, imu_bias=0.0, gyro_noise=0.0, gyro_bias=0.0)
    imus = IMUs(dataclasses.replace(model, plant=p), p.time_step)
    u0 = to_bending([[0.4, 0.3], [0.5, -1.0], [0.3, 2.0]])
    du = np.array([0.2, -0.1, 0.3, 0.1, -0.2, 0.25])
    rp0, _ = imus.read(u0)
    rp1, rate = imus.read(u0 + p.time_step * du)
    np.testing.assert_allclose(rate, (rp1 - rp0) / p.time_step, rtol=2e-3, atol=1e-6)


def test_evaluator_gives_the_functions_own_numbers(model):
    """Evaluator(fn)(x) is fn(x) bit for bit, for one- and two-output functions, and copies."""
    from pcckit.symbolic.evaluator import Evaluator

    fns = model_functions(model)
    rng = np.random.default_rng(2)
    for fn in (fns.tip_pose, fns.disk_poses, fns.imu_roll_pitch, fns.tendon_lengths):
        ev = Evaluator(fn)
        for _ in range(5):
            u = rng.uniform(-1, 1, model.n_config)
            want = fn(u)
            want = want if isinstance(want, (list, tuple)) else [want]
            got = ev(u)
            assert len(got) == len(want)
            for g, w in zip(got, want):
                assert g.shape == np.asarray(w).shape and np.array_equal(g, np.asarray(w, float))
        kept = ev(np.zeros(model.n_config))[0]
        ev(np.ones(model.n_config))
        assert np.array_equal(kept, np.asarray(fn(np.zeros(model.n_config))[0] if fn.n_out() > 1 else fn(np.zeros(model.n_config)), float))


def test_plant_counts_limit_violations(model):
    plant = Plant(model)
    p = model.plant
    ok = np.full(model.n_tendons, p.motor_max_acceleration * p.time_step * 0.5)
    assert plant.step(ok).violations == 0
    too_fast = ok.copy()
    too_fast[2] = p.motor_max_velocity * 2
    assert plant.step(too_fast).violations == 1  # beyond both limits, counted once
    assert np.abs(plant.state.motor_velocity).max() <= p.motor_max_velocity + 1e-15


def test_raw_imu_filter_tracks_attitude(model):
    fns = model_functions(model)
    u = np.array([0.3, -0.2, 0.4, 0.1, -0.3, 0.2])
    imu = IMUs(model, 1e-3, "raw", seed=3)
    for _ in range(2000):
        rp, rate = imu.read(u)
    truth = arr(fns.imu_roll_pitch(u)).ravel()
    # bias-free accelerometer: the filter settles within noise of the truth
    assert np.abs(rp - truth).max() < 5e-3
    assert np.abs(rate).max() < 0.5


def _qp_state(model, rng):
    fns = model_functions(model)
    nu, M = model.n_config, model.n_tendons
    uc = rng.uniform(-0.6, 0.6, nu)
    L = arr(fns.tendon_lengths(uc)[0]).ravel() - model.plant.tendon_slack - rng.uniform(1e-4, 6e-4, M)
    p_d = arr(fns.tip_pose(uc + rng.normal(0, 0.02, nu))[0]).ravel()
    return dict(p_d=p_d, dp_d=rng.normal(0, 0.01, 3), u_d=uc + rng.normal(0, 0.02, nu), du_d=rng.normal(0, 0.05, nu),
                u_c=uc, L_c=L)


def _qp_data(model, st, v_prev):
    Q = qp_functions(model)
    Px, q, Ax, lo, hi = (arr(x).ravel() for x in Q.qp_data(st["u_c"], st["u_d"], st["du_d"], st["p_d"], st["dp_d"],
                                                            st["L_c"], v_prev, qp_parameters(model)))
    P = sp.csc_matrix((Px, Q.P.row(), Q.P.colind()), shape=Q.P.shape)
    A = sp.csc_matrix((Ax, Q.A.row(), Q.A.colind()), shape=Q.A.shape)
    return P, q, A, lo, hi


def test_qp_against_osqp_python_and_a_dense_solve(model):
    """The generated C QP (one solve after a reset), exact and by OSQP, against OSQP's Python
    interface at 1e-9 and against a dense trust-region solve of the same problem: the exact solver
    to 1e-6 v_max, the OSQP controller to its tolerance."""
    exact, ctl = QPController(model), QPController(model, solver="osqp")
    v_max = model.plant.motor_max_velocity
    rng = np.random.default_rng(11)
    M = model.n_tendons
    for _ in range(8):
        st = _qp_state(model, rng)
        ctl.reset()
        exact.reset()
        args = (st["p_d"], st["dp_d"], st["u_d"], st["du_d"], st["u_c"], st["L_c"])
        got = ctl.step(*args)
        assert ctl.state.status in (1, 2) and ctl.state.fallbacks == 0
        got_exact = exact.step(*args)
        assert exact.state.status == 1 and exact.state.fallbacks == 0
        P, q, A, lo, hi = _qp_data(model, st, np.zeros(M))
        solver = osqp.OSQP()
        solver.setup(P, q, A, lo, hi, **{**SETTINGS, "eps_abs": 1e-9, "eps_rel": 1e-9, "max_iter": 100000})
        ref = solver.solve(raise_error=False).x
        H = (P + sp.triu(P, 1).T).toarray()
        Ad = A.toarray()
        upper = np.where(hi < 1e19, hi, np.inf)
        dense = minimize(lambda x: 0.5 * x @ H @ x + q @ x, np.zeros(M), jac=lambda x: H @ x + q,
                         hess=lambda x: H, constraints=[LinearConstraint(Ad, lo, upper)], method="trust-constr",
                         options={"gtol": 1e-12, "xtol": 1e-14, "maxiter": 5000})
        assert dense.status in (1, 2), dense.message
        np.testing.assert_allclose(ref, dense.x, atol=1e-4)  # scaled units: 1e-4 v_max
        np.testing.assert_allclose(got / v_max, ref[:M], atol=2e-2)
        np.testing.assert_allclose(got_exact / v_max, ref[:M], atol=1e-6)
    ctl.close()


def _kkt_violation(H, q, lo, hi, x):
    """The largest violation of the box QP's optimality conditions at x."""
    g = H @ x + q
    free, fixed = (x > lo) & (x < hi), lo == hi  # a fixed variable's multiplier may have either sign
    at_lo, at_hi = (x <= lo) & ~free & ~fixed, (x >= hi) & ~free & ~fixed
    return max(np.max(np.abs(g[free]), initial=0.0), np.max(-g[at_lo], initial=0.0),
               np.max(g[at_hi], initial=0.0), np.max(lo - x), np.max(x - hi))


def _bvls_box_qp(H, q, lo, hi):
    """The box QP's solution by a second solver: scipy's bounded-variable least squares (Stark and
    Parker) on 0.5 |L^T x + L^-1 q|^2 with H = L L^T, the fixed variables (lo == hi) eliminated."""
    free, x = lo < hi, lo.astype(float).copy()
    if free.any():
        L = np.linalg.cholesky(H[np.ix_(free, free)])
        qf = q[free] + H[np.ix_(free, ~free)] @ lo[~free]
        res = lsq_linear(L.T, -solve_triangular(L, qf, lower=True), bounds=(lo[free], hi[free]), method="bvls",
                         tol=1e-15, max_iter=200)  # its default, n iterations, ran out on 2 of 5,000 QPs
        assert res.success, res.message
        x[free] = res.x
    return x


@settings(max_examples=300, deadline=None)
@given(seed=hs.integers(0, 2**32 - 1), warm=hs.booleans())
def test_box_qp_solver_against_bvls(model, seed, warm):
    """pcc_boxqp_solve on random strictly convex box QPs (9 variables, random and warm working
    sets) gives the unique solution, found independently by a second solver (BVLS)."""
    rng = np.random.default_rng(seed)
    n = model.n_tendons
    A = rng.normal(size=(n, n))
    H = A @ A.T + rng.uniform(0.01, 1.0) * np.eye(n)
    q = rng.normal(size=n) * rng.uniform(0.1, 10.0)
    lo = -rng.uniform(0, 1, n)
    hi = lo + rng.uniform(0, 2, n)
    fixed = rng.random(n) < 0.1  # lo == hi: a variable with no freedom
    hi[fixed] = lo[fixed]
    active = rng.integers(-1, 2, n) if warm else None
    st, x, act, it = solve_box_qp(H, q, lo, hi, x0=rng.uniform(-2, 2, n), active=active, model=model)
    assert st == 0 and 1 <= it <= 100
    assert np.all(x >= lo) and np.all(x <= hi)
    assert _kkt_violation(H, q, lo, hi, x) < 1e-9
    np.testing.assert_allclose(x, _bvls_box_qp(H, q, lo, hi), atol=1e-8)
    np.testing.assert_array_equal(x[act < 0], lo[act < 0])
    np.testing.assert_array_equal(x[act > 0], hi[act > 0])


def test_box_qp_solver_cap_and_bad_input(model):
    """At the iteration cap the solver says so (PCC_NOT_CONVERGED) and returns a feasible point no
    worse than its start; bad data is rejected with a status, not solved."""
    rng = np.random.default_rng(5)
    n = model.n_tendons
    A = rng.normal(size=(n, n))
    H, q = A @ A.T + 0.05 * np.eye(n), 5 * rng.normal(size=n)
    lo, hi = -0.3 * np.ones(n), 0.3 * np.ones(n)
    cost = lambda x: 0.5 * x @ H @ x + q @ x  # noqa: E731
    st, x_ref, _, it_ref = solve_box_qp(H, q, lo, hi, model=model)
    assert st == 0 and it_ref > 1
    st, x, _, it = solve_box_qp(H, q, lo, hi, max_iter=1, model=model)
    assert st == 1 and it == 1  # PCC_NOT_CONVERGED
    assert np.all(x >= lo) and np.all(x <= hi) and cost(x) <= cost(np.zeros(n)) + 1e-12
    assert cost(x) > cost(x_ref)
    assert solve_box_qp(H, q, hi, lo, model=model)[0] == -1  # lo > hi: PCC_ERR_INPUT
    assert solve_box_qp(H, np.full(n, np.nan), lo, hi, model=model)[0] == -1
    assert solve_box_qp(-H, q, lo, hi, model=model)[0] < 0  # not positive definite


def test_dense_qp_data_equals_the_sparse_one(model):
    """qp_dense (assembled from its factors) and qp_data (the Hessian and gradient of the cost)
    give the same QP, in CasADi and in the generated C."""
    Q = qp_functions(model)
    lib = load(model, "double")
    rng = np.random.default_rng(3)
    M = model.n_tendons
    for _ in range(5):
        st = _qp_state(model, rng)
        args = (st["u_c"], st["u_d"], st["du_d"], st["p_d"], st["dp_d"], st["L_c"], rng.uniform(-0.01, 0.01, M),
                qp_parameters(model))
        Px, q, _, lo, hi = (arr(a).ravel() for a in Q.qp_data(*args))
        P = np.zeros((M, M))
        P[Q.P.get_triplet()] = Px
        H, qd, lo2, hi2 = (arr(a) for a in Q.qp_dense(*args))
        np.testing.assert_allclose(H, H.T, rtol=0, atol=0)
        np.testing.assert_allclose(np.triu(H), P, rtol=1e-12, atol=1e-12 * np.abs(P).max())
        np.testing.assert_allclose(qd.ravel(), q, rtol=1e-10, atol=1e-12 * np.abs(q).max())
        np.testing.assert_array_equal(lo2.ravel(), lo)
        Hc, qc, _, _ = lib.evaluate("qp_dense", *args)
        np.testing.assert_allclose(Hc, H, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(qc.ravel(), qd.ravel(), rtol=1e-10, atol=1e-15)


def test_exact_qp_controller_threads_share_no_state(model):
    """Exact QP controllers keep all their state in their own structs: two run interleaved and in
    threads give the commands each gives alone."""
    from concurrent.futures import ThreadPoolExecutor

    rng = np.random.default_rng(9)
    states = [_qp_state(model, rng) for _ in range(30)]
    seqs = [[(s["p_d"], s["dp_d"], s["u_d"], s["du_d"], s["u_c"], s["L_c"]) for s in states[i::2]] for i in range(2)]

    def run(seq):
        c = QPController(model)
        return np.array([c.step(*a) for a in seq])

    alone = [run(seq) for seq in seqs]
    with ThreadPoolExecutor(2) as pool:
        together = list(pool.map(run, seqs))
    for a, b in zip(alone, together):
        np.testing.assert_array_equal(a, b)


def test_pid_cascade_signs(model):
    """A desired bend of section 1 towards +y asks for shortening the tendons on the +y side."""
    pid = PIDCascade(model)
    u_d = np.zeros(model.n_config)
    u_d[1] = 0.2
    zeros = np.zeros(model.n_config)
    straight = np.array([np.pi, 0.0] * model.n_sections)  # what the hanging robot's IMUs read when straight
    cmd = pid.step(u_d, zeros, straight, zeros, np.zeros(model.n_tendons))
    J = tendon_jacobian(model)
    assert np.all(np.sign(cmd[np.abs(J[:, 1]) > 1e-3]) == np.sign(J[np.abs(J[:, 1]) > 1e-3, 1]))


def test_pid_integrators_saturate(model):
    """A bend the motors never follow (stalled: measured velocity 0, attitude unchanged) for 20 s:
    each integral stays within what the motors can do, and when the error reverses the command
    follows within a few periods instead of unwinding for seconds."""
    pid = PIDCascade(model)
    v_max, I_v, I_w = model.plant.motor_max_velocity, model.control.motor_integral_gain, model.control.rate_integral_gain
    r_min = min(s.pitch_radius for s in model.sections)
    u_d = np.zeros(model.n_config)
    u_d[1] = 0.2
    zeros, M = np.zeros(model.n_config), model.n_tendons
    straight = np.array([np.pi, 0.0] * model.n_sections)  # the hanging robot's IMUs, straight
    for _ in range(20000):
        cmd = pid.step(u_d, zeros, straight, zeros, np.zeros(M))
    vi, ri = np.ctypeslib.as_array(pid.state.velocity_integral), np.ctypeslib.as_array(pid.state.rate_integral)
    assert np.all(np.abs(vi) <= v_max / I_v * (1 + 1e-12)) and np.all(np.abs(ri) <= v_max / r_min / I_w * (1 + 1e-12))
    assert np.abs(cmd).max() > v_max  # saturated all along: unclamped integrals would have wound up
    j = int(np.argmax(np.abs(cmd)))
    sign = np.sign(cmd[j])
    for k in range(1, 2000):
        if np.sign(pid.step(-u_d, zeros, straight, zeros, np.zeros(M))[j]) == -sign:
            break
    assert k < 50


@pytest.mark.parametrize("controller", ["pid", "qp", "osqp"])
def test_closed_loop_reaches_a_static_target(model, controller):
    fns = model_functions(model)
    goal = arr(fns.tip_pose(np.array([0.25, 0.1, -0.1, 0.2, 0.15, -0.05]))[0]).ravel()
    hold = Scenario("hold", "static target", lambda t: goal, 3.0)
    m = simulate(model, hold, controller).metrics()
    assert m["ik_failures"] == 0 and m["fk_failures"] == 0
    final = m["max_tip_error"] if m["settling_time"] is not None else None
    assert m["settling_time"] is not None and m["settling_time"] < 2.0, m
    assert final is not None


def test_bad_gains_in_model_file(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('name = "bad"\n[control]\nattitude_gain = -1.0\n' + SECTION)
    with pytest.raises(ModelError, match=r"control\.attitude_gain: expected a positive number"):
        load_model(path)
    proc = subprocess.run([sys.executable, "-m", "pcckit.cli", "simulate", "--scenario", "triangle",
                           "--model", str(path)], capture_output=True, text=True)
    assert proc.returncode == 2 and "attitude_gain" in proc.stderr and "Traceback" not in proc.stderr
    path.write_text('name = "bad"\n[plant]\nmotor_max_velocity = "fast"\n' + SECTION)
    with pytest.raises(ModelError, match=r"plant\.motor_max_velocity"):
        load_model(path)


def test_simulate_cli_plot(tmp_path):
    png = tmp_path / "run.png"
    proc = subprocess.run([sys.executable, "-m", "pcckit.cli", "simulate", "--scenario", "hku", "--duration", "0.5",
                           "--plot", str(png)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and "rms_tip_error" in proc.stdout
    proc = subprocess.run([sys.executable, "-m", "pcckit.cli", "simulate", "--scenario", "hku",
                           "--plot", str(tmp_path / "missing" / "run.png")], capture_output=True, text=True)
    assert proc.returncode == 2 and "does not exist" in proc.stderr


def test_simulate_cli_json_and_bad_input():
    proc = subprocess.run([sys.executable, "-m", "pcckit.cli", "simulate", "--scenario", "circle3d",
                           "--speed", "1.3", "--duration", "0.5", "--json"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    m = json.loads(proc.stdout)
    for key in ("rms_tip_error", "max_tip_error", "settling_time", "limit_violations"):
        assert key in m
    assert m["speed_rad_s"] == 1.3
    for bad in (["--speed", "nan"], ["--speed", "-1"], ["--duration", "0"]):
        proc = subprocess.run([sys.executable, "-m", "pcckit.cli", "simulate", "--scenario", "circle3d", *bad],
                              capture_output=True, text=True)
        assert proc.returncode == 2 and "Traceback" not in proc.stderr, bad
    assert len(QP_PARAMS) == len(qp_parameters(load_model()))


def test_experiments_script_runs(tmp_path):
    """scripts/experiments.py in its short form writes figures, JSON and the results table."""
    proc = subprocess.run([sys.executable, "scripts/experiments.py", "--figs", "7", "9", "--quick", "--out",
                           str(tmp_path), "--table", str(tmp_path / "table.md")], capture_output=True, text=True,
                          cwd=str(__import__("pathlib").Path(__file__).resolve().parents[1]), timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    fig9 = json.loads((tmp_path / "fig9.json").read_text())
    assert set(fig9) == {"0.52", "1.30", "2.61"} and fig9["0.52"]["qp"]["limit_violations"] == 0
    assert (tmp_path / "fig7_ik.png").stat().st_size > 10000
    assert "| 0.52 rad/s | 0.025 (2.5 mm) |" in (tmp_path / "table.md").read_text()


def test_controllers_reject_bad_input(model):
    nu, M = model.n_config, model.n_tendons
    pid, qp = PIDCascade(model), QPController(model)
    z = np.zeros(nu)
    for bad in (np.nan, np.inf, 1e9):
        u = z.copy()
        u[2] = bad
        with pytest.raises(RuntimeError, match="status -1"):
            pid.step(u, z, z, z, np.zeros(M))
        with pytest.raises(RuntimeError, match="status -1"):
            qp.step([0, 0, 0.3], [0, 0, 0], z, z, u, np.full(M, 0.1))


def test_closed_loop_on_a_user_model(tmp_path, monkeypatch):
    """A two-section model with four tendons per section: generated (kinematics and QP) into the
    cache, compiled, and run in closed loop with both controllers."""
    monkeypatch.setenv("PCCKIT_CACHE", str(tmp_path / "cache"))
    path = tmp_path / "two.toml"
    path.write_text('name = "two"\n' + "".join(
        f"[[sections]]\nlength = 0.18\npitch_radius = 0.012\ntendon_angles_deg = [{a}, {a + 90}, {a + 180}, {a + 270}]\n"
        "max_bending = 1.5\n" for a in (0, 45)))
    m = load_model(path)
    assert m.n_tendons == 8
    for controller in ("qp", "osqp", "pid"):
        r = simulate(m, "circle3d", controller, duration=0.5).metrics()
        assert r["ik_failures"] == 0 and r["fk_failures"] == 0
        assert r["rms_tip_error"] < (2e-2 if controller == "pid" else 1e-3), r
