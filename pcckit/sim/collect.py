"""Calibration data from the simulated robot: `pcckit collect` holds a set of static poses and
records one sample at each, `pcckit simulate --log` samples a closed-loop run; both write the
format `pcckit calibrate` reads (`pcckit.calibration.calibrate`), from the plant's own sensors.

The sensors: the IMUs as in `simulate` (attitude output with noise and a constant bias, through
their true mounting); the tracker, the true tip in the tracker frame of the [plant] table
(``tracker_position``, ``tracker_quaternion``) with ``tracker_noise`` per coordinate; the encoders,
each motor's position with ``encoder_noise``, zeroed at the straight, pretensioned start (so a
length reads as the model's tendon length there); load cells, each tendon's tension with
``tension_noise``.
"""

from __future__ import annotations

import math

import numpy as np

from pcckit.model import RobotModel
from pcckit.symbolic import model_functions
from pcckit.symbolic.control import pretension_stretch

from pcckit.geometry import quaternion_to_rotation
from pcckit.sim.plant import IMUs, Plant
from pcckit.sim.rod_plant import PLANT_METHODS, Mismatch, RodPlant

#: poses are drawn with alpha_i up to this fraction of max_bending by default
MAX_BEND = 0.6


class Sensors:
    """The tracker and the encoders of one plant (the IMUs are `pcckit.sim.plant.IMUs`)."""

    def __init__(self, model: RobotModel, seed: int = 0):
        p = model.plant
        self.R = quaternion_to_rotation(p.tracker_quaternion)
        self.t = np.array(p.tracker_position, float)
        self.tracker_noise, self.encoder_noise, self.tension_noise = p.tracker_noise, p.encoder_noise, p.tension_noise
        self.zero = pretension_stretch(p)  # encoder lengths read l(0) when homed
        self.rng = np.random.default_rng(seed)

    def tracker(self, tip) -> np.ndarray:
        return self.R @ np.asarray(tip, float) + self.t + self.rng.normal(0.0, self.tracker_noise, 3)

    def encoders(self, encoder) -> np.ndarray:
        e = np.asarray(encoder, float)
        return e + self.zero + self.rng.normal(0.0, self.encoder_noise, e.size)

    def tensions(self, tension) -> np.ndarray:
        t = np.asarray(tension, float)
        return np.maximum(t + self.rng.normal(0.0, self.tension_noise, t.size), 0.0)


def record(imu_rp, tip=None, lengths=None, tensions=None) -> dict:
    """One data line."""
    out = {"imu": np.asarray(imu_rp, float).reshape(-1, 2).tolist()}
    if tip is not None:
        out["tip_position"] = np.asarray(tip, float).tolist()
    if lengths is not None:
        out["tendon_lengths"] = np.asarray(lengths, float).tolist()
        if tensions is not None:
            out["tensions"] = np.asarray(tensions, float).tolist()
    return out


def make_plant(model: RobotModel, plant: str, seed: int, mismatch: Mismatch | None):
    if plant not in PLANT_METHODS:
        raise ValueError(f"unknown plant {plant!r} (expected one of: {', '.join(PLANT_METHODS)})")
    if plant == "pcc":
        if mismatch is not None:
            raise ValueError("--mismatch needs a rod plant (--plant disks or cosserat)")
        return Plant(model, seed)
    return RodPlant(model, plant, seed, 1, mismatch)


def collect(model: RobotModel, poses: int = 200, plant: str = "pcc", mismatch: Mismatch | None = None,
            seed: int = 0, max_bend: float = MAX_BEND, tracker: bool = True, encoders: bool = True):
    """Hold ``poses`` static poses and record one sample at each (a list of data lines) and the
    count of poses whose equilibrium did not converge (skipped)."""
    rng = np.random.default_rng(seed)
    sim = make_plant(model, plant, seed, mismatch)
    imus = IMUs(model, sim.dt, "attitude", seed + 1)
    sensors = Sensors(model, seed + 2)
    fns = model_functions(model)
    n = model.n_sections
    bounds = np.array(model.max_bending) * max_bend
    lines, skipped = [], 0
    # a rod plant is homed as a robot is: straight, every tendon reeled to its pretension (the
    # plant's own lengths, which a mismatched robot's model file does not know), each pose then
    # commanded as the model's change of the tendon lengths from straight; the PCC plant is its
    # model, and takes the model's lengths
    straight = np.asarray(fns.tendon_lengths(np.zeros(2 * n))[0], float).ravel()
    home = sim.state.encoder.copy() if isinstance(sim, RodPlant) else straight - sensors.zero
    for _ in range(poses):
        alpha = bounds * np.sqrt(rng.uniform(0, 1, n))
        beta = rng.uniform(-math.pi, math.pi, n)
        u = np.column_stack([alpha * np.sin(beta), alpha * np.cos(beta)]).ravel()
        # the encoder lengths that put every tendon of the model at its pretension at u
        command = home + np.asarray(fns.tendon_lengths(u)[0], float).ravel() - straight
        if not sim.hold(command):
            skipped += 1
            continue
        imus.prev_R = None  # a static reading: no rate from the jump between poses
        rods = getattr(sim, "imu_rotations", None)
        rp, _ = imus.read(rotations=rods()) if rods else imus.read(sim.state.u)
        lines.append(record(rp, sensors.tracker(sim.tip_position()) if tracker else None,
                            sensors.encoders(sim.state.encoder) if encoders else None,
                            sensors.tensions(sim.tensions()) if encoders else None))
    return lines, skipped
