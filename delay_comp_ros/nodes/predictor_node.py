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
"""

from __future__ import annotations

import math
import sys
import time
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from delay_comp_ros.conventions import dt_to_ns
from delay_comp_ros.core.delays import Delays
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.loop import PredictorFeedback
from delay_comp_ros.core.predictors import Predictor
from delay_comp_ros.core.registry import (
    CONTROLLERS,
    PREDICTORS,
    SYSTEMS,
    make_controller,
    make_predictor,
    make_system,
)
from delay_comp_ros.nodes.convert import (
    OdometryWriter,
    OdomSample,
    fill_twist,
    odom_sample,
    parse_odometry_cdr,
    set_stamp,
)
from delay_comp_ros.nodes.params import (
    NodeConfigError,
    check_range,
    check_system,
    config_call,
    declare,
    describe,
    set_result,
)
from delay_comp_ros.nodes.spin import run_node, spin_waiting
from delay_comp_ros.nodes.supervision import Supervision
from delay_comp_ros.nodes.validation import warn_unknown_parameters

QOS_DEPTH = 1000
#: fault_flags bits in predictor/status (README, "Faults and safety")
FLAG_LIMITED = 1  # the command was clipped by a magnitude or rate limit
FLAG_NONFINITE_CMD = 2  # the predictor gave a non-finite command: zero sent instead
FLAG_GAP = 4  # steps were missing since the previous odometry
FLAG_RESUMED = 8  # first step after an odometry timeout
#: rejected odometry, counted (no status row is published for a rejected message)
ODOM_FAULTS = ("nonfinite", "stamp_not_advancing", "wrong_frame")
LIMIT_NAMES = ("max_omega", "max_v", "max_omega_rate", "max_v_rate")


def status_labels(m: int) -> list[str]:
    """Column labels of predictor/status."""
    return ["t", "compute_ms", *(f"e_{i + 1}" for i in range(m)), "fault_flags"]


class PredictorNode(Node):
    """Thin wrapper of PredictorFeedback: one control step per odometry message."""

    def __init__(self) -> None:
        super().__init__("predictor_node")
        self.exit_code = 0
        self._declare_parameters()
        self.fb = PredictorFeedback(
            self.system, self.controller, self.delays, self.predictor, self.initial_history
        )
        self._init_state()
        self._make_io()
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        watch = min(0.05, self.odom_timeout / 4)
        self._watch_timer = self.create_timer(watch, self._watchdog, clock=steady)
        self._diag_timer = self.create_timer(
            self.diagnostics_period, self._publish_diagnostics, clock=steady
        )
        warn_unknown_parameters(self)
        self.get_logger().info(
            f"predictor_node ready: predictor={self.predictor_name}, system={self.system.name}, "
            f"dt={self.delays.dt:g} s, delays={list(self.delays.seconds)} s"
        )

    # -- parameters ------------------------------------------------------------------------
    def _declare_parameters(self) -> None:
        ro = {"read_only": True}
        name = declare(
            self, "system", "unicycle", describe("plant model", choices=list(SYSTEMS), **ro)
        )
        self.system = check_system(make_system(name))
        ctrl = declare(
            self,
            "controller",
            self.system.default_controller,
            describe("delay-free controller kappa", choices=list(CONTROLLERS), **ro),
        )
        self.controller = config_call(lambda: make_controller(ctrl, self.system), "controller")
        dt = declare(self, "dt", 0.001, describe("step length, s", float_range=(1e-6, 1.0), **ro))
        delays = declare(
            self,
            "delays",
            list(self.system.default_delays),
            describe("input delays D_i, s (multiples of dt, sorted)", **ro),
        )
        self.delays = config_call(lambda: Delays(tuple(delays), dt), "delays")
        hist = declare(
            self,
            "initial_history",
            [0.0] * self.system.m,
            describe("commands assumed in flight before the first one", **ro),
        )
        if len(hist) != self.system.m or not all(math.isfinite(v) for v in hist):
            raise NodeConfigError(
                f"parameter 'initial_history': {list(hist)} not accepted; "
                f"expected {self.system.m} finite numbers"
            )
        self.initial_history = np.array(hist, dtype=np.float64)
        self.dx = declare(
            self, "dx", 0.001, describe("fixed_point grid spacing (1/N)", float_range=(1e-5, 0.5))
        )
        self.model_paths = declare(
            self,
            "model_paths",
            [""],
            describe("checkpoints of a neural predictor, one per P_i (empty: the shipped models)"),
        )
        self.predictor_name = declare(
            self,
            "predictor",
            "exact",
            describe("predictor, settable live", choices=list(PREDICTORS)),
        )
        self.supervision = Supervision(self)
        self.predictor = config_call(
            lambda: self._make_predictor(self.predictor_name, self.dx), "predictor"
        )
        self.use_stamped = declare(
            self, "use_stamped_cmd", False, describe("cmd_vel is TwistStamped", **ro)
        )
        self.odom_frame = declare(self, "odom_frame", "odom", describe("expected odometry frame"))
        self.base_frame = declare(self, "base_frame", "base_link", describe("expected child frame"))
        self.odom_timeout = declare(
            self,
            "odom_timeout",
            0.5,
            describe(
                "wall seconds without sane odometry before a zero command",
                float_range=(1e-3, 3600.0),
            ),
        )
        self.limits = np.zeros(4)
        for i, key in enumerate(LIMIT_NAMES):
            self.limits[i] = declare(
                self,
                key,
                0.0,
                describe(f"{key.replace('_', ' ')} limit (0 = no limit)", float_range=(0.0, 1e9)),
            )
        self.publish_predictions = declare(
            self, "publish_predictions", True, describe("publish prediction_i")
        )
        self.diagnostics_period = declare(
            self,
            "diagnostics_period",
            1.0,
            describe(
                "wall seconds between /diagnostics messages", float_range=(0.01, 3600.0), **ro
            ),
        )
        self.add_on_set_parameters_callback(self._on_set)

    def _make_predictor(self, name: str, dx: float) -> Predictor:
        options: dict[str, Any] = {"dx": dx}
        paths = [p for p in self.model_paths if p]
        if paths:
            options["model_paths"] = paths
        predictor = make_predictor(name, self.system, self.controller, self.delays, **options)
        predictor.warmup()
        return self.supervision.wrap(predictor)

    def _on_set(self, params: list[Parameter]) -> SetParametersResult:
        """Validate live changes; a new predictor is built before it is accepted."""
        values = {p.name: p.value for p in params}
        if reason := self.supervision.check(values):
            return set_result(reason)
        for key in LIMIT_NAMES:
            if key in values and (reason := check_range(key, float(values[key]), 0.0, 1e9)):
                return set_result(reason)
        if "odom_timeout" in values and (
            reason := check_range("odom_timeout", float(values["odom_timeout"]), 1e-3, 3600.0)
        ):
            return set_result(reason)
        if "predictor" in values or "dx" in values:
            name = str(values.get("predictor", self.predictor_name))
            if name not in PREDICTORS:
                return set_result(
                    f"parameter 'predictor': {name!r} not accepted; expected one "
                    f"of: {', '.join(PREDICTORS)}"
                )
            dx = float(values.get("dx", self.dx))
            try:
                predictor = self._make_predictor(name, dx)
            except (ConfigError, OSError, ValueError) as err:
                return set_result(f"parameter 'predictor': {name!r} cannot be used: {err}")
            self.predictor, self.predictor_name, self.dx = predictor, name, dx
            self.fb.predictor = predictor
            self.last_sane_wall = time.monotonic()  # building it is not an odometry gap
            self.get_logger().info(f"predictor switched to {name}")
        for i, key in enumerate(LIMIT_NAMES):
            if key in values:
                self.limits[i] = float(values[key])
        self.odom_frame = str(values.get("odom_frame", self.odom_frame))
        self.base_frame = str(values.get("base_frame", self.base_frame))
        self.odom_timeout = float(values.get("odom_timeout", self.odom_timeout))
        self.publish_predictions = bool(values.get("publish_predictions", self.publish_predictions))
        self.predictor = self.fb.predictor = self.supervision.update(values, self.fb.predictor)
        return set_result(None)

    # -- state and I/O ---------------------------------------------------------------------
    def _init_state(self) -> None:
        m, n = self.system.m, self.system.n
        self.dt_ns = dt_to_ns(self.delays.dt)
        self.delay_ns = [dt_to_ns(self.delays.dt) * d for d in self.delays.steps]
        self.steps_d = self.delays.steps
        self._ring = self.delays.max_steps + 1
        self._pred = np.full((m, self._ring, n), np.nan)  # P_i stored at its target step
        self._pred_k = np.full((m, self._ring), -1, dtype=np.int64)
        self.last_k: int | None = None
        self.last_ns: int | None = None
        self.theta: float | None = None
        self.prev_u = self.initial_history.copy()
        self.last_sane_wall = time.monotonic()
        self.timed_out = False
        self.zero_pending = False  # a zero command was sent after a timeout, not yet in history
        self.errors = np.full(m, np.nan)
        self.counters: dict[str, int] = {
            "steps": 0,
            "timeouts": 0,
            "limited": 0,
            "nonfinite_cmd": 0,
            "gaps": 0,
            **{f"odom_{f}": 0 for f in ODOM_FAULTS},
        }
        self._stats = {"compute_sum": 0.0, "compute_max": 0.0, "compute_n": 0}
        self.max_error = np.zeros(m)

    def _make_io(self) -> None:
        m = self.system.m
        qos = QoSProfile(depth=QOS_DEPTH, reliability=ReliabilityPolicy.RELIABLE)
        cmd_type = TwistStamped if self.use_stamped else Twist
        self.cmd_pub = self.create_publisher(cmd_type, "cmd_vel", qos)
        self._cmd = cmd_type()
        self._cmd_twist = self._cmd.twist if self.use_stamped else self._cmd
        self.pred_pubs = [
            self.create_publisher(Odometry, f"prediction_{i + 1}", qos) for i in range(m)
        ]
        self._pred_msgs = [OdometryWriter(self.odom_frame, self.base_frame) for _ in range(m)]
        self.status_pub = self.create_publisher(Float64MultiArray, "predictor/status", qos)
        self._status = Float64MultiArray()
        labels = status_labels(m)
        self._status.layout.dim = [
            MultiArrayDimension(label=",".join(labels), size=len(labels), stride=len(labels))
        ]
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.odom_sub = self.create_subscription(Odometry, "odom", self._on_odom, qos, raw=True)

    # -- the control step --------------------------------------------------------------------
    def _odom_fault(self, odom: OdomSample) -> str | None:
        if not odom.finite():
            return "nonfinite"
        if odom.frame_id != self.odom_frame or odom.child_frame_id != self.base_frame:
            return "wrong_frame"
        if odom.stamp_ns < 0:  # before t = 0: no step of the history
            return "stamp_not_advancing"
        if self.last_ns is not None and (
            odom.stamp_ns <= self.last_ns
            or (odom.stamp_ns + self.dt_ns // 2) // self.dt_ns <= self.last_k  # same step
        ):
            return "stamp_not_advancing"
        return None

    def _on_odom(self, msg: bytes | Odometry) -> None:
        """One control step (raw CDR from the subscription, or a deserialised message)."""
        start = time.perf_counter()
        odom = odom_sample(msg) if isinstance(msg, Odometry) else parse_odometry_cdr(msg)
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
        history = self.fb.history
        if self.zero_pending:
            self.zero_pending = False
            flags |= FLAG_RESUMED
            if history.next_step < k:
                history.record(history.next_step, np.zeros(self.system.m))
        x = odom.state(self.theta)
        u, prediction = self.fb.predictor.control(x, k, history)
        u, safety = self._safe(u)
        history.record(k, u)
        self._publish_step(ns, k, x, u, prediction.P)
        flags |= safety | self.supervision.step_flags(self.fb.predictor)
        self.last_k, self.last_ns, self.theta = k, ns, float(x[2])
        self.last_sane_wall = time.monotonic()
        self.timed_out = False
        self.counters["steps"] += 1
        self._status_row(ns, k, x, flags, start)

    def _safe(self, u: np.ndarray) -> tuple[np.ndarray, int]:
        """Command safety: never a non-finite command; magnitude and rate limits (0 = off)."""
        flags = 0
        if not np.isfinite(u).all():
            self.counters["nonfinite_cmd"] += 1
            self.get_logger().error(
                "predictor gave a non-finite command; sending zero", throttle_duration_sec=1.0
            )
            u = np.zeros_like(u)
            flags |= FLAG_NONFINITE_CMD
        if self.limits.any():
            limited = u.copy()
            for i in range(min(2, u.size)):
                rate = self.limits[2 + i] * self.delays.dt
                if rate > 0:
                    limited[i] = min(max(limited[i], self.prev_u[i] - rate), self.prev_u[i] + rate)
                if self.limits[i] > 0:
                    limited[i] = min(max(limited[i], -self.limits[i]), self.limits[i])
            if not np.array_equal(limited, u):
                self.counters["limited"] += 1
                flags |= FLAG_LIMITED
            u = limited
        self.prev_u = u
        return u, flags

    def _publish_step(self, ns: int, k: int, x: np.ndarray, u: np.ndarray, p: np.ndarray) -> None:
        if self.use_stamped:
            set_stamp(self._cmd.header.stamp, ns)
        fill_twist(self._cmd_twist, u)
        self.cmd_pub.publish(self._cmd)
        for i, d in enumerate(self.steps_d):
            slot = (k + d) % self._ring
            self._pred[i, slot] = p[i]
            self._pred_k[i, slot] = k + d
            if self.publish_predictions:
                self.pred_pubs[i].publish(self._pred_msgs[i].write(ns + self.delay_ns[i], p[i]))

    def _status_row(self, ns: int, k: int, x: np.ndarray, flags: int, start: float) -> None:
        slot = k % self._ring
        for i in range(self.system.m):
            if self._pred_k[i, slot] == k:
                self.errors[i] = float(np.linalg.norm(self._pred[i, slot] - x))
                self.max_error[i] = max(self.max_error[i], self.errors[i])
            else:
                self.errors[i] = math.nan
        compute_ms = (time.perf_counter() - start) * 1e3
        stats = self._stats
        stats["compute_sum"] += compute_ms
        stats["compute_n"] += 1
        stats["compute_max"] = max(stats["compute_max"], compute_ms)
        self._status.data = [ns * 1e-9, compute_ms, *self.errors.tolist(), float(flags)]
        self.status_pub.publish(self._status)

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
        if self._sim_time and self.get_clock().now().nanoseconds <= (self.last_ns or 0):
            return
        self.timed_out = True
        self.zero_pending = True
        self.counters["timeouts"] += 1
        self.prev_u = np.zeros(self.system.m)
        if self.use_stamped:
            self._cmd.header.stamp = self.get_clock().now().to_msg()
        fill_twist(self._cmd_twist, self.prev_u)
        self.cmd_pub.publish(self._cmd)
        self.get_logger().warn(
            f"no sane odometry for {self.odom_timeout:g} s: zero command sent",
            throttle_duration_sec=1.0,
        )

    def _publish_diagnostics(self) -> None:
        c, stats = self.counters, self._stats
        faults = sum(c[f"odom_{f}"] for f in ODOM_FAULTS) + c["timeouts"] + c["nonfinite_cmd"]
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
        spin_waiting(node, node.odom_sub, node._on_odom)
    finally:
        _report(node)


def main(args: list[str] | None = None) -> int:
    return run_node(PredictorNode, args, spin)


if __name__ == "__main__":
    raise SystemExit(main())
