"""Robot model files: a TOML description of a piecewise-constant-curvature continuum robot.

A model file names the robot and lists its sections from the base outwards::

    name = "hku-triple"
    [[sections]]
    length = 0.12                      # arc length L_i in m
    pitch_radius = 0.012               # tendon distance from the backbone in m
    tendon_angles_deg = [0, 120, 240]  # tendon positions around the disk
    max_bending = 1.5707963            # upper bound on alpha_i in rad
    imu_mounting_rpy = [0, 0, 0]       # optional: the IMU's rotation on its end disk (rad)

``imu_mounting_rpy`` (roll, pitch, yaw) is the fixed rotation of the section's IMU on its end
disk: R_imu = R_disk Rz(yaw) Ry(pitch) Rx(roll); the IMU reports the roll and pitch of R_imu
(eq. (3)). FK, the controllers, the simulated IMUs and the generated C all take it from here.

Optional top-level keys: ``description`` (string) and ``gravity`` (3 numbers, m/s^2, in the base
frame; default [0, 0, -9.81], an upright robot whose base z axis points up). Gravity is one vector
for everything: FK's eq. (7) and the IMUs (which sense the specific force -g, so a robot hanging
from its base, gravity +z, reads a roll near pi at the straight pose), the simulated IMUs, the MCAP
``Imu`` messages, the rod statics and calibration; its magnitude is 0 or in [0.01, 1000] m/s^2
(zero gravity, for statics benchmarks, leaves the IMUs with the upright convention). ``[mechanics] gravity`` states the same vector
(accepted for model files that state it there; both may be given when they agree). Tendons of section i are anchored on
section i's end disk and run through the routing holes of every proximal section at the
same angle and pitch radius.

Optional tables ``[plant]`` (the simulator's physical parameters, `PlantParams`),
``[control]`` (controller gains, `ControlParams`) and ``[mechanics]`` (backbone, disks, masses
and gravity for rod statics, `MechanicsParams`) and ``[tracker]`` (the base frame in an external
tip tracker's frame, `TrackerParams`, used by calibration only); every key has a documented default.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from pcckit.geometry.rotations import euler_zyx
from pcckit.model.limits import (MAX_SECTIONS, MAX_TENDONS_PER_SECTION, MECHANICS_BOUNDS, PLANT_BOUNDS, SECTION_BOUNDS,
                                 valid_model_name)

DEFAULT_MODEL = "hku-triple"

_SECTION_KEYS = {
    "length": "a positive number (m)",
    "pitch_radius": "a positive number (m)",
    "tendon_angles_deg": "a list of at least 2 finite numbers (deg)",
    "max_bending": "a number in (0, pi] (rad)",
}
_OPTIONAL_SECTION_KEYS = {"imu_mounting_rpy": "3 finite numbers (rad): roll, pitch, yaw"}
_TOP_KEYS = {"name", "description", "gravity", "sections", "plant", "control", "mechanics", "tracker"}
DEFAULT_GRAVITY = (0.0, 0.0, -9.81)
#: |gravity| must lie in this range (m/s^2), or be exactly 0 (statics in zero g; the IMUs then keep the
#: upright convention): FK needs a direction, and the statics a finite weight
GRAVITY_RANGE = (0.01, 1000.0)
#: [plant] keys that describe the simulated sensors only: they shape no generated C
_PLANT_SENSOR_ONLY = ("tracker_noise", "encoder_noise", "tension_noise", "tracker_position", "tracker_quaternion")


@dataclass(frozen=True)
class PlantParams:
    """Physical parameters of the simulated robot (pcckit.sim.plant), after eq. (11).

    Defaults make the shipped 0.36 m robot behave like a small tendon-driven arm: a 1.5 mm
    nickel-titanium backbone (E I = 0.02 N m^2), 30 g end disks, 0.4 mm polymer tendons
    (2e4 N/m over the robot's length) with 0.2 mm of slack and 5 N of pretension, and tendon
    motors limited to 20 mm/s and 0.5 m/s^2 with a 5 ms velocity response.
    """

    disk_mass: float = 0.03                 # kg, each end disk; inertia m L_i^2 about the section base
    bending_stiffness: float = 0.02         # N m^2, backbone E I; elastic torque E I / L_i * alpha (eq. (11))
    backbone_damping: float = 0.02          # N m s / rad, structural damping of each section
    tendon_stiffness: float = 2.0e4         # N/m, tendon elasticity (sigma in eq. (16))
    tendon_friction: float = 20.0           # N s / m, friction along the tendon (f_mu in eq. (11))
    tendon_slack: float = 2.0e-4            # m, loose length of every tendon (iota in eq. (16))
    pretension: float = 5.0                 # N, tension of every tendon at the straight start
    motor_max_velocity: float = 0.02        # m/s of tendon
    motor_max_acceleration: float = 0.5     # m/s^2
    motor_time_constant: float = 0.005      # s, first-order response of the motor velocity loop
    time_step: float = 0.001                # s, control period (1 kHz)
    substeps: int = 4                       # integration steps per control period
    imu_noise: float = 1.0e-3               # rad, standard deviation of roll and pitch
    imu_bias: float = 2.0e-3                # rad, largest constant roll/pitch bias (drawn per IMU)
    accel_noise: float = 0.02               # m/s^2, raw accelerometer noise (attitude-filter option)
    gyro_noise: float = 5.0e-3              # rad/s, raw gyroscope noise
    gyro_bias: float = 0.01                 # rad/s, largest constant gyroscope bias
    filter_gain: float = 0.02               # complementary filter: accelerometer weight per sample
    tracker_noise: float = 1.0e-4           # m, standard deviation of each tracked tip coordinate
    encoder_noise: float = 1.0e-5           # m, standard deviation of each tendon length from its encoder
    tension_noise: float = 0.01             # N, standard deviation of each tendon's tension (load cell)
    tracker_position: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m: the simulated tracker's frame,
    tracker_quaternion: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)  # as [tracker] (w, x, y, z)


@dataclass(frozen=True)
class ControlParams:
    """Controller gains: the paper's cascade (eqs. (12)-(20)) and the OSQP velocity controller."""

    attitude_gain: float = 15.0             # K_q, 1/s: attitude error -> angular-rate demand (eq. (19))
    rate_gain: float = 1.0                  # K_omega: angular-rate error -> motor velocity (eq. (19))
    rate_integral_gain: float = 5.0         # I_omega, 1/s
    motor_gain: float = 0.5                 # K_v: motor velocity error correction (eq. (20))
    motor_integral_gain: float = 5.0        # I_v, 1/s
    motor_derivative_gain: float = 0.0      # D_v, s
    qp_task_gain: float = 10.0              # 1/s, tip position error -> tip velocity demand
    qp_config_gain: float = 10.0            # 1/s, configuration error -> configuration rate demand
    qp_task_weight: float = 1.0             # weight of the tip velocity term (per (m/s)^2 / L^2)
    qp_config_weight: float = 0.05          # weight of the configuration rate term (per (rad/s)^2)
    qp_coupling_weight: float = 1.0e4       # weight of motor velocity = tendon rate (per (m/s)^2)
    qp_pretension_gain: float = 5.0         # 1/s, tendon stretch error -> extra pull-in velocity


@dataclass(frozen=True)
class MechanicsParams:
    """The robot's mechanics for rod statics: a solid circular backbone, disks equally spaced along
    each section (the last at its end), their masses, a payload and gravity.

    ``disks_per_section`` holds one count per section (a single number in the model file applies
    to every section). Gravity is in the base frame: the model's one gravity (`RobotModel.gravity`).
    """

    youngs_modulus: float = 54.0e9          # Pa, E of the backbone
    poisson_ratio: float = 0.3              # shear modulus G = E / (2 (1 + nu))
    backbone_radius: float = 0.0007         # m, solid circular backbone
    disks_per_section: tuple[int, ...] = ()  # per section; () gives 10 for every section
    disk_mass: float = 0.0                  # kg per disk
    backbone_density: float = 0.0           # kg/m^3
    tip_mass: float = 0.0                   # kg, payload at the tip
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)  # m/s^2, base frame

    @property
    def shear_modulus(self) -> float:
        return self.youngs_modulus / (2.0 * (1.0 + self.poisson_ratio))

    @property
    def area(self) -> float:
        """Cross-section area A (m^2)."""
        return math.pi * self.backbone_radius ** 2

    @property
    def second_moment(self) -> float:
        """Second moment of area I = pi r^4 / 4 (m^4); J = 2 I."""
        return math.pi * self.backbone_radius ** 4 / 4.0


