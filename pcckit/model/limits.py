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


#: [mechanics] bounds (lowest, highest) within which the rod statics stay finite in double precision:
#: from a soft elastomer to above any metal, a 10 um fibre to a 10 cm tube, and masses of a robot's
#: size. Beyond them a model file is refused with the key named; within them every statics input
#: gets an answer (solved, unstable or failed), never an error.
MECHANICS_BOUNDS = {
    "youngs_modulus": (1.0e3, 1.0e13),    # Pa
    "backbone_radius": (1.0e-5, 0.1),     # m
    "disk_mass": (0.0, 10.0),             # kg
    "backbone_density": (0.0, 1.0e5),     # kg/m^3
    "tip_mass": (0.0, 100.0),             # kg
}


#: model size limits, enforced when a model file loads: beyond them code generation and the solvers'
#: cost grows past what a command should take without warning (a section's tendons also set the
#: generated tendon maps and the QP's size)
MAX_SECTIONS = 8
MAX_TENDONS_PER_SECTION = 8
#: [[sections]] bounds (lowest, highest): a section from 1 mm to 10 m long, tendons from 0.1 mm to 1 m
#: off the backbone
SECTION_BOUNDS = {
    "length": (1.0e-3, 10.0),        # m
    "pitch_radius": (1.0e-4, 1.0),   # m
}


def valid_model_name(name: str) -> bool:
    return isinstance(name, str) and MODEL_NAME.fullmatch(name) is not None and name not in (".", "..")
