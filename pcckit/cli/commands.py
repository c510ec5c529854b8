"""The ``pcckit`` command line: model inspection, FK, IK, Jacobian checks, generation, simulation.

Exit codes: 0 success; 1 a solve or check that did not succeed; 2 bad input, or a build, cache or
output failure (one line on stderr, never a traceback).
"""

from __future__ import annotations

import argparse
import dataclasses
import errno
import itertools
import json
import math
import os
import re
import sys
import time
from pathlib import Path

import numpy as np
import orjson

from pcckit.model import ModelError, RobotModel, load_model
from pcckit.model.limits import INPUT_LIMIT
from pcckit.symbolic.mechanics import METHODS as STATICS_METHODS

from pcckit.calibration.pcc import LOSSES as CALIBRATION_LOSSES
from pcckit.calibration.pcc import PARAMETER_GROUPS as CALIBRATION_GROUPS

from pcckit.native.cbuild import BuildError
from pcckit.solvers.fk import FK_SOLVERS, check_imu_values, imu_disk_gravity, mean_direction, solve_fk
from pcckit.results import InputError
from pcckit.solvers.ik import IK_SOLVERS, Target, check_target_values, solve_ik
from pcckit.results import EXIT_CODES, worst_exit


def _dumps(obj) -> str:
    """One JSON object, compact (orjson; NaN and infinities become null)."""
    return orjson.dumps(obj, option=orjson.OPT_SERIALIZE_NUMPY).decode()


BLANK = object()  # a blank batch line: answered with {"line": N, "skipped": "blank line"}


class UsageError(Exception):
    """Bad command-line input; reported as one line with exit code 2."""


class _Parser(argparse.ArgumentParser):
    # negative numbers in scientific notation ("-1.5e-08", as Python and JSON write them) are values,
    # not options: argparse's own pattern knows only "-1" and "-1.5"
    _NEGATIVE = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-(inf|nan)$", re.IGNORECASE)

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = self._NEGATIVE

    def error(self, message):  # one line, exit 2, no usage dump
        raise UsageError(message)


def _model(args) -> RobotModel:
    return load_model(args.model)


def _fmt(x) -> str:
    return "n/a" if x is None else f"{x:.3e}"


def _print_solution(sol, out=None):
    _print_record(sol.to_json(), out or sys.stdout)


def _print_record(j: dict, out) -> None:
    """The text form of one result (its JSON object)."""
    status = {"solved": "converged", "nearest": "NOT converged (nearest reachable pose)"}.get(j.get("status"), "NOT converged")
    print(f"{j['kind'].upper()} ({j['solver']}): {status} after {j['iterations']} iterations"
          + (f", {j['restarts']} restarts" if j["restarts"] else ""), file=out)
    if j["kind"] == "ik":
        print(f"  position error    {_fmt(j['position_error'])} m", file=out)
        if j["orientation_error"] is not None:
            print(f"  orientation error {_fmt(j['orientation_error'])} rad", file=out)
    else:
        print(f"  residual          {_fmt(j['residual'])}", file=out)
        print(f"  worst tilt error  {_fmt(j['orientation_error'])} rad", file=out)
    print("  section   alpha [rad]   beta [rad]", file=out)
    for i, sec in enumerate(j["sections"], 1):
        print(f"  {i:7d}  {sec['alpha']:12.9f}  {sec['beta']:11.9f}", file=out)
    print("  tip position   " + " ".join(f"{x:.9f}" for x in j["tip"]["position"]) + " m", file=out)
    print("  tip quaternion " + " ".join(f"{x:.9f}" for x in j["tip"]["quaternion"]) + " (w x y z)", file=out)
    print("  tendon lengths " + " ".join(f"{x:.6f}" for x in j["tendon_lengths"]) + " m", file=out)
    if j.get("message"):
        print(f"  note: {j['message']}", file=out)


CHUNK = 4096  # batch lines solved per C call: memory stays flat on files of any length


def _raw_batch_lines(path: str):
    """(line number, raw bytes without the newline) for every line of a JSONL file, read as a stream.

    Lines are split on "\n" only (a final "\n" ends the last line); every line is answered,
    blank ones included, so output line k answers input line k.
    """
    try:
        fh = open(path, "rb") if path != "-" else sys.stdin.buffer
    except OSError as exc:
        raise UsageError(f"{path}: cannot read batch file: {exc.strerror or exc}") from None
    with fh if path != "-" else _nullcontext():
        no = 0
        while True:
            try:
                raw = fh.readline()
            except OSError as exc:
                raise UsageError(f"{path}: cannot read batch file: {exc.strerror or exc}") from None
            if not raw:
                return
            no += 1
            yield no, raw[:-1] if raw.endswith(b"\n") else raw


def _batch_lines(path: str):
    """(line number, decoded object, or BLANK, or an error string) for every line of a JSONL file,
    read as a stream (see _raw_batch_lines)."""
    for no, raw in _raw_batch_lines(path):
        yield no, _decode_line(raw)


class _nullcontext:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def _decode_line(raw: bytes):
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        return f"line is not valid UTF-8 (byte {exc.start + 1})"
    if not text.strip(" \t\r"):
        return BLANK
    try:
        obj = orjson.loads(text)
    except orjson.JSONDecodeError as exc:
        return f"bad JSON: {exc.msg} (column {exc.colno})"
    if not isinstance(obj, dict):
        return "expected a JSON object"
    return obj


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _float_list(values, what: str) -> list[float]:
    """Numbers as floats; refuses what no float can hold (huge integers)."""
    try:
        return [float(x) for x in values]
    except OverflowError:
        raise InputError(f"{what}: number too large") from None


def _numbers(obj, key, where_required=True):
    if key not in obj:
        if where_required:
            raise InputError(f"missing key '{key}'")
        return None
    v = obj[key]
    if type(v) is not list:
        raise InputError(f"'{key}' must be a list of numbers")
    kinds = set(map(type, v))
    if kinds <= {float}:
        return v
    if not kinds <= {float, int}:  # bool is not a number here
        raise InputError(f"'{key}' must be a list of numbers")
    return _float_list(v, f"'{key}'")


def _only_keys(obj, allowed):
    unknown = obj.keys() - allowed
    if unknown:
        raise InputError(f"unknown key {json.dumps(sorted(unknown)[0])} (expected {', '.join(sorted(allowed))})")


def _target_of_line(obj) -> Target:
    """An IK batch line: {"position": [x, y, z], "quaternion": [w, x, y, z] (optional)}."""
    return Target.from_values(*_target_values_of_line(obj))


