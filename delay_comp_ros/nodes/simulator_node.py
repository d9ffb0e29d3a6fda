"""simulator_node: the plant behind one delay queue per input (core DelayedPlant), over ROS.

Subscribes ``cmd_vel`` (Twist, or TwistStamped with ``use_stamped_cmd``); publishes ``odom``
(nav_msgs/Odometry at t_k, twist = the plant's twist on the step that ended at t_k: the
commands applied, or the physics drive's wheel odometry),
``applied_cmd`` (TwistStamped stamped t_k: the commands applied on step k, after the delays),
``/clock`` and ``/diagnostics``.

Modes (parameter ``mode``):

* ``lockstep``: publish /clock t_k and odom X_k, wait up to ``lockstep_timeout`` s (wall) for
  the command of step k, then step the plant and publish X_{k+1}. Deterministic and as fast as
  the loop allows. The command of step k is, with plain Twist, the first one received after
  odom X_k was published; with TwistStamped, the first one stamped t_k or later (older ones are
  counted as stale and dropped). On a miss (no command in time) or a rejected (non-finite)
  command the hold policy decides: ``hold_last`` applies the previous command again (what the
  predictor's command history assumes for a missing step), ``zero`` applies zeros. Misses are
  counted and reported.
* ``realtime``: a wall-clock tick every dt steps the plant; ticks without a new command are
  counted as late, ticks that start more than dt after their due time as missed, and the
  achieved rate is reported. With plain Twist the plant takes the latest command received.
  With TwistStamped each command enters a stamp-indexed queue (core ``StampQueue``, SPEC §6):
  input i of a command stamped s acts from step round(s / dt) + d_i, so any arrival before then
  costs nothing; one that arrives after is counted ``too_late`` and acts at once.

``delay_schedule`` (YAML, docs/timing.md; kinematic plant): input i of the command of step q
acts from t_q + D_i(t_q) (core VaryingDelayedPlant); one arriving after a newer one: ``dropped``.

Realism (defaults off, docs/real-robot.md):

* ``odom_rate`` (Hz, 0 = every step): odometry is sampled at steps round(j / (odom_rate dt)),
  j = 0, 1, ...; the plant still integrates at dt and /clock still ticks every step.
* ``odom_latency`` (s): a sample of step k, stamped t_k, is published at step
  k + round(odom_latency / dt) (before that step's /clock), in both modes.
* ``link_delay``, ``link_jitter`` (s, realtime only): each received command is held back by
  link_delay + |U(-link_jitter, link_jitter)| of wall time (seeded with ``seed``) before the
  plant takes it; commands may so overtake each other. Ignored (with a warning) in lockstep.

The node exits with code 0 once t >= T (``T`` > 0), after a short linger so that reliable
subscribers receive the last messages.
"""

from __future__ import annotations

import math
import time
from collections import deque
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg

from delay_comp_ros.conventions import (
    APPLIED_TOPIC,
    CLOCK_TOPIC,
    CMD_TOPIC,
    DIAGNOSTICS_TOPIC,
    ODOM_TOPIC,
    dt_to_ns,
)
from delay_comp_ros.core.delay_schedule import DelaySchedule, load_schedule
from delay_comp_ros.core.stamp_queue import StampQueue
from delay_comp_ros.core.types import step_of_ns
from delay_comp_ros.core.varying import VaryingDelayedPlant, VaryingDelayLine
from delay_comp_ros.nodes.cdr import ClockWriter, TwistWriter, parse_twist_cdr
from delay_comp_ros.nodes.convert import OdometryWriter
from delay_comp_ros.nodes.link import DelayLink
from delay_comp_ros.nodes.params import (
    NodeConfigError,
    config_call,
    declare_all,
    declare_system,
    on_change,
)
from delay_comp_ros.nodes.physics_params import physics_options
from delay_comp_ros.nodes.robot_model_param import node_robot_model
from delay_comp_ros.nodes.simulator_episode import Episode
from delay_comp_ros.nodes.simulator_params import simulator_params
from delay_comp_ros.nodes.spin import run_node
from delay_comp_ros.nodes.summary import write_summary
from delay_comp_ros.nodes.validation import warn_unknown_parameters
from delay_comp_ros.physics.plants import Plant, make_plant

QOS_DEPTH = 1000


