"""Generate C for one robot model: the CasADi functions the C solvers call, in double and float,
plus a header with the model's dimensions and constants.

Output (for ``--out DIR``)::

    DIR/pcc_functions_double.c/.h   CasADi functions, casadi_real = double
    DIR/pcc_functions_float.c/.h    the same in single precision (float maths and literals only)
    DIR/pcc_lanes_double.c/.h       the batch IK's normal equations on PCC_LANES targets at once
    DIR/pcc_lanes_float.c/.h        (codegen.lanes), both precisions
    DIR/pcc_model.h                 dimensions, lengths, tendon layout, bounds, restart table
    DIR/qp/, qp_double/, qp_float/  the controller's QP as OSQP embedded code (codegen.qp)
    DIR/pcc_statics*.{c,h}          rod statics, double only, for models with [mechanics] (codegen.statics)
    DIR/pcckit-manifest.json        every file written, with its sha256

Generation is deterministic: the same model and CasADi version give identical bytes. A folder is
written only when it is empty or holds an earlier output (its manifest); regenerating replaces
the files of the earlier manifest and removes those no longer generated, never any other file.
"""

from __future__ import annotations

import filecmp
import hashlib
import json
import os
import re
import tempfile
from pathlib import Path

import casadi as ca

from pcckit.symbolic import RobotModel, model_functions
from pcckit.symbolic.control import QP_PARAMS, qp_functions, qp_parameters
from pcckit.symbolic.functions import (ORIENTATION_WEIGHT, OPTIONS, RANK_LEAD, RANK_ORDER, ik_start_features,
                                       ik_start_table)
from pcckit.symbolic.limits import INPUT_LIMIT
from pcckit.symbolic.lm_constants import C_CONSTANTS as LM_C_CONSTANTS
from pcckit.symbolic.paper_constants import C_CONSTANTS as PAPER_C_CONSTANTS

from .cstrings import c_string
from .lanes import lane_sources
from .qp import OSQP_VERSION, generate_qp
from .statics import generate_statics

MANIFEST = "pcckit-manifest.json"

CASADI_VERSION = "3.8.2"  # the version generated/ was made with; generate refuses any other
PREFIX = "pccgen_"
PRECISIONS = ("double", "float")

# functions the C runtime calls, in this order
C_FUNCTIONS = (
    "fk_residual",
    "fk_section_paper",
    "ik_pose_residual",
    "ik_position_residual",
    "ik_paper",
    "tip_pose",
    "imu_gravity",
    "tendon_lengths",
    "section_rotation",
    "ik_pose_normal",
    "imu_attitude",
    "qp_data",
    "qp_dense",
    "ik_pose_accel",
)

_FLOAT_FUNCS = ("sin", "cos", "tan", "asin", "acos", "atan", "atan2", "sqrt", "fabs", "fmin", "fmax",
                "floor", "ceil", "exp", "log", "pow", "tanh", "sinh", "cosh", "fmod", "copysign", "erf")
_REAL_LITERAL = re.compile(r"(?<![\w.])(\d+\.\d*(?:[eE][-+]?\d+)?|\d+[eE][-+]?\d+)(?![\w.])")
_FUNC_CALL = re.compile(r"(?<![\w.])(" + "|".join(_FLOAT_FUNCS) + r")\(")


class GenerateError(RuntimeError):
    """Generation cannot proceed (for example a different CasADi version)."""


def _section_rotation() -> ca.Function:
    from pcckit.symbolic import kinematics as kin

    u = ca.SX.sym("u", 2)
    return ca.Function("section_rotation", [u], [kin.section_rotation(u)], ["u"], ["R"], OPTIONS)


def c_functions(model: RobotModel) -> list[ca.Function]:
    """The functions to export, renamed with the C prefix and with dense outputs."""
    fns = model_functions(model)
    out = []
    for name in C_FUNCTIONS:
        if name == "section_rotation":
            f = _section_rotation()
        elif name in ("qp_data", "qp_dense"):
            f = getattr(qp_functions(model), name)
        else:
            f = getattr(fns, name)
        args = f.sx_in()
        res = [ca.densify(r) for r in f.call(args)]
        out.append(ca.Function(PREFIX + name, args, res, f.name_in(), f.name_out(), OPTIONS))
    return out


_DEFINITION = re.compile(r"^((?:static |CASADI_SYMBOL_EXPORT )?[\w ]+\*? ?\w+\(([^()]*)\)) \{$", re.M)