def _target_values_of_line(obj):
    """The validated (position, quaternion or None) lists of an IK batch line."""
    _only_keys(obj, ("position", "quaternion"))
    return check_target_values(_numbers(obj, "position"), _numbers(obj, "quaternion", False))


def _imu_of_line(model, obj) -> np.ndarray:
    """An FK batch line: {"imu": [[roll, pitch], ...]}, one or more readings of every disk
    (several are fitted jointly); returns the validated (K, 2N) readings."""
    _only_keys(obj, ("imu",))
    imu = obj.get("imu")
    if not isinstance(imu, list) or not all(
        isinstance(p, list) and len(p) == 2 and all(_is_number(x) for x in p) for p in imu
    ):
        raise InputError("'imu' must be a list of [roll, pitch] pairs")
    values = _float_list([x for pair in imu for x in pair], "'imu'")
    k = check_imu_values(model, values)
    rp = np.array(values, dtype=float).reshape(k, 2 * model.n_sections)
    if k > 1:
        mean_direction(np.array([imu_disk_gravity(model, r) for r in rp]), model.n_sections)
    return rp


def _emit(args, no, sol) -> int:
    """Print one result line; returns its outcome's exit code."""
    rec = sol.to_json()
    rec["line"] = no
    if args.json:
        print(_dumps(rec), flush=True)
    else:
        print(f"line {no}:")
        _print_solution(sol)
    return EXIT_CODES[sol.status]


def _emit_error(args, no, message) -> None:
    print(f"pcckit: error: {args.batch}:{no}: {message}", file=sys.stderr)
    print(_dumps({"line": no, "error": message}), flush=True)


def _emit_blank(args, no) -> None:
    if args.json:
        print(_dumps({"line": no, "skipped": "blank line"}), flush=True)
    else:
        print(f"line {no}: skipped (blank line)")


def _each_line(args, answer) -> int:
    """Answer every batch line in order, one output line each: ``answer(no, obj)`` solves a
    decoded line and prints its result, returning its outcome's exit code, or raises InputError.
    The batch's exit code: 2 when a line was bad, else the worst outcome's (`worst_exit`)."""
    bad, code = 0, 0
    for no, obj in _batch_lines(args.batch):
        if obj is BLANK:
            _emit_blank(args, no)
            continue
        try:
            if isinstance(obj, str):
                raise InputError(obj)
            code = worst_exit(code, answer(no, obj))
        except InputError as exc:
            bad += 1
            _emit_error(args, no, str(exc))
    return 2 if bad else code


def _run_batch(args, model, kind) -> int:
    """Solve every line (Python backend), one output line per input line, in order."""

    def answer(no, obj):
        if kind == "ik":
            sol = solve_ik(model, _target_of_line(obj), solver=args.solver)
        else:
            sol = solve_fk(model, _imu_of_line(model, obj), solver=args.solver)
        return _emit(args, no, sol)

    return _each_line(args, answer)


def _chunks(iterable, size):
    chunk = []
    for item in iterable:
        chunk.append(item)
        if len(chunk) == size:
            yield chunk
            chunk = []
    if chunk:
        yield chunk


def _c_batch(args, model, kind) -> int:
    """Batch mode on the C backend: lines are validated and solved in chunks (one C call per kind
    of target in a chunk), and every line answered in order.

    On Linux with two or more CPUs the chunks are answered by forked worker processes, each chunk
    whole (parse, solve, encode), and written in order as they come back: the encoding is Python,
    so processes, not threads, share it out. Elsewhere a thread solves the next chunk (C, without
    the GIL) while this one encodes. Either way the output is the same, byte for byte."""
    if kind == "ik" and args.solver == "ipopt":
        raise UsageError("--solver ipopt has no C backend (use lm or paper-gd)")
    lib = _c_library(model)
    import gc

    gc.freeze()  # the long-lived objects (CasADi, numpy, the library) leave the collector's scans
    gc.disable()  # and the chunks' records, acyclic and freed by reference counting, never enter them
    workers = _batch_workers()
    bad = code = 0

    def write(answer):
        nonlocal bad, code
        text, errors, b, c = answer
        for message in errors:
            print(message, file=sys.stderr)
        sys.stdout.write(text)
        sys.stdout.flush()
        bad, code = bad + b, worst_exit(code, c)

    chunks = _chunks(_raw_batch_lines(args.batch), CHUNK)
    if workers > 1:
        import multiprocessing
        from collections import deque
        from concurrent.futures import ProcessPoolExecutor

        global _WORKER
        _WORKER = (lib, model, kind, args)  # inherited by the forked workers
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("fork")) as pool:
            pending = deque()
            for raw_chunk in chunks:
                pending.append(pool.submit(_worker_answer, raw_chunk))
                if len(pending) > 2 * workers:  # a bounded window: memory stays flat
                    write(pending.popleft().result())
            while pending:
                write(pending.popleft().result())
        return 2 if bad else code
    from concurrent.futures import ThreadPoolExecutor

    # a pipeline: while one chunk's answers are encoded (Python), the next chunk is solved (C,
    # without the GIL); the chunks are answered in order
    with ThreadPoolExecutor(1) as solver:
        pending = None
        for raw_chunk in chunks:
            job = _start_chunk(solver, lib, model, kind, args, raw_chunk, None)
            if pending is not None:
                write(_answer_chunk(lib, model, kind, args, *pending))
            pending = (raw_chunk, job)
        if pending is not None:
            write(_answer_chunk(lib, model, kind, args, *pending))
    return 2 if bad else code


_WORKER = None  # (library, model, kind, args) of the batch the forked workers answer


def _batch_workers() -> int:
    """Worker processes for a C batch: one per CPU (at most 4) on Linux, where fork is safe here;
    0 elsewhere (PCCKIT_BATCH_WORKERS overrides, 0 or 1 = in-process)."""
    env = os.environ.get("PCCKIT_BATCH_WORKERS")
    if env is not None:
        try:
            return max(0, int(env))
        except ValueError:
            raise UsageError(f"PCCKIT_BATCH_WORKERS={env!r}: expected a whole number") from None
    if not sys.platform.startswith("linux"):
        return 0
    n = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return min(n, 4) if n > 1 else 0


def _worker_answer(raw_chunk):
    lib, model, kind, args = _WORKER
    return _answer_chunk(lib, model, kind, args, raw_chunk, _start_chunk(None, lib, model, kind, args, raw_chunk, 1))


