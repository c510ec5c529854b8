"""Batch solving at C speed: numpy in, numpy out.

``solve_ik_batch(model, positions, quaternions=None, ...)`` and ``solve_fk_batch(model, imu, ...)``
solve every row in the C runtime (or, with ``backend="python"``, one by one in Python) and return
a ``BatchResult`` of arrays. The rows are split over ``threads`` threads, each with work memory
of its own; ctypes releases the GIL during every C call. Results equal solving the rows one by
one with ``solve_ik`` / ``solve_fk``, whatever the thread count.

The functions are pure and the model and settings pickle, so they can be handed to a process
pool (or Dask, Ray) unchanged.
"""

from __future__ import annotations

import math
import os

import numpy as np

from pcckit.model import RobotModel
from pcckit.model.limits import INPUT_LIMIT

from pcckit.solvers.fk import FK_SOLVERS
from pcckit.geometry import quaternions_to_rotations
from pcckit.solvers.ik import IK_SOLVERS, IKSettings, _check_settings
from pcckit.results import BatchResult, InputError

MIN_ROWS_PER_THREAD = 256
SLICES_PER_THREAD = 16
MIN_ROWS_PER_SLICE = 2048  # below, a slice's fixed costs (threads, work memory, numpy calls) show


INVALID = ("raise", "mark")


def _marked_rows(a, width: int, what: str, invalid: str, placeholder) -> tuple[np.ndarray, dict]:
    """The rows of ``a`` as `_rows` checks them; with ``invalid="mark"`` the rows that hold NaN,
    infinities or magnitudes beyond INPUT_LIMIT are replaced by ``placeholder`` and returned as
    {row: reason} instead of raising (the CLI's way with bad lines)."""
    if invalid not in INVALID:
        raise InputError(f"invalid must be 'raise' or 'mark', got {invalid!r}")
    if invalid == "raise":
        return _rows(a, width, what), {}
    arr = _rows(a, width, what, check_range=False)  # the type and shape checks; NaN passes for marking
    finite = np.isfinite(arr)
    bad = {i: f"{what} row {i}: NaN or infinity" for i in np.flatnonzero(~np.all(finite, axis=1)).tolist()}
    for i in np.flatnonzero(np.any(np.abs(np.where(finite, arr, 0.0)) > INPUT_LIMIT, axis=1)).tolist():
        bad.setdefault(i, f"{what} row {i}: values must be at most {INPUT_LIMIT:g} in magnitude")
    if bad:
        arr = arr.copy()
        arr[list(bad)] = placeholder
    return np.ascontiguousarray(arr), bad


def _mark(res: "BatchResult", bad: dict) -> "BatchResult":
    """Rows of ``bad`` ({row: reason}) marked invalid in a result: status -1 (the C's invalid
    input), outcome "invalid", not converged, NaN numbers, the reason as the message."""
    if not bad:
        return res
    rows = sorted(bad)
    res.converged[rows] = False
    res.status[rows] = -1
    res.iterations[rows] = 0
    res.restarts[rows] = 0
    for a in (res.u, res.position_error, res.orientation_error, res.residual, res.tendon_lengths, res.tip_position,
              res.tip_rotation) + ((res.stationarity,) if res.stationarity is not None else ()):
        a[rows] = np.nan
    for i in rows:
        res.messages[i] = bad[i]
        res.outcome[i] = "invalid"
    return res


