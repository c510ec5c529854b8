"""Limits shared by the Python solvers, the model-file parser and the generated C (one source:
codegen writes them into pcc_model.h, the C bindings check them when a library loads)."""

from __future__ import annotations

import re

#: Largest magnitude of any solver or controller input (m, rad, m/s): beyond it inputs are
#: refused (PCC_ERR_INPUT in C, an input error in Python), so squares cannot overflow a float.
INPUT_LIMIT = 1.0e6

#: A model name: letters, digits, '_', '.', '-', at most 64 characters, not '.' or '..'. It names
#: folders (generated/<name>) and appears in generated C.
MODEL_NAME = re.compile(r"[A-Za-z0-9_.-]{1,64}")

#: [plant] bounds that keep a simulation finite: (lowest, highest) accepted value.
PLANT_BOUNDS = {
    "time_step": (1.0e-5, 0.1),   # s
    "substeps": (1, 1000),        # integration steps per control period
}


def valid_model_name(name: str) -> bool:
    return isinstance(name, str) and MODEL_NAME.fullmatch(name) is not None and name not in (".", "..")