def _start_chunk(solver, lib, model, kind, args, raw_chunk, threads):
    """The C solve of a chunk whose lines are all of the common form, started on ``solver`` (a
    Future of (line numbers, BatchResult)), or run here when ``solver`` is None; None when any line
    is not: the chunk then goes line by line."""
    from pcckit.solvers.batch import _split

    if not args.json:
        return None
    parsed = _fast_parse(model, kind, raw_chunk)
    if parsed is None:
        return None
    lines, X, Q = parsed
    if kind == "ik":
        run = lambda: (lines, lib.solve_ik_arrays(X, None, None, args.solver, parts=_split(len(X), threads),  # noqa: E731
                                                  quaternions=Q))
    else:
        run = lambda: (lines, lib.solve_fk_arrays(X, args.solver, parts=_split(len(X), threads)))  # noqa: E731
    if solver is not None:
        return solver.submit(run)
    from concurrent.futures import Future

    done = Future()
    done.set_result(run())
    return done


def _answer_chunk(lib, model, kind, args, raw_chunk, job):
    """A chunk's answers: (output text, error messages for stderr, bad lines, the worst outcome's
    exit code)."""
    if job is not None:
        lines, res = job.result()
        if np.all(res.status >= 0):
            # one encoder call for the chunk: each record starts with its "kind" key, and the text
            # ',{"kind":' cannot occur inside a record (quotes in strings are escaped)
            records = res.records(lines)
            text = orjson.dumps(records, option=orjson.OPT_SERIALIZE_NUMPY).decode()[1:-1]
            out = text.replace(',{"kind":', '\n{"kind":')
            if out.count("\n") == len(records) - 1:
                return out + "\n", [], 0, worst_exit(0, *(EXIT_CODES[o] for o in set(res.outcome)))
    bad = code = 0
    errors = []
    chunk = [(no, _decode_line(raw)) for no, raw in raw_chunk]
    items = []
    for no, obj in chunk:
        if obj is BLANK or isinstance(obj, str):
            items.append((no, obj))
            continue
        try:
            items.append((no, _target_values_of_line(obj) if kind == "ik" else _imu_of_line(model, obj)))
        except InputError as exc:
            items.append((no, str(exc)))
    answers = _solve_chunk(lib, kind, args.solver, items)
    lines_out = []
    for no, x in items:
        answer = answers.get(no)
        if x is BLANK:
            lines_out.append(_blank_text(args, no))
        elif isinstance(x, str) or isinstance(answer, str):
            bad += 1
            message = x if isinstance(x, str) else answer
            errors.append(f"pcckit: error: {args.batch}:{no}: {message}")
            lines_out.append(_dumps({"line": no, "error": message}))
        else:
            code = worst_exit(code, EXIT_CODES[answer["status"]])
            lines_out.append(_dumps(answer) if args.json else _text_of_record(answer))
    return "\n".join(lines_out) + ("\n" if lines_out else ""), errors, bad, code


_IK_KEYS = (frozenset(("position",)), frozenset(("position", "quaternion")))


def _fast_parse(model, kind, raw_chunk):
    """(line numbers, positions or IMU readings, quaternions or None) of a chunk in which every
    line is a valid target of the common form (IK: all with a quaternion, or all without; FK: one
    reading each), parsed and checked for the chunk at once; None when any line is not. Such a
    chunk is then answered exactly as line by line: the same solves, records and encoder."""
    try:
        objs = orjson.loads(b"[" + b",".join(raw for _, raw in raw_chunk) + b"]")
    except orjson.JSONDecodeError:
        return None
    if len(objs) != len(raw_chunk) or not all(type(o) is dict for o in objs):
        return None  # a blank line, or a line holding several values
    lines = [no for no, _ in raw_chunk]
    try:
        if kind == "ik":
            if not all(o.keys() in _IK_KEYS for o in objs):
                return None
            pose = len(objs[0]) == 2
            if not all((len(o) == 2) == pose for o in objs):
                return None  # mixed: grouped line by line
            P = _fast_numbers([o["position"] for o in objs], 3)
            Q = _fast_numbers([o["quaternion"] for o in objs], 4) if pose else None
            if Q is not None and not np.all(np.sqrt(np.einsum("ij,ij->i", Q, Q)) > 1e-11):
                return None  # near-zero quaternions: the line-by-line check decides
            return lines, P, Q
        n = model.n_sections
        if not all(len(o) == 1 and "imu" in o for o in objs):
            return None
        readings = [o["imu"] for o in objs]
        if not all(type(r) is list and len(r) == n for r in readings):
            return None
        imu = _fast_numbers([pair for r in readings for pair in r], 2).reshape(len(objs), 2 * n)
        return lines, imu, None
    except ValueError:
        return None


def _fast_numbers(rows, width: int) -> np.ndarray:
    """rows of exactly ``width`` JSON numbers (no booleans), finite and within INPUT_LIMIT, as an
    (N, width) array; ValueError for anything else."""
    if not all(type(r) is list and len(r) == width for r in rows):
        raise ValueError
    if not set(map(type, itertools.chain.from_iterable(rows))) <= {float, int}:
        raise ValueError
    try:
        a = np.array(rows, dtype=float)
    except OverflowError:
        raise ValueError from None
    if not (np.all(np.isfinite(a)) and np.all(np.abs(a) <= INPUT_LIMIT)):
        raise ValueError
    return a


def _solve_chunk(lib, kind, solver, items) -> dict:
    """{line: JSON record or error string} for the valid items of one chunk."""
    from pcckit.solvers.batch import _split
    from pcckit.native.clib import STATUS

    answers = {}
    if kind == "ik":
        groups = [[(no, x) for no, x in items if isinstance(x, tuple) and (x[1] is not None) == pose]
                  for pose in (True, False)]
        for pose, group in zip((True, False), groups):
            if group:
                P = np.array([x[0] for _, x in group], dtype=float).reshape(-1, 3)
                Q = np.array([x[1] for _, x in group], dtype=float) if pose else None
                res = lib.solve_ik_arrays(P, None, None, solver, parts=_split(len(P), None), quaternions=Q)
                _collect(answers, res, [no for no, _ in group], STATUS)
    else:
        single = [(no, x) for no, x in items if isinstance(x, np.ndarray) and len(x) == 1]
        if single:
            res = lib.solve_fk_arrays(np.array([x[0] for _, x in single]), solver, parts=_split(len(single), None))
            _collect(answers, res, [no for no, _ in single], STATUS)
        for no, x in items:  # several readings of one configuration: a joint fit each
            if isinstance(x, np.ndarray) and len(x) > 1:
                sol = lib.fk_batch([x], solver, errors="return")[0]
                answers[no] = str(sol) if not hasattr(sol, "to_json") else {**sol.to_json(), "line": no}
    return answers