def _rows(a, width: int, what: str, check_range: bool = True) -> np.ndarray:
    try:
        raw = np.asarray(a)
    except (TypeError, ValueError):
        raise InputError(f"{what} must be real numbers") from None
    if raw.dtype.kind not in "iuf":  # complex, bool, strings, objects: refused, never coerced
        if raw.dtype.kind == "O":
            try:
                raw = np.asarray(a, dtype=float)
            except (TypeError, ValueError):
                raise InputError(f"{what} must be real numbers") from None
        else:
            kind = {"c": "complex", "b": "bool"}.get(raw.dtype.kind, str(raw.dtype))
            raise InputError(f"{what} must be real numbers, got a {kind} array")
    arr = raw.astype(float, copy=False)
    if arr.ndim == 1 and arr.size == width:
        arr = arr[None, :]
    if arr.ndim > 2:
        arr = arr.reshape(arr.shape[0], int(np.prod(arr.shape[1:])))
    if arr.ndim != 2 or arr.shape[1] != width:
        raise InputError(f"{what} must have shape (N, {width}), got {np.shape(a)}")
    if check_range and arr.size and not (np.max(arr) <= INPUT_LIMIT and np.min(arr) >= -INPUT_LIMIT):  # NaN fails it too
        bad = ~np.all(np.isfinite(arr), axis=1)
        if bad.any():
            raise InputError(f"{what} row {int(np.argmax(bad))}: NaN or infinity")
        big = np.any(np.abs(arr) > INPUT_LIMIT, axis=1)
        raise InputError(f"{what} row {int(np.argmax(big))}: values must be at most {INPUT_LIMIT:g} in magnitude")
    return np.ascontiguousarray(arr)


class Split(list):
    """Row slices of a batch and the number of threads that take them: with several threads, many
    more slices than threads, taken in turn as each thread finishes one (rows differ in cost:
    near-straight targets take a few trial steps, a restarted one hundreds)."""

    def __init__(self, slices, workers: int):
        super().__init__(slices)
        self.workers = workers


