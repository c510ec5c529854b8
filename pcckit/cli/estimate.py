"""pcckit estimate: the iterated EKF (pcckit.solvers.estimate), or with ``--rod`` the rod-model
estimator (pcckit.solvers.rod_estimate), run offline over recorded raw samples.

Input: JSONL, one period a line, as ``pcckit simulate --estimator ekf --raw-log`` writes it:
``{"t": s, "accel": [[ax, ay, az], ...], "gyro": [[wx, wy, wz], ...], "encoders": [e_1, ...]}``
(N accelerometers and gyroscopes in their IMUs' frames, base disk first; M encoder lengths in the
model's tendon order; ``t`` optional: without it the periods are the model's control period).
The encoders' zero is set at the first line, the robot straight, at rest and pretensioned there,
as ``simulate`` starts it.

Output: one JSON line per input line, in order: the estimate (``sections`` as (alpha, beta) per
section, ``u``, ``rate``, ``tip_position`` and its 3 x 3 ``tip_covariance``, ``tensions``,
``gyro_bias``, ``iterations``, ``status``: solved or not converged), or ``{"line": N, "error": ...}``
for a line the filter cannot use (the filter's state then stays as it was), or
``{"line": N, "skipped": "blank line"}``. Exit code 0, 1 when an update did not converge, 2 when a
line was refused.

With ``--rod`` (a model with a [mechanics] table) the lines need ``accel`` and ``encoders``, and
with ``--tensions`` also ``tensions`` (M, N: load cells or motor current), with ``--tip`` also
``tip`` (3, m, base frame: a tip tracker's position, its noise the model's [plant] tracker_noise);
``gyro`` is not used. ``--length-error REL`` gives the sections' relative length tolerance (a
standard deviation): in the tip's covariance, or with ``--tip`` the prior of each section's length
error, which the tracker then estimates. ``--response-time S`` gives how late the robot's shape
follows its motors and its load (s; a step test measures it): the force's rate is then a state,
and each line also gives ``force_rate``. Each output line gives ``tip_force`` and its
``force_covariance``, ``tip_position`` and its ``tip_covariance``, ``tensions``, the tendons'
free-length ``offsets``, the sections' ``length_errors``, ``iterations`` and ``status`` (solved,
not converged, or failed: no equilibrium, the prediction kept).
"""

from __future__ import annotations

import math

import numpy as np

from pcckit.cli.batch import BLANK, _batch_lines, only_keys
from pcckit.cli.common import UsageError, add_common, dumps, model_of
from pcckit.results import InputError

KEYS = {"t", "accel", "gyro", "encoders"}
ROD_KEYS = KEYS | {"tensions", "tip"}


def add_arguments(p) -> None:
    add_common(p)
    p.add_argument("--data", metavar="RAW.jsonl", required=True,
                   help="raw IMU samples and encoder lengths, one period a line (simulate --raw-log), - for stdin")
    p.add_argument("--imus-only", action="store_true", help="leave out the encoders and the statics")
    p.add_argument("--rod", action="store_true",
                   help="the rod-model estimator: the tip force on the disks statics (accelerometers and encoders)")
    p.add_argument("--tensions", action="store_true", help="--rod: every line also has the measured 'tensions'")
    p.add_argument("--tip", action="store_true", help="--rod: every line also has a tip tracker's 'tip' position")
    p.add_argument("--length-error", type=float, default=None, metavar="REL",
                   help="--rod: the sections' relative length tolerance, a standard deviation (default 0: the "
                        "model file's lengths); with --tip, the tracker estimates each section's length error")
    p.add_argument("--response-time", type=float, default=None, metavar="S",
                   help="--rod: how late the robot's shape follows its motors and its load (s, at most 1; "
                        "default 0: quasi-static); the force's rate is then a state")
    p.add_argument("--backend", choices=("c", "python"), default=None,
                   help="--rod: the C update (default) or the Python reference")
    p.set_defaults(func=run)


def _matrix(obj, key: str, rows: int, cols: int | None) -> np.ndarray:
    if key not in obj:
        raise InputError(f"missing key '{key}'")
    v = obj[key]
    flat = v if cols is None else [x for row in v for x in row] if (
        type(v) is list and all(type(row) is list and len(row) == cols for row in v)) else None
    if type(v) is not list or flat is None or len(v) != rows:
        shape = f"{rows} lists of {cols} numbers" if cols else f"{rows} numbers"
        raise InputError(f"'{key}' must be {shape}")
    if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in flat):
        raise InputError(f"'{key}' must hold numbers only")
    a = np.array(flat, float)
    if not np.all(np.isfinite(a)):
        raise InputError(f"'{key}' is not finite")
    return a.reshape(rows, cols) if cols else a


