"""pcckit.symbolic: CasADi expressions of a model: PCC kinematics and the IMU model (eqs. (1)-(10)),
the FK and IK residuals and costs with their exact Jacobians (`functions`), the rod statics
(`mechanics`), the QP controller's pieces (`control`), and the constants the generated C shares."""

from pcckit.symbolic.functions import ModelFunctions, model_functions

__all__ = ["ModelFunctions", "model_functions"]