class SimulatorNode(Node):
    """Thin wrapper of DelayedPlant: one plant step per control step."""

    def __init__(self) -> None:
        super().__init__("simulator_node")
        self.exit_code = 0
        self._declare_parameters()
        self.plant: Plant = (
            make_plant(
                self.plant_name,
                self.system,
                self.delays,
                self.x0,
                self.initial_history,
                self.noise,
                self.seed,
                self.physics,
                self.actuators,
            )
            if self.schedule is None
            else self._scheduled_plant(self.schedule)
        )
        m = self.system.m
        self.n_steps = round(self.T / self.delays.dt) if self.T > 0 else 0
        self.dt_ns = dt_to_ns(self.delays.dt)
        # the command used on the current step; before the first one, the initial history (what
        # the predictor assumes was sent before step 0)
        self.command = self.initial_history.copy()
        self._incoming = np.zeros(m)
        self.cmd_ready = False
        self.done = False
        self.counters = dict.fromkeys(("commands", "misses", "rejected", "stale", "late"), 0)
        self.stamp_queue: StampQueue | VaryingDelayLine | None = None
        if self.use_stamped and self.mode == "realtime":
            self.stamp_queue = (
                StampQueue(self.delays, self.initial_history)
                if self.schedule is None
                else VaryingDelayLine(self.schedule, self.initial_history, stamped=True)
            )
            self.plant.line = self.stamp_queue
            self.counters["too_late"] = 0
        line = getattr(self.plant, "line", None)
        self.varying_line = line if isinstance(line, VaryingDelayLine) else None
        if self.varying_line is not None:
            self.counters["dropped"] = 0  # commands that arrived after a newer one
        self._odom_every_step = self.odom_rate == 0.0 and self.odom_latency_steps == 0
        self._odom_period = 1.0 / (self.odom_rate * self.delays.dt) if self.odom_rate else 1.0
        self._odom_samples = 0
        self._odom_queue: deque[tuple[int, bytes]] = deque()
        # (stamp ns, command): the commands held back by the link (realtime only)
        self.link: DelayLink[tuple[int, tuple[float, ...]]] = DelayLink(
            self.link_delay, self.link_jitter, self.seed
        )
        self._twist_prev = np.zeros(m)
        self._make_io()
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._start_wall = time.monotonic()
        self._ticks = 0
        self._diag_timer = self.create_timer(
            self.diagnostics_period, self.publish_diagnostics, clock=steady
        )
        warn_unknown_parameters(self)
        self._missed_ticks = 0
        self._published_at = 0.0
        self._rtt_sum = self._rtt_max = 0.0

    # -- parameters ------------------------------------------------------------------------
    def _declare_parameters(self) -> None:
        self.system = declare_system(self)
        self.system_name = self.system.name
        self.table = simulator_params(self.system)
        p = declare_all(self, self.table)
        self.mode = p["mode"]
        self.delays, self.actuators, _, self.system = node_robot_model(p, self.system)
        self.schedule_file = p["delay_schedule"]
        self.schedule = config_call(
            lambda: load_schedule(self.schedule_file, self.system.m, p["dt"]), "delay_schedule"
        )
        self.T = p["T"]
        self.x0 = np.array(p["x0"], dtype=np.float64)
        self.initial_history = np.array(p["initial_history"], dtype=np.float64)
        self.noise, self.seed = p["noise"], p["seed"]
        self.plant_name, self.physics = p["plant"], physics_options(p)
        self.odom_rate, self.odom_latency = p["odom_rate"], p["odom_latency"]
        if self.odom_rate and self.odom_rate * self.delays.dt > 1.0 + 1e-9:
            raise NodeConfigError(
                f"odom_rate: {self.odom_rate:g} not accepted; give at most 1/dt = "
                f"{1.0 / self.delays.dt:g} Hz, or 0 for every step"
            )
        self.odom_latency_steps = round(self.odom_latency / self.delays.dt)
        self.link_delay, self.link_jitter = p["link_delay"], p["link_jitter"]
        self.use_stamped = p["use_stamped_cmd"]
        self.odom_frame, self.base_frame = p["odom_frame"], p["base_frame"]
        self.lockstep_timeout, self.hold_policy = p["lockstep_timeout"], p["hold_policy"]
        self.wait_for_subscribers = p["wait_for_subscribers"]
        self.startup_timeout = p["startup_timeout"]
        self.publish_clock = p["publish_clock"]
        self.diagnostics_period = p["diagnostics_period"]
        self.summary_file = p["summary_file"]
        on_change(self, self.table, self._apply)

    def _scheduled_plant(self, schedule: DelaySchedule) -> VaryingDelayedPlant:
        """The kinematic plant behind the delay schedule."""
        if self.plant_name != "kinematic" or self.physics.drive_settings().limits.active:
            raise NodeConfigError(
                "parameter 'delay_schedule': not accepted with a physics plant or drive limits; "
                "give plant kinematic without limits"
            )
        x0, history = self.x0, self.initial_history
        return VaryingDelayedPlant(self.system, schedule, x0, history, self.noise, self.seed)

    def _apply(self, values: dict[str, Any]) -> None:
        self.hold_policy = values.get("hold_policy", self.hold_policy)
        self.lockstep_timeout = values.get("lockstep_timeout", self.lockstep_timeout)

    def write_summary(self, state: str, **data: Any) -> None:
        """The summary file (parameter ``summary_file``) with this state."""
        write_summary(self.summary_file, {"node": self.get_name(), "state": state, **data})

    # -- I/O ---------------------------------------------------------------------------------
    def _make_io(self) -> None:
        qos = QoSProfile(depth=QOS_DEPTH, reliability=ReliabilityPolicy.RELIABLE)
        self.odom_pub = self.create_publisher(Odometry, ODOM_TOPIC, qos)
        self.applied_pub = self.create_publisher(TwistStamped, APPLIED_TOPIC, qos)
        self.clock_pub = self.create_publisher(ClockMsg, CLOCK_TOPIC, qos)
        self.diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, 10)
        cmd_type = TwistStamped if self.use_stamped else Twist
        self.cmd_sub = self.create_subscription(cmd_type, CMD_TOPIC, self.on_cmd, qos, raw=True)
        self._odom = OdometryWriter(self.odom_frame, self.base_frame)
        self._applied_cdr = TwistWriter(self.system.m, True, self.base_frame)  # CDR, per step
        self._clock_cdr = ClockWriter()

    @property
    def link_active(self) -> bool:
        """Whether received commands are held back by the link (realtime only)."""
        return self.mode == "realtime" and self.link.enabled

    def on_cmd(self, msg: bytes) -> None:
        """A cmd_vel message (CDR bytes): to the plant, or held back by the link."""
        cmd = parse_twist_cdr(msg, self.system.m, self.use_stamped)
        if self.link_active:
            self.link.hold(cmd)
            return
        self._take_cmd(*cmd)

    def release_link(self, now: float) -> float | None:
        """Hand the commands whose link hold-back has passed to the plant; the next release."""
        return self.link.release(now, lambda cmd: self._take_cmd(*cmd))

    def _take_cmd(self, ns: int, cmd: tuple[float, ...]) -> None:
        """A command u stamped ns (TwistStamped; 0 for Twist) reaches the plant."""
        if not all(map(math.isfinite, cmd)):
            self.counters["rejected"] += 1
            self.get_logger().warn(
                "cmd_vel: non-finite command rejected", throttle_duration_sec=1.0
            )
            return
        u = self._incoming
        u[:] = cmd
        if self.stamp_queue is not None:
            if self.stamp_queue.receive(step_of_ns(ns, self.dt_ns), u):
                self.counters["too_late"] += 1
        elif self.use_stamped and step_of_ns(ns, self.dt_ns) < self.plant.k:
            self.counters["stale"] += 1
            return
        self.counters["commands"] += 1
        self.command[:] = u
        if not self.cmd_ready:
            rtt = time.perf_counter() - self._published_at
            self._rtt_sum += rtt
            self._rtt_max = max(self._rtt_max, rtt)
        self.cmd_ready = True

    def publish_state(self) -> None:
        """Publish odom and /clock for the current step (X_k at t_k); odom first, since the
        predictor's answer to it is what the lockstep loop waits for."""
        k = self.plant.k
        ns = k * self.dt_ns
        if self._odom_every_step:
            raw = self._odom.write(ns, self.plant.x, self._twist_prev)
            self.cmd_ready = False
            self._published_at = time.perf_counter()
            self.odom_pub.publish(raw)
        else:
            if k >= round(self._odom_samples * self._odom_period):
                self._odom_samples += 1
                raw = self._odom.write(ns, self.plant.x, self._twist_prev)
                self._odom_queue.append((k + self.odom_latency_steps, raw))
            self.cmd_ready = False
            self._published_at = time.perf_counter()
            while self._odom_queue and self._odom_queue[0][0] <= k:
                self.odom_pub.publish(self._odom_queue.popleft()[1])
        if self.publish_clock:
            self.clock_pub.publish(self._clock_cdr.write(ns))

    def advance(self, got_command: bool) -> None:
        """Step the plant with the command of this step (or the hold policy), publish X_{k+1}."""
        if not got_command and self.hold_policy == "zero":
            self.command[:] = 0.0
        k = self.plant.k
        self.plant.step(self.command, got_command)
        if self.varying_line is not None:
            self.counters["dropped"] = self.varying_line.dropped
        applied = self.plant.applied
        self._twist_prev = self.plant.twist
        if self.n_steps and self.plant.k >= self.n_steps:
            self.done = True
        self.publish_state()
        self.applied_pub.publish(self._applied_cdr.write(applied.tolist(), k * self.dt_ns))

    # -- realtime ----------------------------------------------------------------------------
    def start_ticks(self) -> float:
        """Start counting realtime ticks from now (monotonic clock); returns now."""
        self._start_wall = time.monotonic()
        self._ticks = 0
        return self._start_wall

    @property
    def missed_ticks(self) -> int:
        """Realtime ticks that started more than dt late, or that a stall skipped."""
        return self._missed_ticks

    def count_missed(self, n: int) -> None:
        """Count n ticks skipped by a stall (the schedule restarted from now)."""
        self._missed_ticks += n

    def realtime_tick(self, lateness: float) -> None:
        """One wall-clock tick: step with the latest command; lateness in s past its due time."""
        self._ticks += 1
        if lateness > self.delays.dt:
            self._missed_ticks += 1
        got = self.cmd_ready
        if not got:
            self.counters["late"] += 1
        self.advance(got)

    def rate(self) -> tuple[float, int]:
        """Achieved steps per second and missed ticks (started more than dt late) in realtime."""
        elapsed = max(time.monotonic() - self._start_wall, 1e-9)
        return self._ticks / elapsed, self._missed_ticks

    def round_trip_ms(self) -> tuple[float, float]:
        """Mean and max wall time from publishing odom to receiving its command, ms."""
        n = max(self.counters["commands"], 1)
        return self._rtt_sum / n * 1e3, self._rtt_max * 1e3

    # -- diagnostics -------------------------------------------------------------------------
    def publish_diagnostics(self) -> None:
        """Publish /diagnostics (counters, rates); the summary file while running."""
        status = DiagnosticStatus(name="simulator_node: plant", hardware_id=self.get_name())
        c = self.counters
        problems = c["misses"] + c["rejected"]
        status.level = DiagnosticStatus.OK if problems == 0 else DiagnosticStatus.WARN
        status.message = f"{self.mode}: step {self.plant.k}" + (
            f", {c['misses']} lockstep misses, {c['rejected']} rejected commands"
            if problems
            else ""
        )
        values = {
            "mode": self.mode,
            "step": self.plant.k,
            "t": self.plant.k * self.delays.dt,
            **c,
            "hold_policy": self.hold_policy,
        }
        rtt_mean, rtt_max = self.round_trip_ms()
        values.update(round_trip_ms_mean=f"{rtt_mean:.4f}", round_trip_ms_max=f"{rtt_max:.3f}")
        if self.mode == "realtime":
            rate, missed = self.rate()
            values.update(achieved_rate_hz=round(rate, 2), missed_ticks=missed)
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(msg)
        if self.summary_file and not self.done and self._ticks + self.plant.k > 0:
            self.write_summary(
                "running",
                steps=self.plant.k,
                ticks=self._ticks,
                missed_ticks=self._missed_ticks,
                counters=dict(self.counters),
            )

    # -- start-up ----------------------------------------------------------------------------
    def peers_ready(self) -> bool:
        """Whether the odom subscribers and a cmd_vel publisher awaited at start-up are there."""
        need = self.wait_for_subscribers
        return need == 0 or (
            self.odom_pub.get_subscription_count() >= need
            and self.cmd_sub.get_publisher_count() >= 1
        )


def spin(node: Node) -> None:
    """Run the episode in the node's mode, then return (the node exits)."""
    assert isinstance(node, SimulatorNode)
    Episode(node).run()


def main(args: list[str] | None = None) -> int:
    return run_node(SimulatorNode, args, spin)


if __name__ == "__main__":
    raise SystemExit(main())
