"""`pcckit calibrate`: read static samples, calibrate with `pcckit.calibration.pcc`, report, and
write the calibrated model file.

A data file has one JSON object per line (blank lines are skipped)::

    {"imu": [[roll, pitch], ...], "tip_position": [x, y, z], "tendon_lengths": [...], "tensions": [...]}

``imu`` (rad) holds the raw readings of every end-disk IMU, base disk first; ``tip_position`` (m)
the tracker's reading in its own frame; ``tendon_lengths`` (m) the encoders' lengths in the
model's tendon order; ``tensions`` (N, the same order) each tendon's tension at the sample (load
cells or motor current), which the encoder model needs for the tendons' stretch. Only ``imu`` is
required.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import orjson

from pcckit.model import RobotModel
from pcckit.symbolic import model_functions
from pcckit.calibration.pcc import PARAMETER_GROUPS, Calibration, CalibrationResult, Sample
from pcckit.calibration.rod import REPLACED, SHAPES, rod_parameters

from pcckit.solvers.fk import closed_form_section, imu_disk_gravity

DATA_KEYS = ("imu", "tip_position", "tendon_lengths", "tensions")
#: what each parameter group needs in the data
NEEDS = {"lengths": ("tip_position",), "tracker": ("tip_position",), "tendons": ("tendon_lengths",),
         "mechanics": ("tendon_lengths",)}
#: residuals beyond this multiple of the sensor noise are reported as a model that does not fit
NOISE_RATIO_WARN = 3.0
UNITS = {"length": "m", "imu": "rad", "tracker_rotation": "rad", "tracker": "m", "pitch_radius": "m",
         "tendon_offset": "rad", "encoder_offset": "m", "tendon_angle_offset": "rad", "tendon_stiffness": "N/m", "tip_mass": "kg"}


class DataError(ValueError):
    """A data file that cannot be calibrated from: the message names the line and the problem."""


def _numbers(value, count: int, what: str) -> list[float]:
    if not isinstance(value, list) or len(value) != count or not all(
            isinstance(x, (int, float)) and not isinstance(x, bool) for x in value):
        raise ValueError(f"'{what}' must be a list of {count} numbers")
    out = [float(x) for x in value]
    if not all(math.isfinite(x) for x in out):
        raise ValueError(f"'{what}' holds a value that is not finite")
    return out


def parse_sample(model: RobotModel, obj) -> Sample:
    """One data line's sample, validated (ValueError names the problem)."""
    if not isinstance(obj, dict):
        raise ValueError("expected a JSON object")
    unknown = sorted(set(obj) - set(DATA_KEYS))
    if unknown:
        raise ValueError(f"unknown key '{unknown[0]}' (expected {', '.join(DATA_KEYS)})")
    if "imu" not in obj:
        raise ValueError("missing key 'imu'")
    n = model.n_sections
    imu = obj["imu"]
    if not isinstance(imu, list) or len(imu) != n:
        raise ValueError(f"'imu' must hold {n} [roll, pitch] pairs, one per section (got "
                         f"{len(imu) if isinstance(imu, list) else type(imu).__name__})")
    pairs = [_numbers(p, 2, f"imu[{i}]") for i, p in enumerate(imu)]
    if any(abs(x) > math.pi for p in pairs for x in p):
        raise ValueError("'imu' angles must lie in [-pi, pi] rad")
    if any(abs(p[1]) > math.pi / 2 for p in pairs):
        raise ValueError("'imu' pitch angles must lie in [-pi/2, pi/2] rad")
    tip = obj.get("tip_position")
    if tip is not None:
        tip = np.array(_numbers(tip, 3, "tip_position"))
        if np.abs(tip).max() > 1e3:
            raise ValueError("'tip_position' is beyond 1 km: not in metres?")
    lengths = obj.get("tendon_lengths")
    if lengths is not None:
        lengths = np.array(_numbers(lengths, model.n_tendons, "tendon_lengths"))
        if lengths.min() <= 0 or lengths.max() > 1e3:
            raise ValueError("'tendon_lengths' must be positive lengths in m")
    tensions = obj.get("tensions")
    if tensions is not None:
        if lengths is None:
            raise ValueError("'tensions' need 'tendon_lengths' (they correct the encoders for the tendons' stretch)")
        tensions = np.array(_numbers(tensions, model.n_tendons, "tensions"))
        if tensions.min() < 0 or tensions.max() > 1e6:
            raise ValueError("'tensions' must lie in [0, 1e6] N")
    return Sample(np.array(pairs), tip, lengths, tensions)


