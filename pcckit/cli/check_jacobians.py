"""pcckit check-jacobians: the exact (CasADi or compiled C) Jacobians against central finite differences."""

from __future__ import annotations

from pcckit.cli.common import UsageError, add_common, c_library, dumps, model_of


def add_arguments(p) -> None:
    add_common(p)
    p.add_argument("--points", type=int, default=40, help="random points per function (plus fixed straight ones)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--backend", choices=("python", "c"), default="python",
                   help="check CasADi's Jacobians (python) or the compiled double-precision C (c)")
    p.set_defaults(func=run)


def run(args) -> int:
    from pcckit.solvers.jacobian_check import TOLERANCE, check_jacobians

    model = model_of(args)
    if args.seed < 0:
        raise UsageError(f"--seed must be a non-negative integer, got {args.seed}")
    if not 1 <= args.points <= 100000:
        raise UsageError(f"--points must be an integer from 1 to 100000, got {args.points}")
    evaluators = None
    if args.backend == "c":
        lib = c_library(model)
        evaluators = {name: (lambda *a, _n=name: lib.evaluate(_n, *a)) for name in
                      ("fk_residual", "fk_section_paper", "ik_pose_residual", "ik_position_residual", "ik_paper",
                       "tendon_lengths", "imu_attitude")}
    reports = check_jacobians(model, count=args.points, seed=args.seed, evaluators=evaluators)
    ok = all(r.ok for r in reports)
    if args.json:
        print(dumps({"tolerance": TOLERANCE, "ok": ok, "functions": [r.__dict__ for r in reports]}))
    else:
        print(f"Exact Jacobians vs central differences (model {model.name}), tolerance {TOLERANCE:.0e} on the relative error")
        print(f"{'function':24s} {'points':>6s} {'max abs err':>12s} {'max rel err':>12s}  result")
        for r in reports:
            print(f"{r.name:24s} {r.points:6d} {r.max_abs_error:12.3e} {r.max_rel_error:12.3e}  {'ok' if r.ok else 'FAIL'}")
    return 0 if ok else 1
