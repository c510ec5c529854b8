"""The iterated EKF (pcckit.solvers.estimate) and its models (pcckit.symbolic.estimation): the
measurement model against scipy-built arcs and finite differences, the update against the Kalman
filter's formulas and a batch least-squares posterior on a linear-Gaussian problem, the covariance's
consistency on data drawn from the filter's own model, bad input, and the estimator in simulate's
loop against FK on the same run."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pcc_reference import arcs
from pcckit.model import load_model
from pcckit.results import InputError
from pcckit.solvers.estimate import Estimator, EstimatorSettings, nees
from pcckit.symbolic.estimation import layout_of, measurement_function, measurement_groups

MODEL = load_model(None)
LAY = layout_of(MODEL)
N, M = MODEL.n_sections, MODEL.n_tendons
CHI2_95 = {3: (0.2158, 9.348)}


def _u(alpha_beta):
    ab = np.asarray(alpha_beta, float).reshape(-1, 2)
    return np.column_stack([ab[:, 0] * np.sin(ab[:, 1]), ab[:, 0] * np.cos(ab[:, 1])]).ravel()


def _alpha_beta(u):
    uu = np.asarray(u, float).reshape(-1, 2)
    return np.column_stack([np.hypot(uu[:, 0], uu[:, 1]), np.arctan2(uu[:, 0], uu[:, 1])])


def _imu_rotations(u):
    """The IMUs' rotations in the base frame: scipy arcs, then the model file's mountings."""
    _, disk_R, _ = arcs(MODEL, _alpha_beta(u))
    out = []
    for R, sec in zip(disk_R, MODEL.sections):
        roll, pitch, yaw = sec.imu_mounting_rpy
        out.append(R * Rotation.from_euler("ZYX", [yaw, pitch, roll]))
    return out


def _state(rng):
    x = np.zeros(LAY.nx)
    x[LAY.u] = _u(np.column_stack([rng.uniform(0.1, 0.6, N), rng.uniform(-3, 3, N)]))
    x[LAY.du] = rng.normal(0, 0.5, LAY.nu)
    x[LAY.bias] = rng.normal(0, 0.01, 3 * N)
    x[LAY.tension] = rng.uniform(2, 10, M)
    return x


def test_the_imus_read_gravity_and_the_body_rate_of_scipy_arcs():
    rng = np.random.default_rng(1)
    x = _state(rng)
    z = np.asarray(measurement_function(MODEL)(x, np.zeros(M))[0], float).ravel()
    g = np.linalg.norm(MODEL.gravity)
    up = -np.asarray(MODEL.gravity) / g
    u, du, h = x[LAY.u], x[LAY.du], 1e-6
    R0, Rp, Rm = _imu_rotations(u), _imu_rotations(u + h * du), _imu_rotations(u - h * du)
    groups = measurement_groups(MODEL)
    for i in range(N):
        acc = z[groups["accelerometers"][3 * i:3 * i + 3]]
        np.testing.assert_allclose(acc, g * R0[i].inv().apply(up), atol=1e-12)
        # the body angular velocity: R^T dR/dt by central differences of the scipy rotations
        W = R0[i].as_matrix().T @ (Rp[i].as_matrix() - Rm[i].as_matrix()) / (2 * h)
        w = 0.5 * np.array([W[2, 1] - W[1, 2], W[0, 2] - W[2, 0], W[1, 0] - W[0, 1]])
        gyro = z[groups["gyroscopes"][3 * i:3 * i + 3]]
        np.testing.assert_allclose(gyro, w + x[LAY.bias][3 * i:3 * i + 3], atol=1e-7)


def test_the_encoders_and_the_statics_rows():
    """Encoders: the C library's tendon lengths less the zero and the stretch T / k. Statics: the
    PCC plant's own forces (pcckit.sim.plant: stiffness, damping, friction, tendon Jacobian)."""
    from pcckit.native.clib import load
    from pcckit.sim.plant import Plant

    rng = np.random.default_rng(2)
    x, c = _state(rng), rng.normal(0, 1e-3, M)
    z = np.asarray(measurement_function(MODEL)(x, c)[0], float).ravel()
    groups = measurement_groups(MODEL)
    u, du, T = x[LAY.u], x[LAY.du], x[LAY.tension]
    lengths = load(MODEL, "double").maps(u)[2]
    np.testing.assert_allclose(z[groups["encoders"]], lengths - c - T / MODEL.plant.tendon_stiffness, atol=1e-14)
    plant = Plant(MODEL)
    force = -plant.J.T @ T - plant.stiffness * u - MODEL.plant.backbone_damping * du - plant.friction @ du
    np.testing.assert_allclose(z[groups["statics"]], -force, rtol=1e-12, atol=1e-12)