def read_samples(model: RobotModel, path: str | Path) -> list[Sample]:
    """Every sample of a data file; DataError names the first bad line."""
    samples = []
    try:
        f = open(path, "rb")
    except OSError as exc:
        raise DataError(f"{path}: cannot read: {exc.strerror or exc}") from None
    with f:
        for no, raw in enumerate(f, 1):
            if not raw.strip():
                continue
            try:
                obj = orjson.loads(raw)
            except orjson.JSONDecodeError as exc:  # the line is named here: the column is the news
                raise DataError(f"{path}: line {no}: invalid JSON: {exc.msg} (column {exc.colno})") from None
            try:
                samples.append(parse_sample(model, obj))
            except ValueError as exc:
                raise DataError(f"{path}: line {no}: {exc}") from None
    if not samples:
        raise DataError(f"{path}: no samples")
    return samples


def parameter_names(model: RobotModel, groups, shape: str = "pcc") -> list[str]:
    """The names of the parameters the groups calibrate with this shape, in order (the rod
    calibration's: every tendon's angle offset for its section's turn, and the mechanics group)."""
    cal = Calibration(model, [g for g in groups if g != "mechanics"])
    names = [cal.names[i] for i in cal.zidx]
    if shape == "pcc":
        return names
    return ([nm for nm in names if not ("tendons" in groups and nm.startswith(REPLACED))]
            + [name for name, _, _, group in rod_parameters(model) if group in groups])


def check_shape(model: RobotModel, shape: str, groups, loss: str) -> None:
    """Refuse a --shape that cannot calibrate these groups with this loss (ValueError)."""
    if shape not in SHAPES:
        raise ValueError(f"--shape: unknown shape '{shape}' (expected one of: {', '.join(SHAPES)})")
    if shape == "pcc":
        if "mechanics" in groups:
            raise ValueError("--params mechanics (the tendons' stiffness and the tip mass) needs the rod's statics: "
                             "calibrate it with --shape disks")
        return
    if not model.has_mechanics:
        raise ValueError(f"--shape {shape}: model {model.name!r} has no [mechanics] table (the rod's mechanics)")
    if loss != "l2":
        raise ValueError(f"--shape {shape} takes --loss l2 only")


def check_sufficient(model: RobotModel, samples: list[Sample], groups, where: str, hold=(), shape: str = "pcc") -> None:
    """Refuse, before the solve, data that cannot determine the chosen parameters."""
    if not samples:
        raise DataError(f"{where}: no samples")
    if shape != "pcc":
        for no, s in enumerate(samples, 1):
            if s.tendon_lengths is None or s.tensions is None:
                raise DataError(f"{where}: sample {no} has no {'tendon_lengths' if s.tendon_lengths is None else 'tensions'}"
                                f": --shape {shape} takes every sample's shape from its tendon tensions, so every "
                                "sample needs its encoders and tensions")
    has = {"tip_position": sum(s.tip_position is not None for s in samples),
           "tendon_lengths": sum(s.tendon_lengths is not None for s in samples)}
    for g in groups:
        if g in NEEDS and not any(has[k] for k in NEEDS[g]):
            raise DataError(f"{where}: --params {g} needs samples with {' or '.join(NEEDS[g])}; the data has none")
    unknowns = len(set(parameter_names(model, groups, shape)) - set(hold))
    equations = 3 * has["tip_position"] + model.n_tendons * has["tendon_lengths"]
    if equations < 2 * unknowns:
        count = f"{len(samples)} sample{'s' if len(samples) != 1 else ''}"
        raise DataError(f"{where}: {count} give {equations} tracker and encoder equations for {unknowns} "
                        f"parameters, and calibration needs at least two per parameter ({2 * unknowns}): record at "
                        f"least {math.ceil(2 * unknowns / 3)} tracked poses")
    straight = imu_disk_gravity(model, np.asarray(model_functions(model).imu_roll_pitch(np.zeros(model.n_config)), float).ravel())
    bent = [float(np.abs(imu_disk_gravity(model, np.ravel(s.imu)) - straight).max()) for s in samples]
    if max(bent) < 1e-3 and "imu_mounting" in groups:
        raise DataError(f"{where}: every sample is straight (every IMU within 1 mrad of its straight reading): the "
                        "robot must move to calibrate its IMU mountings")


