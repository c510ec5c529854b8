"""pcckit.solvers: FK, IK, Levenberg-Marquardt, rod statics and the batch API, on both backends.

The public solver API: ``solve_ik(model, target, ..., backend="python"|"c")`` and
``solve_fk(model, imu, ..., backend=...)``, thread-safe on both backends, and their numpy batch
forms ``solve_ik_batch`` / ``solve_fk_batch`` (pcckit.solvers.batch).
"""

from pcckit.results import BatchResult
from pcckit.solvers.batch import solve_fk_batch, solve_ik_batch
from pcckit.results import InputError
from pcckit.solvers.fk import solve_fk
from pcckit.solvers.ik import IKSettings, Target, solve_ik

__all__ = ["BatchResult", "IKSettings", "InputError", "Target", "solve_fk", "solve_fk_batch", "solve_ik",
           "solve_ik_batch"]
