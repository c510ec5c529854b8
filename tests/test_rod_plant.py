"""The rod plant (pcckit.sim.rod_plant): tendons as springs on the Cosserat-rod statics, the
motors as in the PCC plant, IMUs on the true disk frames, and a mismatch the controllers never see."""

import numpy as np
import pytest

from pcckit.cli import main
from pcckit.sim.plant import roll_pitch_of_rotations
from pcckit.sim.rod_plant import Mismatch, RodPlant, mismatched
from pcckit.sim.simulate import ClosedLoop, SimulationError
from pcckit.model import load_model
from pcckit.symbolic import model_functions
from pcckit.symbolic.control import qp_parameters


@pytest.fixture(scope="module")
def hku():
    return load_model("hku-triple")


def test_roll_pitch_of_rotations_is_the_imu_model(hku):
    """The IMU model on rotations equals imu_roll_pitch (eq. (3)-(6)) on PCC end-disk rotations."""
    fns = model_functions(hku)
    rng = np.random.default_rng(0)
    for _ in range(5):
        u = rng.uniform(-1, 1, hku.n_config)
        R = np.asarray(fns.disk_poses(u)[1], float)
        Rs = np.stack([R[:, 3 * i:3 * i + 3] for i in range(hku.n_sections)])
        d = roll_pitch_of_rotations(Rs, hku.up) - np.asarray(fns.imu_roll_pitch(u), float).ravel()
        np.testing.assert_allclose(np.angle(np.exp(1j * d)), 0.0, atol=1e-12)


def test_rod_plant_rests_under_pretension_and_bends_towards_a_pulled_tendon(hku):
    plant = RodPlant(hku, "disks", divider=10)
    p0 = plant.tip_position()
    np.testing.assert_allclose(plant.tensions(), hku.plant.pretension, rtol=1e-6)
    assert abs(p0[0]) < 1e-9 and abs(p0[1]) < 1e-9 and p0[2] > 0.35  # hanging straight
    for _ in range(50):  # hold still: nothing moves
        plant.step(np.zeros(hku.n_tendons))
    np.testing.assert_allclose(plant.tip_position(), p0, atol=1e-9)
    cmd = np.zeros(hku.n_tendons)
    cmd[6] = -0.01  # reel in section 3's first tendon (80 deg): the robot bends towards it
    for _ in range(200):
        plant.step(cmd)
    for _ in range(60):  # the motor stops, and the shape catches up (it lags one plant period)
        plant.step(np.zeros(hku.n_tendons))
    p = plant.tip_position()
    assert np.hypot(p[0], p[1]) > 3e-3
    assert np.degrees(np.arctan2(p[1], p[0])) == pytest.approx(hku.sections[2].tendon_angles_deg[0], abs=3)
    assert plant.tensions()[6] > hku.plant.pretension
    # the shape is the equilibrium for the encoder lengths, solved again from scratch
    x, tau = plant.S.strain_start.copy(), np.zeros(hku.n_tendons)
    info = plant.cs.solve_stretch_raw("disks", plant.state.encoder + hku.plant.tendon_slack,
                                      hku.plant.tendon_stiffness, np.zeros(3), np.zeros(3), x, tau)
    assert info.status == 0
    np.testing.assert_allclose(tau, plant.tensions(), rtol=1e-5)  # the plant solves to 1e-8, this to 1e-9
    np.testing.assert_allclose(x, plant._current()[0], atol=1e-5)
    assert plant.solves["failures"] == 0


def test_mismatch_is_the_plants_alone():
    """The plant's own robot differs; the controllers' FK/IK/QP keep the model file's values.
    (On the small Rao robot: its mismatched statics compile fast.)"""
    hku = load_model("rao2021-two-section")
    true, mounts = mismatched(hku, Mismatch())
    assert true.mechanics.tip_mass == pytest.approx(0.02)
    assert all(abs(a.length / b.length - 1) <= 0.02 for a, b in zip(true.sections, hku.sections))
    assert true.plant.tendon_stiffness != hku.plant.tendon_stiffness
    angles = [np.degrees(np.arccos((np.trace(R) - 1) / 2)) for R in mounts]
    assert 0 < max(angles) < np.sqrt(3) * 1.0 + 1e-9
    loop = ClosedLoop(hku, "qp", plant="disks", mismatch=Mismatch())
    assert loop.plant.true == true
    np.testing.assert_array_equal(np.ctypeslib.as_array(loop.control.ctl.settings.params), qp_parameters(hku))
    assert loop.lib.model == hku
    loop.close()
    with pytest.raises(SimulationError, match="needs a rod plant"):
        ClosedLoop(hku, "qp", plant="pcc", mismatch=Mismatch())


def test_simulate_on_rod_plants(capsys):
    import json

    for extra in (["--plant", "disks"], ["--plant", "cosserat", "--plant-rate", "200"],
                  ["--plant", "disks", "--mismatch", "--model", "rao2021-two-section"]):
        assert main(["simulate", "--scenario", "circle", "--duration", "0.2", "--json", *extra]) == 0
        m = json.loads(capsys.readouterr().out)
        assert m["plant_solves"] > 0 and m["plant_solve_failures"] == 0
        assert m["rms_tip_error"] < (0.05 if "--model" in extra else 0.02)  # Rao's robot is not the paths' size
    for bad in (["--mismatch"], ["--plant", "disks", "--plant-rate", "300"], ["--plant", "disks", "--plant-rate", "0"]):
        assert main(["simulate", "--scenario", "circle", "--duration", "0.2", *bad]) == 2
        assert capsys.readouterr().err.count("\n") == 1


def test_a_tip_load_moves_the_rod_plant_as_the_python_statics_says(hku):
    """A constant tip force on the disks plant, motors still: its shape is the Python statics'
    equilibrium for the plant's own tensions and that force (a second solver), and the load moves
    the tip by millimetres."""
    from pcckit.sim.rod_plant import RodPlant, tip_load
    from pcckit.solvers.statics import solve_statics

    plant = RodPlant(hku, "disks", divider=1)
    before = plant.tip_position()
    plant.tip_force = np.array([0.3, 0.0, 0.0])
    for _ in range(3):
        plant.step(np.zeros(hku.n_tendons))
    ref = solve_statics(hku, plant.tensions(), tip_force=plant.tip_force, method="disks", backend="python")
    assert ref.converged
    np.testing.assert_allclose(plant.tip_position(), ref.tip_position, atol=1e-7)
    assert np.linalg.norm(plant.tip_position() - before) > 1e-3
    load = tip_load("steps+sine")
    forces = np.array([load(t) for t in np.arange(0.0, 8.0, 0.01)])
    assert np.abs(forces).max() <= 0.3 + 1e-12 and np.ptp(forces[:, 0]) > 0.3


def test_a_load_needs_a_rod_plant(hku):
    from pcckit.sim.simulate import SimulationError, simulate

    with pytest.raises(SimulationError, match="rod plant"):
        simulate(hku, "circle", "qp", duration=0.01, load="steps")
