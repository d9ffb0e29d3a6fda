"""The ``robot_model`` parameter: a robot-model YAML's delays and actuator model for a node."""

from __future__ import annotations

from typing import Any

from delay_comp_ros.core.actuators import ActuatorModel
from delay_comp_ros.core.delays import Delays
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.robot_model import RobotModel
from delay_comp_ros.core.systems import System
from delay_comp_ros.nodes.params import config_call


def node_robot_model(
    values: dict[str, Any], system: System
) -> tuple[Delays, ActuatorModel | None, str, System]:
    """(delays, actuators, where from, the model's system): the ``robot_model`` file's when one
    is named (its delays replace ``delays``; its system is ``system`` or, with an icr_offset,
    the skid-steer base), else the ``delays`` parameter, no actuator model and ``system``."""
    path = str(values.get("robot_model") or "")
    if not path:
        delays = config_call(lambda: Delays(tuple(values["delays"]), values["dt"]), "delays")
        return delays, None, "parameter delays", system
    model = config_call(lambda: RobotModel.load(path, system.m), "robot_model")
    if model.system and model.system != system.name:
        config_call(lambda: _refuse(model.system, system.name), "robot_model")
    delays = config_call(lambda: Delays(tuple(model.delays), values["dt"]), "robot_model")
    actuators = model.actuators if model.actuators.active else None
    return delays, actuators, f"robot_model {path}", model.predictor_system(system)


def _refuse(have: str, want: str) -> None:
    raise ConfigError(
        f"robot_model: a model of system {have!r} not accepted for system {want!r}; give a "
        f"model identified on {want!r}"
    )
