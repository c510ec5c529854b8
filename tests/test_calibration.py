"""Calibration (pcckit.symbolic.calibration): synthetic recovery of section lengths, IMU
mountings and the tracker frame, honest standard errors, and the unidentifiable direction named."""

import dataclasses

import numpy as np
import pytest

from pcckit.runtime.calibrate import fk_starts
from pcckit.runtime.fk import solve_fk
from pcckit.symbolic import load_model, model_functions
from scipy.spatial.transform import Rotation

from pcckit.symbolic.calibration import Calibration, Sample


def synthetic(model, seed, count=200, yaw_1=None, encoders=False, outliers=0.0):
    """Samples of a perturbed robot (lengths 3 %, mountings 3 deg, tracker 3 cm and 3 deg; with
    ``encoders`` pitch radii 3 % and tendon-angle offsets 3 deg) with IMU noise 1 mrad, tracker noise
    0.1 mm and encoder noise 10 um, written independently of the calibration's own model (scipy
    rotations, numpy tendon lengths). ``yaw_1`` sets IMU 1's mounting yaw (the gauge the data cannot
    fix); ``outliers``: that fraction of tracked positions is off by 5 mm."""
    rng = np.random.default_rng(seed)
    n = model.n_sections
    lengths = np.array([s.length for s in model.sections]) * (1 + rng.uniform(-0.03, 0.03, n))
    mount = np.radians(rng.uniform(-3, 3, (n, 3)))
    if yaw_1 is not None:
        mount[0, 2] = yaw_1
    w, t = np.radians(rng.uniform(-3, 3, 3)), rng.uniform(-0.03, 0.03, 3)
    radii = np.array([s.pitch_radius for s in model.sections]) * (1 + rng.uniform(-0.03, 0.03, n))
    offsets = np.radians(rng.uniform(-3, 3, n))
    true = dataclasses.replace(model, sections=tuple(dataclasses.replace(s, length=L)
                                                     for s, L in zip(model.sections, lengths)))
    fns = model_functions(true)
    R_tr = Rotation.from_rotvec(w).as_matrix()
    a, b = rng.uniform(0, 0.8, (count, n)), rng.uniform(-np.pi, np.pi, (count, n))
    U = np.stack([a * np.cos(b), a * np.sin(b)], axis=-1).reshape(count, 2 * n)
    P, R = fns.disk_poses.map(count)(U.T)
    P, R = np.asarray(P, float).reshape(3, count, n), np.asarray(R, float).reshape(3, count, n, 3)
    mounts = [Rotation.from_euler("ZYX", mount[i][::-1]).as_matrix() for i in range(n)]
    samples = []
    for k in range(count):
        u = U[k]
        imu = []
        for i in range(n):
            g = (R[:, k, i, :] @ mounts[i]).T @ np.array(model.up)  # the specific force's direction
            imu.append([np.arctan2(g[1], g[2]), np.arctan2(-g[0], np.hypot(g[1], g[2]))])
        imu = np.array(imu) + rng.normal(0, 1e-3, (n, 2))
        imu[:, 0] = (imu[:, 0] + np.pi) % (2 * np.pi) - np.pi  # roll in [-pi, pi), as an IMU reports it
        tracked = R_tr @ P[:, k, -1] + t + rng.normal(0, 1e-4, 3)
        if rng.uniform() < outliers:
            tracked = tracked + 5e-3 * rng.normal(size=3) / np.sqrt(3)
        tendon = None
        if encoders:
            tendon = []
            for i, sec in enumerate(model.sections):
                for ang in np.radians(sec.tendon_angles_deg) + offsets[i]:
                    bend = sum(np.cos(ang) * u[2 * j] + np.sin(ang) * u[2 * j + 1] for j in range(i + 1))
                    tendon.append(lengths[:i + 1].sum() - radii[i] * bend)
            tendon = np.array(tendon) + rng.normal(0, 1e-5, len(tendon))
        samples.append(Sample(imu, tracked, tendon))
    starts = fk_starts(model, samples)  # FK of the nominal model: the start (checked against solve_fk below)
    # each encoder's zero: the true straight length less the nominal one the encoder model starts from
    nominal = np.cumsum([s.length for s in model.sections])
    zeros = [lengths[:i + 1].sum() - nominal[i] for i, sec in enumerate(model.sections) for _ in sec.tendon_angles_deg]
    truth = np.concatenate([lengths, mount.ravel(), w, t, radii, offsets, zeros])
    return samples, starts, truth


