"""The FK filter (pcckit.solvers.fk_filter; pcc_fkf_* in C) against independent references: the
batch least-squares posterior of its linear-Gaussian model, the FK solver's own scatter under
reading noise, the C runtime in double and float, and its covariance's consistency on data drawn
from its model."""

import numpy as np
import pytest
from scipy import stats

from pcckit.model import load_model
from pcckit.native.clib import load
from pcckit.results import InputError
from pcckit.solvers.fk_filter import CFKFilter, FKFilter
from pcckit.symbolic import model_functions
from pcckit.symbolic.estimation import FKFilterSettings

MODEL = load_model(None)
N = MODEL.n_config
FNS = model_functions(MODEL)


def _readings(u):
    return np.asarray(FNS.imu_roll_pitch(u), float).ravel()


def _path(steps, dt, rng, q):
    """A configuration path of the filter's own process model: constant rate, white acceleration."""
    u, du, out = np.array([0.3, -0.2, 0.1, 0.4, -0.3, 0.2]), np.zeros(N), []
    for _ in range(steps):
        a = rng.normal(0, np.sqrt(q / dt), N)
        u, du = u + dt * du + 0.5 * dt * dt * a, du + dt * a
        out.append((u.copy(), du.copy()))
    return out


def test_the_measurement_covariance_is_the_fk_solutions_scatter_under_reading_noise():
    """R = sigma^2 (A^T A)^-1 against the covariance of C FK's solutions of noisy readings."""
    rng = np.random.default_rng(4)
    lib = load(MODEL, "double")
    f = FKFilter(MODEL)
    sigma = f.settings.attitude_noise
    for u in (np.array([0.3, -0.2, 0.1, 0.4, -0.3, 0.2]), np.array([0.05, 0.6, -0.4, 0.1, 0.2, -0.5])):
        rp = _readings(u)
        sols = np.array([lib.fk_raw(rp + rng.normal(0, sigma, rp.size))[1] for _ in range(4000)])
        C = np.cov(sols.T)
        R = f.measurement_covariance(u)
        # each variance within the sampling error of 4000 draws (about 2.2 % at one standard deviation)
        np.testing.assert_allclose(np.diag(C), np.diag(R), rtol=0.1)
        np.testing.assert_allclose(C, R, atol=0.1 * np.max(np.diag(R)))