def run(args) -> int:
    from pcckit.geometry import to_alpha_beta
    from pcckit.solvers.estimate import Estimator, EstimatorSettings

    model = model_of(args)
    if args.rod or args.tensions or args.tip or args.length_error is not None or args.response_time is not None:
        return _run_rod(args, model)
    if args.backend is not None:
        raise UsageError("--backend goes with --rod")
    n, M = model.n_sections, model.n_tendons
    try:
        ekf = Estimator(model, EstimatorSettings.for_model(model, use_tendons=not args.imus_only))
    except InputError as exc:
        raise UsageError(str(exc)) from None

    def update(obj, dt, first):
        accel, gyro = _matrix(obj, "accel", n, 3), _matrix(obj, "gyro", n, 3)
        enc = _matrix(obj, "encoders", M, None) if not args.imus_only or "encoders" in obj else None
        if first and not args.imus_only:
            ekf.home(np.zeros(model.n_config), enc)
        return ekf.step(accel, gyro, enc, dt=dt)

    def to_json(est):
        return {"sections": to_alpha_beta(est.u), "u": est.u, "rate": est.du, "tip_position": est.tip_position,
                "tip_covariance": est.tip_covariance, "tensions": est.tensions, "gyro_bias": est.gyro_bias.reshape(n, 3),
                "iterations": est.iterations, "status": est.status}

    return _each_line(args, model, KEYS, update, to_json)


def _each_line(args, model, keys, update, to_json) -> int:
    """Every line of --data through ``update(obj, dt, first)`` (dt None for one control period),
    one output line each; the exit code (0, 1 when an update did not converge, 2 when a line was
    refused). A refused line leaves the estimator as it was."""
    code, first, t_prev = 0, True, None
    for no, obj in _batch_lines(args.data):
        if obj is BLANK:
            print(dumps({"line": no, "skipped": "blank line"}), flush=True)
            continue
        try:
            if isinstance(obj, str):
                raise InputError(obj)
            only_keys(obj, keys)
            t, dt = _time_step(obj, t_prev, model)
            est = update(obj, dt, first)
        except InputError as exc:
            print(dumps({"line": no, "error": str(exc)}), flush=True)
            code = 2
            continue
        first, t_prev = False, (t if t is not None else t_prev)
        print(dumps({"line": no, **to_json(est)}), flush=True)
        if not est.converged and code == 0:
            code = 1
    return code


def _time_step(obj, t_prev, model):
    """(t, dt) of a line: dt None for one control period (the times' rounding aside) or the first line."""
    t = obj.get("t")
    if t is not None and not (isinstance(t, (int, float)) and not isinstance(t, bool) and math.isfinite(t)):
        raise InputError("'t' must be a finite number of seconds")
    dt = None if t is None or t_prev is None else t - t_prev
    if dt is not None and not dt > 0:
        raise InputError(f"'t' ({t:g} s) is not after the last line's ({t_prev:g} s)")
    if dt is not None and math.isclose(dt, model.plant.time_step, rel_tol=1e-6):
        dt = None
    return t, dt


def _run_rod(args, model) -> int:
    from pcckit.solvers.rod_estimate import rod_estimator

    if not args.rod:
        raise UsageError("--tensions, --tip, --length-error and --response-time go with --rod")
    if args.imus_only:
        raise UsageError("--imus-only is the EKF's: the rod estimator needs the encoders")
    n, M = model.n_sections, model.n_tendons
    from pcckit.symbolic.rod_estimation import RodEstimatorSettings

    extra = {name: v for name, v in (("length_error", args.length_error), ("response_time", args.response_time))
             if v is not None}
    try:
        est = rod_estimator(model, RodEstimatorSettings.for_model(model, **extra), measure_tensions=args.tensions,
                            backend=args.backend or "c", measure_tip=args.tip)
    except InputError as exc:
        raise UsageError(str(exc)) from None

    def update(obj, dt, first):
        accel, enc = _matrix(obj, "accel", n, 3), _matrix(obj, "encoders", M, None)
        if not args.tensions and "tensions" in obj:
            raise InputError("the line has 'tensions': give --tensions to use them")
        tensions = _matrix(obj, "tensions", M, None) if args.tensions else None
        if not args.tip and "tip" in obj:
            raise InputError("the line has 'tip': give --tip to use it")
        tip = _matrix(obj, "tip", 3, None) if args.tip else None
        if first:
            est.home(enc)
        return est.step(accel, enc, tensions, dt=dt, tip=tip)

    def to_json(e):
        return {"tip_force": e.tip_force, "force_covariance": e.force_covariance, "tip_position": e.tip_position,
                "tip_covariance": e.tip_covariance, "tensions": e.tensions, "offsets": e.offsets,
                "length_errors": e.length_errors, "iterations": e.iterations, "status": e.status,
                **({"force_rate": e.force_rate} if args.response_time else {})}

    return _each_line(args, model, ROD_KEYS, update, to_json)
