"""pcckit statics: the rod's equilibrium shape under tendon tensions and a tip load (disks or cosserat), one case or a batch."""

from __future__ import annotations

from pcckit.cli.batch import each_line, numbers, only_keys
from pcckit.cli.common import UsageError, add_common, dumps, fmt, model_of
from pcckit.results import EXIT_CODES
from pcckit.symbolic.mechanics import METHODS as STATICS_METHODS


def add_arguments(p) -> None:
    add_common(p)
    p.add_argument("--tensions", nargs="+", type=float, metavar="T",
                   help="tendon tensions in N, in the model's tendon order (section 1's first)")
    p.add_argument("--tip-force", nargs=3, type=float, metavar=("FX", "FY", "FZ"), help="N, base frame")
    p.add_argument("--tip-moment", nargs=3, type=float, metavar=("MX", "MY", "MZ"), help="N m, base frame")
    p.add_argument("--method", choices=STATICS_METHODS, default="disks",
                   help="disks: a Cosserat rod between neighbouring disks (tdcr-modeling's subsegment model); "
                        "cosserat: one rod per section with continuously routed tendons (Rucker & Webster 2011)")
    p.add_argument("--backend", choices=("python", "c"), default="python",
                   help="c: the generated C statics (models with a [mechanics] table; built on first use)")
    p.add_argument("--batch", metavar="FILE.jsonl",
                   help='one case a line: {"tensions": [...], "tip_force": [...], "tip_moment": [...]}')
    p.set_defaults(func=run)


def run(args) -> int:
    """Rod statics of the model (disks or cosserat): one case from the options, or a JSONL batch."""
    from pcckit.solvers.statics import solve_statics

    model = model_of(args)
    if args.batch:
        if args.tensions is not None or args.tip_force is not None or args.tip_moment is not None:
            raise UsageError("--batch cannot be combined with --tensions/--tip-force/--tip-moment")
        start = None

        def answer(no, obj):
            nonlocal start
            only_keys(obj, ("tensions", "tip_force", "tip_moment"))
            res = solve_statics(model, numbers(obj, "tensions"), numbers(obj, "tip_force", False) or (0, 0, 0),
                                numbers(obj, "tip_moment", False) or (0, 0, 0), args.method, start=start,
                                backend=args.backend)
            start = res.strains if res.converged else None  # the next case starts from this shape
            rec = {**res.to_json(), "line": no}
            print(dumps(rec) if args.json else _statics_text(rec), flush=True)
            return EXIT_CODES[res.status]

        return each_line(args, answer)
    if args.tensions is None:
        raise UsageError(f"statics needs --tensions with {model.n_tendons} values (N), or --batch FILE")
    res = solve_statics(model, args.tensions, args.tip_force or (0, 0, 0), args.tip_moment or (0, 0, 0), args.method,
                        backend=args.backend)
    rec = res.to_json()
    print(dumps(rec) if args.json else _statics_text(rec))
    return EXIT_CODES[res.status]


def _statics_outcome(rec) -> str:
    if rec["status"] == "solved":
        return "converged, stable"
    return "converged, UNSTABLE" if rec["status"] == "unstable" else f"NOT converged ({rec['status']})"


def _statics_text(rec) -> str:
    lines = [f"{'line ' + str(rec['line']) + ': ' if 'line' in rec else ''}statics ({rec['method']}): "
             f"{_statics_outcome(rec)} in {rec['iterations']} Newton steps, "
             f"largest imbalance {fmt(rec['residual'])}",
             "  tip position (m): " + " ".join(f"{x:.6f}" for x in rec["tip"]["position"]),
             "  tip quaternion (w x y z): " + " ".join(f"{x:.6f}" for x in rec["tip"]["quaternion"]),
             "  PCC fit: " + ", ".join(f"section {i + 1} alpha {s['alpha']:.4f} beta {s['beta']:.4f}"
                                       for i, s in enumerate(rec["sections"])),
             "  tendon lengths (m): " + " ".join(f"{x:.6f}" for x in rec["tendon_lengths"])]
    return "\n".join(lines)
