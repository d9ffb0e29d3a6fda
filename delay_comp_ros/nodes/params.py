"""Parameter declaration and validation shared by the nodes."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.exceptions import ParameterException
from rclpy.node import Node

from delay_comp_ros.conventions import CMD_FIELDS
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.nodes.validation import type_hint

T = TypeVar("T")


class NodeConfigError(ConfigError):
    """A parameter is invalid: the message names it and says what is accepted."""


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
        return descriptor.additional_constraints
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
    text = descriptor.additional_constraints
    return text[len(prefix) :].split(", ") if text.startswith(prefix) else []


def _override_text(node: Node, name: str) -> str:
    override = getattr(node, "_parameter_overrides", {}).get(name)
    return repr(override.value) if override is not None else "the value"


def check_system(system: Any) -> Any:
    """The system, if the nodes can carry its state in an Odometry (n = 3: x, y, yaw)."""
    if system.n != 3 or system.m > len(CMD_FIELDS):
        raise NodeConfigError(
            f"parameter 'system': {system.name!r} has n = {system.n}, m = {system.m}; the nodes "
            f"carry states with n = 3 (x, y, yaw) and up to {len(CMD_FIELDS)} inputs"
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