def test_synthetic_recovery():
    model = load_model("hku-triple")
    samples, starts, truth = synthetic(model, seed=1)
    res = Calibration(model).solve(samples, start_u=starts)
    assert res.success
    names = res.names
    # a rotation of everything about the base z axis is invisible: every IMU yaw and the tracker's
    # yaw together; it is named, and the first of them is held at its nominal value
    assert len(res.unidentifiable) == 1
    assert all(k in res.unidentifiable[0] for k in ("imu_1_yaw", "imu_2_yaw", "imu_3_yaw", "tracker_rotation_z"))
    assert res.held == ["imu_1_yaw"] and res.value("imu_1_yaw") == 0.0
    assert np.isnan(res.std_error[names.index("imu_1_yaw")])
    est, se = res.estimate, res.std_error
    for k, name in enumerate(names[:18]):  # gauge-free parameters within 4 standard errors
        if "yaw" in name or name.startswith("tracker_rotation"):
            continue
        assert abs(est[k] - truth[k]) < 4 * se[k], (name, est[k], truth[k], se[k])
    y1 = truth[names.index("imu_1_yaw")]  # the yaws relative to the held one
    for name in ("imu_2_yaw", "imu_3_yaw"):
        k = names.index(name)
        assert abs(est[k] - (truth[k] - y1)) < 4 * se[k] + 1e-3
    # the tracker rotation: the true one turned by the held yaw about the base z axis
    k = names.index("tracker_rotation_x")
    R_est, R_true = Rotation.from_rotvec(est[k:k + 3]), Rotation.from_rotvec(truth[k:k + 3])
    turned = min(((R_true * Rotation.from_euler("z", s * y1)).inv() * R_est).magnitude() for s in (1, -1))
    assert turned < 2e-3
    # the residuals fall to the sensors' noise
    assert res.residuals_before["tip_rms"] > 5e-3 and res.residuals_after["tip_rms"] < 2e-4
    assert res.residuals_after["imu_rms"] < 2e-3


def test_standard_errors_are_honest():
    """Over 50 seeds of 200 samples, the estimates fall within 3 standard errors of the truth about
    as often as a normal error does (99.7 %); IMU 1's yaw is true at its nominal, so every other
    parameter is comparable directly."""
    model = load_model("hku-triple")
    cal = Calibration(model)
    inside, count = 0, 0
    for seed in range(50):
        samples, starts, truth = synthetic(model, seed=100 + seed, yaw_1=0.0)
        res = cal.solve(samples, start_u=starts)
        assert res.success and res.held == ["imu_1_yaw"]
        ok = np.isfinite(res.std_error)
        z = np.abs(res.estimate[ok] - truth[ok]) / res.std_error[ok]
        inside += int(np.sum(z < 3))
        count += z.size
    assert count == 50 * 17
    print(f"within 3 sigma: {inside}/{count}")
    assert inside / count >= 0.98, inside / count


def test_encoder_parameters():
    """With encoder lengths, each section's pitch radius and tendon-angle offset are recovered; the
    base-z gauge now runs through the offsets too."""
    model = load_model("hku-triple")
    samples, starts, truth = synthetic(model, seed=5, yaw_1=0.0, encoders=True)
    res = Calibration(model, groups=("lengths", "imu_mounting", "tracker", "tendons")).solve(samples, start_u=starts)
    assert res.success and res.held == ["imu_1_yaw"]
    assert "tendon_offset_1" in res.unidentifiable[0]
    for name in ("pitch_radius_1", "pitch_radius_2", "pitch_radius_3", "tendon_offset_1", "tendon_offset_2",
                 "tendon_offset_3", "length_1", "length_3"):
        k = res.names.index(name)
        assert abs(res.estimate[k] - truth[k]) < 4 * res.std_error[k], (name, res.estimate[k], truth[k])
    assert res.residuals_after["encoder_rms"] < 2e-5


def test_huber_loss_resists_outlying_tracker_samples():
    """8 % of the tracked positions 5 mm off, over 3 seeds: Huber's length errors stay within 3 of
    its standard errors and average under half of least squares' (whose standard errors the
    outliers inflate, honestly)."""
    model = load_model("hku-triple")
    cals = {loss: Calibration(model, loss=loss) for loss in ("l2", "huber")}
    errors = {"l2": [], "huber": []}
    for seed in range(9, 12):
        samples, starts, truth = synthetic(model, seed=seed, yaw_1=0.0, outliers=0.08)
        for loss, cal in cals.items():
            res = cal.solve(samples, start_u=starts)
            assert res.success
            err = np.abs(res.estimate[:3] - truth[:3])
            errors[loss].append(err.max())
            if loss == "huber":
                assert np.all(err < 3 * res.std_error[:3]), (seed, err, res.std_error[:3])
    assert np.mean(errors["huber"]) < 0.5 * np.mean(errors["l2"]), errors


def test_fk_under_calibrated_parameters_matches_the_runtime_fk():
    """The calibration's batched FK (IMUs alone) equals pcckit's FK on the same model."""
    model = load_model("hku-triple")
    samples, _, _ = synthetic(model, seed=3, count=20)
    starts = np.array([solve_fk(model, s.imu).u for s in samples]).T
    cal = Calibration(model)
    U = cal.fk(np.zeros(cal.zidx.size), samples, np.zeros_like(starts))
    assert np.abs(U - starts).max() < 1e-8


def test_unknown_parameter_group():
    with pytest.raises(ValueError, match="unknown parameter groups"):
        Calibration(load_model("hku-triple"), groups=("lengths", "stiffness"))


def test_vectorised_fk_starts_equal_the_runtime_fk():
    model = load_model("hku-triple")
    samples, _, _ = synthetic(model, seed=4, count=40)
    starts = np.array([solve_fk(model, s.imu).u for s in samples]).T
    assert np.abs(fk_starts(model, samples) - starts).max() < 1e-12


def test_default_start_is_fk_of_the_nominal_model():
    """Without start configurations the solve starts from FK (not from straight, where every IMU
    yaw would look undetermined): the same result as from the closed-form starts."""
    model = load_model("hku-triple")
    samples, starts, _ = synthetic(model, seed=1)
    cal = Calibration(model)
    a, b = cal.solve(samples), cal.solve(samples, start_u=starts)
    assert a.held == b.held == ["imu_1_yaw"]
    assert np.allclose(a.estimate, b.estimate, atol=1e-9, rtol=0)