def fk_starts(model: RobotModel, samples: list[Sample]) -> np.ndarray:
    """Each sample's configuration by the closed-form FK of the nominal model (eq. (6) section by
    section, as `pcckit.solvers.fk.solve_fk` takes it, each section's reference mapped over the
    samples): the start of the calibration (2n x K)."""
    n, K = model.n_sections, len(samples)
    g = np.array([imu_disk_gravity(model, s.imu) for s in samples]).reshape(K, n, 3)
    gravity = model_functions(model).imu_gravity.map(K)
    U = np.zeros((2 * n, K))
    a = np.tile(model.up, (K, 1))
    for i in range(n):
        U[2 * i:2 * i + 2] = np.array([closed_form_section(a[k], g[k, i]) for k in range(K)]).T
        a = np.asarray(gravity(U), float)[3 * i:3 * i + 3].T  # the next section's reference
    return U


@dataclass
class Report:
    model: RobotModel
    calibration: Calibration
    result: CalibrationResult
    samples: list[Sample]
    fk_before: dict
    fk_after: dict
    noise_ratio: float
    seconds: float

    @property
    def converged(self) -> bool:
        """IPOPT solved to its tolerance ("Solve_Succeeded", not only an acceptable level) and the
        residuals are within NOISE_RATIO_WARN x the sensor noise: a model that explains the data."""
        return (self.result.success and self.result.status in ("Solve_Succeeded", "no free parameters")
                and bool(self.noise_ratio <= NOISE_RATIO_WARN))

    @property
    def warnings(self) -> list[str]:
        """What the user should know before trusting the result (why it is not converged)."""
        out = []
        if self.noise_ratio > NOISE_RATIO_WARN:  # NaN (nothing fitted): the solver's notes say why
            why = ("unmodelled mechanics such as tendon stretch without logged tensions, a robot that is not PCC "
                   "(try --shape disks), other noise levels, or outlying samples: try --loss huber") \
                if self.calibration.shape == "pcc" else \
                ("[mechanics], a payload or a tendon stiffness that are not the robot's, other noise levels, or "
                 "outlying samples")
            out.append(f"the residuals are {self.noise_ratio:.1f} x the sensor noise: the model does not explain the "
                       f"data to the noise levels of [plant] ({why}); not converged")
        out.extend(self.result.notes)
        if self.result.status not in ("Solve_Succeeded", "no free parameters"):
            out.append(f"{self.calibration.solver_name} stopped at {self.result.status}: not converged")
        return out

    def unit(self, name: str) -> str:
        return next(u for k, u in sorted(UNITS.items(), key=lambda kv: -len(kv[0])) if name.startswith(k))

    def to_json(self) -> dict:
        r = self.result
        cal = self.calibration
        params = []
        for i, name in enumerate(r.names):
            if r.groups[i] not in cal.groups:
                continue
            params.append({"name": name, "group": r.groups[i], "unit": self.unit(name), "nominal": r.nominal[i],
                           "estimate": r.estimate[i],
                           "std_error": None if not np.isfinite(r.std_error[i]) else r.std_error[i],
                           "held": name in r.held})
        return {
            "model": self.model.name, "samples": len(self.samples),
            "tracked": sum(s.tip_position is not None for s in self.samples),
            "with_encoders": sum(s.tendon_lengths is not None for s in self.samples),
            "loss": cal.loss, "shape": cal.shape, "params": list(cal.groups), "converged": self.converged,
            "status": r.status,
            "iterations": r.iterations, "seconds": self.seconds,
            "noise_ratio": self.noise_ratio,
            "residuals": {"before": r.residuals_before, "after": r.residuals_after},
            "fk_tip_error": {"before": {"rms": self.fk_before["tip_rms"], "max": self.fk_before["tip_max"]},
                             "after": {"rms": self.fk_after["tip_rms"], "max": self.fk_after["tip_max"]}},
            "parameters": params,
            "tracker_quaternion": list(cal.tracker_quaternion(r)),
            "identifiability": {"singular_values": list(r.singular_values), "unidentifiable": r.unidentifiable,
                                "held": r.held},
            "warnings": self.warnings,
        }

    def text(self) -> str:
        r, cal, j = self.result, self.calibration, self.to_json()
        lines = [f"pcckit calibrate: model {self.model.name}, {j['samples']} samples ({j['tracked']} tracked, "
                 f"{j['with_encoders']} with encoders), loss {cal.loss}, parameters {', '.join(cal.groups)}",
                 f"{cal.solver_name}: {r.status}, {r.iterations} iterations, {self.seconds:.2f} s; residuals "
                 f"{self.noise_ratio:.2f} x the sensor noise", "",
                 f"{'residual':40s} {'before':>12s} {'after':>12s}"]

        def row(label, key, scale, src=(r.residuals_before, r.residuals_after)):
            a, b = (s.get(key) for s in src)
            if a is None and b is None:
                return
            lines.append(f"  {label:38s} {'' if a is None else f'{a * scale:12.4f}'} "
                         f"{'' if b is None else f'{b * scale:12.4f}'}")

        row("tip vs tracker, RMS [mm]", "tip_rms", 1e3)
        row("tip vs tracker, max [mm]", "tip_max", 1e3)
        row("IMU roll and pitch, RMS [mrad]", "imu_rms", 1e3)
        row("IMU roll and pitch, max [mrad]", "imu_max", 1e3)
        row("encoder lengths, RMS [mm]", "encoder_rms", 1e3)
        row("encoder lengths, max [mm]", "encoder_max", 1e3)
        row("tensions, RMS [N]", "tension_rms", 1.0)
        row("tensions, max [N]", "tension_max", 1.0)
        row("FK (IMUs alone) tip, RMS [mm]", "tip_rms", 1e3, (self.fk_before, self.fk_after))
        row("FK (IMUs alone) tip, max [mm]", "tip_max", 1e3, (self.fk_before, self.fk_after))
        lines += ["", f"{'parameter':28s} {'nominal':>12s} {'estimate':>12s} {'std error':>11s} {'change':>11s}"]
        for p in j["parameters"]:
            deg = p["unit"] == "rad"
            k, unit = (180 / math.pi, "deg") if deg else (1e3, "mm")
            se = "held" if p["held"] else ("" if p["std_error"] is None else f"{p['std_error'] * k:11.4f}")
            lines.append(f"  {p['name'] + ' [' + unit + ']':26s} {p['nominal'] * k:12.4f} {p['estimate'] * k:12.4f} "
                         f"{se:>11s} {(p['estimate'] - p['nominal']) * k:+11.4f}")
        q = j["tracker_quaternion"]
        lines.append(f"  tracker quaternion (w, x, y, z): {q[0]:.6f} {q[1]:.6f} {q[2]:.6f} {q[3]:.6f}")
        sv = r.singular_values
        lines += ["", "identifiability (singular values of the noise-weighted parameter Jacobian, configurations "
                  "eliminated):"]
        if sv.size:
            lines.append(f"  {sv.size} determined: largest {sv[0]:.3e}, smallest {sv[-1]:.3e} "
                         f"(condition {sv[0] / max(sv[-1], 1e-300):.2e})")
        for d in r.unidentifiable:
            lines.append(f"  not determined by the data: {d}")
        if r.held:
            lines.append(f"  held at nominal: {', '.join(r.held)}")
        if not r.unidentifiable:
            lines.append("  every calibrated parameter is determined by the data")
        for w in self.warnings:
            lines.append(f"warning: {w}")
        return "\n".join(lines)