def _collect(answers, res, lines, STATUS):
    for no, rec, st in zip(lines, res.records(lines), res.status.tolist()):
        answers[no] = rec if st >= 0 else f"C {res.kind.upper()}: {STATUS.get(st, st)}"


def _blank_text(args, no) -> str:
    return _dumps({"line": no, "skipped": "blank line"}) if args.json else f"line {no}: skipped (blank line)"


def _text_of_record(rec) -> str:
    import io

    buf = io.StringIO()
    print(f"line {rec['line']}:", file=buf)
    _print_record(rec, buf)
    return buf.getvalue().rstrip("\n")


def cmd_ik(args) -> int:
    model = _model(args)
    if args.batch:
        if args.position or args.quaternion:
            raise UsageError("--batch cannot be combined with --position/--quaternion")

        if args.backend == "c":
            return _c_batch(args, model, "ik")
        return _run_batch(args, model, "ik")
    if args.position is None:
        raise UsageError("ik needs --position X Y Z (or --batch FILE)")
    target = Target.from_values(args.position, args.quaternion)
    if args.backend == "c":
        _c_library(model)
    sol = solve_ik(model, target, solver=args.solver, backend=args.backend)
    if args.json:
        print(_dumps(sol.to_json()))
    else:
        _print_solution(sol)
    return EXIT_CODES[sol.status]


def cmd_fk(args) -> int:
    model = _model(args)
    if args.batch:
        if args.imu:
            raise UsageError("--batch cannot be combined with --imu")

        if args.backend == "c":
            return _c_batch(args, model, "fk")
        return _run_batch(args, model, "fk")
    if not args.imu:
        raise UsageError(f"fk needs --imu with {2 * model.n_sections} values (roll pitch per disk), or --batch FILE")
    if args.backend == "c":
        _c_library(model)
    sol = solve_fk(model, args.imu, solver=args.solver, backend=args.backend)
    if args.json:
        print(_dumps(sol.to_json()))
    else:
        _print_solution(sol)
    return EXIT_CODES[sol.status]


def cmd_statics(args) -> int:
    """Rod statics of the model (disks or cosserat): one case from the options, or a JSONL batch."""
    from pcckit.solvers.statics import solve_statics

    model = _model(args)
    if args.batch:
        if args.tensions is not None or args.tip_force is not None or args.tip_moment is not None:
            raise UsageError("--batch cannot be combined with --tensions/--tip-force/--tip-moment")
        start = None

        def answer(no, obj):
            nonlocal start
            _only_keys(obj, ("tensions", "tip_force", "tip_moment"))
            res = solve_statics(model, _numbers(obj, "tensions"), _numbers(obj, "tip_force", False) or (0, 0, 0),
                                _numbers(obj, "tip_moment", False) or (0, 0, 0), args.method, start=start,
                                backend=args.backend)
            start = res.strains if res.converged else None  # the next case starts from this shape
            rec = {**res.to_json(), "line": no}
            print(_dumps(rec) if args.json else _statics_text(rec), flush=True)
            return EXIT_CODES[res.status]

        return _each_line(args, answer)
    if args.tensions is None:
        raise UsageError(f"statics needs --tensions with {model.n_tendons} values (N), or --batch FILE")
    res = solve_statics(model, args.tensions, args.tip_force or (0, 0, 0), args.tip_moment or (0, 0, 0), args.method,
                        backend=args.backend)
    rec = res.to_json()
    print(_dumps(rec) if args.json else _statics_text(rec))
    return EXIT_CODES[res.status]


def _statics_outcome(rec) -> str:
    if rec["status"] == "solved":
        return "converged, stable"
    return "converged, UNSTABLE" if rec["status"] == "unstable" else f"NOT converged ({rec['status']})"


def _statics_text(rec) -> str:
    lines = [f"{'line ' + str(rec['line']) + ': ' if 'line' in rec else ''}statics ({rec['method']}): "
             f"{_statics_outcome(rec)} in {rec['iterations']} Newton steps, "
             f"largest imbalance {_fmt(rec['residual'])}",
             "  tip position (m): " + " ".join(f"{x:.6f}" for x in rec["tip"]["position"]),
             "  tip quaternion (w x y z): " + " ".join(f"{x:.6f}" for x in rec["tip"]["quaternion"]),
             "  PCC fit: " + ", ".join(f"section {i + 1} alpha {s['alpha']:.4f} beta {s['beta']:.4f}"
                                       for i, s in enumerate(rec["sections"])),
             "  tendon lengths (m): " + " ".join(f"{x:.6f}" for x in rec["tendon_lengths"])]
    return "\n".join(lines)


def cmd_check_jacobians(args) -> int:
    from pcckit.solvers.jacobian_check import TOLERANCE, check_jacobians

    model = _model(args)
    if args.seed < 0:
        raise UsageError(f"--seed must be a non-negative integer, got {args.seed}")
    if not 1 <= args.points <= 100000:
        raise UsageError(f"--points must be an integer from 1 to 100000, got {args.points}")
    evaluators = None
    if args.backend == "c":
        lib = _c_library(model)
        evaluators = {name: (lambda *a, _n=name: lib.evaluate(_n, *a)) for name in
                      ("fk_residual", "fk_section_paper", "ik_pose_residual", "ik_position_residual", "ik_paper",
                       "tendon_lengths", "imu_attitude")}
    reports = check_jacobians(model, count=args.points, seed=args.seed, evaluators=evaluators)
    ok = all(r.ok for r in reports)
    if args.json:
        print(_dumps({"tolerance": TOLERANCE, "ok": ok, "functions": [r.__dict__ for r in reports]}))
    else:
        print(f"Exact Jacobians vs central differences (model {model.name}), tolerance {TOLERANCE:.0e} on the relative error")
        print(f"{'function':24s} {'points':>6s} {'max abs err':>12s} {'max rel err':>12s}  result")
        for r in reports:
            print(f"{r.name:24s} {r.points:6d} {r.max_abs_error:12.3e} {r.max_rel_error:12.3e}  {'ok' if r.ok else 'FAIL'}")
    return 0 if ok else 1


def cmd_generate(args) -> int:
    from pcckit.codegen.generate import check, generate
    from pcckit.codegen.manifest import PRECISIONS, GenerateError, default_output_dir

    model = _model(args)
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


