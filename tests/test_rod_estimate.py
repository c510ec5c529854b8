"""The rod-model estimator (pcckit.solvers.rod_estimate): its readings against the C statics'
frames and lengths, its Jacobians against finite differences, a known tip force recovered from
the rod plant's readings (a round trip through the plant's own solve), and bad input."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy import stats

from pcckit.model import load_model
from pcckit.native.clib import load
from pcckit.results import InputError
from pcckit.sim.plant import roll_pitch_of_rotations
from pcckit.sim.rod_plant import Mismatch, RodPlant, mismatched
from pcckit.solvers.rod_estimate import RodEstimator, rod_estimator
from pcckit.solvers.statics import c_statics
from pcckit.symbolic import model_functions
from pcckit.symbolic.evaluator import Evaluator
from pcckit.symbolic.mechanics import end_disks
from pcckit.symbolic.rod_estimation import RodEstimatorSettings, rod_measurement_function
from pcckit.symbolic.statics import disks_statics

#: the chi-square bound that a 3-dof NEES exceeds once in a thousand
CHI2_3_999 = stats.chi2.ppf(0.999, 3)


@pytest.fixture(scope="module")
def model():
    return load_model(None)


def _bent(model, force=(0.0, 0.0, 0.0)):
    """A rod plant of the nominal model, bent by pulling tendons 1 and 5 and held there under the tip
    force: (plant, encoders)."""
    plant = RodPlant(model, "disks", seed=3)
    e = plant.state.encoder.copy()
    e[0] -= 1.5e-3
    e[4] -= 0.8e-3
    plant.tip_force = np.asarray(force, float)
    assert plant.hold(e)
    return plant, e


def _accel(model, plant, rng, noise):
    """The accelerometers of the plant's IMUs at rest, |g| R^T up, with noise (the plant's frames and
    mountings, apart from the estimator's measurement function)."""
    R = plant.imu_rotations()
    a = np.linalg.norm(model.gravity) * np.einsum("nji,j->ni", R, np.asarray(model.up, float))
    return a + rng.normal(0.0, noise, a.shape)


def test_the_readings_are_the_c_statics_frames_and_lengths(model):
    plant, e = _bent(model, (0.05, -0.02, 0.0))
    x, T = plant.x_next, plant.tau_next
    zero = np.linspace(-1e-3, 1e-3, model.n_tendons)
    h, Hx, Ht, tip, Tx = (np.asarray(v) for v in rod_measurement_function(model)(x, T, zero))
    cs = c_statics(model)
    P, R = cs.frames("disks", x, T)
    D = disks_statics(model).n_disks
    Rd = R.reshape(3, D, 3).transpose(1, 0, 2)[end_disks(model)] @ np.array(model.imu_mountings).reshape(-1, 3, 3)
    accel = np.linalg.norm(model.gravity) * np.einsum("nji,j->ni", Rd, np.asarray(model.up, float))
    n = model.n_sections
    np.testing.assert_allclose(h.ravel()[:3 * n], accel.ravel(), atol=1e-12)
    lengths = cs.lengths("disks", x, T)[0]
    np.testing.assert_allclose(h.ravel()[3 * n:], lengths - T / model.plant.tendon_stiffness - zero, atol=1e-12)
    np.testing.assert_allclose(tip.ravel(), plant.tip_position(), atol=1e-12)
    # the Jacobians against central differences of the same readings
    fn = rod_measurement_function(model)
    eps = 1e-7
    for j in (0, 17, 50, len(x) - 1):
        d = np.zeros(len(x))
        d[j] = eps
        fd = (np.asarray(fn(x + d, T, zero)[0]) - np.asarray(fn(x - d, T, zero)[0])).ravel() / (2 * eps)
        np.testing.assert_allclose(Hx[:, j], fd, atol=1e-6 * max(1.0, np.abs(fd).max()))
    np.testing.assert_allclose(Ht[3 * n:], -np.eye(model.n_tendons) / model.plant.tendon_stiffness, atol=1e-15)


@pytest.mark.parametrize("measure_tensions, measure_tip, response_time",
                         [(False, False, 0.0), (True, False, 0.0), (True, True, 0.0), (False, False, 0.01), (True, True, 0.01)])
