"""The predictor node's online delay estimate and live retargeting (core/retargeting.py).

Parameters (read at start-up; docs/nodes.md):

* ``estimate_delays`` (bool, default false): the predictor follows the delays estimated from its
  own command history and the odometry poses (trigger ``odom``);
* ``estimate_window``, ``estimate_max_delay``, ``estimate_min_change``,
  ``estimate_change_threshold`` (s): the estimator's window and longest delay, the policy's dead
  band, the change flag's threshold (core/delay_estimator.py ``EstimatorConfig``,
  core/retargeting.py ``RetargetConfig``);
* ``delay_schedule`` (a YAML file, default none): the schedule ``predictor: varying_exact``
  knows (docs/timing.md, "Time-varying delays").

With ``estimate_delays`` the node publishes ``predictor/delay_estimate`` (std_msgs/
Float64MultiArray, labels in the layout: ``t``, per input ``D_i, lower_i, upper_i, excited_i,
state_i, used_i``, then ``retargets``), logs every flagged change and every loss of excitation,
and adds the estimate to ``/diagnostics``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from delay_comp_ros.conventions import ESTIMATE_TOPIC
from delay_comp_ros.core.delay_estimator import OK, STANDING, EstimatorConfig
from delay_comp_ros.core.predictors import Predictor
from delay_comp_ros.core.retargeting import EstimatingPredictor, RetargetConfig, parse_options
from delay_comp_ros.nodes.cdr import ArrayWriter
from delay_comp_ros.nodes.params import NodeConfigError, Param, config_call

#: parameter -> estimate_delays setting
SETTINGS = {
    "estimate_window": "window",
    "estimate_max_delay": "max_delay",
    "estimate_min_change": "min_change",
    "estimate_change_threshold": "change_threshold",
}
TEXTS = {
    "estimate_window": "s of odometry the delay estimate is fitted on",
    "estimate_max_delay": "s: the longest delay the estimator considers",
    "estimate_min_change": "s: a smaller move of the estimate is not followed (dead band)",
    "estimate_change_threshold": "s: a lasting move beyond this is flagged as a change",
}


def estimate_labels(m: int) -> list[str]:
    """Column labels of a predictor/delay_estimate row for m inputs."""
    per = ("D", "lower", "upper", "excited", "state", "used")
    return ["t", *(f"{name}_{i + 1}" for i in range(m) for name in per), "retargets"]


def estimate_params() -> list[Param]:
    """The parameters of the delay estimate (the predictor node's table)."""
    est, pol = EstimatorConfig(), RetargetConfig()
    defaults = {**{k: getattr(est, k) for k in EstimatorConfig.names()},
                **{k: getattr(pol, k) for k in RetargetConfig.names()}}  # fmt: skip
    return [
        Param("estimate_delays", False, "follow the delays estimated online (trigger odom)"),
        *(
            Param(name, float(defaults[key]), TEXTS[name], float_range=(1e-6, 3600.0))
            for name, key in SETTINGS.items()
        ),
        Param("delay_schedule", "", "YAML delay schedule that predictor varying_exact knows"),
    ]


class NodeDelayEstimate:
    """Builds the estimating predictor, publishes its estimate, logs its changes."""

    def __init__(self, node: Node, values: dict[str, Any]) -> None:
        self.node, self.logger = node, node.get_logger()
        self.enabled = bool(values["estimate_delays"])
        self.schedule = str(values["delay_schedule"])
        self.settings = {key: float(values[name]) for name, key in SETTINGS.items()}
        self.period = int(values["status_period"])
        self.predictor: EstimatingPredictor | None = None
        self._states: list[int] | None = None
        self._retargets = 0
        self.pub: Any = None
        if not self.enabled:
            return
        if str(values["trigger"]) != "odom":
            raise NodeConfigError(
                "parameter 'estimate_delays': not accepted with trigger 'timer' (the carry needs "
                "the delays); give trigger odom"
            )
        config_call(lambda: parse_options(self.settings), "estimate_delays")
        self.pub = node.create_publisher(Float64MultiArray, ESTIMATE_TOPIC, 100)

    def options(self, options: dict[str, Any]) -> dict[str, Any]:
        """make_predictor's options with the delay schedule, if one is given."""
        if self.schedule:
            options["delay_schedule"] = self.schedule
        return options

    def wrap(self, predictor: Predictor) -> Predictor:
        """``predictor`` following the estimate (when enabled)."""
        if not self.enabled:
            return predictor
        estimator, policy = parse_options(self.settings)
        self.predictor = config_call(
            lambda: EstimatingPredictor(predictor, estimator, policy), "estimate_delays"
        )
        self.predictor.warmup()  # compiled now, not at the first drift of a run
        m = predictor.system.m
        msg = Float64MultiArray()
        labels = estimate_labels(m)
        msg.layout.dim = [
            MultiArrayDimension(label=",".join(labels), size=len(labels), stride=len(labels))
        ]
        self._writer = ArrayWriter(msg, len(labels))
        self._states, self._retargets = None, 0
        self.logger.info(
            f"delay estimate on: window {self.settings['window']:g} s, delays up to "
            f"{self.settings['max_delay']:g} s, dead band {self.settings['min_change']:g} s"
        )
        return self.predictor

    def published(self, k: int, ns: int, delay_ns: list[int]) -> None:
        """After the control step k stamped ns: the row, the log lines; ``delay_ns`` (the
        prediction_i stamps' offsets) set to the delays in use."""
        est = self.predictor
        if est is None or self.pub is None:
            return
        e, used = est.estimate, est.delays.seconds
        self._log(e.state.tolist(), e.changed, e.delay, e.lower, e.upper, est.policy.retargets)
        delay_ns[:] = [round(d * 1e9) for d in used]
        if k % self.period:
            return
        row: list[float] = [ns * 1e-9]
        for i in range(e.delay.size):
            excited, state = float(e.excited[i]), float(e.state[i])
            row += [e.delay[i], e.lower[i], e.upper[i], excited, state, used[i]]
        self.pub.publish(self._writer.write([*row, float(est.policy.retargets)]))

    def _log(
        self,
        states: list[int],
        changed: np.ndarray,
        delay: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
        retargets: int,
    ) -> None:
        """A line per flagged change, per input that stops or starts being excited."""
        assert self.predictor is not None
        for i in np.flatnonzero(changed).tolist():
            self.logger.info(
                f"delay estimate: D_{i + 1} changed to {delay[i]:.4f} s "
                f"[{lower[i]:.4f}, {upper[i]:.4f}]"
            )
        before = self._states or [OK] * len(states)
        for i, (was, now) in enumerate(zip(before, states, strict=True)):
            if now == STANDING and was != STANDING:
                reason = self.predictor.estimate.reason(i)
                self.logger.info(f"delay estimate: u_{i + 1}: {reason}", throttle_duration_sec=5.0)
        self._states = states
        if retargets > self._retargets:
            used = [round(d, 4) for d in self.predictor.delays.seconds]
            self.logger.info(f"retargeted to {used} s", throttle_duration_sec=1.0)
        self._retargets = retargets

    def values(self) -> dict[str, object]:
        """Key values for the periodic diagnostics."""
        est = self.predictor
        if est is None:
            return {"estimate_delays": False}
        e = est.estimate
        out: dict[str, object] = {"estimate_delays": True, "retargets": est.policy.retargets}
        for i in range(e.delay.size):
            out[f"delay_estimate_{i + 1}"] = (
                f"{e.delay[i]:.4f} s [{e.lower[i]:.4f}, {e.upper[i]:.4f}]: {e.reason(i)}"
            )
            out[f"delay_used_{i + 1}"] = f"{est.delays.seconds[i]:.4f} s"
        return out
