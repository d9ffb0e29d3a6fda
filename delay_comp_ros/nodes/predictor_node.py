"""predictor_node: predictor feedback (core PredictorFeedback) from odometry to cmd_vel.

On every ``odom`` message (step k = round(stamp / dt)) the node runs the cascade P_1..P_m from
the measured state and the commands it has itself sent (its command history: the inputs in
flight), computes u_k = kappa(P, t_k + D), applies the command safety (limits, never a
non-finite command), records what it sent in the history and publishes:

* ``cmd_vel`` (Twist, or TwistStamped stamped t_k with ``use_stamped_cmd``);
* ``prediction_1`` .. ``prediction_m`` (nav_msgs/Odometry stamped t_k + D_i: the state predicted
  for that time), when ``publish_predictions``;
* ``predictor/status`` (std_msgs/Float64MultiArray, one per step, labels
  ``t, compute_ms, e_1..e_m, fault_flags``): compute time of the step and the realised
  prediction errors e_i(t_k) = |P_i(t_k - D_i) - X(t_k)| (NaN until the first prediction for
  t_k exists);
* ``/diagnostics`` every ``diagnostics_period`` s (wall): compute time, errors, fault counters.

Odometry faults (non-finite fields, a stamp that does not advance, a frame id other than
``odom_frame`` / ``base_frame``) are rejected and counted; after ``odom_timeout`` s (wall)
without sane odometry one zero command is sent (and recorded in the history for the next step,
since that is what the plant then applies), and the node resumes when sane data returns.

With ``trigger: timer`` the node steps every dt on its own clock instead (/clock with
``use_sim_time``, else ROS time; ``nodes/timebase.py``): at t_c = k dt it takes the latest sane
odometry stamped t_m <= t_c, carries it to t_c with the commands acting on [t_m, t_c) (core
``PredictorFeedback.step_measured``) and publishes the command stamped t_c. Odometry older
than ``max_odom_age`` or stamped more than dt + ``future_tolerance`` ahead of the clock is
rejected and counted; a clock that goes back restarts the command history (``clock_jumps``).
Details: docs/timing.md.
"""

from __future__ import annotations

import sys
import time
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType, JumpThreshold, TimeJump
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from delay_comp_ros.conventions import (
    CLOCK_TOPIC,
    CMD_TOPIC,
    DIAGNOSTICS_TOPIC,
    FLAG_GAP,
    FLAG_LIMITED,
    FLAG_NONFINITE_CMD,
    FLAG_RESUMED,
    ODOM_TOPIC,
    STATUS_TOPIC,
    dt_to_ns,
    prediction_topic,
    status_labels,
)
from delay_comp_ros.core.defaults import DX, ODOM_TIMEOUT
from delay_comp_ros.core.delays import Delays
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.loop import PredictorFeedback
from delay_comp_ros.core.predictors import Predictor
from delay_comp_ros.core.registry import (
    CONTROLLERS,
    PREDICTORS,
    make_controller,
    make_predictor,
)
from delay_comp_ros.core.safety import CommandLimits
from delay_comp_ros.core.systems import System
from delay_comp_ros.core.timing import TRIGGERS, MeasurementBuffer, lookback_steps
from delay_comp_ros.nodes.cdr import ArrayWriter, TwistWriter
from delay_comp_ros.nodes.convert import (
    OdometryWriter,
    OdomSample,
    fill_twist,
    odom_sample,
    parse_odometry_cdr,
    set_stamp,
    stamp_ns,
)
from delay_comp_ros.nodes.params import (
    BASE_FRAME_PARAM,
    DIAGNOSTICS_PERIOD_PARAM,
    DT_PARAM,
    ODOM_FRAME_PARAM,
    SUMMARY_FILE_PARAM,
    SYSTEM_PARAM,
    USE_STAMPED_PARAM,
    Param,
    config_call,
    declare_all,
    declare_system,
    delays_param,
    initial_history_param,
    on_change,
)
from delay_comp_ros.nodes.references import NodeReferences, reference_params
from delay_comp_ros.nodes.spin import run_node, spin_waiting
from delay_comp_ros.nodes.summary import write_summary
from delay_comp_ros.nodes.supervision import Supervision
from delay_comp_ros.nodes.timebase import ControlClock, TimerWaiter, spin_timer
from delay_comp_ros.nodes.validation import warn_unknown_parameters

