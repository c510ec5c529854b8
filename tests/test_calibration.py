"""Calibration (pcckit.calibration.pcc): synthetic recovery of section lengths, IMU
mountings and the tracker frame, honest standard errors, and the unidentifiable direction named."""

import numpy as np
import pytest

from pcckit.calibration.calibrate import fk_starts
from pcckit.solvers.fk import solve_fk
from pcckit.model import load_model
from pcckit.symbolic import model_functions
from scipy.spatial.transform import Rotation

from pcckit.calibration.pcc import Calibration, Sample


def section_rotations(u, fractions=(1.0,)):
    """Eq. (1) in scipy: section i turns by alpha_i about (-cos beta_i, sin beta_i, 0), with the
    bending vector u_i = alpha_i (sin beta_i, cos beta_i); a fraction s of the section turns by
    s alpha_i. (n, len(fractions)) scipy rotations."""
    ab = np.asarray(u, float).reshape(-1, 2)
    alpha = np.hypot(ab[:, 0], ab[:, 1])
    beta = np.arctan2(ab[:, 0], ab[:, 1])
    axis = np.column_stack([-np.cos(beta), np.sin(beta), np.zeros_like(beta)])
    s = np.asarray(fractions, float)
    return [Rotation.from_rotvec(np.outer(s * a, k)) for a, k in zip(alpha, axis)], alpha, beta


def arc_translations(L, alpha, beta, fractions):
    """Eq. (8) for the first fraction s of a section: (s L / s alpha)(1 - cos s alpha)(sin beta,
    cos beta) and sin(s alpha) / alpha L along z; a straight section's limit below 1e-9 rad."""
    a = np.asarray(fractions, float) * alpha
    if alpha < 1e-9:
        return np.column_stack([np.zeros_like(a), np.zeros_like(a), np.asarray(fractions) * L])
    rho = L / alpha
    return np.column_stack([rho * (1 - np.cos(a)) * np.sin(beta), rho * (1 - np.cos(a)) * np.cos(beta),
                            rho * np.sin(a)])


def pcc_disk_poses(lengths, u):
    """End-disk positions (n, 3) and rotations (n, 3, 3) by eqs. (1), (8) and (9), in numpy and
    scipy (nothing of pcckit's kinematics)."""
    rots, alpha, beta = section_rotations(u)
    R, p = np.eye(3), np.zeros(3)
    P, Rs = [], []
    for i, L in enumerate(lengths):
        p = p + R @ arc_translations(L, alpha[i], beta[i], [1.0])[0]
        R = R @ rots[i].as_matrix()[0]
        P.append(p)
        Rs.append(R)
    return np.array(P), np.array(Rs)


def tendon_path_length(lengths, u, upto, radius, angle, points=400):
    """The length of a tendon through sections 1..upto at ``radius`` and ``angle`` in every disk
    frame, as the sum of the chords between its positions at ``points`` frames per section along
    the arcs (a numerical integral of the path: no length formula)."""
    s = np.linspace(0.0, 1.0, points + 1)
    offset = radius * np.array([np.cos(angle), np.sin(angle), 0.0])
    rots, alpha, beta = section_rotations(u, s)
    R, p = np.eye(3), np.zeros(3)
    total = 0.0
    for i in range(upto + 1):
        centres = p + arc_translations(lengths[i], alpha[i], beta[i], s) @ R.T
        path = centres + np.einsum("ij,kjl,l->ki", R, rots[i].as_matrix(), offset)
        total += np.linalg.norm(np.diff(path, axis=0), axis=1).sum()
        p, R = centres[-1], R @ rots[i].as_matrix()[-1]
    return total


def test_the_independent_model_is_pcckits():
    """The synthetic data's own forward model (eqs. (1), (8), (9) in scipy; tendon lengths by
    integrating the path) agrees with pcckit's disk poses and tendon-length formula."""
    model = load_model("hku-triple")
    fns = model_functions(model)
    lengths = [s.length for s in model.sections]
    rng = np.random.default_rng(0)
    for _ in range(5):
        a, b = rng.uniform(0, 0.8, 3), rng.uniform(-np.pi, np.pi, 3)
        u = np.column_stack([a * np.sin(b), a * np.cos(b)]).ravel()
        P, R = pcc_disk_poses(lengths, u)
        Pc, Rc = (np.asarray(x, float) for x in fns.disk_poses(u))
        assert np.abs(P - Pc.T).max() < 1e-14 and np.abs(R - Rc.reshape(3, 3, 3).transpose(1, 0, 2)).max() < 1e-14
        lengths_c = np.asarray(fns.tendon_lengths(u)[0], float).ravel()
        k = 0
        for i, sec in enumerate(model.sections):
            for ang in np.radians(sec.tendon_angles_deg):
                assert abs(tendon_path_length(lengths, u, i, sec.pitch_radius, ang) - lengths_c[k]) < 1e-7
                k += 1