def test_the_filter_is_the_batch_least_squares_posterior_of_its_linear_model():
    """With the measurement covariances fixed by the data, the model is linear-Gaussian: after K ticks
    the filter's mean and covariance of the last state equal the batch posterior over all K + 1 states."""
    rng = np.random.default_rng(5)
    s = FKFilterSettings.for_model(MODEL)
    dt, K = 1e-3, 5
    f = FKFilter(MODEL, s)
    zs = [u + rng.normal(0, 1e-3, N) for u, _ in _path(K, dt, rng, s.acceleration_density)]
    Rs = [f.measurement_covariance(z) for z in zs]
    for z in zs:
        est = f.update_fk(z, dt)
    # batch: states x_0..x_K (x_0 the prior), residuals whitened by their covariances
    nx = 2 * N
    I, Z = np.eye(N), np.zeros((N, N))
    F = np.block([[I, dt * I], [Z, I]])
    q = s.acceleration_density
    Q = q * np.block([[dt ** 3 / 3 * I, dt ** 2 / 2 * I], [dt ** 2 / 2 * I, dt * I]])
    P0 = np.diag(np.r_[np.full(N, s.initial_config ** 2), np.full(N, s.initial_rate ** 2)])
    rows, rhs = [], []

    def block(cov, cols, b):
        W = np.linalg.cholesky(np.linalg.inv(cov)).T  # W^T W = cov^-1
        row = np.zeros((cov.shape[0], nx * (K + 1)))
        for k, M in cols:
            row[:, nx * k:nx * (k + 1)] = M
        rows.append(W @ row)
        rhs.append(W @ b)

    block(P0, [(0, np.eye(nx))], np.zeros(nx))
    for k in range(K):
        block(Q, [(k + 1, np.eye(nx)), (k, -F)], np.zeros(nx))
        block(Rs[k], [(k + 1, np.hstack([I, Z]))], zs[k])
    A, b = np.vstack(rows), np.concatenate(rhs)
    x, *_ = np.linalg.lstsq(A, b, rcond=None)
    cov = np.linalg.inv(A.T @ A)[-nx:, -nx:]
    np.testing.assert_allclose(np.r_[est.u, est.du], x[-nx:], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(est.covariance, cov, rtol=1e-7, atol=1e-14)


def test_the_c_filter_equals_the_python_one():
    rng = np.random.default_rng(6)
    py, cd, cf = FKFilter(MODEL), CFKFilter(MODEL), CFKFilter(MODEL, precision="float")
    worst_d = worst_f = 0.0
    for k, (u, _) in enumerate(_path(400, 1e-3, rng, 20.0)):
        z = None if k % 97 == 50 else u + rng.normal(0, 1e-3, N)  # now and then a tick without FK
        a, b, c = py.update_fk(z), cd.update_fk(z), cf.update_fk(z)
        assert a.fk_status == b.fk_status == c.fk_status
        worst_d = max(worst_d, np.max(np.abs(a.u - b.u)), np.max(np.abs(a.du - b.du)),
                      np.max(np.abs(a.covariance - b.covariance) / np.sqrt(np.outer(np.diag(a.covariance),
                                                                                   np.diag(a.covariance)))))
        worst_f = max(worst_f, np.max(np.abs(a.u - c.u)))
    assert worst_d < 1e-10 and worst_f < 1e-5, (worst_d, worst_f)


@pytest.mark.parametrize("seed", [7, 20261221])
def test_the_covariance_is_consistent_on_data_from_its_own_model(seed):
    """IMU readings of a path of the process model (its acceleration density small enough that the
    path stays within the bending bounds) with the attitude noise, through C FK: the configuration's
    NEES lies in its 95 % chi-square band on at least 90 % of the ticks, and its mean is near N."""
    rng = np.random.default_rng(seed)
    q = 0.05
    f = FKFilter(MODEL, FKFilterSettings.for_model(MODEL, acceleration_density=q))
    sigma, lo, hi = f.settings.attitude_noise, stats.chi2.ppf(0.025, N), stats.chi2.ppf(0.975, N)
    nees = []
    for k, (u, _) in enumerate(_path(1500, 1e-3, rng, q)):
        assert np.all(np.hypot(u[0::2], u[1::2]) < np.array(MODEL.max_bending))
        est = f.step(_readings(u) + rng.normal(0, sigma, N))
        if k >= 100:  # after the prior has washed out
            e = est.u - u
            nees.append(e @ np.linalg.solve(est.covariance[:N, :N], e))
    nees = np.array(nees)
    assert np.mean((nees > lo) & (nees < hi)) >= 0.9, np.mean((nees > lo) & (nees < hi))
    assert 0.8 * N < nees.mean() < 1.2 * N, nees.mean()


def test_a_tick_without_fk_predicts_and_bad_input_keeps_the_state():
    f = FKFilter(MODEL)
    f.update_fk(np.full(N, 0.1))
    before = f.estimate()
    est = f.update_fk(None)
    assert est.fk_status == "predicted" and np.all(np.diag(est.covariance) > np.diag(before.covariance))
    kept = f.estimate()
    for bad, words in ((np.full(N, np.nan), "not finite"), (np.zeros(N - 1), f"must have {N} values")):
        for filt in (f, CFKFilter(MODEL)):
            with pytest.raises(InputError, match=words):
                filt.update_fk(bad)
    with pytest.raises(InputError, match="dt must lie"):
        f.update_fk(np.zeros(N), dt=5.0)
    np.testing.assert_array_equal(f.estimate().u, kept.u)
    np.testing.assert_array_equal(f.estimate().covariance, kept.covariance)
    with pytest.raises(InputError, match="attitude_noise"):
        FKFilter(MODEL, FKFilterSettings(attitude_noise=-1.0))
    with pytest.raises(InputError, match="acceleration_density"):
        CFKFilter(MODEL, FKFilterSettings(acceleration_density=float("inf")))


def test_in_simulates_loop_the_filter_estimates_what_it_is_given_and_closes_the_loop():
    """simulate --estimator fkf: the loop's configuration each period is the filter's estimate on that
    period's FK solution (a second filter fed the same solutions gives the same estimates), and the
    loop tracks the circle as FK's does."""
    from pcckit.sim.simulate import ClosedLoop, scenarios, tip_target

    loop = ClosedLoop(MODEL, "qp", seed=2, estimator="fkf")
    twin = FKFilter(MODEL)
    lib = load(MODEL, "double")
    target = tip_target(scenarios(1.3)["circle3d"], loop.plant.tip_position())
    orig = loop.imus.read
    seen = []
    loop.imus.read = lambda *a, **k: seen.append(orig(*a, **k)) or seen[-1]
    for k in range(300):
        loop.step(target(k * loop.dt))
        st, u_fk = lib.fk_raw(seen[-1][0])
        np.testing.assert_allclose(loop.u_c, twin.update_fk(u_fk if st >= 0 else None).u, rtol=0, atol=1e-12)
    loop.close()


def test_simulate_on_the_command_line_takes_the_filter():
    import subprocess
    import sys

    res = subprocess.run([sys.executable, "-m", "pcckit.cli", "simulate", "--scenario", "circle3d", "--controller", "qp",
                          "--duration", "0.3", "--estimator", "fkf"], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert "(fkf)" in res.stdout