def calibrate(model: RobotModel, samples: list[Sample], groups=PARAMETER_GROUPS[:3], loss: str = "l2",
              hold=(), shape: str = "pcc") -> Report:
    """Calibrate ``model`` from ``samples``, the parameters named in ``hold`` kept at their nominal
    values, every sample's shape a PCC configuration (``shape="pcc"``) or the rod's equilibrium
    under its logged tensions (``"disks"``: `pcckit.calibration.rod`); the report holds
    the result and the FK tip errors of the nominal and the calibrated model."""
    import time

    t0 = time.perf_counter()
    if not samples:
        raise DataError("calibrate: no samples")
    check_shape(model, shape, groups, loss)
    if shape == "pcc":
        cal = Calibration(model, groups, loss)
    else:
        from pcckit.calibration.rod import RodCalibration

        cal = RodCalibration(model, groups, loss)
    starts = fk_starts(model, samples)
    result = cal.solve(samples, fixed=tuple(hold), start_u=starts)
    seconds = time.perf_counter() - t0
    zs = (result.estimate[cal.zidx] - cal.nominal[cal.zidx]) / cal.scale[cal.zidx]
    fk_after = cal.residual_stats(zs, cal.fk(zs, samples, result.configurations.T), samples)
    # before: the nominal model at the FK starts, which is FK of the nominal model (the PCC
    # calibration's own first residuals)
    fk_before = result.residuals_before if shape == "pcc" else \
        cal.residual_stats(np.zeros(cal.zidx.size), starts, samples)
    return Report(model, cal, result, samples, fk_before, fk_after, result.noise_ratio, seconds)


