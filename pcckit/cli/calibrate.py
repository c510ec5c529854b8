"""pcckit calibrate: the robot's model identified from recorded static samples (IPOPT for PCC shapes, Levenberg-Marquardt through the rod's equilibria for disks), with a report and a calibrated model file."""

from __future__ import annotations

from pathlib import Path

from pcckit.calibration.pcc import LOSSES as CALIBRATION_LOSSES
from pcckit.calibration.pcc import PARAMETER_GROUPS as CALIBRATION_GROUPS
from pcckit.cli.common import UsageError, add_common, check_output_path, dumps, model_input, model_of, refuse_clobbering
from pcckit.model import load_model


def add_arguments(p) -> None:
    add_common(p)
    p.add_argument("--data", metavar="FILE.jsonl", required=True,
                   help='one static sample a line: {"imu": [[roll, pitch], ...], "tip_position": [x, y, z], '
                        '"tendon_lengths": [...]} (only imu is required)')
    p.add_argument("--out", metavar="FILE.toml", help="write the calibrated model file (the nominal one's other "
                                                       "keys and comments kept)")
    p.add_argument("--params", default="lengths,imu_mounting,tracker",
                   help=f"parameter groups to calibrate, of {', '.join(CALIBRATION_GROUPS)} "
                        "(default: lengths,imu_mounting,tracker; tendons needs encoder data)")
    p.add_argument("--hold", metavar="NAME,...",
                   help="parameters to keep at their nominal values (names as the report gives them, e.g. "
                        "tracker_z,length_1)")
    p.add_argument("--loss", choices=CALIBRATION_LOSSES, default="l2",
                   help="l2: least squares; huber: robust to outlying samples")
    p.add_argument("--shape", default="pcc", metavar="pcc|disks",
                   help="each sample's shape: pcc (a PCC configuration, fitted) or disks (the rod's equilibrium "
                        "under the sample's logged tensions, with the model's [mechanics]; every sample needs "
                        "tendon_lengths and tensions)")
    p.set_defaults(func=run)


def run(args) -> int:
    from pcckit.io.atomic import write_atomic
    from pcckit.calibration.calibrate import (DataError, calibrate, calibrated_model_text, check_shape,
                                              check_sufficient, parameter_names, read_samples)

    model = model_of(args)
    groups = [g.strip() for g in args.params.split(",") if g.strip()]
    bad = sorted(set(groups) - set(CALIBRATION_GROUPS))
    if bad or not groups:
        raise UsageError(f"--params: unknown parameter group '{bad[0] if bad else args.params}' "
                         f"(expected a comma-separated list of {', '.join(CALIBRATION_GROUPS)})")
    hold = [h.strip() for h in (args.hold or "").split(",") if h.strip()]
    names = parameter_names(model, groups, args.shape)
    unknown = [h for h in hold if h not in names]
    if unknown:
        raise UsageError(f"--hold: '{unknown[0]}' is not a parameter of --params {','.join(groups)} "
                         f"(expected some of: {', '.join(names)})")
    if args.out:
        check_output_path(args.out, "--out", (".toml",))
        refuse_clobbering([("--out", args.out)], [model_input(model), ("the --data file", args.data)])
    try:
        check_shape(model, args.shape, groups, args.loss)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    try:
        samples = read_samples(model, args.data)
        check_sufficient(model, samples, groups, args.data, hold, args.shape)
    except DataError as exc:
        raise UsageError(str(exc)) from None
    report = calibrate(model, samples, groups, args.loss, hold, args.shape)
    if args.out and report.converged:
        try:
            nominal_text = Path(model.source).read_text(encoding="utf-8")
        except OSError as exc:
            raise UsageError(f"{model.source}: cannot read the nominal model file: {exc.strerror or exc}") from None
        write_atomic(args.out, calibrated_model_text(nominal_text, report, args.data))
        load_model(args.out)  # what was written loads back
    if args.json:
        print(dumps({**report.to_json(), "out": args.out if args.out and report.converged else None}))
    else:
        print(report.text())
        if args.out:
            print("" if report.converged else "not converged: no model file written",
                  f"calibrated model: {args.out}" if report.converged else "", sep="")
    return 0 if report.converged else 1
