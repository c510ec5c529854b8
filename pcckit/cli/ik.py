"""pcckit ik: inverse kinematics to a tip pose or position (eq. (10), Algorithm 2), one target or a batch."""

from __future__ import annotations

from pcckit.cli.batch import answer_kinematics
from pcckit.cli.common import UsageError, add_common, model_of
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
    if args.batch and (args.position or args.quaternion):
        raise UsageError("--batch cannot be combined with --position/--quaternion")
    if not args.batch and args.position is None:
        raise UsageError("ik needs --position X Y Z (or --batch FILE)")
    target = None if args.batch else Target.from_values(args.position, args.quaternion)  # checked before any build
    return answer_kinematics(args, model, "ik", lambda: solve_ik(model, target, solver=args.solver,
                                                                  backend=args.backend))
