"""pcckit.model: robot model files: the TOML format, its validation and limits, the shipped models
(`models/*.toml`), and `RobotModel`, the immutable description every other package reads."""

from pcckit.model.robot import (DEFAULT_MODEL, ControlParams, MechanicsParams, ModelError, PlantParams, RobotModel,
                                Section, TrackerParams, load_model, parse_model, shipped_model_path, shipped_models)

__all__ = ["ControlParams", "DEFAULT_MODEL", "MechanicsParams", "ModelError", "PlantParams", "RobotModel", "Section",
           "TrackerParams", "load_model", "parse_model", "shipped_model_path", "shipped_models"]
