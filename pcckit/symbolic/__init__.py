"""pcckit.symbolic: CasADi expressions of a model: PCC kinematics and the IMU model (eqs. (1)-(10)),
the FK and IK residuals and costs with their exact Jacobians (`functions`), the rod statics
(`mechanics`), the QP controller's pieces (`control`), and the constants the generated C shares."""

__all__ = ["ModelFunctions", "model_functions"]


def __getattr__(name):  # CasADi is imported when a function set is first asked for, not with a constant
    if name in __all__:
        from pcckit.symbolic import functions

        return getattr(functions, name)
    raise AttributeError(f"module 'pcckit.symbolic' has no attribute {name!r}")