def test_the_sensitivities_match_finite_differences_of_the_equilibrium(model, measure_tensions, measure_tip,
                                                                       response_time):
    """H = dh/dtheta and dtip/dtheta by the implicit function theorem, against central differences
    of the readings at the equilibria of theta +- a step (each solved by the C statics). With a
    tracker, the length errors' columns too, and each column at length errors of zero and of up to
    1.5 %: the tip's move along the end disks' axes is taken at the linearisation's axes (their
    turn with the force times the length errors, a second-order term, is left out), so there the
    columns of the force and the offsets hold to 2 % of the tip's. With a response time, the force
    rate's columns too (the equilibrium under the force less response_time times its rate)."""
    settings = RodEstimatorSettings.for_model(model, length_error=0.02, response_time=response_time)
    est = RodEstimator(model, settings, measure_tensions=measure_tensions, measure_tip=measure_tip)
    assert est.nt == 3 + model.n_tendons * measure_tensions + 3 * (response_time > 0) + model.n_sections * measure_tip
    plant, e = _bent(model)
    est.home(RodPlant(model, "disks").state.encoder)
    theta = np.zeros(est.nt)
    theta[:3] = (0.04, -0.03, 0.02)
    if measure_tensions:
        theta[3:3 + model.n_tendons] = np.linspace(-5e-5, 5e-5, model.n_tendons)
    theta[est.ne:est.nq] = (0.5, 0.8, -0.2)[:est.nr]  # N/s
    steps = np.r_[np.full(3, 1e-5), np.full(est.ne - 3, 1e-8), np.full(est.nr, 1e-3), np.full(est.nl, 1e-5)]
    for lengths, rtol in (((0.0, 0.0, 0.0), 1e-4),) + (((0.01, -0.015, 0.005), 2e-2),) * measure_tip:
        theta[est.nq:] = lengths[:est.nl]
        x, T = est._equilibrium(theta, e, est.x, est.T)
        h, H, tip, G, dT = est.measure(x, T, theta)
        for j in range(est.nt):
            d = np.zeros(est.nt)
            d[j] = steps[j]
            (xp, Tp), (xm, Tm) = est._equilibrium(theta + d, e, x, T), est._equilibrium(theta - d, e, x, T)
            hp, _, tp, _, _ = est.measure(xp, Tp, theta + d)
            hm, _, tm, _, _ = est.measure(xm, Tm, theta - d)
            np.testing.assert_allclose(H[:, j], (hp - hm) / (2 * steps[j]), rtol=rtol, atol=rtol * np.abs(H).max())
            np.testing.assert_allclose(G[:, j], (tp - tm) / (2 * steps[j]), rtol=rtol, atol=rtol * np.abs(G).max())


@pytest.mark.parametrize("measure_tensions", [False, True])
@pytest.mark.parametrize("backend", ["python", "c"])
def test_a_known_tip_force_is_recovered_from_the_rod_plants_readings(model, measure_tensions, backend):
    """The nominal rod plant under a tip force the test sets: its readings (accelerometers of its
    own frames, with noise; its encoders; its tensions with noise) give the force back within its
    covariance, and a tip nearer the true tip than FK's."""
    force = np.array([0.12, -0.06, 0.0])
    plant, e = _bent(model, force)
    home = RodPlant(model, "disks").state.encoder
    # a constant force: a slow walk, so that the periods' readings average
    est = rod_estimator(model, RodEstimatorSettings.for_model(model, force_walk=1e-4), measure_tensions=measure_tensions,
                        backend=backend)
    est.home(home)
    rng = np.random.default_rng(11)
    noise = model.plant.accel_noise
    for _ in range(25):
        tensions = plant.tensions() + rng.normal(0, model.plant.tension_noise, model.n_tendons) if measure_tensions else None
        out = est.step(_accel(model, plant, rng, noise), e, tensions, dt=0.02)
        assert out.converged, out.status
    err = out.tip_force - force
    assert np.abs(err[:2]).max() < 0.02, out.tip_force
    assert err @ np.linalg.solve(out.force_covariance, err) < CHI2_3_999
    tip_err = out.tip_position - plant.tip_position()
    assert np.linalg.norm(tip_err) < 1e-3
    assert tip_err @ np.linalg.solve(out.tip_covariance, tip_err) < CHI2_3_999
    # FK of the same IMUs' attitudes (the PCC arcs) is further off under this load
    rp = roll_pitch_of_rotations(plant.imu_rotations(), model.up)
    st, u = load(model, "double").fk_raw(rp)
    fk_tip = Evaluator(model_functions(model).tip_pose)(u)[0].ravel()
    assert np.linalg.norm(tip_err) < 0.5 * np.linalg.norm(fk_tip - plant.tip_position())
    np.testing.assert_allclose(out.tensions, plant.tensions(), atol=0.3)


