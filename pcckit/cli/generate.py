"""pcckit generate: C for a robot model (double and float), or --check that the committed C is up to date."""

from __future__ import annotations

import sys
from pathlib import Path

from pcckit.cli.common import UsageError, model_of


def add_arguments(p) -> None:
    p.add_argument("--model", metavar="FILE", help="robot model file or shipped model name (default: hku-triple)")
    p.add_argument("--out", metavar="DIR", help="output folder (default: generated/<model name>)")
    p.add_argument("--precision", choices=("double", "float", "both"), default="both")
    p.add_argument("--check", action="store_true", help="regenerate to a temporary folder and fail on any difference")
    p.add_argument("--force", action="store_true",
                   help="write into a non-empty folder that holds no earlier generate output (its files are kept)")
    p.set_defaults(func=run)


def run(args) -> int:
    from pcckit.codegen.generate import check, generate
    from pcckit.codegen.manifest import PRECISIONS, GenerateError, default_output_dir

    model = model_of(args)
    out = Path(args.out) if args.out else default_output_dir(model)
    try:
        if args.check:
            differ = check(model, out)
            if differ:
                print(f"pcckit: generated C is stale (regenerate with 'pcckit generate'): {', '.join(differ)}",
                      file=sys.stderr)
                return 1
            print(f"{out}: up to date")
            return 0
        precisions = PRECISIONS if args.precision == "both" else (args.precision,)
        files = generate(model, out, precisions, force=args.force)
    except GenerateError as exc:
        raise UsageError(str(exc)) from None
    except OSError as exc:
        raise UsageError(f"{out}: cannot write generated C: {exc.strerror or exc}") from None
    for f in files:
        print(f)
    return 0
