"""One gravity for every model: FK's eq. (7), the simulated IMUs, the MCAP Imu messages, statics and
calibration take the model's gravity; the IMUs sense the specific force -g. Readings are made here
by scipy, independently of pcckit's own IMU model."""

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pcckit.solvers import solve_fk
from pcckit.native.clib import load
from pcckit.geometry import to_bending
from pcckit.sim.plant import IMUs
from pcckit.model import ModelError, load_model
from pcckit.symbolic import model_functions
from pcckit.model.robot import shipped_model_path

SHIPPED = shipped_model_path("hku-triple").read_text()


def _model(tmp_path, name, gravity_line, text=SHIPPED):
    """The shipped robot with its gravity stated as ``gravity_line`` (top level, before the sections)."""
    body = text.replace("gravity = [0.0, 0.0, 9.81]       # m/s^2, base frame\n", "")
    body = body.replace('name = "hku-triple"', f'name = "hku-triple"\n{gravity_line}')
    path = tmp_path / f"{name}.toml"
    path.write_text(body)
    return load_model(path)


def _tilted():
    return (Rotation.from_euler("xy", [0.5, -0.3]).as_matrix() @ np.array([0.0, 0.0, -9.81])).tolist()


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("gravity")
    return {"upright": _model(tmp, "upright", "gravity = [0.0, 0.0, -9.81]"),
            "hanging": load_model("hku-triple"),  # [mechanics] gravity = +z, as shipped
            "tilted": _model(tmp, "tilted", f"gravity = {_tilted()}")}


def scipy_readings(model, u):
    """(roll, pitch) of every end-disk IMU: the direction of the specific force -g in the disk frame,
    with the disk rotations composed by scipy from each section's rotation vector (-u_y, u_x, 0)."""
    f = -np.asarray(model.gravity, float)
    f /= np.linalg.norm(f)
    R = Rotation.identity()
    out = []
    for i in range(model.n_sections):
        ux, uy = u[2 * i], u[2 * i + 1]
        R = R * Rotation.from_rotvec([-uy, ux, 0.0])
        d = R.as_matrix().T @ f
        out += [np.arctan2(d[1], d[2]), np.arctan2(-d[0], np.hypot(d[1], d[2]))]
    return np.array(out)


def test_a_hanging_robot_reads_a_roll_near_pi_when_straight(models):
    rp = scipy_readings(models["hanging"], np.zeros(6))
    np.testing.assert_allclose(np.abs(rp[0::2]), np.pi, atol=1e-12)
    np.testing.assert_allclose(scipy_readings(models["upright"], np.zeros(6)), 0.0, atol=1e-12)
    assert models["hanging"].up == (0.0, 0.0, -1.0) and models["upright"].up == (0.0, 0.0, 1.0)
    # the model's own IMU model agrees with the independent one
    for name, m in models.items():
        d = np.asarray(model_functions(m).imu_roll_pitch(np.zeros(6)), float).ravel() - scipy_readings(m, np.zeros(6))
        np.testing.assert_allclose(np.angle(np.exp(1j * d)), 0.0, atol=1e-12)  # on the circle: +-pi alike


@pytest.mark.parametrize("which", ["upright", "hanging", "tilted"])
def test_fk_recovers_configurations_from_independent_readings(models, which):
    m = models[which]
    rng = np.random.default_rng(4)
    float_lib = load(m, "float")
    for k in range(12):
        alpha = rng.uniform(0.05, 1.4, 3) if k else np.zeros(3)
        u = to_bending(np.column_stack([alpha, rng.uniform(-np.pi, np.pi, 3)]))
        rp = scipy_readings(m, u)
        for backend in ("python", "c"):
            s = solve_fk(m, rp, backend=backend)
            assert s.converged, (which, backend, s.message)
            np.testing.assert_allclose(s.u, u, atol=1e-8)
        f = float_lib.fk(rp)
        assert f.converged
        np.testing.assert_allclose(f.u, u, atol=5e-4)


def test_wrong_gravity_convention_is_not_recovered(models):
    """The check can fail: upright readings fed to the hanging model give another configuration."""
    u = to_bending(np.array([[0.6, 0.4], [0.3, -1.0], [0.8, 2.0]]))
    s = solve_fk(models["hanging"], scipy_readings(models["upright"], u))
    assert np.max(np.abs(s.u - u)) > 0.1


