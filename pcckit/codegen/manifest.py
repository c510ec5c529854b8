"""What the C backend needs to know of generated C without generating any (no CasADi, no OSQP
imported): the layout of the generated function table the C runtime calls by index, the
manifest every generated folder carries and its check, and where the committed output lives."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from pcckit.model import RobotModel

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
#: the shape's EKF (pcc_est.c), in a file of its own (pcc_estimator_<precision>.c): builds that do
#: not ask for it (PCC_WITH_ESTIMATOR=1) never compile it; its enum pcc_function entries follow
ESTIMATOR_FUNCTIONS = ("estimator_measurement", "estimator_tip")


class GenerateError(RuntimeError):
    """Generation cannot proceed (for example a different CasADi version)."""


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def read_manifest(folder: Path) -> dict | None:
    """A generated folder's manifest, or None when it has none or it is not one of ours."""
    try:
        data = json.loads((Path(folder) / MANIFEST).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or data.get("generator") != "pcckit.codegen" or not isinstance(data.get("files"), dict):
        return None
    return data


#: the parts of a generated folder one build needs: a library of one precision, or the statics
PARTS = ("double", "float", "statics")


def part_of(rel: str) -> str:
    """The part a generated file belongs to ("shared" for the model header and OSQP's sources)."""
    name = rel.split("/")[0]
    if name.startswith("pcc_statics"):
        return "statics"
    for precision in PRECISIONS:
        if name.endswith(f"_{precision}") or name.endswith(f"_{precision}.c") or name.endswith(f"_{precision}.h"):
            return precision
    return "shared"


def part_files(data: dict, part: str | None = None) -> dict:
    """{relative path: sha256} of a manifest's files that ``part`` needs (all of them when None)."""
    files = data["files"]
    if part is None:
        return dict(files)
    if part not in PARTS:
        raise ValueError(f"part must be one of {PARTS}, got {part!r}")
    return {rel: digest for rel, digest in files.items() if part_of(rel) in (part, "shared")}


def verify(folder: Path, model: RobotModel | None = None, part: str | None = None) -> bool:
    """True when ``folder`` holds a complete generated output (of ``model``, when given) whose
    files (those ``part`` needs, when given: a build reads no others) all match their manifest
    checksums."""
    data = read_manifest(folder)
    if data is None or (model is not None and data.get("model_sha256") != model.content_sha256):
        return False
    try:
        return all(_sha256(inside(folder, rel)) == digest for rel, digest in part_files(data, part).items())
    except (OSError, GenerateError):
        return False


def inside(root: Path, rel: str) -> Path:
    """``root / rel``, refusing any path that would leave ``root``."""
    root = Path(root).resolve()
    path = (root / rel).resolve()
    if path == root or root not in path.parents:
        raise GenerateError(f"refusing path {rel!r}: it leaves {root}")
    return path


def default_output_dir(model: RobotModel) -> Path:
    """generated/<model name>: beside the pcckit package in a source tree, inside it
    (pcckit/generated) in an installed wheel."""
    package = Path(__file__).resolve().parent.parent
    installed = package / "generated"
    return (installed if installed.is_dir() else package.parent / "generated") / model.name
