"""The predictor node's side of the supervised predictor (core ``supervisor``, issue 6 item 3).

Parameters (README, "Faults and safety"):

* ``supervise`` (bool, live): wrap every predictor other than ``exact`` in a SupervisedPredictor
  whose fallback is the exact predictor;
* ``supervisor.error_bound`` (> 0), ``supervisor.window`` (steps), ``supervisor.quiet_period``
  (s of sim time, 0 = only reset), ``supervisor.range_margin`` (fraction of the span): live;
* ``supervisor.reset`` (bool): setting it to true hands control back to the primary on the next
  step (each set to true is one reset; the value itself means nothing).

Every switch is logged (warn), published at once on ``/diagnostics`` (status
``predictor_node: supervisor``, WARN on a switch to the fallback) and flagged in
``predictor/status``: FLAG_FALLBACK on every step the fallback drives, FLAG_SWITCH on a step with
a switch.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

from delay_comp_ros.conventions import FLAG_FALLBACK, FLAG_SWITCH
from delay_comp_ros.core.predictors import Predictor
from delay_comp_ros.core.registry import make_predictor
from delay_comp_ros.core.supervisor import (
    FALLBACK,
    SupervisedPredictor,
    SupervisorConfig,
    SupervisorEvent,
)
from delay_comp_ros.nodes.params import declare, describe

PREFIX = "supervisor."
#: parameter -> (SupervisorConfig field, default, accepted range)
FIELDS: dict[str, tuple[str, Any, tuple[float, float]]] = {
    "supervisor.error_bound": ("error_bound", 0.05, (1e-12, 1e12)),
    "supervisor.window": ("window", 100, (1, 100_000)),
    "supervisor.quiet_period": ("quiet_period", 1.0, (0.0, 1e6)),
    "supervisor.range_margin": ("range_margin", 0.1, (0.0, 1e3)),
}
TEXTS = {
    "supervisor.error_bound": "bound on the window mean of the realised error e_i",
    "supervisor.window": "steps over which the realised error is averaged",
    "supervisor.quiet_period": (
        "s without a violation before the primary drives again (0 = reset only)"
    ),
    "supervisor.range_margin": "training-range margin, fraction of each range's span",
}


class Supervision:
    """Declares the parameters, wraps predictors, and reports the supervisor's events."""

    def __init__(self, node: Node) -> None:
        self.node = node
        self.enabled = bool(
            declare(node, "supervise", False, describe("supervise a non-exact predictor"))
        )
        values: dict[str, Any] = {}
        for name, (key, default, (lo, hi)) in FIELDS.items():
            if isinstance(default, int):
                descr = describe(TEXTS[name], int_range=(int(lo), int(hi)))
            else:
                descr = describe(TEXTS[name], float_range=(lo, hi))
            values[key] = declare(node, name, default, descr)
        declare(node, "supervisor.reset", False, describe("set true: back to the primary"))
        self.config = SupervisorConfig(**values).validate()
        self._diag_pub: Any = None

    # -- predictors ---------------------------------------------------------------------------
    def wrap(self, predictor: Predictor) -> Predictor:
        """The predictor itself, or supervised with the exact predictor as fallback (with the
        primary's robot model where it has one: the grey-box model behind a learned one)."""
        primary = predictor.primary if isinstance(predictor, SupervisedPredictor) else predictor
        if not self.enabled or primary.name == "exact":
            return primary
        actuators = getattr(primary, "actuators", None)
        fallback = make_predictor(
            "exact", primary.system, primary.controller, primary.delays, actuators
        )
        fallback.warmup()
        return SupervisedPredictor(primary, fallback, self.config)

    # -- parameters ---------------------------------------------------------------------------
    def check(self, values: dict[str, Any]) -> str | None:
        """A one-line reason when a supervision parameter is not accepted, else None."""
        if "supervise" in values and not isinstance(values["supervise"], bool):
            return f"parameter 'supervise': {values['supervise']!r} not accepted; true or false"
        for name, (_key, default, (lo, hi)) in FIELDS.items():
            if name not in values:
                continue
            value = values[name]
            kind = int if isinstance(default, int) else float
            ok = isinstance(value, kind) and not isinstance(value, bool)
            if not ok or not (math.isfinite(value) and lo <= value <= hi):
                what = "an integer" if kind is int else "a number"
                return (
                    f"parameter '{name}': {value!r} not accepted; expected {what} in "
                    f"[{lo:g}, {hi:g}]"
                )
        return None

    def update(self, values: dict[str, Any], current: Predictor) -> Predictor:
        """Apply accepted changes; returns the predictor to use from now on."""
        changes = {FIELDS[n][0]: v for n, v in values.items() if n in FIELDS}
        result = current
        if changes or "supervise" in values:
            self.config = replace(self.config, **changes).validate()
            self.enabled = bool(values.get("supervise", self.enabled))
            result = self.wrap(current)
            state = "on" if isinstance(result, SupervisedPredictor) else "off"
            self.node.get_logger().info(f"supervision {state}: {self.config}")
        if values.get("supervisor.reset") is True and isinstance(result, SupervisedPredictor):
            result.reset()
            self.node.get_logger().info("supervisor: reset requested")
        return result

    # -- reporting ----------------------------------------------------------------------------
    def step_flags(self, predictor: Predictor) -> int:
        """Flags of this step; publishes and logs the events of the step."""
        if not isinstance(predictor, SupervisedPredictor):
            return 0
        events = predictor.pop_events()
        for event in events:
            self._report(event)
        return (FLAG_FALLBACK if predictor.using_fallback else 0) | (FLAG_SWITCH if events else 0)

    def _report(self, event: SupervisorEvent) -> None:
        to_fallback = event.to == FALLBACK
        log = self.node.get_logger()
        if to_fallback:  # one call site per severity (rclpy refuses a change between calls)
            log.warn(event.text())
        else:
            log.info(event.text())
        if self._diag_pub is None:
            self._diag_pub = getattr(self.node, "diag_pub", None) or self.node.create_publisher(
                DiagnosticArray, "/diagnostics", 10
            )
        status = DiagnosticStatus(
            name="predictor_node: supervisor",
            hardware_id=self.node.get_name(),
            level=DiagnosticStatus.WARN if to_fallback else DiagnosticStatus.OK,
            message=event.text(),
        )
        values = {
            "step": event.step, "t": event.t, "to": event.to, "reason": event.reason,
            "detail": event.detail, **event.values,
        }  # fmt: skip
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self._diag_pub.publish(msg)

    def values(self, predictor: Predictor) -> dict[str, object]:
        """Key values for the periodic diagnostics."""
        if not isinstance(predictor, SupervisedPredictor):
            return {"supervised": False}
        return {
            "supervised": True,
            "supervisor_active": predictor.active,
            "supervisor_switches": predictor.switches,
        }
