"""The rod-model calibration's derivatives against central differences: the statics with the tendon
routing free, and the calibration's residual Jacobians through re-solved equilibria (the strains
eliminated by the implicit function theorem)."""

import numpy as np
import pytest

from pcckit.model import load_model
from pcckit.calibration.pcc import Sample
from pcckit.symbolic.mechanics import disks_routing_statics
from pcckit.symbolic.statics import disks_statics
from pcckit.calibration.rod import RodCalibration


@pytest.fixture(scope="module")
def model():
    return load_model("hku-triple")


def test_routing_jacobians_are_central_differences(model):
    F = disks_routing_statics(model)
    S = disks_statics(model)
    rng = np.random.default_rng(3)
    x = S.strain_start.reshape(-1, 6).copy()
    x[:, 3:5] += rng.uniform(-4, 4, (len(x), 2))  # bent (curvatures in rad/m), unsheared
    x = x.ravel()
    tau = rng.uniform(1, 8, model.n_tendons)
    rho = np.r_[[s.pitch_radius for s in model.sections], rng.uniform(-0.2, 0.2, model.n_tendons)]
    body = np.r_[[s.length * f for s, f in zip(model.sections, (1.02, 0.99, 1.015))], 0.03]
    out = [np.asarray(a, float) for a in F(x, tau, rho, body)]
    for k, h in enumerate([1e-7] * 3 + [1e-6] * model.n_tendons):  # the pitch radii, every tendon's angle
        d = np.zeros(rho.size)
        d[k] = h
        plus, minus = F(x, tau, rho + d, body), F(x, tau, rho - d, body)
        for value, jac in ((0, 3), (5, 7)):  # the balance and the tendon lengths
            fd = (np.asarray(plus[value]) - np.asarray(minus[value])).ravel() / (2 * h)
            assert np.abs(fd - out[jac][:, k]).max() <= 1e-6 * max(1.0, np.abs(fd).max()), (k, value)
    for k, h in enumerate([1e-5] * 3 + [1e-6]):  # the section lengths (m: rounding rules below 1e-5), then the tip mass
        d = np.zeros(body.size)
        d[k] = h
        plus, minus = F(x, tau, rho, body + d), F(x, tau, rho, body - d)
        for value, jac in ((0, 4), (5, 8), (9, 11)):  # the balance, the tendon lengths, the end disks' frames
            fd = (np.asarray(plus[value]) - np.asarray(minus[value])).ravel(order="F") / (2 * h)
            assert np.abs(fd - out[jac][:, k]).max() <= 1e-6 * max(1.0, np.abs(fd).max()), (k, value)


def test_the_free_statics_at_the_models_own_routing_and_body_are_the_models(model):
    """disks_routing_statics at the model's routing and body against the generated compact statics
    (pcckit.symbolic.statics.disks_statics, a graph of its own): the same balance and tendon lengths."""
    F, S = disks_routing_statics(model), disks_statics(model)
    rng = np.random.default_rng(8)
    x = S.strain_start.reshape(-1, 6).copy()
    x[:, 3:5] += rng.uniform(-4, 4, (len(x), 2))
    x = x.ravel()
    tau = rng.uniform(1, 8, model.n_tendons)
    rho = np.r_[[s.pitch_radius for s in model.sections], np.zeros(model.n_tendons)]
    out = F(x, tau, rho, [s.length for s in model.sections] + [model.mechanics.tip_mass])
    r, lengths = S.balance(x, tau, np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(np.asarray(out[0], float), np.asarray(r, float), rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.asarray(out[5], float), np.asarray(lengths, float), rtol=0, atol=1e-12)


def _samples(model, K=3, seed=5):
    rng = np.random.default_rng(seed)
    n = model.n_sections
    return [Sample(imu=rng.uniform(-0.3, 0.3, (n, 2)) + np.array([np.pi, 0.0]) * (k % 2),
                   tip_position=rng.uniform(-0.1, 0.1, 3), tendon_lengths=rng.uniform(0.1, 0.4, model.n_tendons),
                   tensions=rng.uniform(1.0, 9.0, model.n_tendons)) for k in range(K)]


def test_residual_jacobians_through_the_equilibria_are_central_differences(model):
    cal = RodCalibration(model, ("lengths", "imu_mounting", "tracker", "tendons", "mechanics"))
    samples = _samples(model)
    meas = cal._rod_measurements(samples)
    K = len(samples)
    rng = np.random.default_rng(11)
    z = 0.05 * rng.standard_normal(cal.zidx.size)
    Tau = meas[3] + rng.uniform(-0.5, 0.5, meas[3].shape)
    X, ok = cal._equilibria(np.tile(cal.x0[:, None], (1, K)), Tau, cal._routing(z), continuation=True)
    assert ok.all()
    free = np.ones(cal.zidx.size, bool)
    r, Jt, Jz = cal._linearise(z, X, Tau, meas, free)

    def residual(zz, TT):
        XX, good = cal._equilibria(X, TT, cal._routing(zz))
        assert good.all()
        return cal._linearise(zz, XX, TT, meas, free)[0]

    names = [cal.names[i] for i in cal.zidx]
    for j in range(cal.zidx.size):
        h = 1e-6
        d = np.zeros_like(z)
        d[j] = h
        fd = (residual(z + d, Tau) - residual(z - d, Tau)) / (2 * h)
        an = Jz[:, :, j].T
        assert np.abs(fd - an).max() <= 1e-5 * max(1.0, np.abs(fd).max()), names[j]
    for q in range(model.n_tendons):
        h = 1e-6
        d = np.zeros_like(Tau)
        d[q, 1] = h
        fd = (residual(z, Tau + d) - residual(z, Tau - d))[:, 1] / (2 * h)
        assert np.abs(fd - Jt[1, :, q]).max() <= 1e-5 * max(1.0, np.abs(fd).max()), q
