"""Parameter tables of the nodes: declaration, descriptors and validation of live changes."""

from __future__ import annotations

import array
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, replace
from typing import Any, TypeVar

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter

from delay_comp_ros.conventions import BASE_FRAME, CMD_FIELDS, ODOM_FRAME
from delay_comp_ros.core import defaults
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.registry import SYSTEMS, make_system
from delay_comp_ros.core.systems import System
from delay_comp_ros.nodes.validation import type_hint

T = TypeVar("T")

#: the values a parameter of the nodes takes
Value = bool | int | float | str | list[bool] | list[int] | list[float] | list[str]


class NodeConfigError(ConfigError):
    """A parameter is invalid: the message names it and says what is accepted."""


@dataclass(frozen=True, slots=True)
class Param:
    """One parameter: its default (whose type is the parameter's type), text and limits.

    ``size``: a list parameter must hold that many finite numbers. ``read_only`` parameters are
    set at start-up only; the others are checked by :func:`check` when set live.
    """

    name: str
    default: Value
    description: str
    float_range: tuple[float, float] | None = None
    int_range: tuple[int, int] | None = None
    choices: tuple[str, ...] = ()
    read_only: bool = True
    size: int | None = None

    def descriptor(self) -> ParameterDescriptor:
        """The ParameterDescriptor of the parameter."""
        text = self.description if self.size is None else f"{self.description} ({self.size} values)"
        return describe(
            text,
            read_only=self.read_only,
            float_range=self.float_range,
            int_range=self.int_range,
            choices=self.choices or None,
        )

    def live(self, description: str | None = None) -> Param:
        """The same parameter, settable while the node runs."""
        return replace(self, read_only=False, description=description or self.description)

    def text(self, description: str) -> Param:
        """The same parameter with another description."""
        return replace(self, description=description)


#: a node's parameters, in declaration order
Table = Sequence[Param]

# -- entries shared by the nodes' tables -------------------------------------------------------
SYSTEM_PARAM = Param(
    "system", "unicycle", "plant model: " + ", ".join(SYSTEMS) + ", or module:Class"
)
DT_PARAM = Param("dt", defaults.DT, "step length, s", float_range=(1e-6, 1.0))
USE_STAMPED_PARAM = Param("use_stamped_cmd", False, "cmd_vel is TwistStamped")
ODOM_FRAME_PARAM = Param("odom_frame", ODOM_FRAME, "odometry frame")
BASE_FRAME_PARAM = Param("base_frame", BASE_FRAME, "robot frame")
SUMMARY_FILE_PARAM = Param(
    "summary_file", "", "JSON file the node writes its state to (empty: none)"
)
DIAGNOSTICS_PERIOD_PARAM = Param(
    "diagnostics_period",
    1.0,
    "wall seconds between /diagnostics messages",
    float_range=(0.01, 3600.0),
)
STARTUP_TIMEOUT_PARAM = Param(
    "startup_timeout", 30.0, "wall seconds to wait for them", float_range=(0.0, 3600.0)
)


def delays_param(system: System) -> Param:
    """``delays``: the input delays, by default the system's."""
    return Param(
        "delays", list(system.default_delays), "input delays D_i, s (sorted; any positive)"
    )


#: ``robot_model``: a robot-model YAML whose delays and actuators replace ``delays``
ROBOT_MODEL_PARAM = Param(
    "robot_model",
    "",
    "robot-model YAML (delays, actuators; identify --robot-model-out); empty: the delays "
    "parameter and no actuator model",
)


def initial_history_param(system: System, description: str) -> Param:
    """``initial_history``: the m commands taken as applied before the first one."""
    return Param("initial_history", [0.0] * system.m, description, size=system.m)


