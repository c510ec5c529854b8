"""What every subcommand shares: the one-line usage error, the argument parser that reads negative
numbers in scientific notation as values, JSON output, the model option, the checks that refuse
an output file before a run (wrong type, unwritable, or one of the command's own inputs), and the
C library of a model."""

from __future__ import annotations

import argparse
import os
import re
from pathlib import Path

import orjson

from pcckit.model import RobotModel, load_model


def dumps(obj) -> str:
    """One JSON object, compact (orjson; NaN and infinities become null)."""
    return orjson.dumps(obj, option=orjson.OPT_SERIALIZE_NUMPY).decode()


class UsageError(Exception):
    """Bad command-line input; reported as one line with exit code 2."""


class Parser(argparse.ArgumentParser):
    # negative numbers in scientific notation ("-1.5e-08", as Python and JSON write them) are values,
    # not options: argparse's own pattern knows only "-1" and "-1.5"
    _NEGATIVE = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-(inf|nan)$", re.IGNORECASE)

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = self._NEGATIVE

    def error(self, message):  # one line, exit 2, no usage dump
        raise UsageError(message)


def add_common(parser) -> None:
    """The --model and --json options most subcommands take."""
    parser.add_argument("--model", metavar="FILE", help="robot model file or shipped model name (default: hku-triple)")
    parser.add_argument("--json", action="store_true", help="print JSON (one object per result)")


def model_of(args) -> RobotModel:
    return load_model(args.model)


def fmt(x) -> str:
    return "n/a" if x is None else f"{x:.3e}"


def write_lines(path: str, lines: list[dict]) -> None:
    """A JSONL file, written whole through a temporary file and a rename."""
    from pcckit.io.atomic import write_atomic

    try:
        write_atomic(path, "".join(orjson.dumps(x).decode() + "\n" for x in lines))
    except OSError as exc:
        raise UsageError(f"cannot write {path}: {exc.strerror or exc}") from None


def check_plot_path(path: str) -> None:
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
    check_output_path(path, "--plot", None)


def _same_file(a, b) -> bool:
    """Whether two paths name one file: the same inode when both exist (hard links, symlinks,
    bind mounts), else the same resolved path."""
    try:
        if os.path.exists(a) and os.path.exists(b):
            return os.path.samefile(a, b)
    except OSError:
        pass
    return os.path.realpath(a) == os.path.realpath(b)


def refuse_clobbering(outputs, inputs) -> None:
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


def model_input(model):
    return ("the model file", model.source if model.source and os.path.exists(model.source) else None)


def check_output_path(path: str, option: str, extensions) -> None:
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


def c_library(model):
    from pcckit.native.clib import BuildError, load

    try:
        return load(model, "double")
    except BuildError as exc:
        raise UsageError(f"C backend: {exc}") from None
