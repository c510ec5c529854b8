"""pcckit.symbolic: robot model files and CasADi expressions of PCC kinematics, residuals and costs."""

from .functions import ModelFunctions, model_functions
from .model import (DEFAULT_MODEL, ControlParams, MechanicsParams, ModelError, PlantParams, RobotModel, Section,
                    load_model, parse_model, shipped_models)

__all__ = [
    "ControlParams",
    "DEFAULT_MODEL",
    "ModelError",
    "ModelFunctions",
    "MechanicsParams",
    "PlantParams",
    "RobotModel",
    "Section",
    "load_model",
    "model_functions",
    "parse_model",
    "shipped_models",
]
