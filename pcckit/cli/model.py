"""pcckit model show: a robot model as the loader reads it (text or JSON)."""

from __future__ import annotations

import dataclasses
import math

from pcckit.cli.common import Parser, add_common, dumps, model_of


def add_arguments(p) -> None:
    sub = p.add_subparsers(dest="model_command", parser_class=Parser)
    show = sub.add_parser("show", help="print a model")
    add_common(show)
    show.set_defaults(func=run)


def run(args) -> int:
    model = model_of(args)
    if args.json:
        print(dumps(model.to_dict()))
        return 0
    print(f"model {model.name}: {model.n_sections} sections, {model.n_tendons} tendons, "
          f"total length {model.total_length:.4f} m")
    print(f"  source {model.source}")
    if model.description:
        print(f"  {model.description}")
    print("  section  length [m]  pitch radius [m]  max bending [rad]  tendon angles [deg]")
    for i, s in enumerate(model.sections, 1):
        print(f"  {i:7d}  {s.length:10.4f}  {s.pitch_radius:16.4f}  {s.max_bending:17.6f}  "
              + ", ".join(f"{a:g}" for a in s.tendon_angles_deg))
    if model.has_imu_mounting:
        print("  IMU mounting (roll, pitch, yaw) [deg]: " + "; ".join(
            ", ".join(f"{math.degrees(a):.4f}" for a in s.imu_mounting_rpy) for s in model.sections))
    t = model.tracker
    if t.position != (0.0, 0.0, 0.0) or t.quaternion != (1.0, 0.0, 0.0, 0.0):
        print(f"  [tracker] position {', '.join(f'{x:g}' for x in t.position)} m, quaternion "
              f"{', '.join(f'{x:.6f}' for x in t.quaternion)}")
    for title, table in (("plant", model.plant), ("control", model.control)):
        items = [f"{k} = [{', '.join(f'{x:g}' for x in v)}]" if isinstance(v, tuple) else f"{k} = {v:g}"
                 for k, v in dataclasses.asdict(table).items()]
        print(f"  [{title}] " + ", ".join(items))
    return 0