@dataclass(frozen=True)
class TrackerParams:
    """The robot's base frame in the frame of an external tip tracker: p_tracker = R p_base + t,
    R the rotation of the unit ``quaternion`` (w, x, y, z) and t = ``position`` (m)."""

    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quaternion: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)


class ModelError(ValueError):
    """A model file that cannot be read or does not describe a valid robot."""


@dataclass(frozen=True)
class Section:
    """One constant-curvature section."""

    length: float
    pitch_radius: float
    tendon_angles_deg: tuple[float, ...]
    max_bending: float
    imu_mounting_rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def tendon_angles(self) -> tuple[float, ...]:
        """Tendon angles around the disk in rad."""
        return tuple(math.radians(a) for a in self.tendon_angles_deg)


@dataclass(frozen=True)
class RobotModel:
    """A continuum robot: sections from the base outwards, plus where it came from."""

    name: str
    sections: tuple[Section, ...]
    description: str = ""
    source: str = "<memory>"
    source_sha256: str = field(default="", compare=False)
    plant: PlantParams = field(default_factory=PlantParams)
    control: ControlParams = field(default_factory=ControlParams)
    mechanics: MechanicsParams = field(default_factory=MechanicsParams)
    tracker: TrackerParams = field(default_factory=TrackerParams)
    #: the model file has a [mechanics] table: its rod statics are generated as C too
    has_mechanics: bool = False

    def __post_init__(self):
        if not self.mechanics.disks_per_section:  # the default: 10 disks per section
            object.__setattr__(self, "mechanics", dataclasses.replace(
                self.mechanics, disks_per_section=(10,) * len(self.sections)))

    @property
    def n_sections(self) -> int:
        return len(self.sections)

    @property
    def n_config(self) -> int:
        """Number of configuration variables (2 per section)."""
        return 2 * len(self.sections)

    @property
    def n_tendons(self) -> int:
        return sum(len(s.tendon_angles_deg) for s in self.sections)

    @property
    def total_length(self) -> float:
        return sum(s.length for s in self.sections)

    @property
    def max_bending(self) -> tuple[float, ...]:
        return tuple(s.max_bending for s in self.sections)

    @property
    def gravity(self) -> tuple[float, float, float]:
        """Gravity in the base frame (m/s^2): the one vector FK, the IMUs, statics and calibration use."""
        return self.mechanics.gravity

    @property
    def up(self) -> tuple[float, float, float]:
        """The unit vector against gravity in the base frame: the direction an accelerometer at rest
        senses (specific force -g). (0, 0, 1) for an upright robot, (0, 0, -1) for a hanging one."""
        g = self.gravity
        n = math.sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2])
        if n == 0.0:  # statics in zero g (a mechanics benchmark): IMUs keep the upright convention
            return (0.0, 0.0, 1.0)
        return tuple(-x / n + 0.0 for x in g)

    @property
    def content_sha256(self) -> str:
        """sha256 of everything that shapes the generated C (name, sections, [plant], [control] and,
        when the model file has one, [mechanics]), in a canonical JSON form: equal for equal models
        however they were written or loaded."""
        d = self.to_dict()
        for key in ("source", "sha256", "description", "tracker") + (() if self.has_mechanics else ("mechanics",)):
            d.pop(key)
        if self.has_mechanics or tuple(self.gravity) == DEFAULT_GRAVITY:  # else gravity shapes the FK alone
            d.pop("gravity")
        for key in _PLANT_SENSOR_ONLY:
            d["plant"].pop(key)
        for sec in d["sections"]:  # a straight mounting is the default: the same model as without the key
            if not any(sec["imu_mounting_rpy"]):
                sec.pop("imu_mounting_rpy")
        return hashlib.sha256(json.dumps(d, sort_keys=True, separators=(",", ":")).encode()).hexdigest()

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "description": self.description,
            "source": self.source,
            "sha256": self.source_sha256,
            "n_sections": self.n_sections,
            "n_tendons": self.n_tendons,
            "total_length": self.total_length,
            "gravity": list(self.gravity),
            "sections": [
                {
                    "length": s.length,
                    "pitch_radius": s.pitch_radius,
                    "tendon_angles_deg": list(s.tendon_angles_deg),
                    "max_bending": s.max_bending,
                    "imu_mounting_rpy": list(s.imu_mounting_rpy),
                }
                for s in self.sections
            ],
            "plant": {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self.plant).items()},
            "control": dataclasses.asdict(self.control),
            "mechanics": {**dataclasses.asdict(self.mechanics),
                          "disks_per_section": list(self.mechanics.disks_per_section),
                          "gravity": list(self.mechanics.gravity)},
            "tracker": {"position": list(self.tracker.position), "quaternion": list(self.tracker.quaternion)},
        }

    @property
    def tendon_holes(self) -> tuple[tuple[float, float, float], ...]:
        """Every tendon's hole in its disk frames, r (cos theta, sin theta, 0) at its section's pitch
        radius r and its angle theta, in the model's tendon order (section 1's first); the holes
        the statics, the drawn shapes and the tendon paths all use."""
        return tuple((s.pitch_radius * math.cos(t), s.pitch_radius * math.sin(t), 0.0)
                     for s in self.sections for t in s.tendon_angles)

    @property
    def imu_mountings(self) -> tuple[tuple[float, ...], ...]:
        """Every section's IMU mounting rotation Rz(yaw) Ry(pitch) Rx(roll), row-major (9 numbers)."""
        return tuple(tuple(float(x) for x in euler_zyx(*s.imu_mounting_rpy).ravel()) for s in self.sections)

    @property
    def has_imu_mounting(self) -> bool:
        return any(any(s.imu_mounting_rpy) for s in self.sections)