# -- declaration -------------------------------------------------------------------------------
def declare_all(node: Node, table: Iterable[Param]) -> dict[str, Any]:
    """Declare every parameter of the table; their values by name. A bad override (wrong type,
    out of range, not a choice, wrong size) raises NodeConfigError naming it."""
    values: dict[str, Any] = {}
    for param in table:
        value = declare(node, param.name, param.default, param.descriptor())
        if param.size is not None and (reason := _size_reason(param, value)):
            raise NodeConfigError(reason)
        values[param.name] = _plain(value)
    return values


def describe(
    text: str,
    *,
    read_only: bool = False,
    float_range: tuple[float, float] | None = None,
    int_range: tuple[int, int] | None = None,
    choices: Sequence[str] | None = None,
) -> ParameterDescriptor:
    """A ParameterDescriptor with description, optional range and the accepted choices."""
    if choices:
        text = f"{text} (one of: {', '.join(choices)})"
    descriptor = ParameterDescriptor(description=text, read_only=read_only)
    if choices:
        descriptor.additional_constraints = "one of: " + ", ".join(choices)
    if float_range is not None:
        lo, hi = float_range
        descriptor.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi)]
    if int_range is not None:
        lo_i, hi_i = int_range
        descriptor.integer_range = [IntegerRange(from_value=lo_i, to_value=hi_i, step=1)]
    return descriptor


def _accepted(default: Any, descriptor: ParameterDescriptor) -> str:
    if descriptor.floating_point_range:
        r = descriptor.floating_point_range[0]
        return f"a number in [{r.from_value:g}, {r.to_value:g}]"
    if descriptor.integer_range:
        r = descriptor.integer_range[0]
        return f"an integer in [{r.from_value}, {r.to_value}]"
    if descriptor.additional_constraints:
        return str(descriptor.additional_constraints)
    kinds = {
        bool: "true or false",
        int: "an integer",
        float: "a floating-point number (1.0, not 1)",
        str: "a string",
    }
    if isinstance(default, list):
        item = type(default[0]) if default else float
        return f"a list of {kinds.get(item, 'values')} values"
    return kinds.get(type(default), "a value of the default's type")


def declare(node: Node, name: str, default: Any, descriptor: ParameterDescriptor) -> Any:
    """Declare a parameter and return its value; a bad override raises NodeConfigError."""
    try:
        value = node.declare_parameter(name, default, descriptor).value
    except ParameterException as err:
        given = _override_text(node, name)
        override = getattr(node, "_parameter_overrides", {}).get(name)
        hint = type_hint(override.value, default) if override is not None else ""
        raise NodeConfigError(
            f"parameter '{name}': {given} not accepted; expected "
            f"{_accepted(default, descriptor)}{hint}"
        ) from err
    choices = _choices(descriptor)
    if choices and value not in choices:
        raise NodeConfigError(
            f"parameter '{name}': {value!r} not accepted; expected one of: {', '.join(choices)}"
        )
    return value


def _choices(descriptor: ParameterDescriptor) -> list[str]:
    prefix = "one of: "
    text = str(descriptor.additional_constraints)
    return text[len(prefix) :].split(", ") if text.startswith(prefix) else []


def _override_text(node: Node, name: str) -> str:
    override = getattr(node, "_parameter_overrides", {}).get(name)
    return repr(override.value) if override is not None else "the value"


def _plain(value: Any) -> Any:
    """A parameter value with array.array (rclpy's numeric lists) as a list."""
    return list(value) if isinstance(value, array.array | tuple) else value


def _size_reason(param: Param, value: Any) -> str | None:
    items = list(value)
    finite = all(
        isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in items
    )
    if len(items) != param.size or not finite:
        return (
            f"parameter '{param.name}': {items} not accepted; expected {param.size} finite numbers"
        )
    return None


# -- live changes ------------------------------------------------------------------------------
def check(table: Iterable[Param], values: dict[str, Any]) -> str | None:
    """The one-line reason a live change of the table's parameters is not accepted, else None
    (names the table does not hold are left to the caller)."""
    params = {p.name: p for p in table}
    for name, value in values.items():
        param = params.get(name)
        if param is not None and (reason := _reason(param, _plain(value))):
            return reason
    return None


