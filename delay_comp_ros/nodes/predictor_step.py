"""The part of a predictor node's control step that both triggers share: before the command
(the gap flag, a pending reference) and after it (its fault flags, publishing, status row)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from rclpy.node import Node

from delay_comp_ros.conventions import FLAG_GAP, FLAG_LIMITED, FLAG_NONFINITE_CMD, FLAG_RESUMED
from delay_comp_ros.core.loop import PredictorFeedback, Step
from delay_comp_ros.core.types import FloatArray
from delay_comp_ros.nodes.odom_watchdog import OdomWatchdog
from delay_comp_ros.nodes.predictor_status import StatusRows
from delay_comp_ros.nodes.references import NodeReferences
from delay_comp_ros.nodes.supervision import Supervision

#: publishes a step's command and predictions: (stamp ns, u, P)
Publish = Callable[[int, FloatArray, FloatArray], None]


class StepTail:
    """Flags, counters, publishing and the status row around ``PredictorFeedback``'s step."""

    def __init__(
        self,
        node: Node,
        fb: PredictorFeedback,
        counters: dict[str, int],
        parts: tuple[Supervision, NodeReferences, OdomWatchdog, StatusRows],
        publish: Publish,
    ) -> None:
        self.logger = node.get_logger()
        self.fb, self.counters, self.publish = fb, counters, publish
        self.supervision, self.references, self.watchdog, self.status = parts
        self.reset()

    def reset(self) -> None:
        """A new episode: no control step yet, no realised errors."""
        self.last_k: int | None = None
        self.errors = np.full(self.fb.system.m, np.nan)  # the latest e_i (diagnostics)

    def begin(self, k: int) -> int:
        """Before the step k: its gap flag (steps missed since the last one, counted), and the
        reference followed published from the first step on (when the logger listens)."""
        flags = 0
        if self.last_k is not None and k > self.last_k + 1:
            self.counters["gaps"] += 1
            flags |= FLAG_GAP
        if self.references.pending:
            self.references.publish()
        return flags

    def finish(self, k: int, ns: int, step: Step, flags: int, start: float) -> None:
        """After the step k stamped ns (begun at perf_counter() = start): the command and the
        predictions published, the step counted, its status row with every flag."""
        flags |= self.step_flags(step)
        self.publish(ns, step.u, step.prediction.P)
        flags |= self.supervision.step_flags(self.fb.predictor)
        self.last_k = k
        self.watchdog.timed_out = False
        self.counters["steps"] += 1
        self.status.row(ns, flags, start, step.errors)

    def step_flags(self, step: Step) -> int:
        """The step's fault flags (resumed, non-finite, limited), counted and logged."""
        flags = FLAG_RESUMED if step.resumed else 0
        if step.nonfinite:
            self.counters["nonfinite_cmd"] += 1
            self.logger.error(
                "predictor gave a non-finite command; sending zero", throttle_duration_sec=1.0
            )
            flags |= FLAG_NONFINITE_CMD
        if step.limited:
            self.counters["limited"] += 1
            flags |= FLAG_LIMITED
        return flags