@pytest.mark.parametrize("which", ["upright", "hanging", "tilted"])
def test_simulated_imus_sense_the_specific_force(models, which):
    """Both IMU modes of the plants read what a real accelerometer senses on this base."""
    m = models[which]
    u = to_bending(np.array([[0.5, 0.2], [0.7, -1.3], [0.4, 2.2]]))
    want = scipy_readings(m, u)
    for mode in ("attitude", "raw"):
        imus = IMUs(m, m.plant.time_step, mode, seed=3)
        imus.p = type(m.plant)(**{**m.plant.__dict__, "imu_noise": 0.0, "imu_bias": 0.0, "accel_noise": 0.0,
                                   "gyro_noise": 0.0, "gyro_bias": 0.0, "filter_gain": 1.0})
        imus.bias[:] = 0.0
        imus.gyro_bias[:] = 0.0
        rp, _ = imus.read(u)
        rp, _ = imus.read(u)
        d = np.angle(np.exp(1j * (rp - want)))  # on the circle: roll near pi wraps
        np.testing.assert_allclose(d, 0.0, atol=1e-9)


def test_raw_filter_blends_across_the_wrap_at_pi(models):
    """A hanging robot's roll sits at pi, where atan2 wraps: the complementary filter keeps it there."""
    m = models["hanging"]
    imus = IMUs(m, m.plant.time_step, "raw", seed=5)
    u = np.zeros(6)
    for _ in range(300):
        rp, _ = imus.read(u)
    assert np.all(np.abs(np.angle(np.exp(1j * (rp[0::2] - np.pi)))) < 0.05)
    assert np.all(np.abs(rp[1::2]) < 0.05)


def test_gravity_keys(tmp_path):
    both = _model(tmp_path, "both", "gravity = [0.0, 0.0, 9.81]", SHIPPED)
    assert both.gravity == (0.0, 0.0, 9.81) and both.mechanics.gravity == (0.0, 0.0, 9.81)
    assert both.content_sha256 == load_model("hku-triple").content_sha256  # the same robot either way
    clash = tmp_path / "clash.toml"
    clash.write_text(SHIPPED.replace('name = "hku-triple"', 'name = "hku-triple"\ngravity = [0.0, 0.0, -9.81]'))
    with pytest.raises(ModelError, match="disagree"):
        load_model(clash)
    for bad in ("[0.0, 0.0, 0.001]", "[0.0, 0.0, 1e300]", "[1, 2]"):
        p = tmp_path / "bad.toml"
        p.write_text(SHIPPED.replace("gravity = [0.0, 0.0, 9.81]", f"gravity = {bad}"))
        with pytest.raises(ModelError, match="gravity"):
            load_model(p)
    rao = load_model("rao2021-two-section")  # zero gravity: statics only; the IMUs keep the upright convention
    assert rao.gravity == (0.0, 0.0, 0.0) and rao.up == (0.0, 0.0, 1.0)
    text = SHIPPED.replace("gravity = [0.0, 0.0, 9.81]       # m/s^2, base frame\n", "").replace("[mechanics]", "[unused]")
    text = text[:text.index("[unused]")]
    p.write_text(text)
    assert load_model(p).up == (0.0, 0.0, 1.0)  # no gravity stated: upright


def test_mcap_imu_messages_carry_the_specific_force(tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from pcckit.cli import main

    out = tmp_path / "run.mcap"
    assert main(["simulate", "--scenario", "circle", "--duration", "0.05", "--record", str(out), "--json"]) == 0
    with open(out, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, _, msg in reader.iter_decoded_messages(topics=["/pcckit/imu_1"]):
            a = msg.linear_acceleration
            # the hanging robot starts straight: its base IMU senses -g = (0, 0, -9.81) in its frame
            assert a.z == pytest.approx(-9.81, abs=0.2) and abs(a.x) < 0.3 and abs(a.y) < 0.3
            break
        else:
            raise AssertionError("no Imu message")


def test_closed_loop_on_the_rod_plant_tracks_hanging_as_upright(tmp_path, capsys):
    """The rod plant's IMUs sense the rod's own gravity: the hanging robot (as shipped) and the same
    robot upright track the same circle about as well, each with FK on its own IMUs."""
    from pcckit.cli import main

    upright = tmp_path / "upright.toml"
    upright.write_text(SHIPPED.replace("gravity = [0.0, 0.0, 9.81]", "gravity = [0.0, 0.0, -9.81]"))
    runs = {}
    for name, model in (("hanging", "hku-triple"), ("upright", str(upright))):
        code = main(["simulate", "--scenario", "circle", "--duration", "0.5", "--plant", "disks", "--model", model,
                     "--json"])
        runs[name] = json.loads(capsys.readouterr().out)
        assert code == 0 and runs[name]["status"] == "ok" and runs[name]["plant_solve_failures"] == 0, runs[name]
        assert runs[name]["fk_failures"] == 0 and runs[name]["ik_failures"] == 0
    h, u = runs["hanging"], runs["upright"]
    assert h["rms_tip_error"] < 0.01 and u["rms_tip_error"] < 0.01
    assert h["rms_tip_error"] < 1.5 * u["rms_tip_error"] + 1e-4
    assert h["fk_rms_tip_error"] < 1.5 * u["fk_rms_tip_error"] + 1e-4