def mark_parameters_used(code: str) -> str:
    """Add (void)param; to every function definition so -Wextra -Werror accepts unused ones."""

    def fix(m):
        names = []
        for param in m.group(2).split(","):
            param = param.strip()
            if param and param != "void":
                names.append(re.findall(r"\w+", param)[-1])
        if not names:
            return m.group(0)
        return m.group(0) + "\n  " + " ".join(f"(void){n};" for n in names)

    return _DEFINITION.sub(fix, code)


def to_single_precision(code: str) -> str:
    """Map double maths to float: f-suffixed literals and the float versions of libm calls."""
    code = _REAL_LITERAL.sub(lambda m: m.group(1) + "f", code)
    return _FUNC_CALL.sub(lambda m: m.group(1) + "f(", code)


def _fmt(x: float, precision: str) -> str:
    s = repr(float(x))
    if "e" not in s and "." not in s:
        s += ".0"
    return s + ("f" if precision == "float" else "")


def _array(values) -> str:
    """A brace list of PCC_R(literal): the runtime makes each a float or double literal."""
    return "{" + ", ".join(f"PCC_R({_fmt(v, 'double')})" for v in values) + "}"


def model_header(model: RobotModel, functions: list[ca.Function], qp=None) -> str:
    """pcc_model.h: the model's constants for the C runtime (both precisions)."""
    n = model.n_sections
    starts = ik_start_table(model)
    start_features = ik_start_features(model, starts)
    sz = {k: max(getattr(f, k)() for f in functions) for k in ("sz_arg", "sz_res", "sz_iw", "sz_w")}
    tendon_section = [i for i, s in enumerate(model.sections) for _ in s.tendon_angles_deg]
    tendon_angles = [a for s in model.sections for a in s.tendon_angles]
    lines = [
        "/* Generated by pcckit.codegen from a robot model; do not edit. */",
        f"/* model {c_string(model.name)}, CasADi {c_string(ca.__version__)} */",
        "#ifndef PCC_MODEL_H",
        "#define PCC_MODEL_H",
        "",
        f"#define PCC_MODEL_NAME {c_string(model.name)}",
        f"#define PCC_MODEL_SHA256 {c_string(model.content_sha256)} /* RobotModel.content_sha256 */",
        f"#define PCC_CASADI_VERSION {c_string(ca.__version__)}",
        f"#define PCC_N_SECTIONS {n}",
        f"#define PCC_NU {2 * n}            /* configuration size: bending vectors */",
        f"#define PCC_N_TENDONS {model.n_tendons}",
        f"#define PCC_N_STARTS {len(starts)}       /* rows of the IK start table (pcckit.symbolic.functions) */",
        f"#define PCC_SZ_ARG {sz['sz_arg']}",
        f"#define PCC_SZ_RES {sz['sz_res']}",
        f"#define PCC_SZ_IW {max(sz['sz_iw'], 1)}",
        f"#define PCC_SZ_W {max(sz['sz_w'], 1)}",
        "",
        "/* PCC_R(x) is defined by pcckit.h as x (double) or x##f (float) */",
        f"#define PCC_ORIENTATION_WEIGHT PCC_R({_fmt(ORIENTATION_WEIGHT, 'double')}) /* of R in the IK residual */",
        f"#define PCC_INPUT_LIMIT PCC_R({_fmt(INPUT_LIMIT, 'double')}) /* pcckit.symbolic.limits.INPUT_LIMIT */",
        "/* Levenberg-Marquardt constants (pcckit.symbolic.lm_constants) */",
        *[f"#define {name} {int(v)}" if is_int else f"#define {name} PCC_R({_fmt(v, 'double')})"
          for name, v, is_int in LM_C_CONSTANTS],
        "/* the paper's Algorithm 2 as its authors ran it (pcckit.symbolic.paper_constants) */",
        *[f"#define {name} PCC_R({_fmt(v, 'double')})" for name, v, _ in PAPER_C_CONSTANTS],
        f"#define PCC_TOTAL_LENGTH PCC_R({_fmt(model.total_length, 'double')})",
        f"#define PCC_SECTION_LENGTHS {_array([s.length for s in model.sections])}",
        f"#define PCC_MAX_BENDING {_array(model.max_bending)}",
        f"#define PCC_PITCH_RADII {_array([s.pitch_radius for s in model.sections])}",
        f"#define PCC_TENDON_SECTION {{{', '.join(str(i) for i in tendon_section)}}}",
        f"#define PCC_TENDON_ANGLES {_array(tendon_angles)}",
        "/* each IMU's mounting on its end disk, M = Rz(yaw) Ry(pitch) Rx(roll) row-major: g_disk = M g_imu */",
        f"#define PCC_IMU_MOUNTED {int(model.has_imu_mounting)}",
        f"#define PCC_IMU_MOUNTING {_array([x for m in model.imu_mountings for x in m])}",
        "/* the unit vector against gravity in the base frame (RobotModel.up): what a resting accelerometer senses */",
        f"#define PCC_UP {_array(model.up)}",
        "#define PCC_STARTS { \\",
    ]
    lines += [f"  {_array(row)}, \\" for row in starts]
    lead, rest = RANK_ORDER[:RANK_LEAD], RANK_ORDER[RANK_LEAD:]
    lines += ["}", "/* their tip poses' features p / L (3), vec(R) / sqrt(2) (9, column-major) in the ranking's order",
              " * (pcckit.symbolic.functions.RANK_ORDER): the first six, one row per feature (summed for every",
              " * start), */", f"#define PCC_RANK_ORDER {{{', '.join(map(str, RANK_ORDER))}}}",
              f"#define PCC_RANK_LEAD {RANK_LEAD}", "#define PCC_START_LEAD { \\"]
    lines += [f"  {_array(row)}, \\" for row in start_features[:, list(lead)].T]
    lines += ["}", "/* and the other six, one row per start (summed for the candidates only) */",
              "#define PCC_START_REST { \\"]
    lines += [f"  {_array(row)}, \\" for row in start_features[:, list(rest)]]
    lines += ["}", ""]
    c = model.control
    lines += ["/* controller defaults from the model file's [control] and [plant] tables */"]
    for key in ("attitude_gain", "rate_gain", "rate_integral_gain", "motor_gain", "motor_integral_gain",
                "motor_derivative_gain"):
        lines.append(f"#define PCC_CONTROL_{key.upper()} PCC_R({_fmt(getattr(c, key), 'double')})")
    lines.append(f"#define PCC_CONTROL_DT PCC_R({_fmt(model.plant.time_step, 'double')})")
    lines.append(f"#define PCC_CONTROL_MOTOR_MAX_VELOCITY PCC_R({_fmt(model.plant.motor_max_velocity, 'double')})")
    if qp is not None:
        lines += [
            "/* the velocity-level QP (pcckit.symbolic.control; OSQP workspace in qp_<precision>/) */",
            f"#define PCC_QP_N {qp.n}",
            f"#define PCC_QP_M {qp.m}",
            f"#define PCC_QP_P_NNZ {qp.P.nnz()}",
            f"#define PCC_QP_A_NNZ {qp.A.nnz()}",
            f"#define PCC_QP_N_PARAMS {len(QP_PARAMS)}",
            f"#define PCC_QP_PARAM_V_MAX {QP_PARAMS.index('v_max')}",
            f"#define PCC_QP_PARAMS {_array(qp_parameters(model))} /* {', '.join(QP_PARAMS)} */",
        ]
    lines += ["", "#endif /* PCC_MODEL_H */", ""]
    return "\n".join(lines)


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def write_casadi_sources(model: RobotModel, functions, name: str, precision: str, out: Path) -> list[Path]:
    """``functions`` as CasADi C in ``precision``: out/name.c and out/name.h, parameters marked used
    and, in float, single-precision maths only; returns the two files."""
    written = []
    with tempfile.TemporaryDirectory() as tmp:
        opts = {"with_header": True, "casadi_real": precision, "casadi_int": "int", "verbose": False}
        cg = ca.CodeGenerator(name, opts)
        for f in functions:
            cg.add(f)
        cg.generate(tmp + "/")
        for ext in (".c", ".h"):
            code = Path(tmp, name + ext).read_text()
            if ext == ".c":
                code = mark_parameters_used(code)
            if precision == "float":
                code = to_single_precision(code)
            header = f"/* Generated by pcckit.codegen for model {c_string(model.name)}; do not edit. */\n"
            target = out / (name + ext)
            target.write_text(header + code)
            written.append(target)
    return written


