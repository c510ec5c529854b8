"""pcckit fk: forward kinematics from the end disks' roll and pitch (eqs. (4)-(7), Algorithm 1), one reading or a batch."""

from __future__ import annotations

from pcckit.cli.batch import answer_kinematics
from pcckit.cli.common import UsageError, add_common, model_of
from pcckit.solvers.fk import FK_SOLVERS, solve_fk


def add_arguments(p) -> None:
    add_common(p)
    p.add_argument("--imu", nargs="+", type=float, metavar="ANGLE", help="roll pitch of each end disk in rad, base first")
    p.add_argument("--solver", choices=FK_SOLVERS, default="exact")
    p.add_argument("--batch", metavar="FILE.jsonl", help='one reading a line: {"imu": [[roll, pitch], ...]}')
    p.add_argument("--backend", choices=("python", "c"), default="python")
    p.set_defaults(func=run)


def run(args) -> int:
    model = model_of(args)
    if args.batch and args.imu:
        raise UsageError("--batch cannot be combined with --imu")
    if not args.batch and not args.imu:
        raise UsageError(f"fk needs --imu with {2 * model.n_sections} values (roll pitch per disk), or --batch FILE")
    return answer_kinematics(args, model, "fk", lambda: solve_fk(model, args.imu, solver=args.solver,
                                                                  backend=args.backend))
