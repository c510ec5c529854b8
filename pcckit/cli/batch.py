"""Batch mode of ik, fk and statics: a JSONL file (or stdin) read as a stream, every line answered
in order, one output line each (blank and bad lines included), and the exit code of the worst
outcome. On the C backend the lines are validated and solved in chunks, by forked worker processes
or a solving thread; the output is the same, byte for byte."""

from __future__ import annotations

import itertools
import json
import os
import sys

import numpy as np
import orjson

from pcckit.model.limits import INPUT_LIMIT
from pcckit.results import EXIT_CODES, InputError, worst_exit
from pcckit.solvers.fk import check_imu_values, imu_disk_gravity, mean_direction, solve_fk
from pcckit.solvers.ik import Target, check_target_values, solve_ik
from pcckit.cli.common import UsageError, c_library, dumps, fmt


BLANK = object()  # a blank batch line: answered with {"line": N, "skipped": "blank line"}


def print_solution(sol, out=None):
    print_record(sol.to_json(), out or sys.stdout)


def print_record(j: dict, out) -> None:
    """The text form of one result (its JSON object)."""
    status = {"solved": "converged", "nearest": "NOT converged (nearest reachable pose)"}.get(j.get("status"), "NOT converged")
    print(f"{j['kind'].upper()} ({j['solver']}): {status} after {j['iterations']} iterations"
          + (f", {j['restarts']} restarts" if j["restarts"] else ""), file=out)
    if j["kind"] == "ik":
        print(f"  position error    {fmt(j['position_error'])} m", file=out)
        if j["orientation_error"] is not None:
            print(f"  orientation error {fmt(j['orientation_error'])} rad", file=out)
    else:
        print(f"  residual          {fmt(j['residual'])}", file=out)
        print(f"  worst tilt error  {fmt(j['orientation_error'])} rad", file=out)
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


def numbers(obj, key, where_required=True):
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


def only_keys(obj, allowed):
    unknown = obj.keys() - allowed
    if unknown:
        raise InputError(f"unknown key {json.dumps(sorted(unknown)[0])} (expected {', '.join(sorted(allowed))})")


def _target_of_line(obj) -> Target:
    """An IK batch line: {"position": [x, y, z], "quaternion": [w, x, y, z] (optional)}."""
    return Target.from_values(*_target_values_of_line(obj))


def _target_values_of_line(obj):
    """The validated (position, quaternion or None) lists of an IK batch line."""
    only_keys(obj, ("position", "quaternion"))
    return check_target_values(numbers(obj, "position"), numbers(obj, "quaternion", False))


def _imu_of_line(model, obj) -> np.ndarray:
    """An FK batch line: {"imu": [[roll, pitch], ...]}, one or more readings of every disk
    (several are fitted jointly); returns the validated (K, 2N) readings."""
    only_keys(obj, ("imu",))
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
        print(dumps(rec), flush=True)
    else:
        print(f"line {no}:")
        print_solution(sol)
    return EXIT_CODES[sol.status]


def _emit_error(args, no, message) -> None:
    print(f"pcckit: error: {args.batch}:{no}: {message}", file=sys.stderr)
    print(dumps({"line": no, "error": message}), flush=True)


def _emit_blank(args, no) -> None:
    if args.json:
        print(dumps({"line": no, "skipped": "blank line"}), flush=True)
    else:
        print(f"line {no}: skipped (blank line)")


def each_line(args, answer) -> int:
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


def run_batch(args, model, kind) -> int:
    """Solve every line (Python backend), one output line per input line, in order."""

    def answer(no, obj):
        if kind == "ik":
            sol = solve_ik(model, _target_of_line(obj), solver=args.solver)
        else:
            sol = solve_fk(model, _imu_of_line(model, obj), solver=args.solver)
        return _emit(args, no, sol)

    return each_line(args, answer)


def answer_kinematics(args, model, kind: str, one) -> int:
    """ik and fk: the batch (``--batch``) on the chosen backend, or the one solve ``one()``,
    printed as JSON or text; the exit code of its outcome."""
    if args.batch:
        return c_batch(args, model, kind) if args.backend == "c" else run_batch(args, model, kind)
    if args.backend == "c":
        c_library(model)  # a build or cache failure is one line before any solve
    sol = one()
    if args.json:
        print(dumps(sol.to_json()))
    else:
        print_solution(sol)
    return EXIT_CODES[sol.status]


def _chunks(iterable, size):
    chunk = []
    for item in iterable:
        chunk.append(item)
        if len(chunk) == size:
            yield chunk
            chunk = []
    if chunk:
        yield chunk


def c_batch(args, model, kind) -> int:
    """Batch mode on the C backend: lines are validated and solved in chunks (one C call per kind
    of target in a chunk), and every line answered in order.

    On Linux with two or more CPUs the chunks are answered by forked worker processes, each chunk
    whole (parse, solve, encode), and written in order as they come back: the encoding is Python,
    so processes, not threads, share it out. Elsewhere a thread solves the next chunk (C, without
    the GIL) while this one encodes. Either way the output is the same, byte for byte."""
    if kind == "ik" and args.solver == "ipopt":
        raise UsageError("--solver ipopt has no C backend (use lm or paper-gd)")
    lib = c_library(model)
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
            lines_out.append(dumps({"line": no, "error": message}))
        else:
            code = worst_exit(code, EXIT_CODES[answer["status"]])
            lines_out.append(dumps(answer) if args.json else _text_of_record(answer))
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
    return dumps({"line": no, "skipped": "blank line"}) if args.json else f"line {no}: skipped (blank line)"


def _text_of_record(rec) -> str:
    import io

    buf = io.StringIO()
    print(f"line {rec['line']}:", file=buf)
    print_record(rec, buf)
    return buf.getvalue().rstrip("\n")
