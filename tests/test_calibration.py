"""Calibration (pcckit.symbolic.calibration): synthetic recovery of section lengths, IMU
mountings and the tracker frame, honest standard errors, and the unidentifiable direction named."""

import dataclasses

import numpy as np
import pytest

from pcckit.runtime.fk import solve_fk
from pcckit.symbolic import load_model, model_functions
from pcckit.symbolic.calibration import Calibration, Sample, rpy_matrix


def _rotvec(w):
    th = np.linalg.norm(w)
    K = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    return np.eye(3) + np.sin(th) / th * K + (1 - np.cos(th)) / th ** 2 * K @ K


def synthetic(model, seed, count=200):
    """Samples of a perturbed robot (lengths 3 %, mountings 3 deg, tracker 3 cm and 3 deg) with IMU
    noise 1 mrad and tracker noise 0.1 mm, written independently of the calibration's own model."""
    rng = np.random.default_rng(seed)
    n = model.n_sections
    lengths = np.array([s.length for s in model.sections]) * (1 + rng.uniform(-0.03, 0.03, n))
    mount = np.radians(rng.uniform(-3, 3, (n, 3)))
    w, t = np.radians(rng.uniform(-3, 3, 3)), rng.uniform(-0.03, 0.03, 3)
    true = dataclasses.replace(model, sections=tuple(dataclasses.replace(s, length=L)
                                                     for s, L in zip(model.sections, lengths)))
    fns = model_functions(true)
    samples, starts = [], []
    for _ in range(count):
        a, b = rng.uniform(0, 0.8, n), rng.uniform(-np.pi, np.pi, n)
        u = np.column_stack([a * np.cos(b), a * np.sin(b)]).ravel()
        R = np.asarray(fns.disk_poses(u)[1], float)
        imu = []
        for i in range(n):
            g = (R[:, 3 * i:3 * i + 3] @ np.asarray(rpy_matrix(*mount[i]), float))[2]
            imu.append([np.arctan2(g[1], g[2]), np.arctan2(-g[0], np.hypot(g[1], g[2]))])
        imu = np.array(imu) + rng.normal(0, 1e-3, (n, 2))
        tip = np.asarray(fns.tip_pose(u)[0], float).ravel()
        samples.append(Sample(imu, _rotvec(w) @ tip + t + rng.normal(0, 1e-4, 3)))
        starts.append(solve_fk(model, imu).u)  # FK of the nominal model: the start
    return samples, np.array(starts).T, np.concatenate([lengths, mount.ravel(), w, t])


def test_synthetic_recovery():
    model = load_model("hku-triple")
    samples, starts, truth = synthetic(model, seed=1)
    res = Calibration(model).solve(samples, start_u=starts)
    assert res.success
    names = res.names
    # a rotation of everything about the base z axis is invisible: every IMU yaw and the tracker's
    # yaw together; it is named, and one of them is held at its nominal value
    assert len(res.unidentifiable) == 1
    assert all(k in res.unidentifiable[0] for k in ("imu_1_yaw", "imu_2_yaw", "imu_3_yaw", "tracker_rotation_z"))
    assert res.held == ["imu_1_yaw"] and res.estimate[names.index("imu_1_yaw")] == 0.0
    assert np.isnan(res.std_error[names.index("imu_1_yaw")])
    # gauge-invariant quantities within 4 standard errors (18 parameters: 3 sigma is exceeded by chance)
    est, se = res.estimate, res.std_error
    for k, name in enumerate(names):
        if "yaw" in name or name == "tracker_rotation_z":
            continue
        assert abs(est[k] - truth[k]) < 4 * se[k], (name, est[k], truth[k], se[k])
    # the yaws relative to the held one (the tracker yaw turns the other way)
    y1 = truth[names.index("imu_1_yaw")]
    for name in ("imu_2_yaw", "imu_3_yaw"):
        k = names.index(name)
        assert abs(est[k] - (truth[k] - y1)) < 4 * se[k] + 1e-3
    # the residuals fall to the sensors' noise
    assert res.residuals_before["tip_rms"] > 5e-3 and res.residuals_after["tip_rms"] < 2e-4
    assert res.residuals_after["imu_rms"] < 1e-3


def test_unknown_parameter_group():
    with pytest.raises(ValueError, match="unknown parameter groups"):
        Calibration(load_model("hku-triple"), groups=("lengths", "tendons"))
