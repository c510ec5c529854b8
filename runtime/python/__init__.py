"""pcckit.runtime: solvers, command line and bindings.

The public solver API: ``solve_ik(model, target, ..., backend="python"|"c")`` and
``solve_fk(model, imu, ..., backend=...)``, thread-safe on both backends.
"""

from .fk import InputError, solve_fk
from .ik import IKSettings, Target, solve_ik

__all__ = ["IKSettings", "InputError", "Target", "solve_fk", "solve_ik"]