@pytest.mark.parametrize("backend", ["python", "c"])
def test_bad_input_raises_one_line_and_leaves_the_state(model, backend):
    est = rod_estimator(model, measure_tensions=True, backend=backend)
    rng = np.random.default_rng(2)
    plant, e = _bent(model)
    a = _accel(model, plant, rng, 0.02)
    t = plant.tensions()
    est.step(a, e, t)
    theta, P = est.theta.copy(), est.P.copy()
    bad_a = a.copy()
    bad_a[1, 2] = np.nan
    cases = [((bad_a, e, t), {}, "not finite"), ((a[:2], e, t), {}, "accelerometer"), ((a, e[:-1], t), {}, "encoder"),
             ((a, e, None), {}, "tensions"), ((a, e, t), {"dt": 0.0}, "time since"),
             ((a, e, t), {"dt": np.inf}, "time since")]
    for args, kw, match in cases:
        with pytest.raises(InputError, match=match) as info:
            est.step(*args, **kw)
        assert "\n" not in str(info.value)
        np.testing.assert_array_equal(est.theta, theta)
        np.testing.assert_array_equal(est.P, P)
    with pytest.raises(InputError, match="without measure_tensions"):
        rod_estimator(model, backend=backend).step(a, e, t)
    with pytest.raises(InputError, match="without measure_tip"):
        est.step(a, e, t, tip=plant.tip_position())
    tracked = rod_estimator(model, measure_tensions=True, backend=backend, measure_tip=True)
    tracked.step(a, e, t, tip=plant.tip_position())
    theta, P = tracked.theta.copy(), tracked.P.copy()
    for tip, match in ((None, "tip position"), ([0.0, 0.0], "tip position"), ([0.0, np.nan, 0.2], "not finite"),
                       ([0.0, 0.0, np.inf], "not finite")):
        with pytest.raises(InputError, match=match) as info:
            tracked.step(a, e, t, tip=tip)
        assert "\n" not in str(info.value)
        np.testing.assert_array_equal(tracked.theta, theta)
        np.testing.assert_array_equal(tracked.P, P)
    for bad, match in ((RodEstimatorSettings(attitude_error=-1.0), "attitude_error"),
                       (RodEstimatorSettings(force_walk=float("nan")), "force_walk"),
                       (RodEstimatorSettings(refactor_every=-1), "refactor_every"),
                       (RodEstimatorSettings(tracker_noise=0.0), "tracker_noise"),
                       (RodEstimatorSettings(response_time=-0.01), "response_time"),
                       (RodEstimatorSettings(response_time=float("nan")), "response_time"),
                       (RodEstimatorSettings(response_time=2.0), "response_time"),
                       (RodEstimatorSettings(response_time=0.01, force_rate_walk=0.0), "force_rate_walk")):
        with pytest.raises(InputError, match=match):
            rod_estimator(model, bad, backend=backend)
    with pytest.raises(InputError, match="home"):
        est.home([0.1] * 3)
    with pytest.raises(InputError, match="backend"):
        rod_estimator(model, backend="fortran")


def test_a_model_without_mechanics_is_refused(model):
    with pytest.raises(InputError, match="mechanics"):
        RodEstimator(dataclasses.replace(model, has_mechanics=False))