QOS_DEPTH = 1000
#: rejected odometry, counted (no status row is published for a rejected message)
#: what the odom trigger does with odometry messages that wait behind the one taken
ODOM_BACKLOG = ("all", "latest")
ODOM_FAULTS = ("nonfinite", "stamp_not_advancing", "wrong_frame")
#: further odometry faults under trigger ``timer`` (its own clock): too old, from the future
TIMER_FAULTS = ("too_old", "future")


CONTROLLER_TEXT = "delay-free controller kappa: " + ", ".join(CONTROLLERS) + ", or module:Class"


def limit_names(system: System) -> list[tuple[str, str]]:
    """(magnitude, rate) parameter names per input: ``max_<input>``, ``max_<input>_rate``."""
    return [(f"max_{name}", f"max_{name}_rate") for name in system.input_names]


def parameter_table(system: System) -> list[Param]:
    """The predictor node's parameters (the supervisor's are declared by Supervision)."""
    limits = [
        Param(key, 0.0, f"{what} limit of {unit} (0 = no limit)", float_range=(0.0, 1e9)).live()
        for (mag, rate), name in zip(limit_names(system), system.input_names, strict=True)
        for key, what, unit in ((mag, "magnitude", name), (rate, "rate", f"{name} per s"))
    ]
    return [
        SYSTEM_PARAM,
        Param("controller", system.default_controller, CONTROLLER_TEXT),
        DT_PARAM,
        delays_param(system),
        initial_history_param(system, "commands assumed in flight before the first one"),
        Param("dx", DX, "fixed_point grid spacing (1/N)", float_range=(1e-5, 0.5)).live(),
        Param(
            "model_paths",
            [""],
            "checkpoints of a neural predictor, one per P_i (empty: the shipped models)",
        ).live(),
        Param("predictor", "exact", "predictor, settable live", choices=PREDICTORS).live(),
        USE_STAMPED_PARAM,
        ODOM_FRAME_PARAM.live("expected odometry frame"),
        BASE_FRAME_PARAM.live("expected child frame"),
        Param(
            "odom_timeout",
            ODOM_TIMEOUT,
            "wall seconds without sane odometry before a zero command",
            float_range=(1e-3, 3600.0),
        ).live(),
        *limits,
        Param("publish_predictions", True, "publish prediction_i").live(),
        Param(
            "prediction_period",
            1,
            "publish prediction_i on the steps k that are multiples of this (1: every step)",
            int_range=(1, 1_000_000),
        ).live(),
        Param(
            "status_period",
            1,
            "publish predictor/status on the steps k that are multiples of this; its e_i is then "
            "the largest since the previous row, its fault_flags their union (1: every step)",
            int_range=(1, 1_000_000),
        ),
        Param(
            "trigger",
            "odom",
            "control step per odometry message (odom) or every dt on the node's clock (timer)",
            choices=TRIGGERS,
        ),
        Param(
            "odom_backlog",
            "all",
            "odom trigger: every odometry message is a step (all), or when several wait only "
            "the newest, the older dropped and counted (latest: realtime at a rate the node "
            "cannot sustain)",
            choices=ODOM_BACKLOG,
        ),
        Param(
            "max_odom_age",
            0.5,
            "timer: odometry older than this (s, node's clock) is not used",
            float_range=(1e-3, 60.0),
        ),
        Param(
            "future_tolerance",
            0.05,
            "timer: odometry stamped over dt + this (s) ahead of the node's clock is rejected",
            float_range=(0.0, 3600.0),
        ).live(),
        *reference_params(),
        DIAGNOSTICS_PERIOD_PARAM,
        SUMMARY_FILE_PARAM,
    ]