def _write_sources(model: RobotModel, out: Path, precisions) -> list[Path]:
    """Write every generated file into the fresh folder ``out``; returns them."""
    functions = c_functions(model)
    written = []
    for precision in precisions:
        written += write_casadi_sources(model, functions, f"pcc_functions_{precision}", precision, out)
        code, header = lane_sources(model, dict(zip(C_FUNCTIONS, functions)), precision)
        for text, ext in ((code, ".c"), (header, ".h")):
            target = out / f"pcc_lanes_{precision}{ext}"
            target.write_text(text)
            written.append(target)
    target = out / "pcc_model.h"
    target.write_text(model_header(model, functions, qp_functions(model)))
    written.append(target)
    written += generate_qp(model, out, precisions)
    if model.has_mechanics:
        written += generate_statics(model, out)
    return written


def manifest_of(model: RobotModel, root: Path, files) -> dict:
    """The manifest of a generated folder: model, versions and every file's sha256."""
    return {
        "generator": "pcckit.codegen",
        "model": model.name,
        "model_sha256": model.content_sha256,
        "casadi": ca.__version__,
        "osqp": OSQP_VERSION,
        "files": {f.relative_to(root).as_posix(): _sha256(f) for f in sorted(files)},
    }


def read_manifest(folder: Path) -> dict | None:
    """A generated folder's manifest, or None when it has none or it is not one of ours."""
    try:
        data = json.loads((Path(folder) / MANIFEST).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or data.get("generator") != "pcckit.codegen" or not isinstance(data.get("files"), dict):
        return None
    return data


def verify(folder: Path, model: RobotModel | None = None) -> bool:
    """True when ``folder`` holds a complete generated output (of ``model``, when given) whose
    files all match their manifest checksums."""
    data = read_manifest(folder)
    if data is None or (model is not None and data.get("model_sha256") != model.content_sha256):
        return False
    try:
        return all(_sha256(inside(folder, rel)) == digest for rel, digest in data["files"].items())
    except (OSError, GenerateError):
        return False


def inside(root: Path, rel: str) -> Path:
    """``root / rel``, refusing any path that would leave ``root``."""
    root = Path(root).resolve()
    path = (root / rel).resolve()
    if path == root or root not in path.parents:
        raise GenerateError(f"refusing path {rel!r}: it leaves {root}")
    return path


def generate(model: RobotModel, out: Path, precisions=PRECISIONS, force: bool = False) -> list[Path]:
    """Write the C sources for ``model`` into ``out``; returns the files written.

    ``out`` must be missing, empty, or an earlier output of ``generate`` (it has a manifest);
    ``force`` allows any other folder, whose own files are kept unless a generated one has
    the same name. Files of the earlier manifest that are no longer generated are removed.
    """
    if ca.__version__ != CASADI_VERSION:
        raise GenerateError(
            f"CasADi {ca.__version__} is installed but generated code is pinned to {CASADI_VERSION}: "
            f"pip install casadi=={CASADI_VERSION}"
        )
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise GenerateError(f"{out}: exists and is not a folder")
    previous = read_manifest(out) if out.is_dir() else None
    if out.is_dir() and previous is None and any(out.iterdir()) and not force:
        raise GenerateError(f"{out}: folder is not empty and holds no earlier 'pcckit generate' output "
                            f"({MANIFEST}); choose another --out or pass --force")
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out, prefix=".pcckit-generate-") as tmp:
        tmp = Path(tmp)
        files = _write_sources(model, tmp, precisions)
        manifest = manifest_of(model, tmp, files)
        written = []
        for rel in manifest["files"]:
            target = inside(out, rel)
            target.parent.mkdir(parents=True, exist_ok=True)
            os.replace(tmp / rel, target)
            written.append(target)
    for rel in sorted((previous or {}).get("files", {})):
        if rel not in manifest["files"]:
            try:
                stale = inside(out, rel)
            except GenerateError:
                continue
            if stale.is_file():
                stale.unlink()
                _remove_empty_parents(stale.parent, out)
    target = out / MANIFEST
    tmp_manifest = out / f".{MANIFEST}.{os.getpid()}.tmp"
    tmp_manifest.write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n")
    os.replace(tmp_manifest, target)  # written last: the folder is complete once it names it
    return written + [target]


def _remove_empty_parents(folder: Path, root: Path) -> None:
    root = Path(root).resolve()
    folder = folder.resolve()
    while folder != root and root in folder.parents:
        try:
            folder.rmdir()
        except OSError:
            return
        folder = folder.parent


def check(model: RobotModel, committed: Path) -> list[str]:
    """Regenerate into a temporary folder; names of files that differ from ``committed``."""
    with tempfile.TemporaryDirectory() as tmp:
        files = generate(model, Path(tmp) / "out")
        differ = []
        for f in files:
            other = Path(committed) / f.relative_to(Path(tmp) / "out")
            if not other.exists() or not filecmp.cmp(f, other, shallow=False):
                differ.append(str(other))
        return differ


def default_output_dir(model: RobotModel) -> Path:
    """generated/<model name> in the source tree."""
    return Path(__file__).resolve().parent.parent / "generated" / model.name