def cmd_calibrate(args) -> int:
    from pcckit.io.atomic import write_atomic
    from pcckit.calibration.calibrate import (DataError, calibrate, calibrated_model_text, check_shape,
                                              check_sufficient, parameter_names, read_samples)

    model = _model(args)
    groups = [g.strip() for g in args.params.split(",") if g.strip()]
    bad = sorted(set(groups) - set(CALIBRATION_GROUPS))
    if bad or not groups:
        raise UsageError(f"--params: unknown parameter group '{bad[0] if bad else args.params}' "
                         f"(expected a comma-separated list of {', '.join(CALIBRATION_GROUPS)})")
    hold = [h.strip() for h in (args.hold or "").split(",") if h.strip()]
    names = parameter_names(model, groups)
    unknown = [h for h in hold if h not in names]
    if unknown:
        raise UsageError(f"--hold: '{unknown[0]}' is not a parameter of --params {','.join(groups)} "
                         f"(expected some of: {', '.join(names)})")
    if args.out:
        _check_output_path(args.out, "--out", (".toml",))
        _refuse_clobbering([("--out", args.out)], [_model_input(model), ("the --data file", args.data)])
    try:
        check_shape(model, args.shape, groups, args.loss)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    try:
        samples = read_samples(model, args.data)
        check_sufficient(model, samples, groups, args.data, hold, args.shape)
    except DataError as exc:
        raise UsageError(str(exc)) from None
    report = calibrate(model, samples, groups, args.loss, hold, args.shape)
    if args.out and report.converged:
        try:
            nominal_text = Path(model.source).read_text(encoding="utf-8")
        except OSError as exc:
            raise UsageError(f"{model.source}: cannot read the nominal model file: {exc.strerror or exc}") from None
        write_atomic(args.out, calibrated_model_text(nominal_text, report, args.data))
        load_model(args.out)  # what was written loads back
    if args.json:
        print(_dumps({**report.to_json(), "out": args.out if args.out and report.converged else None}))
    else:
        print(report.text())
        if args.out:
            print("" if report.converged else "not converged: no model file written",
                  f"calibrated model: {args.out}" if report.converged else "", sep="")
    return 0 if report.converged else 1


def cmd_cache(args) -> int:
    from pcckit.native.cbuild import BuildError, cache_dir, clear_cache

    if args.cache_command == "clear":
        try:
            removed = clear_cache()
        except (OSError, BuildError) as exc:
            raise UsageError(f"cannot clear the cache {cache_dir()}: {getattr(exc, 'strerror', None) or exc}") from None
        print(f"{cache_dir()}: removed {len(removed)} pcckit entries")
        return 0
    print(cache_dir())
    return 0


def cmd_simulate(args) -> int:
    from pcckit.sim.simulate import SimulationError, plot, simulate

    model = _model(args)
    _refuse_clobbering([("--plot", args.plot), ("--record", args.record), ("--log", args.log)],
                       [_model_input(model), ("the --plant-model file", args.plant_model)])
    if args.plot:
        _check_plot_path(args.plot)
    if args.record:
        _check_output_path(args.record, "--record", (".mcap",))
    if args.log:
        _check_output_path(args.log, "--log", (".jsonl",))
    dt = model.plant.time_step
    if not (math.isfinite(args.log_every) and dt <= args.log_every <= 3600):
        raise UsageError(f"--log-every must be between one control period ({dt:g} s) and 3600 s, got {args.log_every}")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration >= dt):
        raise UsageError(f"--duration must be at least one control period ({dt:g} s), got {args.duration}")
    if args.seed < 0:
        raise UsageError(f"--seed must be a non-negative integer, got {args.seed}")
    rate = args.plant_rate
    divider = round(1.0 / (rate * dt)) if math.isfinite(rate) and rate > 0 else 0
    if args.plant != "pcc" and not (1 <= divider <= 1000 and math.isclose(divider * rate * dt, 1.0, rel_tol=1e-6)):
        raise UsageError(f"--plant-rate must divide the control rate ({1 / dt:g} Hz) by a whole number up to 1000, "
                         f"got {rate:g}")
    _c_library(model)
    from pcckit.sim.rod_plant import Mismatch

    recorder = None
    if args.record:  # written by a process of its own while the run goes
        from pcckit.io.record import RecorderProcess

        recorder = RecorderProcess(args.record, model)
    try:
        result = simulate(model, args.scenario, args.controller, args.speed, imu_mode=args.imu, seed=args.seed,
                          progress=not args.json and sys.stderr.isatty(), duration=args.duration,
                          record=bool(args.record), plant=args.plant,
                          mismatch=Mismatch() if args.mismatch else None, plant_divider=max(divider, 1),
                          log_every=args.log_every if args.log else None,
                          plant_model=load_model(args.plant_model) if args.plant_model else None, recorder=recorder)
    except BaseException as exc:
        if recorder is not None:
            recorder.abort()
        if isinstance(exc, SimulationError):
            raise UsageError(str(exc)) from None
        if isinstance(exc, BuildError):
            raise UsageError(f"the C statics could not be built: {exc}") from None
        raise
    metrics = result.metrics()
    if args.log:
        _write_lines(args.log, result.samples)
        metrics["log"], metrics["log_samples"] = str(args.log), len(result.samples)
    if args.plot:
        try:
            plot(result, args.plot)
        except OSError as exc:
            if recorder is not None:
                recorder.abort()
            raise UsageError(f"--plot: cannot write {args.plot}: {exc.strerror or exc}") from None
        metrics["plot"] = str(args.plot)
    if args.record:
        try:
            recorder.close()
        except OSError as exc:
            raise UsageError(f"--record: cannot write {args.record}: {exc.strerror or exc}") from None
        metrics["record"] = str(args.record)
    code = 0 if metrics["status"] == "ok" else 1
    if args.json:
        print(_dumps(metrics))
        return code
    plant = args.plant + (" plant with mismatch" if args.mismatch else " plant")
    print(f"{args.scenario} with the {args.controller} controller on the {plant} ({model.name}, "
          f"{metrics['duration_s']:.2f} s scored)")
    for key in ("rms_tip_error", "max_tip_error", "fk_rms_tip_error"):
        print(f"  {key:22s} {metrics[key] * 1e3:10.3f} mm")
    settle = metrics["settling_time"]
    print(f"  {'settling_time':22s} {'never' if settle is None else f'{settle:.3f} s':>13s}")
    for key in ("limit_violations", "ik_failures", "fk_failures", "slack_tendon_steps", "qp_fallbacks", "plant_solves",
                "plant_solve_failures"):
        if key in metrics:
            print(f"  {key:22s} {metrics[key]:10d}")
    if args.plot:
        print(f"  plot written to {args.plot}")
    if args.record:
        print(f"  run recorded to {args.record} (MCAP, ROS 2 messages)")
    if args.log:
        print(f"  {len(result.samples)} calibration samples written to {args.log}")
    if code:
        print(f"  NOT valid: {metrics['message']}")
    return code