def test_pcckit_estimate_rod_reads_jsonl_and_refuses_a_bad_line(model, tmp_path, capsys):
    """pcckit estimate --rod --tensions on lines of the rod plant's readings under a known tip force:
    the last estimate is the force within 0.02 N; a line with an accelerometer short gets its
    one-line error (exit 2)."""
    import json

    from pcckit.cli import main

    force = np.array([0.1, 0.05, 0.0])
    plant, e = _bent(model, force)
    rng = np.random.default_rng(4)
    home = RodPlant(model, "disks")
    lines = [{"t": 0.0, "accel": _accel(model, home, rng, 0.02).tolist(), "encoders": home.state.encoder.tolist(),
              "tensions": home.tensions().tolist()}]
    for k in range(1, 20):
        lines.append({"t": 0.02 * k, "accel": _accel(model, plant, rng, 0.02).tolist(), "encoders": e.tolist(),
                      "tensions": (plant.tensions() + rng.normal(0, 0.01, model.n_tendons)).tolist()})
    bad = dict(lines[-1], t=0.02 * 20)
    bad["accel"] = bad["accel"][1:]
    data = tmp_path / "rod.jsonl"
    data.write_text("\n".join(json.dumps(x) for x in lines + [bad]) + "\n")
    code = main(["estimate", "--rod", "--tensions", "--data", str(data)])
    out = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert code == 2
    assert len(out) == len(lines) + 1 and out[-1]["line"] == len(lines) + 1 and "'accel' must be 3 lists" in out[-1]["error"]
    assert all(o["status"] == "solved" for o in out[:-1])
    assert np.abs(np.array(out[-2]["tip_force"])[:2] - force[:2]).max() < 0.02
    np.testing.assert_allclose(out[-2]["tip_position"], plant.tip_position(), atol=1e-3)
    assert main(["estimate", "--tensions", "--data", str(data)]) == 2  # --tensions without --rod: a usage error
    capsys.readouterr()
    # the Python reference on the same lines: the same force, within a tenth of its standard deviation
    main(["estimate", "--rod", "--tensions", "--backend", "python", "--data", str(data)])
    ref = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    sd = np.sqrt(np.diag(ref[-2]["force_covariance"]))
    assert np.all(np.abs(np.array(ref[-2]["tip_force"]) - out[-2]["tip_force"]) < 0.1 * sd)
    assert main(["estimate", "--backend", "c", "--data", str(data)]) == 2  # --backend without --rod: a usage error
    capsys.readouterr()
    # with a tip tracker: each line's 'tip' (the plant's, with the tracker's noise) pulls the tip to it
    tracked = [dict(x, tip=((home if k == 0 else plant).tip_position() + rng.normal(0, 1e-4, 3)).tolist())
               for k, x in enumerate(lines)]
    data.write_text("\n".join(json.dumps(x) for x in tracked) + "\n")
    assert main(["estimate", "--rod", "--tensions", "--tip", "--length-error", "0.01", "--data", str(data)]) == 0
    got = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert len(got[-1]["length_errors"]) == model.n_sections
    assert np.linalg.norm(np.array(got[-1]["tip_position"]) - plant.tip_position()) < 2e-4
    # with a response time: every line's estimate is the library's with that setting, its force rate given
    plain = tmp_path / "plain.jsonl"
    plain.write_text("\n".join(json.dumps(x) for x in lines) + "\n")
    assert main(["estimate", "--rod", "--tensions", "--response-time", "0.01", "--data", str(plain)]) == 0
    lagged = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    lib = rod_estimator(model, RodEstimatorSettings.for_model(model, response_time=0.01), measure_tensions=True)
    lib.home(lines[0]["encoders"])
    for k, (obj, o) in enumerate(zip(lines, lagged)):
        want = lib.step(obj["accel"], obj["encoders"], obj["tensions"], dt=None if k == 0 else 0.02)
        np.testing.assert_allclose(o["tip_force"], want.tip_force, rtol=0, atol=1e-9)  # N, as printed
        np.testing.assert_allclose(o["force_rate"], want.force_rate, rtol=0, atol=1e-9)
    assert np.abs(np.array(lagged[-1]["tip_force"])[:2] - force[:2]).max() < 0.02
    for bad_time in ("-0.01", "nan", "2"):
        assert main(["estimate", "--rod", "--response-time", bad_time, "--data", str(plain)]) == 2
        err = capsys.readouterr().err
        assert "response_time" in err and len(err.strip().splitlines()) == 1, err
    assert main(["estimate", "--response-time", "0.01", "--data", str(plain)]) == 2  # without --rod
    capsys.readouterr()
    assert main(["estimate", "--rod", "--tensions", "--data", str(data)]) == 2  # 'tip' in the lines without --tip
    assert "give --tip" in capsys.readouterr().out
    assert main(["estimate", "--tip", "--data", str(data)]) == 2  # --tip without --rod: a usage error


