"""pcckit.cli: the `pcckit` command, one module per subcommand.

Each subcommand's module holds its options (``add_arguments``) and its body (``run``); `main`
imports the one module the command line names and builds its options alone, so that a command
imports nothing another one needs. `common` holds what they share, `batch` the JSONL batch mode
of ik, fk and statics."""

from __future__ import annotations

import errno
import os
import sys
from importlib import import_module

from pcckit.cli.common import Parser, UsageError
from pcckit.model import ModelError
from pcckit.results import InputError

#: subcommand -> (its module in pcckit.cli, its one-line help), in the order `pcckit --help` lists them
COMMANDS = {
    "ik": ("ik", "inverse kinematics to a tip pose or position"),
    "fk": ("fk", "forward kinematics from end-disk roll and pitch"),
    "statics": ("statics", "rod statics: the shape under tendon tensions and a tip load"),
    "check-jacobians": ("check_jacobians", "exact Jacobians against finite differences"),
    "generate": ("generate", "generate C for a robot model"),
    "cache": ("cache", "the C build cache: where it is, and clearing it"),
    "simulate": ("simulate", "closed-loop tracking of a scenario on the simulated robot"),
    "collect": ("collect", "hold static poses on the simulated robot and record calibration samples"),
    "view": ("view", "live 3D view in the browser with a 6-DOF target interactor"),
    "calibrate": ("calibrate", "identify the robot's model from recorded static samples (IPOPT)"),
    "estimate": ("estimate", "the shape's iterated EKF over recorded raw IMU samples and encoder lengths"),
    "model": ("model", "robot model files"),
    "ros2": ("ros2", "the kinematics node on a ROS 2 graph, and a simulated robot for it (Python 3.12, pcckit[ros2])"),
}

#: subcommands whose work is over when `main` returns (no recorder process, server or pool left):
#: `run` ends them with os._exit once their output is flushed, skipping the interpreter's teardown
#: of NumPy and CasADi, which takes about a tenth of their start-up (scripts/bench_startup.py)
FAST_EXIT = frozenset(("ik", "fk", "model"))

_OUTPUT_ERRORS = {errno.ENOSPC, errno.EIO, errno.EFBIG, errno.EDQUOT, errno.EBADF}


def build_parser(command: str | None = None) -> Parser:
    """The `pcckit` parser: ``command`` alone with its options when it names a subcommand; every
    subcommand with its options when None (for `pcckit --help` and documentation); every one
    listed, none with options, for anything else (argparse then refuses it, listing them)."""
    p = Parser(prog="pcckit", description="Kinematics and control of tendon-driven continuum robots (PCC).")
    sub = p.add_subparsers(dest="command", parser_class=Parser)
    for name, (module, help_) in COMMANDS.items():
        if command in COMMANDS and name != command:
            continue  # a known subcommand is parsed alone: each parser costs a millisecond or two to make
        sp = sub.add_parser(name, help=help_)
        if command is None or name == command:
            import_module(f"pcckit.cli.{module}").add_arguments(sp)
    return p


def _command_of(argv: list[str]) -> str:
    """The subcommand a command line names: its first word that is not an option ('' if none)."""
    return next((a for a in argv if not a.startswith("-")), "")


def _user_errors() -> tuple[type, ...]:
    """The exceptions reported as one line and exit 2; BuildError only once the C backend (which
    defines it) has been imported, since no other code raises it."""
    types = [UsageError, InputError, ModelError]
    cbuild = sys.modules.get("pcckit.native.cbuild")
    if cbuild is not None:
        types.append(cbuild.BuildError)
    return tuple(types)


def _silence_stdout() -> None:
    """Point fd 1 at /dev/null so the interpreter's final flush cannot fail again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):
        pass


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        parser = build_parser(_command_of(argv))
        args = parser.parse_args(argv)
        if not hasattr(args, "func"):
            parser.print_help()
            return 2
        code = args.func(args)
        sys.stdout.flush()
        return code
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
    except Exception as exc:
        if isinstance(exc, _user_errors()):
            print(f"pcckit: error: {exc}", file=sys.stderr)
            return 2
        raise


def run() -> None:
    """The `pcckit` command (the console script, and ``python -m pcckit.cli``): `main`, then exit."""
    code = main()
    if _command_of(sys.argv[1:]) in FAST_EXIT:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        except (OSError, ValueError):
            pass  # as the interpreter's own exit would: the output is already lost
        else:
            os._exit(code)
    sys.exit(code)


__all__ = ["COMMANDS", "build_parser", "main", "run"]