def test_the_measurement_jacobian_matches_finite_differences():
    rng = np.random.default_rng(3)
    f = measurement_function(MODEL)
    for _ in range(3):
        x, c = _state(rng), rng.normal(0, 1e-3, M)
        H = np.asarray(f(x, c)[1], float)
        h = 1e-6
        fd = np.column_stack([(np.asarray(f(x + h * e, c)[0], float) - np.asarray(f(x - h * e, c)[0], float)).ravel()
                              / (2 * h) for e in np.eye(LAY.nx)])
        np.testing.assert_allclose(H, fd, atol=1e-6 * max(1.0, np.abs(H).max()))


class LinearEstimator(Estimator):
    """The estimator with a linear measurement model z = A x + b (a linear-Gaussian problem)."""

    def __init__(self, A, b, **kw):
        super().__init__(MODEL, **kw)
        self.A, self.b = A, b
        self.R = np.diag(np.random.default_rng(5).uniform(0.5, 2.0, len(A)) ** 2)

    def measure(self, x=None):
        return self.A @ (self.x if x is None else x) + self.b, self.A


def _linear_problem(seed=4, rows=12):
    rng = np.random.default_rng(seed)
    return rng.normal(0, 1, (rows, LAY.nx)), rng.normal(0, 1, rows), rng