def test_simulate_closes_the_loop_on_the_rod_estimate_and_records_its_force(model, tmp_path):
    """simulate --estimator rod on the mismatched rod plant under the sine load: its tip estimate and
    its loop beat FK's on the same seed, and the recording's WrenchStamped topics hold the estimated
    force and the load the plant applied (the load function's own values, read back through
    mcap_ros2's decoder)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from pcckit.io.record import McapRecorder
    from pcckit.sim.rod_plant import Mismatch, tip_load
    from pcckit.sim.simulate import APPROACH_TIME, simulate

    common = dict(speed=1.3, seed=0, duration=0.6, plant="disks", mismatch=Mismatch(seed=0), load="sine")
    fk = simulate(model, "circle3d", "qp", estimator="fk", **common).metrics()
    path = tmp_path / "rod.mcap"
    with McapRecorder(path, model) as rec:
        res = simulate(model, "circle3d", "qp", estimator="rod", record=True, recorder=rec, **common)
    m = res.metrics()
    assert m["estimate_rms_tip_error"] < 0.6 * fk["estimate_rms_tip_error"], (m, fk)
    assert m["rms_tip_error"] < fk["rms_tip_error"], (m, fk)
    assert m.get("estimator_failed", 0) == 0
    load = tip_load("sine")
    got = {"estimated": [], "true": []}
    with open(path, "rb") as fh:
        for _, channel, message, msg in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            if channel.topic.startswith("/pcckit/tip/force/"):
                f = msg.wrench.force
                got[channel.topic.rsplit("/", 1)[1]].append((message.log_time * 1e-9, np.array([f.x, f.y, f.z])))
    assert len(got["estimated"]) == len(got["true"]) > 100
    for t, f in got["true"]:
        np.testing.assert_allclose(f, load(t - APPROACH_TIME) if t >= APPROACH_TIME else np.zeros(3), atol=1e-12)
    k = np.rint(np.array([t for t, _ in got["estimated"]]) / res.period).astype(int)
    np.testing.assert_allclose(np.array([f for _, f in got["estimated"]]), res.log["force_estimated"][k], atol=1e-12)
    # the estimated force follows the load across the robot (x), within a few hundredths of a newton
    scored = k[res.t[k] >= APPROACH_TIME + 0.2]
    err = res.log["force_estimated"][scored, 0] - res.log["tip_force"][scored, 0]
    assert np.sqrt(np.mean(err ** 2)) < 0.06


def test_simulate_gives_the_rod_estimator_its_response_time(model, capsys):
    """simulate --estimator rod --response-time on the rod plant (its own robot, which lags its load
    by its 10 ms period) under the sine load: with the plant's period as the response time, the
    estimated force across the robot is nearer the load than the quasi-static one on the same seed;
    a bad --response-time, or one without --estimator rod, is one line and exit 2."""
    from pcckit.cli import main
    from pcckit.sim.simulate import APPROACH_TIME, simulate

    common = dict(speed=1.3, seed=0, duration=1.0, plant="disks", load="sine", record=True)
    err = {}
    for t in (0.0, 0.01):
        res = simulate(model, "circle3d", "qp", estimator="rod", estimator_settings={"response_time": t}, **common)
        k = np.nonzero(res.t >= APPROACH_TIME + 0.3)[0]
        err[t] = np.sqrt(np.mean((res.log["force_estimated"][k, 0] - res.log["tip_force"][k, 0]) ** 2))
    # measured: 4.3 against 5.7 mN (the rest is the load's change while an estimate is held 20 periods)
    assert err[0.01] < 0.85 * err[0.0], err
    for args in (["--estimator", "rod", "--response-time", "-0.01"], ["--estimator", "rod", "--response-time", "nan"],
                 ["--response-time", "0.01"]):
        assert main(["simulate", "--scenario", "circle3d", "--plant", "disks", *args]) == 2
        out = capsys.readouterr().err
        assert "--response-time" in out and len(out.strip().splitlines()) == 1, out


def test_an_update_whose_balance_is_singular_says_failed_and_keeps_the_state(model, monkeypatch):
    """A singular balance Jacobian (or a failed generated function) mid-update: the estimate says
    "failed", the state stays the prediction's, and the next update goes on."""
    est = RodEstimator(model)
    plant, e = _bent(model)
    rng = np.random.default_rng(6)
    est.step(_accel(model, plant, rng, 0.02), e)
    theta, P = est.theta.copy(), est.P.copy()
    real = est.sensitivity

    def singular(*args):
        raise np.linalg.LinAlgError("Singular matrix")

    monkeypatch.setattr(est, "sensitivity", singular)
    out = est.step(_accel(model, plant, rng, 0.02), e)
    assert out.status == "failed" and not out.converged
    np.testing.assert_array_equal(est.theta, theta)
    assert np.all(np.diag(est.P) > np.diag(P))  # the prediction's covariance
    monkeypatch.setattr(est, "sensitivity", real)
    assert est.step(_accel(model, plant, rng, 0.02), e).status == "solved"