#: the shipped model files (a folder of the package, in a source tree and an installed wheel alike)
MODELS_DIR = Path(__file__).resolve().parent / "models"


def shipped_models() -> list[str]:
    """Names of the model files shipped with pcckit."""
    return sorted(p.stem for p in MODELS_DIR.glob("*.toml"))


def shipped_model_path(name: str = DEFAULT_MODEL) -> Path:
    """Path of a shipped model file by name."""
    return MODELS_DIR / f"{name}.toml"


def _number(where: str, value, expected: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ModelError(f"{where}: expected {expected}, got {type(value).__name__} {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ModelError(f"{where}: expected {expected}, got {value!r}")
    return value


def parse_model(data: dict, source: str = "<memory>", sha256: str = "") -> RobotModel:
    """Validate a decoded TOML document and build the model; errors name source and key."""
    for key in data:
        if key not in _TOP_KEYS:
            raise ModelError(f"{source}: unknown key '{key}' (expected one of: {', '.join(sorted(_TOP_KEYS))})")
    name = data.get("name")
    if not valid_model_name(name):
        raise ModelError(f"{source}: name: expected 1 to 64 letters, digits, '_', '.' or '-' (not '.' or '..'), "
                         f"got {name!r}")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ModelError(f"{source}: description: expected a string, got {type(description).__name__}")
    raw_sections = data.get("sections")
    if raw_sections is None:
        raise ModelError(f"{source}: sections: missing (expected at least one [[sections]] table)")
    if not isinstance(raw_sections, list) or not all(isinstance(s, dict) for s in raw_sections):
        raise ModelError(f"{source}: sections: expected an array of tables ([[sections]])")
    if len(raw_sections) == 0:
        raise ModelError(f"{source}: sections: expected at least one section, got 0")
    if len(raw_sections) > MAX_SECTIONS:
        raise ModelError(f"{source}: sections: at most {MAX_SECTIONS} sections are supported, got {len(raw_sections)}")
    sections = []
    for i, raw in enumerate(raw_sections):
        here = f"{source}: sections[{i}]"
        for key in raw:
            if key not in _SECTION_KEYS and key not in _OPTIONAL_SECTION_KEYS:
                raise ModelError(f"{here}: unknown key '{key}' (expected one of: "
                                 f"{', '.join([*_SECTION_KEYS, *_OPTIONAL_SECTION_KEYS])})")
        for key, expected in _SECTION_KEYS.items():
            if key not in raw:
                raise ModelError(f"{here}.{key}: missing (expected {expected})")
        length = _number(f"{here}.length", raw["length"], _SECTION_KEYS["length"])
        if length <= 0:
            raise ModelError(f"{here}.length: expected a positive number (m), got {length!r}")
        radius = _number(f"{here}.pitch_radius", raw["pitch_radius"], _SECTION_KEYS["pitch_radius"])
        if radius <= 0:
            raise ModelError(f"{here}.pitch_radius: expected a positive number (m), got {radius!r}")
        angles = raw["tendon_angles_deg"]
        if not isinstance(angles, list) or len(angles) < 2:
            raise ModelError(f"{here}.tendon_angles_deg: expected {_SECTION_KEYS['tendon_angles_deg']}, got {angles!r}")
        if len(angles) > MAX_TENDONS_PER_SECTION:
            raise ModelError(f"{here}.tendon_angles_deg: at most {MAX_TENDONS_PER_SECTION} tendons per section are "
                             f"supported, got {len(angles)}")
        angles = tuple(
            _number(f"{here}.tendon_angles_deg[{j}]", a, "a finite number (deg)") for j, a in enumerate(angles)
        )
        _check_tendon_angles(here, angles)
        for key, value in (("length", length), ("pitch_radius", radius)):
            lo, hi = SECTION_BOUNDS[key]
            if not lo <= value <= hi:
                raise ModelError(f"{here}.{key}: expected a value in [{lo:g}, {hi:g}] m, got {value!r}")
        max_bending = _number(f"{here}.max_bending", raw["max_bending"], _SECTION_KEYS["max_bending"])
        if not 0 < max_bending <= math.pi + 1e-12:
            raise ModelError(f"{here}.max_bending: expected a number in (0, pi] (rad), got {max_bending!r}")
        mounting = (0.0, 0.0, 0.0)
        if "imu_mounting_rpy" in raw:
            mounting = _vector(f"{here}.imu_mounting_rpy", raw["imu_mounting_rpy"], 3,
                               _OPTIONAL_SECTION_KEYS["imu_mounting_rpy"])
            if max(abs(a) for a in mounting) > math.pi:
                raise ModelError(f"{here}.imu_mounting_rpy: expected angles in [-pi, pi] (rad), got {list(mounting)!r}")
        sections.append(Section(length, radius, angles, max_bending, mounting))
    plant = _parameters(data.get("plant", {}), PlantParams, f"{source}: plant")
    control = _parameters(data.get("control", {}), ControlParams, f"{source}: control")
    for key, (lo, hi) in PLANT_BOUNDS.items():
        v = getattr(plant, key)
        if not lo <= v <= hi:
            raise ModelError(f"{source}: plant.{key}: expected a value in [{lo:g}, {hi:g}], got {v!r}")
    mechanics = _mechanics(data.get("mechanics", {}), sections, f"{source}: mechanics", "mechanics" in data)
    gravity = _gravity(data, mechanics, source)
    mechanics = dataclasses.replace(mechanics, gravity=gravity)
    tracker = _tracker(data.get("tracker", {}), f"{source}: tracker")
    return RobotModel(name, tuple(sections), description, source, sha256, plant, control, mechanics, tracker,
                      "mechanics" in data)


def _gravity(data: dict, mechanics: MechanicsParams, source: str) -> tuple[float, float, float]:
    """The model's one gravity: the top-level ``gravity``, or ``[mechanics] gravity``, or upright."""
    expected = (f"3 numbers (m/s^2, base frame) of magnitude 0 or in [{GRAVITY_RANGE[0]:g}, {GRAVITY_RANGE[1]:g}]")
    top = None
    if "gravity" in data:
        top = _vector(f"{source}: gravity", data["gravity"], 3, expected)
    stated = isinstance(data.get("mechanics"), dict) and "gravity" in data["mechanics"]
    if top is not None and stated and tuple(top) != tuple(mechanics.gravity):
        raise ModelError(f"{source}: gravity {list(top)!r} and mechanics.gravity {list(mechanics.gravity)!r} disagree "
                         f"(state it once, as the top-level gravity)")
    g = top if top is not None else (mechanics.gravity if stated else DEFAULT_GRAVITY)
    where = f"{source}: gravity" if top is not None else f"{source}: mechanics.gravity"
    n = math.sqrt(sum(x * x for x in g))
    if n != 0.0 and not GRAVITY_RANGE[0] <= n <= GRAVITY_RANGE[1]:
        raise ModelError(f"{where}: expected {expected}, got {list(g)!r} (magnitude {n:.6g})")
    return tuple(float(x) for x in g)


def _check_tendon_angles(here: str, angles) -> None:
    """Refuse repeated angles (mod 360), and sets that leave a gap of more than 180 degrees: tendons
    only pull, so such a section could not bend towards the gap's side at all (an antagonistic
    pair 180 degrees apart, a planar section, is accepted)."""
    a = sorted(x % 360.0 for x in angles)
    if any(abs(b - c) < 1e-9 for b, c in zip(a, a[1:])) or abs(a[0] + 360.0 - a[-1]) < 1e-9:
        raise ModelError(f"{here}.tendon_angles_deg: two tendons at the same angle {list(angles)!r}: "
                         f"each needs a hole of its own")
    gaps = [b - c for b, c in zip(a[1:], a)] + [a[0] + 360.0 - a[-1]]
    if max(gaps) > 180.0 + 1e-9:
        raise ModelError(f"{here}.tendon_angles_deg: {list(angles)!r} leave a gap of {max(gaps):g} degrees: "
                         f"tendons can only pull, so the section could not bend towards every direction "
                         f"(spread them so that no gap exceeds 180 degrees)")


def _vector(where: str, value, size: int, expected: str) -> tuple[float, ...]:
    if not isinstance(value, list) or len(value) != size:
        raise ModelError(f"{where}: expected {expected}, got {value!r}")
    return tuple(_number(f"{where}[{j}]", x, "a finite number") for j, x in enumerate(value))


def _quaternion(where: str, value) -> tuple[float, ...]:
    q = _vector(where, value, 4, "4 finite numbers (w, x, y, z)")
    norm = math.sqrt(sum(x * x for x in q))
    if abs(norm - 1.0) > 1e-6:
        raise ModelError(f"{where}: expected a unit quaternion (w, x, y, z), got {list(q)!r} of norm {norm:.9g}")
    return q


def _tracker(raw, where: str) -> TrackerParams:
    """The [tracker] table: the base frame in the tracker's frame."""
    if not isinstance(raw, dict):
        raise ModelError(f"{where}: expected a table ([tracker])")
    for key in raw:
        if key not in ("position", "quaternion"):
            raise ModelError(f"{where}: unknown key '{key}' (expected one of: position, quaternion)")
    values = {}
    if "position" in raw:
        values["position"] = _vector(f"{where}.position", raw["position"], 3, "3 finite numbers (m)")
    if "quaternion" in raw:
        values["quaternion"] = _quaternion(f"{where}.quaternion", raw["quaternion"])
    return TrackerParams(**values)


def _mechanics(raw, sections, where: str, stated: bool = True) -> MechanicsParams:
    """The [mechanics] table, validated: every problem names its key. ``stated``: the model file
    has the table (an absent one's defaults are not checked against the sections)."""
    if not isinstance(raw, dict):
        raise ModelError(f"{where}: expected a table ([mechanics])")
    fields = [f.name for f in dataclasses.fields(MechanicsParams)]
    for key in raw:
        if key not in fields:
            raise ModelError(f"{where}: unknown key '{key}' (expected one of: {', '.join(fields)})")
    values = {}
    for key in ("youngs_modulus", "backbone_radius"):
        if key in raw:
            values[key] = _number(f"{where}.{key}", raw[key], "a positive number")
            if values[key] <= 0:
                raise ModelError(f"{where}.{key}: expected a positive number, got {values[key]!r}")
    if "poisson_ratio" in raw:
        nu = _number(f"{where}.poisson_ratio", raw["poisson_ratio"], "a number in [0, 0.5)")
        if not 0 <= nu < 0.5:
            raise ModelError(f"{where}.poisson_ratio: expected a number in [0, 0.5), got {nu!r}")
        values["poisson_ratio"] = nu
    for key in ("disk_mass", "backbone_density", "tip_mass"):
        if key in raw:
            values[key] = _number(f"{where}.{key}", raw[key], "a number >= 0")
            if values[key] < 0:
                raise ModelError(f"{where}.{key}: expected a number >= 0, got {values[key]!r}")
    disks = raw.get("disks_per_section", 10)
    counts = disks if isinstance(disks, list) else [disks] * len(sections)
    if len(counts) != len(sections) or not all(isinstance(c, int) and not isinstance(c, bool) and 1 <= c <= 1000
                                               for c in counts):
        raise ModelError(f"{where}.disks_per_section: expected an integer in [1, 1000] or a list of {len(sections)} "
                         f"of them (one per section), got {disks!r}")
    values["disks_per_section"] = tuple(counts)
    if "gravity" in raw:
        values["gravity"] = _vector(f"{where}.gravity", raw["gravity"], 3, "3 numbers (m/s^2, base frame)")
    for key, (lo, hi) in MECHANICS_BOUNDS.items():
        if key in values and not lo <= values[key] <= hi:
            raise ModelError(f"{where}.{key}: expected a value in [{lo:g}, {hi:g}], got {values[key]!r}")
    out = MechanicsParams(**values)
    if not stated:  # the defaults of an absent table never make a model invalid
        return out
    for i, sec in enumerate(sections):
        if out.backbone_radius >= sec.pitch_radius:
            raise ModelError(f"{where}.backbone_radius: {out.backbone_radius!r} m is not inside the tendons of "
                             f"sections[{i}] (pitch radius {sec.pitch_radius!r} m)")
    return out


# parameters that may be zero (everything else must be positive)
_MAY_BE_ZERO = {"backbone_damping", "tendon_friction", "tendon_slack", "imu_noise", "imu_bias", "accel_noise",
                "gyro_noise", "gyro_bias", "tracker_noise", "encoder_noise", "tension_noise", "rate_integral_gain", "motor_gain", "motor_integral_gain",
                "motor_derivative_gain", "qp_pretension_gain", "qp_config_weight"}


def _parameters(raw, cls, where: str):
    """A parameter table: known keys only, finite numbers, positive (or >= 0 where allowed)."""
    if not isinstance(raw, dict):
        raise ModelError(f"{where}: expected a table ([{where.rsplit(' ', 1)[-1]}])")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    values = {}
    for key, value in raw.items():
        if key not in fields:
            raise ModelError(f"{where}: unknown key '{key}' (expected one of: {', '.join(fields)})")
        if key == "tracker_position":
            values[key] = _vector(f"{where}.{key}", value, 3, "3 finite numbers (m)")
            continue
        if key == "tracker_quaternion":
            values[key] = _quaternion(f"{where}.{key}", value)
            continue
        if fields[key].type in ("int", int):
            if isinstance(value, bool) or not isinstance(value, int):
                raise ModelError(f"{where}.{key}: expected an integer, got {value!r}")
            values[key] = value
            continue
        expected = "a number >= 0" if key in _MAY_BE_ZERO else "a positive number"
        v = _number(f"{where}.{key}", value, expected)
        if v < 0 or (v == 0 and key not in _MAY_BE_ZERO):
            raise ModelError(f"{where}.{key}: expected {expected}, got {v!r}")
        values[key] = v
    out = cls(**values)
    return out


def load_model(path_or_name: str | Path | None = None) -> RobotModel:
    """Load a model file by path, or a shipped model by name; the default robot when None."""
    if path_or_name is None:
        path = shipped_model_path(DEFAULT_MODEL)
    else:
        path = Path(path_or_name)
        if not path.exists() and str(path_or_name) in shipped_models():
            path = shipped_model_path(str(path_or_name))
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ModelError(f"{path}: cannot read model file: {exc.strerror or exc}") from None
    try:
        data = tomllib.loads(raw.decode("utf-8-sig"))  # a byte-order mark, as some editors write, is accepted
    except UnicodeDecodeError:
        raise ModelError(f"{path}: not a UTF-8 text file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ModelError(f"{path}: invalid TOML: {exc}") from None
    return parse_model(data, str(path), hashlib.sha256(raw).hexdigest())