def synthetic(model, seed, count=200, yaw_1=None, encoders=False, outliers=0.0, bend=(0.0, 0.8)):
    """Samples of a perturbed robot (lengths 3 %, mountings 3 deg, tracker 3 cm and 3 deg; with
    ``encoders`` pitch radii 3 % and tendon-angle offsets 3 deg) with IMU noise 1 mrad, tracker noise
    0.1 mm and encoder noise 10 um, made without the calibration's or pcckit's models: disk
    poses by eqs. (1), (8), (9) in scipy (pcc_disk_poses), tendon lengths by integrating the path
    (tendon_path_length). ``yaw_1`` sets IMU 1's mounting yaw (the gauge the data cannot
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
    R_tr = Rotation.from_rotvec(w).as_matrix()
    a, b = rng.uniform(*bend, (count, n)), rng.uniform(-np.pi, np.pi, (count, n))
    U = np.stack([a * np.cos(b), a * np.sin(b)], axis=-1).reshape(count, 2 * n)
    poses = [pcc_disk_poses(lengths, u) for u in U]
    P = np.stack([q[0] for q in poses]).transpose(2, 0, 1)            # 3 x count x n
    R = np.stack([q[1] for q in poses]).transpose(2, 0, 1, 3)         # 3 x count x n x 3 (row, sample, disk, col)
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
            tendon = [tendon_path_length(lengths, u, i, radii[i], ang, points=100)
                      for i, sec in enumerate(model.sections) for ang in np.radians(sec.tendon_angles_deg) + offsets[i]]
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
    """Over 50 seeds of 200 samples, the errors of the estimates in units of their standard errors
    have an RMS within [0.9, 1.1] (a normal error's is 1; over 850 honest values the RMS spreads by
    1 / sqrt(1700) = 0.024), and 99 % or more fall within 3 of them. IMU 1's yaw is true
    at its nominal, so every other parameter is comparable directly."""
    model = load_model("hku-triple")
    cal = Calibration(model)
    zs = []
    for seed in range(50):
        samples, starts, truth = synthetic(model, seed=100 + seed, yaw_1=0.0)
        res = cal.solve(samples, start_u=starts)
        assert res.success and res.held == ["imu_1_yaw"]
        ok = np.isfinite(res.std_error)
        zs.append((res.estimate[ok] - truth[ok]) / res.std_error[ok])
    z = np.concatenate(zs)
    assert z.size == 50 * 17
    rms = float(np.sqrt(np.mean(z ** 2)))
    print(f"RMS z {rms:.3f}, within 3 sigma: {np.sum(np.abs(z) < 3)}/{z.size}")
    assert 0.9 <= rms <= 1.1, rms
    assert np.mean(np.abs(z) < 3) >= 0.99


def test_standard_errors_cover_at_large_pitch():
    """Sections bent by 0.5-1.1 rad put the IMUs at large pitch (a tenth of the readings beyond
    70 deg), where a reading's roll moves the gravity direction by only cos(pitch) of itself: the
    rows are whitened through that (imu_rows), and the standard errors still cover (RMS z within
    [0.85, 1.15] over 340 values: 4 of its spreads)."""
    model = load_model("hku-triple")
    cal = Calibration(model)
    zs, pitch = [], []
    for seed in range(20):
        samples, starts, truth = synthetic(model, seed=300 + seed, yaw_1=0.0, bend=(0.5, 1.1))
        pitch += [np.abs(np.asarray(s.imu).reshape(-1, 2)[:, 1]).max() for s in samples]
        res = cal.solve(samples, start_u=starts)
        assert res.success and res.noise_ratio <= 3
        ok = np.isfinite(res.std_error)
        zs.append((res.estimate[ok] - truth[ok]) / res.std_error[ok])
    assert np.percentile(pitch, 90) > np.radians(65)
    z = np.concatenate(zs)
    rms = float(np.sqrt(np.mean(z ** 2)))
    print(f"large pitch: RMS z {rms:.3f}")
    assert 0.85 <= rms <= 1.15, rms


def test_imu_rows_are_the_roll_and_pitch_errors():
    """To first order the whitened rows are the readings' own errors, at any pitch short of 90 deg
    (finite differences of the gravity direction in roll and pitch)."""
    import casadi as ca

    from pcckit.calibration.pcc import gravity_rows, imu_rows

    g, gm = ca.SX.sym("g", 3), ca.SX.sym("gm", 3)
    f = ca.Function("rows", [g, gm], [imu_rows(g, gm, 1)])
    for roll, pitch in ((0.3, 0.1), (-2.5, 1.2), (3.0, -1.45), (0.0, 0.0)):
        meas = gravity_rows(np.array([[roll, pitch]]))
        for d in (np.array([1e-6, 0.0]), np.array([0.0, 1e-6]), np.array([-7e-7, 4e-7])):
            pred = gravity_rows(np.array([[roll + d[0], pitch + d[1]]]))
            rows = np.asarray(f(pred, meas), float).ravel()
            assert np.allclose(rows[:2], d, rtol=1e-4, atol=1e-11) and abs(rows[2]) < 1e-11  # second order
        # the opposite direction is no match
        assert abs(float(f(-gravity_rows(np.array([[0.3, 0.1]])), gravity_rows(np.array([[0.3, 0.1]])))[2])) > 1.9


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


@pytest.mark.parametrize("shape, groups", [("pcc", ("lengths", "imu_mounting", "tracker")),
                                           ("disks", ("imu_mounting", "tracker", "tendons"))])
def test_no_samples_is_one_clear_error(shape, groups):
    """The library's calibrate and its data check refuse an empty sample list with one line (the
    CLI says "no samples" for an empty file already), not a CasADi assertion."""
    from pcckit.calibration.calibrate import DataError, calibrate, check_sufficient

    model = load_model(None)
    with pytest.raises(DataError, match="no samples") as info:
        calibrate(model, [], groups=groups, shape=shape)
    assert "\n" not in str(info.value)
    with pytest.raises(DataError, match="no samples"):
        check_sufficient(model, [], groups, "data", shape=shape)