def _readings(model, plant, e, rng, measure_tensions, measure_tip=False):
    tensions = plant.tensions() + rng.normal(0, model.plant.tension_noise, model.n_tendons) if measure_tensions else None
    tip = plant.tip_position() + rng.normal(0, model.plant.tracker_noise, 3) if measure_tip else None
    return (_accel(model, plant, rng, model.plant.accel_noise), e, tensions) + ((tip,) if measure_tip else ())


@pytest.mark.parametrize("measure_tensions, measure_tip, response_time",
                         [(False, False, 0.0), (True, False, 0.0), (True, True, 0.0), (True, False, 0.01)])
def test_the_c_estimator_follows_the_python_reference_on_the_same_readings(model, measure_tensions, measure_tip,
                                                                           response_time):
    """A second solver: the C update (kept factorisation and linearisation, first-order posterior)
    and the Python reference (exact Jacobians at every iterate) on the same readings of the rod
    plant, its tip force stepping from one value to another. After the transient of the first
    updates (large steps from the prior, where the C linearises afresh only every prior standard
    deviation; they stay within one, or 1.5 with a tip tracker): forces within a fifth of the
    reference's standard deviation, tips within 0.1 mm, standard deviations within 10 %. With a
    response time the force ramps instead (its rate a state)."""
    from pcckit.solvers.rod_estimate import CRodEstimator

    home = RodPlant(model, "disks").state.encoder
    settings = RodEstimatorSettings.for_model(model, length_error=0.02 if measure_tip else 0.0,
                                              response_time=response_time)
    py = RodEstimator(model, settings, measure_tensions=measure_tensions, measure_tip=measure_tip)
    c = CRodEstimator(model, settings, measure_tensions=measure_tensions, measure_tip=measure_tip)
    py.home(home)
    c.home(home)
    rng = np.random.default_rng(21)
    df, dtip, dsd = [], [], []
    for k in range(30):
        if response_time:  # a ramp of (-0.25, 0.25, 0) N/s
            plant, e = _bent(model, (0.1 - 0.005 * k, -0.05 + 0.005 * k, 0.0))
        else:
            plant, e = _bent(model, (0.1, -0.05, 0.0) if k < 15 else (-0.05, 0.1, 0.0))
        *readings, tip = _readings(model, plant, e, rng, measure_tensions, True)
        tip = tip if measure_tip else None
        a, b = py.step(*readings, dt=0.02, tip=tip), c.step(*readings, dt=0.02, tip=tip)
        assert a.status == "solved" and b.status == "solved", (k, a.status, b.status)
        sd = np.sqrt(np.diag(a.force_covariance))
        df.append(np.max(np.abs(b.tip_force - a.tip_force) / sd))
        dtip.append(np.max(np.abs(b.tip_position - a.tip_position)))
        dsd.append(np.max(np.abs(np.sqrt(np.diag(b.covariance) / np.diag(a.covariance)) - 1)))
    # the transient from the prior: measured up to 0.62 sd and 0.47 in the sd over the first 5
    # updates; with the tracker, whose tip rows weigh the kept linearisation the most, up to 1.30 sd
    # and 1.55 in the sd over the first 8
    n0, (f0, s0) = (8, (1.5, 1.7)) if measure_tip else (5, (1.0, 0.6))
    assert max(df[:n0]) < f0 and max(dsd[:n0]) < s0, (df[:n0], dsd[:n0])
    # then: measured up to 0.14 sd in the force (0.17 with the tracker), 5 % in the sds, 47 um at the tip
    assert max(df[n0:]) < 0.2 and max(dtip[n0:]) < 1e-4 and max(dsd[n0:]) < 0.1, \
        (max(df[n0:]), max(dtip[n0:]), max(dsd[n0:]))
    np.testing.assert_allclose(c.theta, np.r_[b.tip_force, b.offsets[:c.ne - 3], b.force_rate[:c.nr],
                                              b.length_errors[:c.nl]])
    np.testing.assert_allclose(c.P, b.covariance)
    if measure_tip:  # the length errors at the end: measured within 0.16 of their sds (0.7 to 1.5 %)
        sd = np.sqrt(np.diag(a.covariance)[c.nq:])
        assert np.max(np.abs(b.length_errors - a.length_errors) / sd) < 0.25, (a.length_errors, b.length_errors)


