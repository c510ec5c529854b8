"""pcckit.runtime: solvers, command line and bindings.

The public solver API: ``solve_ik(model, target, ..., backend="python"|"c")`` and
``solve_fk(model, imu, ..., backend=...)``, thread-safe on both backends, and their numpy batch
forms ``solve_ik_batch`` / ``solve_fk_batch`` (pcckit.runtime.batch).
"""

from .batch import BatchResult, solve_fk_batch, solve_ik_batch
from .fk import InputError, solve_fk
from .ik import IKSettings, Target, solve_ik

__all__ = ["BatchResult", "IKSettings", "InputError", "Target", "solve_fk", "solve_fk_batch", "solve_ik",
           "solve_ik_batch"]