def calibrated_model_text(nominal_text: str, report: Report, data_name: str) -> str:
    """The nominal model file with the calibrated values written in (comments and every other key
    kept)."""
    import tomlkit

    doc = tomlkit.parse(nominal_text)
    r, cal = report.result, report.calibration
    n = report.model.n_sections
    sections = doc["sections"]
    for i in range(n):
        sec = sections[i]
        if "lengths" in cal.groups:
            sec["length"] = r.value(f"length_{i + 1}")
        if "imu_mounting" in cal.groups:
            sec["imu_mounting_rpy"] = [r.value(f"imu_{i + 1}_{a}") for a in ("roll", "pitch", "yaw")]
        if "tendons" in cal.groups:
            sec["pitch_radius"] = r.value(f"pitch_radius_{i + 1}")
            offset = math.degrees(r.value(f"tendon_offset_{i + 1}"))
            first = sum(len(s.tendon_angles_deg) for s in report.model.sections[:i])
            own = [math.degrees(r.value(f"tendon_angle_offset_{first + j + 1}")) if
                   f"tendon_angle_offset_{first + j + 1}" in r.names else 0.0
                   for j in range(len(report.model.sections[i].tendon_angles_deg))]
            sec["tendon_angles_deg"] = [a + offset + d for a, d in zip(report.model.sections[i].tendon_angles_deg, own)]
    if "mechanics" in cal.groups:
        for table_name, key in (("plant", "tendon_stiffness"), ("mechanics", "tip_mass")):
            table = doc.get(table_name)
            if table is None:
                table = tomlkit.table()
                doc[table_name] = table
            table[key] = r.value(key)
    if "tracker" in cal.groups:
        table = doc.get("tracker")
        if table is None:
            table = tomlkit.table()
            doc["tracker"] = table
        table["position"] = [r.value(f"tracker_{a}") for a in "xyz"]
        table["quaternion"] = [float(x) for x in cal.tracker_quaternion(r)]
    header = (f"# calibrated by pcckit calibrate from {os.path.basename(data_name)} ({len(report.samples)} samples, "
              f"parameters {', '.join(cal.groups)})\n")
    return header + tomlkit.dumps(doc)