def _write_lines(path: str, lines: list[dict]) -> None:
    """A JSONL file, written whole through a temporary file and a rename."""
    from pcckit.io.atomic import write_atomic

    try:
        write_atomic(path, "".join(orjson.dumps(x).decode() + "\n" for x in lines))
    except OSError as exc:
        raise UsageError(f"cannot write {path}: {exc.strerror or exc}") from None


def cmd_collect(args) -> int:
    from pcckit.sim.collect import MAX_BEND, collect
    from pcckit.sim.rod_plant import Mismatch

    model = _model(args)
    _check_output_path(args.out, "--out", (".jsonl",))
    _refuse_clobbering([("--out", args.out)], [_model_input(model)])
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
    _write_lines(args.out, lines)
    summary = {"out": args.out, "samples": len(lines), "skipped": skipped, "plant": args.plant,
               "mismatch": bool(args.mismatch)}
    if args.json:
        print(_dumps(summary))
    else:
        print(f"{len(lines)} static samples from the {args.plant} plant{' with mismatch' if args.mismatch else ''} "
              f"written to {args.out}" + (f" ({skipped} poses skipped: no equilibrium)" if skipped else ""))
    return 0 if lines else 1


def _check_plot_path(path: str) -> None:
    """Refuse, before a run, a plot file that cannot be written or has no image format."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    target = Path(path)
    formats = Figure().canvas.get_supported_filetypes()
    ext = target.suffix.lower().lstrip(".")
    if ext not in formats:
        raise UsageError(f"--plot: unsupported file type '{target.suffix or target.name}' "
                         f"(expected one of: {', '.join('.' + f for f in sorted(formats))})")
    _check_output_path(path, "--plot", None)


def _same_file(a, b) -> bool:
    """Whether two paths name one file: the same inode when both exist (hard links, symlinks,
    bind mounts), else the same resolved path."""
    try:
        if os.path.exists(a) and os.path.exists(b):
            return os.path.samefile(a, b)
    except OSError:
        pass
    return os.path.realpath(a) == os.path.realpath(b)


def _refuse_clobbering(outputs, inputs) -> None:
    """Refuse, before a run, an output that is one of the command's inputs (or another of its
    outputs): ``outputs`` and ``inputs`` are (what, path) pairs, paths None where not given."""
    outs = [(what, path) for what, path in outputs if path]
    for i, (what, path) in enumerate(outs):
        for src_what, src in inputs:
            if src and os.path.exists(src) and _same_file(path, src):
                raise UsageError(f"{what} {path} is {src_what}: writing it would destroy the input; "
                                 f"write the output elsewhere")
        for other_what, other in outs[i + 1:]:
            if _same_file(path, other):
                raise UsageError(f"{what} and {other_what} name the same file {path}")


def _model_input(model):
    return ("the model file", model.source if model.source and os.path.exists(model.source) else None)


def _check_output_path(path: str, option: str, extensions) -> None:
    """Refuse, before a run, an output file of the wrong type or that cannot be written."""
    import tempfile

    target = Path(path)
    if extensions and target.suffix.lower() not in extensions:
        raise UsageError(f"{option}: expected a {' or '.join(extensions)} file, got '{target.name}'")
    if target.is_dir():
        raise UsageError(f"{option}: {target} is a folder")
    folder = target.resolve().parent
    if not folder.is_dir():
        raise UsageError(f"{option}: folder {folder} does not exist")
    try:
        if target.exists():
            with open(target, "ab"):
                pass
        else:
            with tempfile.NamedTemporaryFile(dir=folder, prefix=".pcckit-out-"):
                pass
    except OSError as exc:
        raise UsageError(f"{option}: cannot write {target}: {exc.strerror or exc}") from None


def _c_library(model):
    from pcckit.native.clib import BuildError, load

    try:
        return load(model, "double")
    except BuildError as exc:
        raise UsageError(f"C backend: {exc}") from None


def cmd_view(args) -> int:
    from pcckit.sim.simulate import SCENARIOS
    from pcckit.viz.view import Viewer

    model = _model(args)
    if not 0 < args.port < 65536:
        raise UsageError(f"--port must be in 1..65535, got {args.port}")
    if args.replay and not Path(args.replay).is_file():
        raise UsageError(f"--replay: {args.replay}: no such file")
    if args.scenario and args.scenario not in SCENARIOS:
        raise UsageError(f"unknown scenario '{args.scenario}'")
    if args.speed is not None and not (math.isfinite(args.speed) and 0 < args.speed <= 20):
        raise UsageError(f"--speed must be a positive number of rad/s up to 20, got {args.speed}")
    _c_library(model)
    try:
        viewer = Viewer(model, args.controller, args.scenario, args.speed, args.replay, args.host, args.port,
                        allow_remote=args.allow_remote, port_retries=args.port_retries, record_dir=args.record_dir)
        url = viewer.start()
    except ValueError as exc:  # ServeError included
        raise UsageError(str(exc)) from None
    except OSError as exc:
        raise UsageError(f"cannot serve on {args.host}:{args.port}: {exc.strerror or exc}") from None
    if viewer.listener.token is not None:
        print(f"pcckit view: serving other machines on {args.host}, port {viewer.listener.port}: anyone with the "
              "URL (token included) can drive the simulation and record into --record-dir; the traffic is "
              "not encrypted", file=sys.stderr)
    print(f"pcckit view: {url}  (Ctrl+C stops)", flush=True)
    try:
        while True:
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        viewer.stop()
    print("pcckit view: stopped", file=sys.stderr)
    return 0


def cmd_model_show(args) -> int:
    model = _model(args)
    if args.json:
        print(_dumps(model.to_dict()))
        return 0
    print(f"model {model.name}: {model.n_sections} sections, {model.n_tendons} tendons, "
          f"total length {model.total_length:.4f} m")
    print(f"  source {model.source}")
    if model.description:
        print(f"  {model.description}")
    print("  section  length [m]  pitch radius [m]  max bending [rad]  tendon angles [deg]")
    for i, s in enumerate(model.sections, 1):
        print(f"  {i:7d}  {s.length:10.4f}  {s.pitch_radius:16.4f}  {s.max_bending:17.6f}  "
              + ", ".join(f"{a:g}" for a in s.tendon_angles_deg))
    if model.has_imu_mounting:
        print("  IMU mounting (roll, pitch, yaw) [deg]: " + "; ".join(
            ", ".join(f"{math.degrees(a):.4f}" for a in s.imu_mounting_rpy) for s in model.sections))
    t = model.tracker
    if t.position != (0.0, 0.0, 0.0) or t.quaternion != (1.0, 0.0, 0.0, 0.0):
        print(f"  [tracker] position {', '.join(f'{x:g}' for x in t.position)} m, quaternion "
              f"{', '.join(f'{x:.6f}' for x in t.quaternion)}")
    for title, table in (("plant", model.plant), ("control", model.control)):
        items = [f"{k} = [{', '.join(f'{x:g}' for x in v)}]" if isinstance(v, tuple) else f"{k} = {v:g}"
                 for k, v in dataclasses.asdict(table).items()]
        print(f"  [{title}] " + ", ".join(items))
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="pcckit", description="Kinematics and control of tendon-driven continuum robots (PCC).")
    sub = p.add_subparsers(dest="command", parser_class=_Parser)

    def common(sp):
        sp.add_argument("--model", metavar="FILE", help="robot model file or shipped model name (default: hku-triple)")
        sp.add_argument("--json", action="store_true", help="print JSON (one object per result)")

    ik = sub.add_parser("ik", help="inverse kinematics to a tip pose or position")
    common(ik)
    ik.add_argument("--position", nargs=3, type=float, metavar=("X", "Y", "Z"), help="tip position in m")
    ik.add_argument("--quaternion", nargs=4, type=float, metavar=("W", "X", "Y", "Z"),
                    help="tip orientation (normalised); omit for a position-only target")
    ik.add_argument("--solver", choices=IK_SOLVERS, default="lm")
    ik.add_argument("--batch", metavar="FILE.jsonl", help='one target a line: {"position": [..], "quaternion": [..]}')
    ik.add_argument("--backend", choices=("python", "c"), default="python",
                    help="python (CasADi) or c (the generated C runtime, built on first use)")
    ik.set_defaults(func=cmd_ik)

    fk = sub.add_parser("fk", help="forward kinematics from end-disk roll and pitch")
    common(fk)
    fk.add_argument("--imu", nargs="+", type=float, metavar="ANGLE", help="roll pitch of each end disk in rad, base first")
    fk.add_argument("--solver", choices=FK_SOLVERS, default="exact")
    fk.add_argument("--batch", metavar="FILE.jsonl", help='one reading a line: {"imu": [[roll, pitch], ...]}')
    fk.add_argument("--backend", choices=("python", "c"), default="python")
    fk.set_defaults(func=cmd_fk)

    st = sub.add_parser("statics", help="rod statics: the shape under tendon tensions and a tip load")
    common(st)
    st.add_argument("--tensions", nargs="+", type=float, metavar="T",
                    help="tendon tensions in N, in the model's tendon order (section 1's first)")
    st.add_argument("--tip-force", nargs=3, type=float, metavar=("FX", "FY", "FZ"), help="N, base frame")
    st.add_argument("--tip-moment", nargs=3, type=float, metavar=("MX", "MY", "MZ"), help="N m, base frame")
    st.add_argument("--method", choices=STATICS_METHODS, default="disks",
                    help="disks: a Cosserat rod between neighbouring disks (tdcr-modeling's subsegment model); "
                         "cosserat: one rod per section with continuously routed tendons (Rucker & Webster 2011)")
    st.add_argument("--backend", choices=("python", "c"), default="python",
                    help="c: the generated C statics (models with a [mechanics] table; built on first use)")
    st.add_argument("--batch", metavar="FILE.jsonl",
                    help='one case a line: {"tensions": [...], "tip_force": [...], "tip_moment": [...]}')
    st.set_defaults(func=cmd_statics)

    cj = sub.add_parser("check-jacobians", help="exact Jacobians against finite differences")
    common(cj)
    cj.add_argument("--points", type=int, default=40, help="random points per function (plus fixed straight ones)")
    cj.add_argument("--seed", type=int, default=0)
    cj.add_argument("--backend", choices=("python", "c"), default="python",
                    help="check CasADi's Jacobians (python) or the compiled double-precision C (c)")
    cj.set_defaults(func=cmd_check_jacobians)

    gen = sub.add_parser("generate", help="generate C for a robot model")
    gen.add_argument("--model", metavar="FILE", help="robot model file or shipped model name (default: hku-triple)")
    gen.add_argument("--out", metavar="DIR", help="output folder (default: generated/<model name>)")
    gen.add_argument("--precision", choices=("double", "float", "both"), default="both")
    gen.add_argument("--check", action="store_true", help="regenerate to a temporary folder and fail on any difference")
    gen.add_argument("--force", action="store_true",
                     help="write into a non-empty folder that holds no earlier generate output (its files are kept)")
    gen.set_defaults(func=cmd_generate)

    cache = sub.add_parser("cache", help="the C build cache: where it is, and clearing it")
    csub = cache.add_subparsers(dest="cache_command", parser_class=_Parser)
    csub.add_parser("path", help="print the cache folder").set_defaults(func=cmd_cache)
    csub.add_parser("clear", help="remove pcckit's entries from the cache").set_defaults(func=cmd_cache)

    from pcckit.sim.control import CONTROLLERS
    from pcckit.sim.simulate import SCENARIOS

    sim = sub.add_parser("simulate", help="closed-loop tracking of a scenario on the simulated robot")
    common(sim)
    sim.add_argument("--scenario", choices=SCENARIOS, required=True,
                     help="Fig. 8 shapes (triangle ... circle) or Fig. 9's 3D circle (circle3d)")
    sim.add_argument("--controller", choices=CONTROLLERS, default="qp",
                     help="pid: the paper's cascade, eqs. (12)-(20); qp: the velocity-level QP, solved exactly "
                          "(active set); osqp: the same QP solved by OSQP")
    sim.add_argument("--speed", type=float, metavar="W", help="circle3d angular speed in rad/s (default 0.52)")
    sim.add_argument("--imu", choices=("attitude", "raw"), default="attitude",
                     help="IMU attitude output, or raw accelerometer + gyroscope through a complementary filter")
    sim.add_argument("--duration", type=float, metavar="S", help="score only the first S seconds of the path")
    sim.add_argument("--seed", type=int, default=0, help="noise seed")
    sim.add_argument("--plant", choices=("pcc", *STATICS_METHODS), default="pcc",
                     help="the simulated robot: pcc (the controllers' own model), or a Cosserat rod: disks "
                          "(tdcr-modeling's subsegment model) or cosserat (continuous routing); rod plants need a "
                          "[mechanics] table")
    sim.add_argument("--plant-rate", type=float, default=100.0, metavar="HZ",
                     help="rod plants: statics solves per second, the shape interpolated between them (default 100)")
    sim.add_argument("--mismatch", action="store_true",
                     help="rod plants: perturb the plant's section lengths (2 %%), pitch radii (5 %%), tendon angles "
                          "(2 deg), IMU mounting (1 deg), tendon stiffness (10 %%) and slack (25 %%), and add a 20 g "
                          "payload; the controllers keep the model file")
    sim.add_argument("--plot", metavar="FILE.png", help="write the desired and actual paths and the error")
    sim.add_argument("--record", metavar="RUN.mcap",
                     help="record the run as MCAP with ROS 2 messages (Foxglove, ros2 bag play)")
    sim.add_argument("--plant-model", metavar="FILE",
                     help="the robot the plant simulates (default: --model, the controllers' own), before "
                          "--mismatch: run a calibrated --model against the robot it was calibrated on")
    sim.add_argument("--log", metavar="SAMPLES.jsonl",
                     help="write calibration samples from the plant's sensors (the pcckit calibrate format)")
    sim.add_argument("--log-every", type=float, default=0.1, metavar="S",
                     help="--log: one sample every S seconds (default 0.1)")
    sim.set_defaults(func=cmd_simulate)

    col = sub.add_parser("collect", help="hold static poses on the simulated robot and record calibration samples")
    common(col)
    col.add_argument("--out", metavar="SAMPLES.jsonl", required=True)
    col.add_argument("--poses", type=int, default=200, help="poses to hold (default 200)")
    col.add_argument("--plant", choices=("pcc", *STATICS_METHODS), default="pcc",
                     help="pcc, or a Cosserat rod (disks, cosserat; needs a [mechanics] table)")
    col.add_argument("--mismatch", action="store_true",
                     help="rod plants: the plant's own parameters perturbed as simulate --mismatch")
    col.add_argument("--max-bend", type=float, metavar="FRACTION",
                     help="bend each section up to this fraction of its max_bending (default 0.6)")
    col.add_argument("--seed", type=int, default=0)
    col.add_argument("--no-tracker", action="store_true", help="leave out the tracked tip position")
    col.add_argument("--no-encoders", action="store_true", help="leave out the encoder lengths")
    col.set_defaults(func=cmd_collect)

    view = sub.add_parser("view", help="live 3D view in the browser with a 6-DOF target interactor")
    view.add_argument("--model", metavar="FILE", help="robot model file or shipped model name (default: hku-triple)")
    view.add_argument("--controller", choices=CONTROLLERS + ("none",), default="qp")
    view.add_argument("--scenario", choices=SCENARIOS, help="play a Fig. 8 or Fig. 9 path as the moving target")
    view.add_argument("--speed", type=float, metavar="W", help="circle3d angular speed in rad/s")
    view.add_argument("--replay", metavar="RUN.mcap", help="play a recorded run (simulate --record) with a time slider")
    view.add_argument("--host", default="127.0.0.1", help="address to serve on (default: this machine only)")
    view.add_argument("--port", type=int, default=8080)
    view.add_argument("--port-retries", type=int, default=0, metavar="N",
                      help="if --port is busy, try the next N ports (default 0: exit instead)")
    view.add_argument("--allow-remote", action="store_true",
                      help="let a --host that other machines reach be served; the URL then carries a token")
    view.add_argument("--record-dir", metavar="DIR", default=".",
                      help="where the record button writes its MCAP files (default: the working directory)")
    view.set_defaults(func=cmd_view)

    cal = sub.add_parser("calibrate", help="identify the robot's model from recorded static samples (IPOPT)")
    common(cal)
    cal.add_argument("--data", metavar="FILE.jsonl", required=True,
                     help='one static sample a line: {"imu": [[roll, pitch], ...], "tip_position": [x, y, z], '
                          '"tendon_lengths": [...]} (only imu is required)')
    cal.add_argument("--out", metavar="FILE.toml", help="write the calibrated model file (the nominal one's other "
                                                         "keys and comments kept)")
    cal.add_argument("--params", default="lengths,imu_mounting,tracker",
                     help=f"parameter groups to calibrate, of {', '.join(CALIBRATION_GROUPS)} "
                          "(default: lengths,imu_mounting,tracker; tendons needs encoder data)")
    cal.add_argument("--hold", metavar="NAME,...",
                     help="parameters to keep at their nominal values (names as the report gives them, e.g. "
                          "tracker_z,length_1)")
    cal.add_argument("--loss", choices=CALIBRATION_LOSSES, default="l2",
                     help="l2: least squares; huber: robust to outlying samples")
    cal.add_argument("--shape", default="pcc", metavar="pcc|disks",
                     help="each sample's shape: pcc (a PCC configuration, fitted) or disks (the rod's equilibrium "
                          "under the sample's logged tensions, with the model's [mechanics]; every sample needs "
                          "tendon_lengths and tensions)")
    cal.set_defaults(func=cmd_calibrate)

    mdl = sub.add_parser("model", help="robot model files")
    msub = mdl.add_subparsers(dest="model_command", parser_class=_Parser)
    show = msub.add_parser("show", help="print a model")
    common(show)
    show.set_defaults(func=cmd_model_show)
    return p


_OUTPUT_ERRORS = {errno.ENOSPC, errno.EIO, errno.EFBIG, errno.EDQUOT, errno.EBADF}


def _silence_stdout() -> None:
    """Point fd 1 at /dev/null so the interpreter's final flush cannot fail again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):
        pass


def main(argv=None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if not hasattr(args, "func"):
            parser.print_help()
            return 2
        code = args.func(args)
        sys.stdout.flush()
        return code
    except (UsageError, InputError, ModelError, BuildError) as exc:
        print(f"pcckit: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        _silence_stdout()
        return 0
    except OSError as exc:
        if exc.errno not in _OUTPUT_ERRORS:
            print(f"pcckit: error: {exc.strerror or exc}: {exc.filename or ''}".rstrip(": "), file=sys.stderr)
            return 2
        _silence_stdout()  # output to a full device, a closed terminal, ...
        print(f"pcckit: error: cannot write output: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("pcckit: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