def test_the_update_of_a_linear_model_is_the_kalman_filters():
    A, b, rng = _linear_problem()
    est = LinearEstimator(A, b)
    x0, P0 = rng.normal(0, 1, LAY.nx), est.P.copy()
    est.x = x0.copy()
    z = rng.normal(0, 1, len(A))
    iterations, converged = est.update(z)
    S = A @ P0 @ A.T + est.R
    K = P0 @ A.T @ np.linalg.inv(S)
    np.testing.assert_allclose(est.x, x0 + K @ (z - A @ x0 - b), rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(est.P, (np.eye(LAY.nx) - K @ A) @ P0, rtol=1e-8, atol=1e-12)
    assert converged and iterations == 2  # the second iterate repeats the first


def test_a_linear_gaussian_run_ends_at_the_batch_posterior():
    """Five periods of predict and update against the batch maximum a posteriori of all states at
    once (weighted least squares over the prior, the process and the measurements): the filter's
    last mean and covariance are the batch's last state's marginal."""
    A, b, rng = _linear_problem(rows=10)
    est = LinearEstimator(A, b)
    F, Q, R = est.F, est.Q, est.R
    m0, P0 = rng.normal(0, 1, LAY.nx), est.P.copy()
    est.x = m0.copy()
    K, nx = 5, LAY.nx
    zs = [rng.normal(0, 1, len(A)) for _ in range(K)]
    for z in zs:
        est.predict()
        est.update(z)
    # the batch: unknowns x_0..x_K; rows whitened by each block's Cholesky factor
    rows, rhs = [], []

    def block(W, cols, target):
        L = np.linalg.cholesky(np.linalg.inv(W))
        row = np.zeros((len(W), nx * (K + 1)))
        for k, Mk in cols:
            row[:, k * nx:(k + 1) * nx] = Mk
        rows.append(L.T @ row)
        rhs.append(L.T @ target)

    block(P0, [(0, np.eye(nx))], m0)
    for k in range(1, K + 1):
        block(Q, [(k, np.eye(nx)), (k - 1, -F)], np.zeros(nx))
        block(R, [(k, A)], zs[k - 1] - b)
    G, y = np.vstack(rows), np.concatenate(rhs)
    mean = np.linalg.lstsq(G, y, rcond=None)[0]
    cov = np.linalg.inv(G.T @ G)
    np.testing.assert_allclose(est.x, mean[K * nx:], rtol=1e-7, atol=1e-7)
    np.testing.assert_allclose(est.P, cov[K * nx:, K * nx:], rtol=1e-6, atol=1e-9)


def test_the_covariance_is_consistent_on_data_from_its_own_model():
    """States drawn from the filter's process model and readings from its measurement model with
    its noise: the tip's NEES lies in its 95 % chi-square band on about 95 % of the steps (at
    least 90 %), and the full state's mean NEES is near its dimension."""
    f = measurement_function(MODEL)
    inside, total, full = 0, 0, []
    for seed in range(4):
        rng = np.random.default_rng(100 + seed)
        est = Estimator(MODEL)
        lo = np.linalg.cholesky(est.P)
        x = est.x + lo @ rng.normal(size=LAY.nx)
        LQ, LR = np.linalg.cholesky(est.Q), np.linalg.cholesky(est.R)
        for k in range(150):
            x = est.F @ x + LQ @ rng.normal(size=LAY.nx)
            z = np.asarray(f(x, est.encoder_zero)[0], float).ravel()[est.rows] + LR @ rng.normal(size=len(est.rows))
            est.predict()
            est.update(z)
            e = est.estimate()
            tip = np.asarray(est._tip(x[LAY.u])[0], float).ravel()
            q = nees(e.tip_position - tip, e.tip_covariance)
            inside += CHI2_95[3][0] < q < CHI2_95[3][1]
            total += 1
            full.append(nees(est.x - x, est.P))
    assert inside / total >= 0.90, inside / total
    assert 0.8 * LAY.nx < np.mean(full) < 1.2 * LAY.nx, np.mean(full)


@pytest.mark.parametrize("accel, gyro, encoders, words", [
    (np.full((N, 3), np.nan), np.zeros((N, 3)), np.zeros(M), "not finite"),
    (np.zeros((N - 1, 3)), np.zeros((N, 3)), np.zeros(M), "accelerometer"),
    (np.zeros((N, 3)), np.zeros((N, 3)), np.zeros(M - 1), "encoder"),
    (np.zeros((N, 3)), np.zeros((N, 3)), np.array([math.inf] * M), "not finite"),
])
def test_a_bad_reading_is_one_line_and_leaves_the_state(accel, gyro, encoders, words):
    est = Estimator(MODEL)
    x, P = est.x.copy(), est.P.copy()
    with pytest.raises(InputError) as err:
        est.step(accel, gyro, encoders)
    assert words in str(err.value) and "\n" not in str(err.value)
    np.testing.assert_array_equal(est.x, x)
    np.testing.assert_array_equal(est.P, P)


@pytest.mark.parametrize("name, value", [("accel_noise", 0.0), ("gyro_noise", math.nan), ("max_iterations", 0),
                                         ("statics_noise", -1.0)])
def test_bad_settings_are_refused(name, value):
    with pytest.raises(InputError, match=name):
        Estimator(MODEL, EstimatorSettings.for_model(MODEL, **{name: value}))


def test_in_simulates_loop_the_ekf_estimates_the_tip_better_than_fk():
    """The same circle, plant and seed: the tip of the EKF's estimate (raw IMUs and encoders) is
    nearer the true tip than FK's (the IMUs' attitude output, with its bias), and the loop tracks."""
    from pcckit.sim.simulate import simulate

    fk = simulate(MODEL, "circle3d", "qp", speed=1.3, seed=3, duration=1.0).metrics()
    ekf = simulate(MODEL, "circle3d", "qp", speed=1.3, seed=3, duration=1.0, estimator="ekf").metrics()
    assert ekf["estimator"] == "ekf" and "fk_rms_tip_error" not in ekf
    assert ekf["estimate_rms_tip_error"] < 0.5 * fk["estimate_rms_tip_error"], (ekf, fk)
    assert ekf["rms_tip_error"] < 1e-3 and ekf.get("estimator_unconverged", 0) == 0


def test_the_tip_orientation_jacobian_matches_scipy_rotation_differences():
    """dtheta/du of the tip: the rotation vector of R(u + h e_k) R(u)^T over h (scipy arcs)."""
    from pcckit.symbolic.estimation import tip_function

    u = _u([[0.4, 0.3], [0.2, -2.0], [0.5, 1.2]])
    _, _, Jtheta = (np.asarray(a, float) for a in tip_function(MODEL)(u))
    h = 1e-6
    for k in range(LAY.nu):
        e = np.zeros(LAY.nu)
        e[k] = h
        Rp = arcs(MODEL, _alpha_beta(u + e))[1][-1]
        Rm = arcs(MODEL, _alpha_beta(u - e))[1][-1]
        np.testing.assert_allclose(Jtheta[:, k], (Rp * Rm.inv()).as_rotvec() / (2 * h), atol=1e-7)


def test_the_recording_carries_the_tip_pose_with_its_covariance(tmp_path):
    """simulate --record with the EKF: /pcckit/tip/estimated/covariance, read back by mcap's ROS 2
    decoder, holds the estimated tip and the estimator's covariance (symmetric, positive definite)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from pcckit.io.record import write_mcap
    from pcckit.sim.simulate import simulate

    result = simulate(MODEL, "circle3d", "qp", speed=1.3, duration=0.2, estimator="ekf", record=True)
    path = tmp_path / "run.mcap"
    write_mcap(path, MODEL, result)
    got = []
    with open(path, "rb") as fh:
        for _, channel, message, msg in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            if channel.topic == "/pcckit/tip/estimated/covariance":
                got.append((message.log_time, msg))
    assert len(got) == len(result.t[::10])
    for log_time, msg in got:
        k = int(round(log_time * 1e-9 / result.period))
        C = np.asarray(msg.pose.covariance, float).reshape(6, 6)
        np.testing.assert_allclose(C, result.log["tip_covariance"][k].reshape(6, 6), rtol=0, atol=0)
        assert np.allclose(C, C.T) and np.linalg.eigvalsh(C).min() > 0
        p = msg.pose.pose.position
        np.testing.assert_allclose((p.x, p.y, p.z), result.estimated[k], atol=1e-12)


def _run_cli(args, capsys):
    from pcckit.cli import main

    code = main(args)
    out = capsys.readouterr().out
    import json

    return code, [json.loads(line) for line in out.splitlines()]


def test_pcckit_estimate_offline_repeats_the_loops_estimates(tmp_path, capsys):
    """simulate --estimator ekf --raw-log, then pcckit estimate on that file: the same inputs give
    the same estimates, bit for bit, as the filter in the loop gave."""
    from pcckit.cli import main
    from pcckit.sim.simulate import simulate

    raw = tmp_path / "raw.jsonl"
    assert main(["simulate", "--scenario", "circle3d", "--speed", "1.3", "--duration", "0.1", "--estimator", "ekf",
                 "--raw-log", str(raw), "--record", str(tmp_path / "run.mcap"), "--json"]) == 0
    capsys.readouterr()
    code, lines = _run_cli(["estimate", "--data", str(raw)], capsys)
    assert code == 0
    result = simulate(MODEL, "circle3d", "qp", speed=1.3, duration=0.1, estimator="ekf", record=True)
    assert len(lines) == len(result.t)
    np.testing.assert_array_equal(np.array([line["u"] for line in lines]), result.log["u_estimated"])
    cov = np.array([line["tip_covariance"] for line in lines]).reshape(len(lines), 9)
    positions = [0, 1, 2, 6, 7, 8, 12, 13, 14]  # the position block of the 6 x 6 pose covariance
    np.testing.assert_array_equal(cov, result.log["tip_covariance"][:, positions])


def test_pcckit_estimate_answers_each_bad_line_and_goes_on(tmp_path, capsys):
    good = {"accel": [[0.0, 0.0, -9.81]] * N, "gyro": [[0.0, 0.0, 0.0]] * N, "encoders": None}
    from pcckit.native.clib import load

    lengths = load(MODEL, "double").maps(np.zeros(LAY.nu))[2]
    good["encoders"] = (lengths - MODEL.plant.pretension / MODEL.plant.tendon_stiffness).tolist()
    import json

    rows = [json.dumps(good), "{not json", "", json.dumps({**good, "accel": [[0.0, 0.0]] * N}),
            json.dumps({**good, "gyro": [[float("nan")] * 3] * N}),
            json.dumps({**good, "encoders": good["encoders"][:-1]}), json.dumps({**good, "extra": 1}),
            json.dumps({**good, "t": 1.0}), json.dumps({**good, "t": 0.5}), json.dumps(good)]
    data = tmp_path / "raw.jsonl"
    data.write_text("\n".join(rows) + "\n")
    code, lines = _run_cli(["estimate", "--data", str(data)], capsys)
    assert code == 2 and [line["line"] for line in lines] == list(range(1, len(rows) + 1))
    kinds = ["status" if "status" in line else "error" if "error" in line else "skipped" for line in lines]
    assert kinds == ["status", "error", "skipped", "error", "error", "error", "error", "status", "error", "status"]
    assert "JSON" in lines[1]["error"] and "accel" in lines[3]["error"] and "JSON" in lines[4]["error"]  # NaN: not JSON
    assert "encoders" in lines[5]["error"] and "extra" in lines[6]["error"] and "after" in lines[8]["error"]


@pytest.fixture(scope="module")
def raw_run():
    from pcckit.sim.simulate import simulate

    return simulate(MODEL, "circle3d", "qp", speed=1.3, duration=0.2, estimator="ekf", raw_log=True).raw_samples


def test_the_c_estimator_is_the_python_one(raw_run):
    """pcc_est_step (C, double) against Estimator (Python) on the same raw samples: the same
    estimates to rounding, the same iteration counts; the float build within its precision, every
    update converged."""
    from pcckit.solvers.estimate import CEstimator

    py, c, f = Estimator(MODEL), CEstimator(MODEL), CEstimator(MODEL, precision="float")
    for est in (py, c, f):
        est.home(np.zeros(LAY.nu), raw_run[0]["encoders"])
    for line in raw_run:
        a = py.step(line["accel"], line["gyro"], line["encoders"])
        b = c.step(line["accel"], line["gyro"], line["encoders"])
        s = f.step(line["accel"], line["gyro"], line["encoders"])
        np.testing.assert_allclose(b.u, a.u, rtol=0, atol=1e-12)
        np.testing.assert_allclose(b.tensions, a.tensions, rtol=1e-12, atol=1e-10)
        np.testing.assert_allclose(b.tip_position, a.tip_position, rtol=0, atol=1e-13)
        np.testing.assert_allclose(b.tip_covariance, a.tip_covariance, rtol=0, atol=1e-9 * np.abs(a.tip_covariance).max())
        for i in range(LAY.nx):  # each row on the scale of its variance
            np.testing.assert_allclose(b.covariance[i], a.covariance[i], rtol=0, atol=1e-9 * a.covariance[i, i])
        assert b.iterations == a.iterations and b.converged == a.converged
        np.testing.assert_allclose(s.u, a.u, rtol=0, atol=1e-4)
        assert s.converged
    assert a.converged


def test_the_c_estimator_refuses_a_bad_reading_and_keeps_its_state(raw_run):
    from pcckit.solvers.estimate import CEstimator

    c = CEstimator(MODEL)
    c.home(np.zeros(LAY.nu), raw_run[0]["encoders"])
    c.step(raw_run[0]["accel"], raw_run[0]["gyro"], raw_run[0]["encoders"])
    x, P = c.x, c.P
    bad = np.array(raw_run[1]["gyro"])
    bad[1, 2] = np.nan
    with pytest.raises(InputError, match="not finite"):
        c.step(raw_run[1]["accel"], bad, raw_run[1]["encoders"])
    with pytest.raises(InputError, match="encoder"):
        c.step(raw_run[1]["accel"], raw_run[1]["gyro"], raw_run[1]["encoders"][:-1])
    np.testing.assert_array_equal(c.x, x)
    np.testing.assert_array_equal(c.P, P)


def test_the_simulated_gyroscopes_read_the_body_angular_velocity():
    """IMUs.gyro less its bias against scipy's body rate between the true rotations of consecutive
    periods (rotvec(R_prev^T R) / dt): equal within the gyroscope's noise."""
    from pcckit.sim.simulate import ClosedLoop, scenarios, tip_target

    loop = ClosedLoop(MODEL, "qp", seed=4)
    target = tip_target(scenarios(1.3)["circle3d"], loop.plant.tip_position())
    err, prev = [], None
    for k in range(1500):
        R_now = loop.imus._rotations(loop.plant.state.u)  # what this period's reading sees
        loop.step(target(k * loop.dt))
        if prev is not None:
            true = np.array([(Rotation.from_matrix(a).inv() * Rotation.from_matrix(b)).as_rotvec()
                             for a, b in zip(prev, R_now)]) / loop.dt
            err.append(loop.imus.gyro - loop.imus.gyro_bias - true)
        prev = R_now
    err = np.array(err)
    sigma = MODEL.plant.gyro_noise
    assert np.abs(err.mean(axis=0)).max() < 4 * sigma / math.sqrt(len(err)) + 1e-6
    np.testing.assert_allclose(err.std(axis=0), sigma, rtol=0.1)


@pytest.mark.parametrize("backend", ["python", "c"])
def test_one_estimator_stepped_from_several_threads_steps_one_period_at_a_time(raw_run, backend):
    """Four threads stepping one filter with the same readings end where as many steps in one thread
    end (a period is the filter's alone while it runs: without that, the C filter's state and work
    memory, which ctypes lets threads share outside the GIL, would be written by two at once)."""
    import threading

    from pcckit.solvers.estimate import CEstimator

    make = Estimator if backend == "python" else CEstimator
    shared, serial = make(MODEL), make(MODEL)
    line = raw_run[5]
    for est in (shared, serial):
        est.home(np.zeros(LAY.nu), raw_run[0]["encoders"])
    steps, threads = 25, 4
    for _ in range(steps * threads):
        serial.step(line["accel"], line["gyro"], line["encoders"])
    barrier = threading.Barrier(threads)

    def run():
        barrier.wait()
        for _ in range(steps):
            shared.step(line["accel"], line["gyro"], line["encoders"])

    workers = [threading.Thread(target=run) for _ in range(threads)]
    for t in workers:
        t.start()
    for t in workers:
        t.join()
    np.testing.assert_array_equal(shared.x, serial.x)
    np.testing.assert_array_equal(shared.P, serial.P)
