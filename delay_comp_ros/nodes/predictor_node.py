"""predictor_node: predictor feedback (core PredictorFeedback) from odometry to cmd_vel.

On every ``odom`` message (step k = round(stamp / dt)) the node runs the cascade P_1..P_m from
the measured state and the commands it has itself sent (its command history: the inputs in
flight), computes u_k = kappa(P, t_k + D), applies the command safety (limits, never a
non-finite command), records what it sent in the history and publishes:

* ``cmd_vel`` (Twist, or TwistStamped stamped t_k with ``use_stamped_cmd``);
* ``prediction_1`` .. ``prediction_m`` (nav_msgs/Odometry stamped t_k + D_i: the state predicted
  for that time), when ``publish_predictions``, each while a subscription to it is matched;
* ``predictor/status`` (std_msgs/Float64MultiArray, one per step, labels
  ``t, compute_ms, e_1..e_m, fault_flags``): compute time of the step and the realised
  prediction errors e_i(t_k) = |P_i(t_k - D_i) - X(t_k)| (NaN until the first prediction for
  t_k exists), while a subscription is matched;
* ``/diagnostics`` every ``diagnostics_period`` s (wall): compute time, errors, fault counters,
  while a subscription is matched (``nodes/listened.py``: nothing is built for no subscriber).

Odometry faults are rejected and counted (``nodes/odom_gate.py``); after ``odom_timeout`` s
(wall) without sane odometry one zero command is sent (``nodes/odom_watchdog.py``). With
``trigger: timer`` the node steps every dt on its own clock instead (``nodes/timer_trigger.py``);
a clock that goes back restarts the command history (``clock_jumps``). Details: docs/timing.md.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray

from delay_comp_ros.conventions import (
    CMD_TOPIC,
    DIAGNOSTICS_TOPIC,
    ODOM_TOPIC,
    STATUS_TOPIC,
    dt_to_ns,
)
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.limit_aware import limit_aware_gains
from delay_comp_ros.core.loop import PredictorFeedback
from delay_comp_ros.core.predictors import Predictor
from delay_comp_ros.core.registry import make_controller, make_predictor
from delay_comp_ros.core.timing import MeasurementBuffer, lookback_steps
from delay_comp_ros.core.types import FloatArray, step_of_ns
from delay_comp_ros.nodes.cdr import TwistWriter
from delay_comp_ros.nodes.clock_back import on_clock_back
from delay_comp_ros.nodes.convert import OdomSample
from delay_comp_ros.nodes.delay_estimate import NodeDelayEstimate
from delay_comp_ros.nodes.listened import listened_publisher
from delay_comp_ros.nodes.odom_gate import OdomGate, odom_of
from delay_comp_ros.nodes.odom_watchdog import OdomWatchdog
from delay_comp_ros.nodes.params import config_call, declare_all, declare_system, on_change
from delay_comp_ros.nodes.predictor_out import PredictionOut
from delay_comp_ros.nodes.predictor_params import (
    command_limits,
    initial_counters,
    limit_names,
    parameter_table,
)
from delay_comp_ros.nodes.predictor_status import StatusRows, report_stop
from delay_comp_ros.nodes.predictor_step import StepTail
from delay_comp_ros.nodes.references import NodeReferences
from delay_comp_ros.nodes.robot_model_param import node_robot_model
from delay_comp_ros.nodes.spin import DRAIN_S, run_node, spin_waiting
from delay_comp_ros.nodes.summary import write_summary
from delay_comp_ros.nodes.supervision import Supervision
from delay_comp_ros.nodes.timebase import spin_timer
from delay_comp_ros.nodes.timer_trigger import TimerTrigger
from delay_comp_ros.nodes.validation import warn_unknown_parameters

QOS_DEPTH = 1000


class PredictorNode(Node):
    """Thin wrapper of PredictorFeedback: one control step per odometry message."""

    def __init__(self) -> None:
        super().__init__("predictor_node")
        self.exit_code = 0
        values = self._declare_parameters()
        self.fb = PredictorFeedback(
            self.model_system,
            self.controller,
            self.delays,
            self.predictor,
            self.initial_history,
            command_limits(self.system, self.limit_values),
            lookback_steps(self.max_odom_age, self.delays.dt) if self.timer_mode else 0,
            self.actuators,
        )
        self.dt_ns = dt_to_ns(self.delays.dt)
        self.delay_ns = [round(d * 1e9) for d in self.delays.seconds]
        self.counters = initial_counters(self.odom_backlog, self.timer_mode, self._sim_time)
        self.counters.update(self.references.counters)
        self.references.counters = self.counters
        frames = (str(values["odom_frame"]), str(values["base_frame"]))
        tolerance = float(values["future_tolerance"])
        self.gate = OdomGate(self, self.counters, self.dt_ns, frames, self.max_odom_age, tolerance)
        timeout, shape = float(values["odom_timeout"]), (self.system.m, self.use_stamped)
        self.watchdog = OdomWatchdog(self, self.counters, timeout, self.dt_ns, shape)
        self.buffer = MeasurementBuffer()
        self._make_io()
        self.new_episode()
        self._jump_handle = None  # trigger odom, sim time: a /clock gone back is a new episode
        if not self.timer_mode and self._sim_time:
            self._jump_handle = on_clock_back(self, lambda: self.gate.last_ns, self.restart)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        watch = min(0.05, self.watchdog.odom_timeout / 4)
        self._watch_timer = self.create_timer(watch, self._watchdog, clock=steady)
        self._diag_timer = self.create_timer(
            self.diagnostics_period, self._publish_diagnostics, clock=steady
        )
        warn_unknown_parameters(self)
        write_summary(self.summary_file, {"node": self.get_name(), "state": "ready"})
        self.get_logger().info(
            f"predictor_node ready: predictor={self.predictor_name}, system={self.system.name}, "
            f"dt={self.delays.dt:g} s, delays={list(self.delays.seconds)} s ({self.model_source})"
        )

    # -- parameters ------------------------------------------------------------------------
    def _declare_parameters(self) -> dict[str, Any]:
        """Declare the parameters and keep the node's own; all values (the gate and the
        watchdog take theirs from them)."""
        self.system = declare_system(self)
        self.table = parameter_table(self.system)
        values = declare_all(self, self.table[1:])  # the system is declared above
        self.controller = config_call(
            lambda: make_controller(values["controller"], self.system), "controller"
        )
        model = node_robot_model(values, self.system)
        self.delays, self.actuators, self.model_source, self.model_system = model
        gains = limit_aware_gains(self.actuators)  # the laws within the robot's limits
        name = str(values["controller"])
        self.references = NodeReferences(self, values, self.system, name, gains)
        self.references.lead_s = max(self.delays.seconds)  # an approach starts as commands act
        self.controller = self.references.controller or self.controller  # goals, references
        self.initial_history = np.array(values["initial_history"], dtype=np.float64)
        self.dx = float(values["dx"])
        self.model_paths = list(values["model_paths"])
        self.predictor_name = str(values["predictor"])
        self.supervision = Supervision(self)
        self.estimate = NodeDelayEstimate(self, values)
        self.predictor = config_call(
            lambda: self._make_predictor(self.predictor_name, self.dx), "predictor"
        )
        self.use_stamped = bool(values["use_stamped_cmd"])
        self.limit_values = {
            name: float(values[name]) for pair in limit_names(self.system) for name in pair
        }
        self.prediction_options = (
            bool(values["publish_predictions"]),
            int(values["prediction_period"]),
        )
        self.status_period = int(values["status_period"])
        self.trigger = str(values["trigger"])
        self.timer_mode = self.trigger == "timer"
        self.odom_backlog = str(values["odom_backlog"])
        self.max_odom_age = float(values["max_odom_age"])
        self.diagnostics_period = float(values["diagnostics_period"])
        self.summary_file = str(values["summary_file"])
        self._built: tuple[str, float, Predictor] | None = None
        on_change(self, self.table, self._apply, self._validate)
        return values

    def _make_predictor(self, name: str, dx: float) -> Predictor:
        options: dict[str, Any] = self.estimate.options({"dx": dx})
        paths = [p for p in self.model_paths if p]
        if paths:
            options["model_paths"] = paths
        args = (name, self.model_system, self.controller, self.delays, self.actuators)
        predictor = make_predictor(*args, **options)
        predictor.warmup()
        return self.estimate.wrap(self.supervision.wrap(predictor))

    def _validate(self, values: dict[str, Any]) -> str | None:
        """The reason a live change is refused; a new predictor is built before it is accepted."""
        if reason := self.supervision.check(values):
            return reason
        self._built = None
        if "predictor" in values or "dx" in values:
            name = str(values.get("predictor", self.predictor_name))
            dx = float(values.get("dx", self.dx))
            try:
                self._built = (name, dx, self._make_predictor(name, dx))
            except (ConfigError, OSError, ValueError) as err:
                return f"parameter 'predictor': {name!r} cannot be used: {err}"
        return None

    def _apply(self, values: dict[str, Any]) -> None:
        """Apply an accepted live change."""
        if self._built is not None:
            self.predictor_name, self.dx, self.fb.predictor = self._built
            self._built = None
            self.watchdog.fed()  # building it is not an odometry gap
            self.get_logger().info(f"predictor switched to {self.predictor_name}")
        if any(key in values for key in self.limit_values):
            for key in self.limit_values:
                self.limit_values[key] = float(values.get(key, self.limit_values[key]))
            self.fb.limiter.limits = command_limits(self.system, self.limit_values)
        gate, watchdog = self.gate, self.watchdog
        gate.odom_frame = str(values.get("odom_frame", gate.odom_frame))
        gate.base_frame = str(values.get("base_frame", gate.base_frame))
        watchdog.odom_timeout = float(values.get("odom_timeout", watchdog.odom_timeout))
        out = self.predictions
        out.enabled = bool(values.get("publish_predictions", out.enabled))
        out.period = int(values.get("prediction_period", out.period))
        gate.future_tolerance = float(values.get("future_tolerance", gate.future_tolerance))
        self.model_paths = list(values.get("model_paths", self.model_paths))
        self.fb.predictor = self.supervision.update(values, self.fb.predictor)
        self.predictor = self.fb.predictor

    # -- state and I/O ---------------------------------------------------------------------
    def new_episode(self) -> None:
        """A fresh episode: the initial history, no odometry or step yet, every counter zero."""
        self.fb.reset()
        self.gate.reset()
        self.watchdog.reset()
        self.tail.reset()
        self.status.reset()
        self.buffer.clear()
        if self.timer is not None:
            self.timer.reset()
        self.counters.update(dict.fromkeys(self.counters, 0))

    def _make_io(self) -> None:
        m = self.system.m
        qos = QoSProfile(depth=QOS_DEPTH, reliability=ReliabilityPolicy.RELIABLE)
        cmd_type = TwistStamped if self.use_stamped else Twist
        self.cmd_pub = self.create_publisher(cmd_type, CMD_TOPIC, qos)
        self._cmd_cdr = TwistWriter(m, self.use_stamped)  # the per-step command, as CDR
        frames = (self.odom_frame, self.base_frame)
        self.predictions = PredictionOut(self, frames, self.delay_ns, qos, *self.prediction_options)
        status_pub = listened_publisher(self, Float64MultiArray, STATUS_TOPIC, qos)
        self.status = StatusRows(status_pub, m, self.dt_ns, self.status_period)
        self.diag_pub = listened_publisher(self, DiagnosticArray, DIAGNOSTICS_TOPIC, 10)
        self.odom_sub = self.create_subscription(Odometry, ODOM_TOPIC, self.on_odom, qos, raw=True)
        self.references.make_io(lambda: self.odom_frame, lambda: (self.gate.last_ns or 0) / 1e9)
        parts = (self.supervision, self.references, self.watchdog, self.status)
        self.tail = StepTail(self, self.fb, self.counters, parts, self._publish_step)
        self.timer: TimerTrigger | None = None
        if self.timer_mode:
            clock_qos = qos if self._sim_time else None
            trigger = (self.gate, self.tail, self.buffer)
            self.timer = TimerTrigger(self, trigger, self.odom_sub, clock_qos, self.restart)

    # -- the control step (trigger odom; trigger timer: nodes/timer_trigger.py) ---------------
    def on_odom(self, msg: bytes | Odometry) -> None:
        """One control step (raw CDR from the subscription, or a deserialised message)."""
        start = time.perf_counter()
        self.odom_step(odom_of(msg), start)

    def odom_step(self, odom: OdomSample, start: float) -> None:
        """The control step of a parsed odometry sample (``on_odom`` from perf_counter start)."""
        if self.timer is not None:
            self.timer.take(odom)
            return
        if self.gate.rejected(self.gate.fault(odom, self.tail.last_k)):
            return
        ns = odom.stamp_ns
        k = step_of_ns(ns, self.dt_ns)
        flags = self.tail.begin(k)
        x = self.gate.state(odom)
        self.references.plan(x, ns * 1e-9)  # goal_law approach: a goal waiting for a state
        step = self.fb.step(x, k)
        self.tail.errors = step.errors
        self.gate.passed(ns, x)
        self.watchdog.fed()
        self.tail.finish(k, ns, step, flags, start)
        self.estimate.published(k, ns, self.delay_ns)

    def _publish_step(self, ns: int, u: FloatArray, p: FloatArray) -> None:
        self.cmd_pub.publish(self._cmd_cdr.write(u.tolist(), ns))
        self.predictions.publish(step_of_ns(ns, self.dt_ns), ns, p)

    def restart(self, now_ns: int) -> None:
        """The clock went back (sim time reset): a new episode, from a new history."""
        self.counters["clock_jumps"] += 1
        self.get_logger().warn(
            f"clock jumped back to {now_ns * 1e-9:.6f} s: command history restarted",
            throttle_duration_sec=1.0,
        )
        self.fb.reset()
        self.buffer.clear()
        self.tail.last_k = None
        self.gate.reset()
        self.watchdog.timed_out = False

    def _dropped_odom(self, n: int) -> None:
        """Odometry passed over for a newer message (``odom_backlog: latest``)."""
        self.counters["odom_dropped"] += n

    @property
    def odom_frame(self) -> str:
        """The odometry frame expected."""
        return self.gate.odom_frame

    @property
    def base_frame(self) -> str:
        """The child frame expected."""
        return self.gate.base_frame

    @property
    def limits(self) -> np.ndarray:
        """The limits in force: magnitudes of u_1..u_m, then rates of u_1..u_m (0 = off)."""
        limits = self.fb.limiter.limits
        return np.array([*limits.magnitude, *limits.rate])

    @property
    def prev_u(self) -> np.ndarray:
        """The last command sent (what the rate limits act against)."""
        return self.fb.limiter.previous

    @property
    def max_error(self) -> np.ndarray:
        """max e_i over the steps so far."""
        return self.fb.realised.max

    # -- watchdog and diagnostics ------------------------------------------------------------
    @property
    def _sim_time(self) -> bool:
        return bool(self.get_parameter("use_sim_time").value)

    def _clock_moved(self) -> bool:
        """Without sim time always; with it, whether sim time has passed the last odometry."""
        if not self._sim_time:
            return True
        last = self.gate.last_ns or 0
        if self.timer is not None:
            return self.timer.clock_past(last)
        return bool(self.get_clock().now().nanoseconds > last)

    def _watchdog(self) -> None:
        """Zero command after odom_timeout s (wall) without sane odometry. With sim time, only
        while sim time has moved past the last odometry: a paused simulation is not a fault."""
        if self.watchdog.expired(self.tail.last_k is not None, self._clock_moved):
            k_zero = None if self.timer is None else self.timer.zero_step()
            now_ns = int(self.get_clock().now().nanoseconds)
            self.watchdog.send_zero(self.fb, k_zero, now_ns, self.cmd_pub.publish)

    def _publish_diagnostics(self) -> None:
        if not self.diag_pub.listened:  # nobody listens: only this period's compute times end
            self.status.reset()
            return
        msg = self.status.diagnostics(
            self.get_name(),
            self.predictor_name,
            self.counters,
            self.watchdog.timed_out,
            {**self.supervision.values(self.fb.predictor), **self.estimate.values()},
            self.tail.errors,
            self.max_error,
        )
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(msg)

    # -- spinning ------------------------------------------------------------------------------
    def report(self) -> None:
        """The summary file and the line on stderr of the stopped node."""
        label = self.references.label
        report_stop(self.summary_file, self.get_name(), self.counters, self.max_error, label)

    def serve(self) -> None:
        """Odometry messages straight to the control step; timers and parameters in between."""
        try:
            if (t := self.timer) is not None:
                on = (t.on_clock, t.on_wall, t.wall_due_s)
                spin_timer(self, self.odom_sub, self.on_odom, t.clock_sub, *on)
            else:
                spin_waiting(
                    self,
                    self.odom_sub,
                    self.on_odom,
                    latest=lambda: self.odom_backlog == "latest",
                    dropped=self._dropped_odom,
                )
        finally:
            self.report()


def spin(node: Node) -> None:
    """Run the predictor node until shutdown (``PredictorNode.serve``)."""
    assert isinstance(node, PredictorNode)
    node.serve()


def main(args: list[str] | None = None) -> int:
    return run_node(PredictorNode, args, spin, drain_s=DRAIN_S)


if __name__ == "__main__":
    raise SystemExit(main())
