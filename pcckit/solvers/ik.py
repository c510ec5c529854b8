"""Inverse kinematics: the configuration that puts the tip at a 6-DOF pose or a 3-DOF position.

Solvers:
- ``lm`` (default): projected Levenberg-Marquardt on the weighted eq. (10) residual in bending
  vectors, with the bending bounds and the damping lambda = mu |r| (fast at the singular straight
  pose). An attempt that stalls, or is still far from any solution after 10 trial steps, restarts
  from the generated start table's rows nearest the target's tip pose. ``max_total_iter`` caps
  the trial steps of one solve. Position-only targets first solve a problem regularised towards the start
  configuration until the position is reached, then polish the position alone, so redundancy resolves
  towards the start.
- ``paper-gd``: the paper's Algorithm 2, xi += mu J^T (T_d - T), mu = 0.0515, in (alpha, beta), with
  the translation in the paper's decimetres (``pcckit.symbolic.paper_constants``).
- ``ipopt``: IPOPT through ``casadi.nlpsol`` with the same bounds, as a reference.

An unreachable target returns the best configuration found with ``converged = False``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from pcckit.model import RobotModel
from pcckit.symbolic.lm_constants import CLOSE_COST, EXTEND_ITER, IK_MU_INIT, REGULARISATION, RESTART_DAMPING
from pcckit.symbolic.paper_constants import LENGTH_UNIT as PAPER_LENGTH_UNIT
from pcckit.symbolic.paper_constants import MU as PAPER_MU

from pcckit.results import InputError
from pcckit.solvers.fk import check_finite_in_range, check_range
from pcckit.geometry import paper_to_alpha_beta, quaternion_to_rotation, rotation_angle_between, to_bending
from pcckit.solvers.lm import levenberg_marquardt, normal_equations, stationarity
from pcckit.results import Solution, nearest_message, unreached_message


def _symbolic():
    """pcckit.symbolic.functions (CasADi), imported on first use: the C backend needs none of it."""
    from pcckit.symbolic import functions

    return functions

IK_SOLVERS = ("lm", "paper-gd", "ipopt")
#: IPOPT's optimality tolerance and its acceptable level (it ends at the acceptable level after
#: 15 iterations there, its default acceptable_iter)
IPOPT_TOL = 1e-12
IPOPT_ACCEPTABLE_TOL = 1e-10


@dataclass(frozen=True)
class IKSettings:
    """Tolerances and budgets of an IK solve."""

    position_tol: float = 1e-9  # m
    orientation_tol: float = 1e-9  # rad
    max_iter: int = 20  # LM trial steps per attempt
    max_restarts: int = 12  # further attempts from the start table, nearest tip pose first
    paper_max_iter: int = 5000
    max_total_iter: int = 0  # cap on LM trial steps over all attempts (0: none); then the best so far
    lambda_init: float = IK_MU_INIT  # initial mu of the LM damping lambda = mu |r|; ~1e-3 suits warm starts


@dataclass(frozen=True)
class Target:
    """A tip target: position (m) and, for a 6-DOF target, a rotation matrix."""

    position: np.ndarray
    rotation: np.ndarray | None = None

    @classmethod
    def from_values(cls, position, quaternion=None) -> "Target":
        p, q = check_target_values(np.asarray(position, dtype=float).ravel().tolist(),
                                   None if quaternion is None else np.asarray(quaternion, dtype=float).ravel().tolist())
        if q is None:
            return cls(np.array(p), None)
        return cls(np.array(p), quaternion_to_rotation(q))


def check_target_values(position: list, quaternion: list | None):
    """Validate a target's position (3 floats, m) and quaternion (4 floats or None); returns them.
    The one check every IK entry point (CLI lines, Target.from_values, both backends) goes through."""
    if len(position) != 3:
        raise InputError(f"expected 3 position values (x y z), got {len(position)}")
    check_finite_in_range(position, "position", "position values (m)")
    if quaternion is None:
        return position, None
    if len(quaternion) != 4:
        raise InputError(f"expected 4 quaternion values (w x y z), got {len(quaternion)}")
    check_finite_in_range(quaternion, "quaternion", "quaternion values")
    if math.hypot(*quaternion) < 1e-12:
        raise InputError("quaternion has zero length")
    return position, quaternion


def _np(x):
    return np.asarray(x, dtype=float)


def _errors(fns, u, target: Target):
    p, R = fns.tip_pose(u)
    p, R = _np(p).ravel(), _np(R)
    perr = float(np.linalg.norm(p - target.position))
    oerr = 0.0 if target.rotation is None else rotation_angle_between(R, target.rotation)
    return perr, oerr, p, R


def _solution(model, fns, u, target, solver, iterations, restarts, settings, message="") -> Solution:
    """The outcome at u: "solved" when the recomputed tip pose meets the tolerances, else "nearest"
    when u is a stationary point of the pose error within the bounds (`lm.stationarity` at most
    STATIONARY_TOL), else "failed" with ``message`` (or the general reason)."""
    perr, oerr, p, R = _errors(fns, u, target)
    slack = 1 + 1e-9
    converged = perr <= settings.position_tol * slack and oerr <= settings.orientation_tol * slack
    if target.rotation is None:
        residual = perr / fns.position_scale
    else:
        residual = float(np.linalg.norm(_np(fns.ik_pose_residual(u, target.position, target.rotation)[0])))
    status, kappa = "solved", None
    if not converged:
        if target.rotation is None:
            r, J = fns.ik_position_residual(u, target.position)
            r, A, g = normal_equations(_np(r).ravel(), _np(J))
        else:
            r, A, g = (_np(x) for x in fns.ik_pose_normal(u, target.position, target.rotation))
            r, g = r.ravel(), g.ravel()
        kappa, still = stationarity(np.asarray(u, float), r, A, g, np.array(model.max_bending))
        status = "nearest" if still else "failed"
        if status == "nearest":
            message = nearest_message(perr, None if target.rotation is None else oerr, kappa, model.total_length,
                                      target.position, settings.position_tol)
        elif not message:
            message = unreached_message(model.total_length, target.position, settings.position_tol)
    return Solution(
        kind="ik",
        solver=solver,
        converged=bool(converged),
        iterations=int(iterations),
        u=np.asarray(u, dtype=float),
        position_error=perr,
        orientation_error=None if target.rotation is None else oerr,
        tendon_lengths=_np(fns.tendon_lengths(u)[0]).ravel(),
        tip_position=p,
        tip_rotation=R,
        residual=residual,
        restarts=restarts,
        message=message if not converged else "",
        status=status,
        stationarity=kappa,
    )


def solve_ik(
    model: RobotModel,
    target: Target,
    solver: str = "lm",
    start=None,
    settings: IKSettings = IKSettings(),
    backend: str = "python",
) -> Solution:
    """Solve one IK target from ``start`` (stacked bending vector; straight when None).

    ``backend`` is ``"python"`` (CasADi) or ``"c"`` (the generated C runtime, double precision,
    solvers ``lm`` and ``paper-gd``). Both take the same steps and are safe to call from any
    number of threads; ``converged`` is only reported when the recomputed tip pose meets the
    tolerances.
    """
    if solver not in IK_SOLVERS:
        raise InputError(f"unknown IK solver '{solver}' (expected one of: {', '.join(IK_SOLVERS)})")
    if not isinstance(target, Target):
        raise InputError(f"target must be a Target (Target.from_values(position, quaternion)), got {type(target).__name__}")
    u0 = np.zeros(model.n_config) if start is None else np.asarray(start, dtype=float).ravel()
    if u0.size != model.n_config or not np.all(np.isfinite(u0)):
        raise InputError(f"start must be {model.n_config} finite numbers")
    check_range(u0, "start values")
    _check_settings(settings)
    if backend == "c":
        if solver == "ipopt":
            raise InputError("--solver ipopt has no C backend (use lm or paper-gd)")
        from dataclasses import asdict

        from pcckit.native.clib import load

        return load(model, "double").ik(target, solver, None if start is None else u0, **asdict(settings))
    if backend != "python":
        raise InputError(f"unknown backend '{backend}' (expected python or c)")
    if solver == "lm":
        return _solve_lm(model, target, u0, settings)
    if solver == "paper-gd":
        return solve_ik_paper_batch(model, [target], settings, u0)[0]
    return _solve_ipopt(model, target, u0, settings)


def _check_settings(settings: IKSettings) -> None:
    for key in ("position_tol", "orientation_tol", "lambda_init"):
        v = getattr(settings, key)
        if not (isinstance(v, (int, float)) and math.isfinite(v) and 0 < v < 1e10):
            raise InputError(f"IK setting {key} must be a positive number, got {v!r}")
    for key, low in (("max_iter", 1), ("max_restarts", 0), ("paper_max_iter", 0), ("max_total_iter", 0)):
        v = getattr(settings, key)
        if isinstance(v, bool) or not isinstance(v, int) or not low <= v <= 10**7:
            raise InputError(f"IK setting {key} must be an integer of at least {low}, got {v!r}")


def _start_table(model: RobotModel):
    return _symbolic().model_functions(model).start_table()


def _solve_lm(model, target, u0, settings) -> Solution:
    fns = _symbolic().model_functions(model)
    radii = np.array(model.max_bending)
    scale = fns.position_scale
    ptol = settings.position_tol / scale
    otol = settings.orientation_tol
    pd = target.position

    if target.rotation is None:
        f = fns.ik_position_residual

        def evaluate(u):
            r, J = f(u, pd)
            return normal_equations(_np(r).ravel(), _np(J))

        def done(u, r):
            return float(np.linalg.norm(r)) <= ptol

        def done_reg(u, r):  # the regularised problem: its position rows reach the target
            return float(np.linalg.norm(r[:3])) <= ptol

        def evaluate_reg(u, anchor):
            r, J = f(u, pd)
            return normal_equations(np.concatenate([_np(r).ravel(), REGULARISATION * (u - anchor)]),
                                    np.vstack([_np(J), REGULARISATION * np.eye(u.size)]))

    else:
        Rd = target.rotation
        f = fns.ik_pose_normal

        def evaluate(u):
            r, A, g = f(u, pd, Rd)
            return _np(r).ravel(), _np(A), _np(g).ravel()

        # |R - R_d|_F / sqrt(2) = 2 sin(angle / 2) <= angle
        def done(u, r):
            return float(np.linalg.norm(r[:3])) <= ptol and float(np.linalg.norm(r[3:])) <= otol

        done_reg = None
        fa = fns.ik_pose_accel

        def accel(u, du):
            return _np(fa(u, du)).ravel()

    total = 0
    best_u, best_cost = u0, math.inf
    starts, features = _start_table(model)
    attempts = min(settings.max_restarts + 1, len(starts) + 1)
    order = None

    def budget(want, used=0):  # as the C runtime's: what is left of max_total_iter, when set
        left = settings.max_total_iter - total - used
        return left if settings.max_total_iter > 0 and left < want else want

    extended = False  # one attempt per solve may take more, accelerated steps (pcckit.solvers.lm)

    attempt = 0
    for attempt in range(attempts):
        if budget(1) < 1:
            break
        if attempt == 1:
            order = _symbolic().restart_rows(model, features, pd, target.rotation)
        s = u0 if attempt == 0 else starts[order[attempt - 1]]
        if target.rotation is None:
            anchor = s
            pre = levenberg_marquardt(lambda u: evaluate_reg(u, anchor), s, done_reg,
                                      budget(settings.max_iter // 2), radii, lambda_init=settings.lambda_init,
                                      scaled=True, hold=True)
            total += pre.iterations
            if pre.status == "done":  # the position reached
                return _solution(model, fns, pre.u, target, "lm", total, attempt, settings)
            s = pre.u
        steps = budget(settings.max_iter)
        extend = None
        if target.rotation is not None and not extended:
            extend = (budget(EXTEND_ITER * settings.max_iter, steps), accel)
        mu = settings.lambda_init
        if target.rotation is not None and attempt > 0:  # a restart, from a start near the target's pose
            mu = settings.lambda_init * RESTART_DAMPING
        out = levenberg_marquardt(evaluate, s, done, steps, radii, lambda_init=mu, scaled=True, abandon=True,
                                  extend=extend, hold=True)
        extended = extended or out.extended
        total += out.iterations
        cost = float(out.r @ out.r)
        if cost < best_cost:
            best_u, best_cost = out.u, cost
        if out.status == "done":
            return _solution(model, fns, out.u, target, "lm", total, attempt, settings)
        if (out.status == "stalled" and attempt == 0 and 0.5 * cost < CLOSE_COST
                and stationarity(out.u, out.r, out.A, out.g, radii)[1]):
            # the first attempt is stuck this close to the target, at a stationary point of the pose
            # error: the nearest reachable pose (restarts would only find it again), as the C decides
            return _solution(model, fns, out.u, target, "lm", total, attempt, settings)
    else:
        attempt = attempts
    restarts = max(attempt - 1, 0)
    # no attempt converged: polish the best one with a larger budget (slow convergence near
    # singular configurations looks like a stall within one attempt's budget)
    if budget(1) >= 1:
        start = best_u
        if target.rotation is None:
            pre = levenberg_marquardt(lambda u: evaluate_reg(u, u0), best_u, done_reg, budget(settings.max_iter),
                                      radii, lambda_init=settings.lambda_init, scaled=True, hold=True)
            total += pre.iterations
            start = pre.u
        out = levenberg_marquardt(evaluate, start, done, budget(4 * settings.max_iter), radii,
                                  lambda_init=settings.lambda_init, scaled=True, hold=True)
        total += out.iterations
        if out.status == "done" or float(out.r @ out.r) < best_cost:
            best_u = out.u
    return _solution(model, fns, best_u, target, "lm", total, restarts, settings)


def solve_ik_paper_batch(model: RobotModel, targets, settings: IKSettings = IKSettings(), start=None):
    """Algorithm 2 on many 6-DOF targets at once (vectorised over targets); one Solution each.

    Position-only targets use the position rows of eq. (10) alone.
    """
    fns = _symbolic().model_functions(model)
    m = len(targets)
    n = model.n_config
    xi = np.zeros((n, m))
    if start is not None:
        xi[:] = paper_to_alpha_beta(start).ravel()[:, None]
    P = np.column_stack([t.position for t in targets])
    Rs = np.hstack([t.rotation if t.rotation is not None else np.eye(3) for t in targets])
    pos_only = np.array([t.rotation is None for t in targets])
    mask = np.ones((12, m))
    mask[:9, pos_only] = 0.0
    F = fns.ik_paper.map(m)
    active = np.ones(m, dtype=bool)
    iters = np.zeros(m, dtype=int)
    for k in range(1, settings.paper_max_iter + 1):
        e, J = F(xi, P, Rs)
        e = _np(e) * mask  # 12 x m
        Jb = _np(J).reshape(12, m, n)  # block j of the 12 x (n m) map output is target j's Jacobian
        perr = np.linalg.norm(e[9:], axis=0) * PAPER_LENGTH_UNIT  # the rows are in the paper's unit (dm)
        oerr = np.linalg.norm(e[:9], axis=0) / (2 * math.sqrt(2))
        now_done = (perr <= settings.position_tol) & (oerr <= settings.orientation_tol / 2)
        active &= ~now_done
        if not active.any():
            break
        step = -PAPER_MU * np.einsum("ijc,ij->cj", Jb, e)
        xi[:, active] += step[:, active]
        iters[active] = k
    out = []
    for j, t in enumerate(targets):
        u = to_bending(paper_to_alpha_beta(xi[:, j]))
        out.append(_solution(model, fns, u, t, "paper-gd", iters[j], 0, settings,
                             "gradient descent did not reach the tolerance within its iteration budget"))
    return out


@lru_cache(maxsize=None)
def _ipopt_solver(model: RobotModel, position_only: bool):
    import casadi as ca

    fns = _symbolic().model_functions(model)
    n = model.n_config
    u = ca.SX.sym("u", n)
    pd = ca.SX.sym("p_d", 3)
    g = ca.vertcat(*[u[2 * i] ** 2 + u[2 * i + 1] ** 2 for i in range(model.n_sections)])
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.max_iter": 300}
    if position_only:
        u_start = ca.SX.sym("u_start", n)
        r = fns.ik_position_residual(u, pd)[0]
        # min |u - u_start|^2 / 2 subject to reaching the position and the bounds
        nlp = {"x": u, "p": ca.vertcat(pd, u_start), "f": 0.5 * ca.sumsqr(u - u_start), "g": ca.vertcat(r, g)}
        opts["ipopt.tol"] = 1e-14
        opts["ipopt.constr_viol_tol"] = 1e-14
    else:
        Rd = ca.SX.sym("R_d", 3, 3)
        r = fns.ik_pose_residual(u, pd, Rd)[0]
        nlp = {"x": u, "p": ca.vertcat(pd, ca.vec(Rd)), "f": 0.5 * ca.sumsqr(r), "g": g}
        # as IPOPT's users would set it for a zero-residual least-squares fit: a tight tolerance on
        # the (scaled) optimality error, and IPOPT's acceptable termination (IPOPT_TOL, IPOPT_ACCEPTABLE_TOL)
        opts["ipopt.tol"] = IPOPT_TOL
        if IPOPT_ACCEPTABLE_TOL is None:
            opts["ipopt.acceptable_iter"] = 0
        else:
            opts["ipopt.acceptable_tol"] = IPOPT_ACCEPTABLE_TOL
    return ca.nlpsol("pcckit_ik_ipopt", "ipopt", nlp, opts)


def _solve_ipopt(model, target, u0, settings) -> Solution:
    """IPOPT from u0, then, as LM restarts, from the start table's rows in LM's order (up to
    ``max_restarts`` of them) until a solve converges; the best kept."""
    fns = _symbolic().model_functions(model)
    radii_sq = np.array(model.max_bending) ** 2
    solver = _ipopt_solver(model, target.rotation is None)
    if target.rotation is None:
        lbg = np.concatenate([np.zeros(3), np.zeros(model.n_sections)])
        ubg = np.concatenate([np.zeros(3), radii_sq])
    else:
        p = np.concatenate([target.position, target.rotation.ravel(order="F")])
        lbg, ubg = np.zeros(model.n_sections), radii_sq
    starts, features = _start_table(model)
    attempts = min(settings.max_restarts + 1, len(starts) + 1)
    best, best_error, iterations, order = None, math.inf, 0, None
    for attempt in range(attempts):
        if attempt == 1:
            order = _symbolic().restart_rows(model, features, target.position, target.rotation)
        s = u0 if attempt == 0 else starts[order[attempt - 1]]
        if target.rotation is None:
            p = np.concatenate([target.position, s])
        sol = solver(x0=s, p=p, lbg=lbg, ubg=ubg)
        stats = solver.stats()
        iterations += int(stats.get("iter_count", 0))
        u = _np(sol["x"]).ravel()
        if not np.all(np.isfinite(u)):
            u = s
        out = _solution(model, fns, u, target, "ipopt", iterations, attempt, settings,
                        f"IPOPT: {stats.get('return_status', 'unknown')}")
        error = out.position_error / settings.position_tol + (out.orientation_error or 0.0) / settings.orientation_tol
        if out.converged:
            return out
        if error < best_error:
            best, best_error = out, error
    best.iterations = iterations
    best.restarts = attempts - 1
    return best