def test_the_c_estimator_refuses_input_beyond_its_limit_and_says_failed_without_equilibrium(model):
    """Encoders beyond the C statics' input limit: one line, the state kept. A tendon pulled in
    0.2 m (no equilibrium): "failed", the prediction stands, and the next update goes on."""
    from pcckit.solvers.rod_estimate import CRodEstimator

    est = CRodEstimator(model, measure_tensions=True)
    rng = np.random.default_rng(4)
    plant, e = _bent(model)
    a, _, t = _readings(model, plant, e, rng, True)
    est.step(a, e, t)
    theta, P = est.theta.copy(), est.P.copy()
    big = e.copy()
    big[2] = 2e6
    with pytest.raises(InputError, match="refused its input") as info:
        est.step(a, big, t)
    assert "\n" not in str(info.value)
    np.testing.assert_array_equal(est.theta, theta)
    np.testing.assert_array_equal(est.P, P)
    # no equilibrium (a tendon pulled 0.2 m in): "failed", the prediction stands, the next update goes on
    pulled = e.copy()
    pulled[0] -= 0.2
    out = est.step(a, pulled, t)
    assert out.status == "failed" and not out.converged
    np.testing.assert_array_equal(est.theta, theta)
    assert np.all(np.diag(est.P) > np.diag(P))
    assert est.step(a, e, t).status == "solved"


@pytest.mark.parametrize("backend", ["python", "c"])
def test_a_tip_tracker_finds_the_sections_length_errors(model, backend):
    """A rod plant whose sections are longer or shorter than the model file says (by up to 2 %, its
    only difference), bent and under a known tip force: from the same accelerometers, encoders and
    tensions, the estimator without a tracker misses the true tip by what the lengths move it (its
    covariance says so: length_error); with the tracker's tip (the plant's, with the model's
    tracker noise), the tip is within 0.3 mm and within its covariance, nearer by a factor of 3 or
    more, and the sections' estimated length errors move the tip as the true ones do, within half
    of that move. Measured, both backends: 3.48 mm without the tracker (NEES 5.5), 0.073 mm with
    it (NEES 0.87); the estimated lengths' move of the tip within 0.11 mm of the true ones' 3.46 mm
    (each section's error alone is not determined: they trade against one another)."""
    true, _ = mismatched(model, Mismatch(length=0.02, pitch_radius=0.0, tendon_angle_deg=0.0, imu_mounting_deg=0.0,
                                         tendon_stiffness=0.0, tendon_slack=0.0, payload=0.0, seed=4))
    rel = np.array([t.length / s.length - 1 for t, s in zip(true.sections, model.sections)])
    assert np.abs(rel).max() > 0.01  # the draw moves at least one section by more than 1 %
    force = np.array([0.1, -0.05, 0.0])
    plant, e = _bent(true, force)
    home = RodPlant(true, "disks").state.encoder
    settings = RodEstimatorSettings.for_model(model, length_error=0.02 / math.sqrt(3), force_walk=1e-3)
    blind = rod_estimator(model, settings, measure_tensions=True, backend=backend)
    tracked = rod_estimator(model, settings, measure_tensions=True, backend=backend, measure_tip=True)
    for est in (blind, tracked):
        est.home(home)
    rng = np.random.default_rng(5)
    for _ in range(25):
        *readings, tip = _readings(model, plant, e, rng, True, True)
        a, b = blind.step(*readings, dt=0.02), tracked.step(*readings, dt=0.02, tip=tip)
        assert b.status != "failed"
    truth = plant.tip_position()
    err_a, err_b = a.tip_position - truth, b.tip_position - truth
    assert err_a @ np.linalg.solve(a.tip_covariance, err_a) < CHI2_3_999  # honest without the tracker
    assert np.linalg.norm(err_b) < 3e-4 and np.linalg.norm(err_b) < np.linalg.norm(err_a) / 3, (err_a, err_b)
    assert err_b @ np.linalg.solve(b.tip_covariance, err_b) < CHI2_3_999
    # the estimated length errors' move of the tip against the true ones' (the end disks' axes)
    cs = c_statics(model)
    R = cs.frames("disks", b.strains, b.tensions)[1].reshape(3, -1, 3).transpose(1, 0, 2)[end_disks(model)]
    axes = np.column_stack([R[i][:, 2] * s.length for i, s in enumerate(model.sections)])
    assert np.linalg.norm(axes @ (b.length_errors - rel)) < 0.5 * np.linalg.norm(axes @ rel), (b.length_errors, rel)


