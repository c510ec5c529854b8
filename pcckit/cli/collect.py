"""pcckit collect: static poses held on the simulated robot (PCC or rod plant), written as calibration samples."""

from __future__ import annotations

import math

from pcckit.cli.common import (UsageError, add_common, check_output_path, dumps, model_input, model_of, refuse_clobbering,
                               write_lines)
from pcckit.native.cbuild import BuildError
from pcckit.symbolic.mechanics import METHODS as STATICS_METHODS


def add_arguments(p) -> None:
    add_common(p)
    p.add_argument("--out", metavar="SAMPLES.jsonl", required=True)
    p.add_argument("--poses", type=int, default=200, help="poses to hold (default 200)")
    p.add_argument("--plant", choices=("pcc", *STATICS_METHODS), default="pcc",
                   help="pcc, or a Cosserat rod (disks, cosserat; needs a [mechanics] table)")
    p.add_argument("--mismatch", action="store_true",
                   help="rod plants: the plant's own parameters perturbed as simulate --mismatch")
    p.add_argument("--max-bend", type=float, metavar="FRACTION",
                   help="bend each section up to this fraction of its max_bending (default 0.6)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-tracker", action="store_true", help="leave out the tracked tip position")
    p.add_argument("--no-encoders", action="store_true", help="leave out the encoder lengths")
    p.set_defaults(func=run)


def run(args) -> int:
    from pcckit.sim.collect import MAX_BEND, collect
    from pcckit.sim.rod_plant import Mismatch

    model = model_of(args)
    check_output_path(args.out, "--out", (".jsonl",))
    refuse_clobbering([("--out", args.out)], [model_input(model)])
    if not 1 <= args.poses <= 1_000_000:
        raise UsageError(f"--poses must be between 1 and 1000000, got {args.poses}")
    if args.seed < 0:
        raise UsageError(f"--seed must be a non-negative integer, got {args.seed}")
    bend = MAX_BEND if args.max_bend is None else args.max_bend
    if not (math.isfinite(bend) and 0 < bend <= 1):
        raise UsageError(f"--max-bend must be a fraction of max_bending in (0, 1], got {bend}")
    if args.plant != "pcc" and not model.has_mechanics:
        raise UsageError(f"--plant {args.plant} needs a [mechanics] table in the model file ({model.source})")
    if args.mismatch and args.plant == "pcc":
        raise UsageError("--mismatch needs a rod plant (--plant disks or cosserat)")
    try:
        lines, skipped = collect(model, args.poses, args.plant, Mismatch() if args.mismatch else None, args.seed,
                                 bend, tracker=not args.no_tracker, encoders=not args.no_encoders)
    except BuildError as exc:
        raise UsageError(f"the C statics could not be built: {exc}") from None
    write_lines(args.out, lines)
    summary = {"out": args.out, "samples": len(lines), "skipped": skipped, "plant": args.plant,
               "mismatch": bool(args.mismatch)}
    if args.json:
        print(dumps(summary))
    else:
        print(f"{len(lines)} static samples from the {args.plant} plant{' with mismatch' if args.mismatch else ''} "
              f"written to {args.out}" + (f" ({skipped} poses skipped: no equilibrium)" if skipped else ""))
    return 0 if lines else 1