class PredictorNode(Node):
    """Thin wrapper of PredictorFeedback: one control step per odometry message."""

    def __init__(self) -> None:
        super().__init__("predictor_node")
        self.exit_code = 0
        self._declare_parameters()
        self.fb = PredictorFeedback(
            self.system,
            self.controller,
            self.delays,
            self.predictor,
            self.initial_history,
            self._limits(),
            lookback_steps(self.max_odom_age, self.delays.dt) if self.timer_mode else 0,
        )
        self._init_state()
        self.counters.update(self.references.counters)
        self.references.counters = self.counters
        self._make_io()
        self._jump_handle = None
        if not self.timer_mode and self._sim_time:  # a /clock that goes back: a new episode
            self._jump_handle = self.get_clock().create_jump_callback(
                JumpThreshold(min_forward=None, min_backward=Duration(nanoseconds=-1)),
                post_callback=self._on_time_jump,
            )
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        watch = min(0.05, self.odom_timeout / 4)
        self._watch_timer = self.create_timer(watch, self._watchdog, clock=steady)
        self._diag_timer = self.create_timer(
            self.diagnostics_period, self._publish_diagnostics, clock=steady
        )
        warn_unknown_parameters(self)
        write_summary(self.summary_file, {"node": self.get_name(), "state": "ready"})
        self.get_logger().info(
            f"predictor_node ready: predictor={self.predictor_name}, system={self.system.name}, "
            f"dt={self.delays.dt:g} s, delays={list(self.delays.seconds)} s"
        )

    # -- parameters ------------------------------------------------------------------------
    def _declare_parameters(self) -> None:
        self.system = declare_system(self)
        self.table = parameter_table(self.system)
        values = declare_all(self, self.table[1:])  # the system is declared above
        self.controller = config_call(
            lambda: make_controller(values["controller"], self.system), "controller"
        )
        self.references = NodeReferences(self, values, self.system, str(values["controller"]))
        self.controller = self.references.controller or self.controller  # goals, references
        self.delays = config_call(lambda: Delays(tuple(values["delays"]), values["dt"]), "delays")
        self.initial_history = np.array(values["initial_history"], dtype=np.float64)
        self.dx = float(values["dx"])
        self.model_paths = list(values["model_paths"])
        self.predictor_name = str(values["predictor"])
        self.supervision = Supervision(self)
        self.predictor = config_call(
            lambda: self._make_predictor(self.predictor_name, self.dx), "predictor"
        )
        self.use_stamped = bool(values["use_stamped_cmd"])
        self.odom_frame, self.base_frame = str(values["odom_frame"]), str(values["base_frame"])
        self.odom_timeout = float(values["odom_timeout"])
        self.limit_values = {
            name: float(values[name]) for pair in limit_names(self.system) for name in pair
        }
        self.publish_predictions = bool(values["publish_predictions"])
        self.prediction_period = int(values["prediction_period"])
        self.status_period = int(values["status_period"])
        self.trigger = str(values["trigger"])
        self.timer_mode = self.trigger == "timer"
        self.odom_backlog = str(values["odom_backlog"])
        self.max_odom_age = float(values["max_odom_age"])
        self.future_tolerance = float(values["future_tolerance"])
        self.diagnostics_period = float(values["diagnostics_period"])
        self.summary_file = str(values["summary_file"])
        self._built: tuple[str, float, Predictor] | None = None
        on_change(self, self.table, self._apply, self._validate)

    def _limits(self) -> CommandLimits:
        names = limit_names(self.system)
        return CommandLimits(
            tuple(self.limit_values[mag] for mag, _ in names),
            tuple(self.limit_values[rate] for _, rate in names),
        )

    def _make_predictor(self, name: str, dx: float) -> Predictor:
        options: dict[str, Any] = {"dx": dx}
        paths = [p for p in self.model_paths if p]
        if paths:
            options["model_paths"] = paths
        predictor = make_predictor(name, self.system, self.controller, self.delays, **options)
        predictor.warmup()
        return self.supervision.wrap(predictor)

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
            self.last_sane_wall = time.monotonic()  # building it is not an odometry gap
            self.get_logger().info(f"predictor switched to {self.predictor_name}")
        if any(key in values for key in self.limit_values):
            for key in self.limit_values:
                self.limit_values[key] = float(values.get(key, self.limit_values[key]))
            self.fb.limiter.limits = self._limits()
        self.odom_frame = str(values.get("odom_frame", self.odom_frame))
        self.base_frame = str(values.get("base_frame", self.base_frame))
        self.odom_timeout = float(values.get("odom_timeout", self.odom_timeout))
        self.publish_predictions = bool(values.get("publish_predictions", self.publish_predictions))
        self.prediction_period = int(values.get("prediction_period", self.prediction_period))
        self.future_tolerance = float(values.get("future_tolerance", self.future_tolerance))
        self.model_paths = list(values.get("model_paths", self.model_paths))
        self.fb.predictor = self.supervision.update(values, self.fb.predictor)
        self.predictor = self.fb.predictor

    # -- state and I/O ---------------------------------------------------------------------
    def _init_state(self) -> None:
        m = self.system.m
        self.dt_ns = dt_to_ns(self.delays.dt)
        self.delay_ns = [dt_to_ns(self.delays.dt) * d for d in self.delays.steps]
        self.steps_d = self.delays.steps
        self.fb.reset()
        self.last_k: int | None = None
        self.last_ns: int | None = None
        self.theta: float | None = None
        self.last_sane_wall = time.monotonic()
        self.timed_out = False
        self.errors = np.full(m, np.nan)
        self.counters: dict[str, int] = {
            "steps": 0,
            "timeouts": 0,
            "limited": 0,
            "nonfinite_cmd": 0,
            "gaps": 0,
            **{f"odom_{f}": 0 for f in ODOM_FAULTS},
        }
        self.buffer = MeasurementBuffer()
        self.clock = ControlClock(self.dt_ns)
        if self.odom_backlog == "latest":
            self.counters["odom_dropped"] = 0
        if self.timer_mode:
            self.counters.update({f"odom_{f}": 0 for f in TIMER_FAULTS})
            self.counters.update(clock_jumps=0, skipped_steps=0)
        elif self._sim_time:
            self.counters["clock_jumps"] = 0
        self._stats = {"compute_sum": 0.0, "compute_max": 0.0, "compute_n": 0}

    def _make_io(self) -> None:
        m = self.system.m
        qos = QoSProfile(depth=QOS_DEPTH, reliability=ReliabilityPolicy.RELIABLE)
        cmd_type = TwistStamped if self.use_stamped else Twist
        self.cmd_pub = self.create_publisher(cmd_type, CMD_TOPIC, qos)
        self._cmd = cmd_type()
        self._cmd_twist = self._cmd.twist if self.use_stamped else self._cmd
        self._cmd_cdr = TwistWriter(m, self.use_stamped)  # the per-step command, as CDR
        self.pred_pubs = [
            self.create_publisher(Odometry, prediction_topic(i), qos) for i in range(m)
        ]
        self._pred_msgs = [OdometryWriter(self.odom_frame, self.base_frame) for _ in range(m)]
        self.status_pub = self.create_publisher(Float64MultiArray, STATUS_TOPIC, qos)
        self._status = Float64MultiArray()
        labels = status_labels(m)
        self._status.layout.dim = [
            MultiArrayDimension(label=",".join(labels), size=len(labels), stride=len(labels))
        ]
        self._status_cdr = ArrayWriter(self._status, len(labels))
        self._row_errors = np.full(m, np.nan)  # status_period > 1: largest e_i since the last row
        self._row_flags = 0
        self.diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, 10)
        self.odom_sub = self.create_subscription(Odometry, ODOM_TOPIC, self._on_odom, qos, raw=True)
        self.references.make_io(lambda: self.odom_frame, lambda: (self.last_ns or 0) / 1e9)
        self.clock_sub = None
        if self.timer_mode and self._sim_time:
            self.clock_sub = self.create_subscription(ClockMsg, CLOCK_TOPIC, self._on_clock, qos)

    # -- the control step --------------------------------------------------------------------
    def _odom_fault(self, odom: OdomSample) -> str | None:
        if not odom.finite():
            return "nonfinite"
        if odom.frame_id != self.odom_frame or odom.child_frame_id != self.base_frame:
            return "wrong_frame"
        if odom.stamp_ns < 0:  # before t = 0: no step of the history
            return "stamp_not_advancing"
        if (self.last_ns is not None and odom.stamp_ns <= self.last_ns) or (
            self.last_k is not None
            and (odom.stamp_ns + self.dt_ns // 2) // self.dt_ns <= self.last_k  # same step
        ):
            return "stamp_not_advancing"
        return None

    def _on_odom(self, msg: bytes | Odometry) -> None:
        """One control step (raw CDR from the subscription, or a deserialised message)."""
        start = time.perf_counter()
        odom = odom_sample(msg) if isinstance(msg, Odometry) else parse_odometry_cdr(msg)
        if self.timer_mode:
            self._take_odom(odom)
            return
        fault = self._odom_fault(odom)
        if fault is not None:
            self.counters[f"odom_{fault}"] += 1
            self.get_logger().warn(
                f"odom rejected: {fault.replace('_', ' ')}", throttle_duration_sec=1.0
            )
            return
        ns = odom.stamp_ns
        k = (ns + self.dt_ns // 2) // self.dt_ns
        flags = 0
        if self.last_k is not None and k > self.last_k + 1:
            self.counters["gaps"] += 1
            flags |= FLAG_GAP
        x = odom.state(self.theta)
        if self.references.pending:
            self.references.publish()  # from the first step on, when the logger listens
        step = self.fb.step(x, k)
        flags |= self._step_flags(step)
        self._publish_step(ns, step.u, step.prediction.P)
        flags |= self.supervision.step_flags(self.fb.predictor)
        self.errors = step.errors
        self.last_k, self.last_ns, self.theta = k, ns, float(x[2])
        self.last_sane_wall = time.monotonic()
        self.timed_out = False
        self.counters["steps"] += 1
        self._status_row(ns, flags, start)

    # -- the timer trigger (docs/timing.md) ---------------------------------------------------
    def _now_ns(self) -> int | None:
        """The node's clock: the last /clock received with sim time (None before it), else ROS
        time."""
        if self.clock_sub is not None:
            return self.clock.last_ns
        return int(self.get_clock().now().nanoseconds)

    def _timer_fault(self, odom: OdomSample) -> str | None:
        if fault := self._odom_fault_timer(odom):
            return fault
        now = self._now_ns()
        if now is not None:
            if odom.stamp_ns > now + self.dt_ns + round(self.future_tolerance * 1e9):
                return "future"
            if now - odom.stamp_ns > round(self.max_odom_age * 1e9):
                return "too_old"
        return None

    def _odom_fault_timer(self, odom: OdomSample) -> str | None:
        if not odom.finite():
            return "nonfinite"
        if odom.frame_id != self.odom_frame or odom.child_frame_id != self.base_frame:
            return "wrong_frame"
        if odom.stamp_ns < 0 or (self.last_ns is not None and odom.stamp_ns <= self.last_ns):
            return "stamp_not_advancing"
        return None

    def _take_odom(self, odom: OdomSample) -> None:
        """Trigger timer: a sane sample goes into the buffer for the next control steps."""
        fault = self._timer_fault(odom)
        if fault is not None:
            self.counters[f"odom_{fault}"] += 1
            self.get_logger().warn(
                f"odom rejected: {fault.replace('_', ' ')}", throttle_duration_sec=1.0
            )
            return
        x = odom.state(self.theta)
        self.buffer.push(odom.stamp_ns * 1e-9, x)
        self.last_ns, self.theta = odom.stamp_ns, float(x[2])
        self.last_sane_wall = time.monotonic()

    def _on_clock(self, msg: ClockMsg) -> None:
        """A /clock message (sim time): odometry received so far first, then the step, if due."""
        while (odom := TimerWaiter.take(self.odom_sub)) is not None:
            self._on_odom(odom)
        self._read_clock(stamp_ns(msg.clock))

    def _on_wall(self) -> None:
        self._read_clock(int(self.get_clock().now().nanoseconds))

    def wall_due_s(self) -> float:
        """Seconds of ROS time to the next control step (trigger timer without sim time)."""
        return (self.clock.next_due_ns() - int(self.get_clock().now().nanoseconds)) * 1e-9

    def _read_clock(self, now_ns: int) -> None:
        k, jumped = self.clock.read(now_ns)
        if jumped:
            self._clock_jump(now_ns)
        if k is not None:
            self._tick(k)

    def _on_time_jump(self, jump: TimeJump) -> None:
        """Trigger odom with sim time: /clock went back before the last odometry (a simulation
        reset), so the history restarts and odometry on the new clock is taken again."""
        now_ns = int(self.get_clock().now().nanoseconds)
        if jump.delta.nanoseconds < 0 and self.last_ns is not None and now_ns < self.last_ns:
            self._clock_jump(now_ns)

    def _clock_jump(self, now_ns: int) -> None:
        """The clock went back (sim time reset): a new episode, from a new history."""
        self.counters["clock_jumps"] += 1
        self.get_logger().warn(
            f"clock jumped back to {now_ns * 1e-9:.6f} s: command history restarted",
            throttle_duration_sec=1.0,
        )
        self.fb.reset()
        self.buffer.clear()
        self.last_k = self.last_ns = None
        self.theta = None
        self.timed_out = False

    def _tick(self, k: int) -> None:
        """The control step at t_c = k dt from the latest sane odometry with t_m <= t_c."""
        start = time.perf_counter()
        t_c = k * self.delays.dt
        sample = self.buffer.latest(t_c, self.delays.dt)
        if sample is None:
            return  # no odometry yet (or none since a timeout / clock jump)
        if k * self.dt_ns - round(sample.t * 1e9) > round(self.max_odom_age * 1e9):
            self.counters["skipped_steps"] += 1
            self.get_logger().warn(
                f"step {k}: latest odometry is {t_c - sample.t:.3f} s old; nothing sent",
                throttle_duration_sec=1.0,
            )
            return
        flags = 0
        if self.last_k is not None and k > self.last_k + 1:
            self.counters["gaps"] += 1
            flags |= FLAG_GAP
        if self.references.pending:
            self.references.publish()
        step = self.fb.step_measured(sample.x, sample.t, k, new=not sample.used)
        sample.used = True
        flags |= self._step_flags(step)
        ns = k * self.dt_ns
        self._publish_step(ns, step.u, step.prediction.P)
        flags |= self.supervision.step_flags(self.fb.predictor)
        if not np.isnan(step.errors).all():
            self.errors = step.errors
        self.last_k = k
        self.timed_out = False
        self.counters["steps"] += 1
        self._status_row(ns, flags, start, step.errors)

    def _dropped_odom(self, n: int) -> None:
        """Odometry passed over for a newer message (``odom_backlog: latest``)."""
        self.counters["odom_dropped"] += n

    def _step_flags(self, step: Any) -> int:
        """The step's fault flags (resumed, non-finite, limited), counted and logged."""
        flags = FLAG_RESUMED if step.resumed else 0
        if step.nonfinite:
            self.counters["nonfinite_cmd"] += 1
            self.get_logger().error(
                "predictor gave a non-finite command; sending zero", throttle_duration_sec=1.0
            )
            flags |= FLAG_NONFINITE_CMD
        if step.limited:
            self.counters["limited"] += 1
            flags |= FLAG_LIMITED
        return flags

    def _publish_step(self, ns: int, u: np.ndarray, p: np.ndarray) -> None:
        self.cmd_pub.publish(self._cmd_cdr.write(u.tolist(), ns))
        k = (ns + self.dt_ns // 2) // self.dt_ns
        if self.publish_predictions and k % self.prediction_period == 0:
            for i in range(self.system.m):
                self.pred_pubs[i].publish(self._pred_msgs[i].write(ns + self.delay_ns[i], p[i]))

    def _status_row(
        self, ns: int, flags: int, start: float, errors: np.ndarray | None = None
    ) -> None:
        compute_ms = (time.perf_counter() - start) * 1e3
        stats = self._stats
        stats["compute_sum"] += compute_ms
        stats["compute_n"] += 1
        stats["compute_max"] = max(stats["compute_max"], compute_ms)
        errors = self.errors if errors is None else errors
        if self.status_period > 1:
            np.fmax(self._row_errors, errors, out=self._row_errors)
            self._row_flags |= flags
            if ((ns + self.dt_ns // 2) // self.dt_ns) % self.status_period:
                return
            errors, flags = self._row_errors, self._row_flags
            self._row_flags = 0
        self.status_pub.publish(
            self._status_cdr.write([ns * 1e-9, compute_ms, *errors.tolist(), float(flags)])
        )
        if self.status_period > 1:
            self._row_errors.fill(np.nan)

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

    def _watchdog(self) -> None:
        """Zero command after odom_timeout s (wall) without sane odometry. With sim time, only
        while sim time has moved past the last odometry: a paused simulation is not a fault."""
        if self.last_k is None or self.timed_out:
            return
        if time.monotonic() - self.last_sane_wall < self.odom_timeout:
            return
        if self.timer_mode:
            now = self._now_ns()
            if self._sim_time and (now is None or now <= (self.last_ns or 0)):
                return
        elif self._sim_time and self.get_clock().now().nanoseconds <= (self.last_ns or 0):
            return
        self.timed_out = True
        self.counters["timeouts"] += 1
        zero = np.zeros(self.system.m)
        fill_twist(self._cmd_twist, zero)
        if self.timer_mode:  # stamped, recorded and acting from the step of the node's clock
            k_zero = (self._now_ns() or 0) // self.dt_ns
            self.fb.send_between(zero, k_zero)
            self.buffer.clear()  # steps resume from odometry received after the timeout
            if self.use_stamped:
                set_stamp(self._cmd.header.stamp, k_zero * self.dt_ns)
            self.cmd_pub.publish(self._cmd)
            self.get_logger().warn(
                f"no sane odometry for {self.odom_timeout:g} s: zero command sent "
                f"(from step {k_zero})",
                throttle_duration_sec=1.0,
            )
            return
        self.fb.send_between(zero)
        if self.use_stamped:
            self._cmd.header.stamp = self.get_clock().now().to_msg()
        self.cmd_pub.publish(self._cmd)
        self.get_logger().warn(
            f"no sane odometry for {self.odom_timeout:g} s: zero command sent",
            throttle_duration_sec=1.0,
        )

    def _publish_diagnostics(self) -> None:
        c, stats = self.counters, self._stats
        faults = sum(c.get(f"odom_{f}", 0) for f in ODOM_FAULTS + TIMER_FAULTS)
        faults += c["timeouts"] + c["nonfinite_cmd"] + c.get("clock_jumps", 0)
        status = DiagnosticStatus(name="predictor_node: predictor", hardware_id=self.get_name())
        status.level = DiagnosticStatus.OK if faults == 0 else DiagnosticStatus.WARN
        if self.timed_out:
            status.level = DiagnosticStatus.ERROR
        status.message = (
            f"{self.predictor_name}: {c['steps']} steps"
            + (f", {faults} faults" if faults else "")
            + (", odometry timed out" if self.timed_out else "")
        )
        mean = stats["compute_sum"] / max(stats["compute_n"], 1)
        values: dict[str, object] = {
            "predictor": self.predictor_name,
            **self.supervision.values(self.fb.predictor),
            **c,
            "compute_ms_mean": f"{mean:.4f}",
            "compute_ms_max": f"{stats['compute_max']:.4f}",
        }
        for i in range(self.system.m):
            values[f"e_{i + 1}"] = f"{self.errors[i]:.3e}"
            values[f"e_{i + 1}_max"] = f"{self.max_error[i]:.3e}"
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        stats.update(compute_sum=0.0, compute_max=0.0, compute_n=0)
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(msg)


def _report(node: PredictorNode) -> None:
    c = node.counters
    write_summary(
        node.summary_file,
        {
            "node": node.get_name(),
            "state": "stopped",
            "steps": c["steps"],
            "counters": dict(c),
            "max_prediction_error": node.max_error.tolist(),
            "reference": node.references.label,
        },
    )
    print(
        f"predictor_node stopped: {c['steps']} steps, cpu {time.process_time():.3f} s, "
        f"max e = {node.max_error.tolist()}, counters {c}",
        file=sys.stderr,
        flush=True,
    )


def spin(node: Node) -> None:
    """Odometry messages straight to the control step; timers and parameters in between."""
    assert isinstance(node, PredictorNode)
    try:
        if node.timer_mode:
            spin_timer(
                node,
                node.odom_sub,
                node._on_odom,
                node.clock_sub,
                node._on_clock,
                node._on_wall,
                node.wall_due_s,
            )
        else:
            spin_waiting(
                node,
                node.odom_sub,
                node._on_odom,
                latest=lambda: node.odom_backlog == "latest",
                dropped=node._dropped_odom,
            )
    finally:
        _report(node)


def main(args: list[str] | None = None) -> int:
    return run_node(PredictorNode, args, spin)


if __name__ == "__main__":
    raise SystemExit(main())
