"""pcckit: kinematics, mechanics and control of tendon-driven continuum robots.

Data flows one way through its sub-packages:

- `pcckit.geometry`: the shared conventions (rotations, quaternions, bending vectors, gravity);
- `pcckit.model`: robot model files, their validation and the shipped models;
- `pcckit.symbolic`: CasADi expressions of the kinematics, residuals, costs and statics;
- `pcckit.codegen`: C generated from them (committed in generated/);
- `pcckit.native`: the build cache and the bindings of the C backend;
- `pcckit.solvers`: FK, IK, statics and the batch API on both backends;
- `pcckit.sim`, `pcckit.calibration`, `pcckit.io`, `pcckit.viz`: simulation and control,
  calibration, recordings, the viewer;
- `pcckit.cli`: the `pcckit` command.

The solver API is importable from here: ``pcckit.solve_ik``, ``pcckit.solve_fk``,
``pcckit.solve_ik_batch``, ``pcckit.solve_fk_batch``, ``pcckit.load_model`` (imported when first used).
"""

_API = {"solve_ik": "pcckit.solvers", "solve_fk": "pcckit.solvers", "solve_ik_batch": "pcckit.solvers",
        "solve_fk_batch": "pcckit.solvers", "BatchResult": "pcckit.solvers", "IKSettings": "pcckit.solvers",
        "Target": "pcckit.solvers", "InputError": "pcckit.solvers", "load_model": "pcckit.model",
        "RobotModel": "pcckit.model"}

__all__ = sorted(_API)


def __getattr__(name):
    if name in _API:
        import importlib

        return getattr(importlib.import_module(_API[name]), name)
    raise AttributeError(f"module 'pcckit' has no attribute {name!r}")