def _split(n: int, threads: int | None) -> Split:
    if threads is None:
        threads = os.cpu_count() or 1
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        raise InputError(f"threads must be a positive integer, got {threads!r}")
    workers = max(1, min(threads, n // MIN_ROWS_PER_THREAD))
    k = 1 if workers == 1 else max(workers, min(SLICES_PER_THREAD * workers, n // MIN_ROWS_PER_SLICE))
    edges = np.linspace(0, n, k + 1).astype(int)
    return Split([slice(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])], workers)


def solve_ik_batch(model: RobotModel, positions, quaternions=None, backend: str = "c", threads: int | None = None,
                   settings: IKSettings = IKSettings(), solver: str = "lm", start=None,
                   invalid: str = "raise") -> BatchResult:
    """IK for N targets: ``positions`` (N, 3) m, ``quaternions`` (N, 4) (w, x, y, z) or None for
    position-only targets; each from ``start`` (straight when None). A row with NaN, infinities,
    values beyond INPUT_LIMIT or a zero quaternion raises InputError (``invalid="raise"``), or with
    ``invalid="mark"`` is answered as invalid (status -1, outcome "invalid", the reason in its
    message) while the other rows are solved, as the CLI answers every good line of a file."""
    if solver not in IK_SOLVERS or (backend == "c" and solver == "ipopt"):
        raise InputError(f"solver {solver!r} is not available on the {backend} backend")
    _check_settings(settings)
    P, bad = _marked_rows(positions, 3, "positions", invalid, 0.0)
    Q = None
    if quaternions is not None:
        Q, bad_q = _marked_rows(quaternions, 4, "quaternions", invalid, [1.0, 0.0, 0.0, 0.0])
        if len(Q) != len(P):
            raise InputError(f"{len(P)} positions but {len(Q)} quaternions")
        zero = np.sqrt(np.einsum("ij,ij->i", Q, Q)) < 1e-12
        if zero.any() and invalid == "raise":
            raise InputError(f"quaternions row {int(np.argmax(zero))}: quaternion has zero length")
        for i in np.flatnonzero(zero).tolist():
            bad_q.setdefault(i, f"quaternions row {i}: quaternion has zero length")
            Q[i] = [1.0, 0.0, 0.0, 0.0]
        for i, reason in bad_q.items():
            bad.setdefault(i, reason)
        if bad:
            P[sorted(bad)] = 0.0
    u0 = None
    if start is not None:  # one start for every row, or one per row
        u0 = _rows(start, model.n_config, "start")
        if len(u0) == 1:
            u0 = u0[0]
        elif len(u0) != len(P):
            raise InputError(f"start must have shape ({model.n_config},) or ({len(P)}, {model.n_config}) "
                             f"(one per target), got {np.shape(start)}")
    if backend == "python":
        from pcckit.solvers.ik import Target, solve_ik

        Rd = None if Q is None else quaternions_to_rotations(Q)
        sols = [solve_ik(model, Target(P[i], None if Rd is None else Rd[i]), solver,
                         None if u0 is None else (u0 if u0.ndim == 1 else u0[i]), settings) for i in range(len(P))]
        return _mark(_from_solutions("ik", solver, sols, model), bad)
    if backend != "c":
        raise InputError(f"unknown backend '{backend}' (expected python or c)")
    from pcckit.native.clib import load

    lib = load(model, "double")
    return _mark(lib.solve_ik_arrays(P, None, u0, solver, settings, _split(len(P), threads), quaternions=Q), bad)


def solve_fk_batch(model: RobotModel, imu, backend: str = "c", threads: int | None = None, solver: str = "exact",
                   tol: float = 1e-12, invalid: str = "raise") -> BatchResult:
    """FK for N readings: ``imu`` (N, n, 2) or (N, 2n) roll and pitch of every end disk, rad. Bad
    rows raise, or with ``invalid="mark"`` are answered as invalid (as `solve_ik_batch`)."""
    if solver not in FK_SOLVERS:
        raise InputError(f"unknown FK solver '{solver}' (expected one of: {', '.join(FK_SOLVERS)})")
    if not (isinstance(tol, (int, float)) and math.isfinite(tol) and tol > 0):
        raise InputError(f"tol must be a positive number, got {tol!r}")
    A, bad = _marked_rows(imu, model.n_config, "imu", invalid, 0.0)
    if backend == "python":
        from pcckit.solvers.fk import solve_fk

        return _mark(_from_solutions("fk", solver, [solve_fk(model, a, solver, tol) for a in A], model), bad)
    if backend != "c":
        raise InputError(f"unknown backend '{backend}' (expected python or c)")
    from pcckit.native.clib import load

    return _mark(load(model, "double").solve_fk_arrays(A, solver, tol, _split(len(A), threads)), bad)


def _from_solutions(kind, solver, sols, model) -> BatchResult:
    n = len(sols)
    nan = float("nan")
    res = BatchResult(
        kind=kind, solver=sols[0].solver if sols else solver,
        converged=np.array([s.converged for s in sols], bool), status=np.array([{"solved": 0, "nearest": 2}.get(s.status, 1) for s in sols], int),
        iterations=np.array([s.iterations for s in sols], int), restarts=np.array([s.restarts for s in sols], int),
        u=np.array([s.u for s in sols]).reshape(n, model.n_config),
        position_error=np.array([nan if s.position_error is None else s.position_error for s in sols]),
        orientation_error=np.array([nan if s.orientation_error is None else s.orientation_error for s in sols]),
        residual=np.array([s.residual for s in sols]),
        tendon_lengths=np.array([s.tendon_lengths for s in sols]).reshape(n, model.n_tendons),
        tip_position=np.array([s.tip_position for s in sols]).reshape(n, 3),
        tip_rotation=np.array([s.tip_rotation for s in sols]).reshape(n, 3, 3),
        messages=[s.message for s in sols], outcome=[s.status for s in sols],
        stationarity=np.array([nan if s.stationarity is None else s.stationarity for s in sols]) if kind == "ik" else None)
    if kind == "fk":
        res.beyond_max_bending = np.zeros((n, model.n_sections), bool)
        for i, s in enumerate(sols):
            for k in s.extra.get("beyond_max_bending", []):
                res.beyond_max_bending[i, k - 1] = True
    return res


__all__ = ["BatchResult", "solve_fk_batch", "solve_ik_batch"]