def _reason(param: Param, value: Any) -> str | None:
    where = f"parameter '{param.name}': {value!r} not accepted"
    if param.read_only:
        return f"{where}; it is read-only: give it at start-up (-p {param.name}:=...)"
    if not _same_type(param.default, value):
        accepted = _accepted(param.default, param.descriptor())
        return f"{where}; expected {accepted}{type_hint(value, param.default)}"
    if param.float_range is not None:
        return check_range(param.name, float(value), *param.float_range)
    if param.int_range is not None:
        lo, hi = param.int_range
        if not lo <= value <= hi:
            return f"{where}; expected an integer in [{lo}, {hi}]"
    if param.choices and value not in param.choices:
        return f"{where}; expected one of: {', '.join(param.choices)}"
    if param.size is not None:
        return _size_reason(param, value)
    return None


def _same_type(default: Any, value: Any) -> bool:
    if isinstance(default, list):
        if not isinstance(value, list):
            return False
        kind = type(default[0]) if default else None
        return kind is None or all(_same_type(kind(), v) for v in value)
    return type(value) is type(default)


def on_change(
    node: Node,
    table: Iterable[Param],
    apply: Callable[[dict[str, Any]], None],
    validate: Callable[[dict[str, Any]], str | None] | None = None,
) -> None:
    """Register the set-parameters callbacks of a node: a live change is checked against the
    table, then by ``validate`` (a reason refuses it), and once set ``apply`` receives the new
    values by name. Call it after the parameters are declared."""
    table = tuple(table)

    def on_set(params: list[Parameter]) -> SetParametersResult:
        values = parameter_values(params)
        reason = check(table, values)
        if reason is None and validate is not None:
            reason = validate(values)
        return set_result(reason)

    def post_set(params: list[Parameter]) -> None:
        apply(parameter_values(params))

    node.add_on_set_parameters_callback(on_set)
    node.add_post_set_parameters_callback(post_set)


def parameter_values(params: Iterable[Parameter]) -> dict[str, Any]:
    """Name -> value of a list of rclpy Parameters (numeric lists as lists)."""
    return {p.name: _plain(p.value) for p in params}


# -- checks shared by the nodes ----------------------------------------------------------------
def declare_system(node: Node) -> System:
    """Declare ``system`` and build it; refused (NodeConfigError) unless the nodes carry it."""
    name = str(declare_all(node, (SYSTEM_PARAM,))["system"])
    return check_system(config_call(lambda: make_system(name), "system"))


def check_system(system: System) -> System:
    """The system, if the nodes can carry it: n = 3, since the odometry message carries the
    state as (x, y, yaw), and at most one input per Twist field."""
    if system.n != 3 or system.m > len(CMD_FIELDS):
        raise NodeConfigError(
            f"parameter 'system': {system.name!r} (n = {system.n}, m = {system.m}) not accepted; "
            f"give a system with n = 3 (the odometry message carries the state x, y, yaw) and "
            f"m <= {len(CMD_FIELDS)} (one Twist field per input)"
        )
    return system


def config_call(build: Callable[[], T], name: str) -> T:
    """Run a core constructor; its ConfigError becomes a NodeConfigError naming the parameter."""
    try:
        return build()
    except NodeConfigError:
        raise
    except ConfigError as err:
        text = str(err).removeprefix(f"{name}: ")
        raise NodeConfigError(f"parameter '{name}': {text}") from None


def check_range(name: str, value: float, lo: float, hi: float) -> str | None:
    """A one-line reason when value is outside [lo, hi] or not finite, else None."""
    if not math.isfinite(value) or not lo <= value <= hi:
        return f"parameter '{name}': {value!r} not accepted; expected a number in [{lo:g}, {hi:g}]"
    return None


def set_result(reason: str | None) -> SetParametersResult:
    """SetParametersResult accepting (reason None) or rejecting with the reason."""
    return SetParametersResult(successful=reason is None, reason=reason or "")