@pytest.mark.parametrize("backend", ["python", "c"])
def test_a_response_time_estimates_the_force_now_on_the_lagging_rod_plant(model, backend):
    """The rod plant's shape follows its load one plant period late (its stand-in for the disks'
    dynamics: each period's equilibrium, reached over the next). Under a load ramping at 0.3 N/s
    along x, the quasi-static estimator's force is the force of that period ago, 3 mN behind the
    load, outside its own covariance; with the plant's period as its response time, the estimate is
    of the force now: unbiased, nearer, and within its covariance."""
    plant = RodPlant(model, "disks", seed=3)
    e = plant.state.encoder.copy()
    e[0] -= 1.5e-3
    assert plant.hold(e)
    lag = plant.divider * plant.dt
    assert lag == pytest.approx(0.01)
    kw = dict(force_walk=1e-3, force_rate_walk=0.01)  # a slow load
    quasi, lagged = (rod_estimator(model, RodEstimatorSettings.for_model(model, response_time=t, **kw),
                                   measure_tensions=True, backend=backend) for t in (0.0, lag))
    for est in (quasi, lagged):
        est.home(RodPlant(model, "disks").state.encoder)
    rng = np.random.default_rng(5)
    rate, errors = 0.3, {quasi: [], lagged: []}
    for k in range(1, 1201):  # 1.2 s at 1 kHz, the estimators at 50 Hz
        plant.tip_force = np.array([rate * k * plant.dt, 0.0, 0.0])
        plant.step(np.zeros(model.n_tendons))
        if k % 20:
            continue
        readings = (_accel(model, plant, rng, model.plant.accel_noise), e,
                    plant.tensions() + rng.normal(0, model.plant.tension_noise, model.n_tendons))
        for est, errs in errors.items():
            out = est.step(*readings, dt=0.02)
            assert out.status != "failed", k  # measured: one update of 60 not converged, the second
            err = out.tip_force - plant.tip_force
            errs.append((err, err @ np.linalg.solve(out.force_covariance, err)))
    late = {est: errs[25:] for est, errs in errors.items()}  # after 0.5 s: the rate found
    x = {est: np.array([err[0] for err, _ in errs]) for est, errs in late.items()}
    q = {est: np.array([v for _, v in errs]) for est, errs in late.items()}
    # measured: the quasi-static estimate 3.5 mN behind on average (sd 1.1 mN), its NEES 10.9 on
    # average; with the response time 0.24 mN (sd 2.6 mN: the rate's uncertainty), its NEES 2.8
    assert np.mean(x[quasi]) == pytest.approx(-rate * lag, rel=0.3)  # the lag's 3 mN
    assert abs(np.mean(x[lagged])) < 1e-3
    assert np.sqrt(np.mean(x[lagged] ** 2)) < np.sqrt(np.mean(x[quasi] ** 2))
    assert q[lagged].max() < CHI2_3_999 and np.mean(q[lagged]) < 4.5  # a 3-dof NEES averages 3
    assert np.mean(q[quasi]) > 6.0  # the quasi-static covariance misses the lag
