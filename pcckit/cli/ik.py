"""pcckit ik: inverse kinematics to a tip pose or position (eq. (10), Algorithm 2), one target or a batch."""

from __future__ import annotations

from pcckit.cli.batch import c_batch, print_solution, run_batch
from pcckit.cli.common import UsageError, add_common, c_library, dumps, model_of
from pcckit.results import EXIT_CODES
from pcckit.solvers.ik import IK_SOLVERS, Target, solve_ik


def add_arguments(p) -> None:
    add_common(p)
    p.add_argument("--position", nargs=3, type=float, metavar=("X", "Y", "Z"), help="tip position in m")
    p.add_argument("--quaternion", nargs=4, type=float, metavar=("W", "X", "Y", "Z"),
                   help="tip orientation (normalised); omit for a position-only target")
    p.add_argument("--solver", choices=IK_SOLVERS, default="lm")
    p.add_argument("--batch", metavar="FILE.jsonl", help='one target a line: {"position": [..], "quaternion": [..]}')
    p.add_argument("--backend", choices=("python", "c"), default="python",
                   help="python (CasADi) or c (the generated C runtime, built on first use)")
    p.set_defaults(func=run)


def run(args) -> int:
    model = model_of(args)
    if args.batch:
        if args.position or args.quaternion:
            raise UsageError("--batch cannot be combined with --position/--quaternion")

        if args.backend == "c":
            return c_batch(args, model, "ik")
        return run_batch(args, model, "ik")
    if args.position is None:
        raise UsageError("ik needs --position X Y Z (or --batch FILE)")
    target = Target.from_values(args.position, args.quaternion)
    if args.backend == "c":
        c_library(model)
    sol = solve_ik(model, target, solver=args.solver, backend=args.backend)
    if args.json:
        print(dumps(sol.to_json()))
    else:
        print_solution(sol)
    return EXIT_CODES[sol.status]
