"""A bag from an offline simulation, with the topics and conventions of the stack."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.typesys.store import Typestore

from delay_comp_ros.conventions import (
    APPLIED_TOPIC,
    BASE_FRAME,
    CLOCK_TOPIC,
    CMD_FIELDS,
    CMD_TOPIC,
    NS,
    ODOM_FRAME,
    ODOM_TOPIC,
    STATUS_TOPIC,
    prediction_topic,
    status_labels,
    yaw_quaternion,
)
from delay_comp_ros.core.loop import DelayedPlant, PredictorFeedback
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import SimResult, build
from delay_comp_ros.core.types import FloatArray
from delay_comp_ros.recording.topics import bag_topic
from delay_comp_ros.recording.writer import BagRecorder


class _Msgs:
    """Builders of the stack's messages with the rosbags typestore (CDR without rclpy)."""

    def __init__(self, typestore: Typestore) -> None:
        self.ts = typestore
        self.t = typestore.types

    def time(self, ns: int) -> Any:
        sec, nsec = divmod(int(ns), NS)
        return self.t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)

    def header(self, ns: int, frame: str) -> Any:
        return self.t["std_msgs/msg/Header"](stamp=self.time(ns), frame_id=frame)

    def twist(self, u: FloatArray) -> Any:
        """u_1, u_2, ... in the fields of CMD_FIELDS, the others zero."""
        fields = {group: {"x": 0.0, "y": 0.0, "z": 0.0} for group in ("linear", "angular")}
        for (group, axis), value in zip(CMD_FIELDS, u, strict=False):
            fields[group][axis] = float(value)
        vec = self.t["geometry_msgs/msg/Vector3"]
        return self.t["geometry_msgs/msg/Twist"](
            linear=vec(**fields["linear"]), angular=vec(**fields["angular"])
        )

    def odometry(self, ns: int, x: FloatArray, u: FloatArray) -> bytes:
        t = self.t
        qz, qw = yaw_quaternion(float(x[2]))
        pose = t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=float(x[0]), y=float(x[1]), z=0.0),
            orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=qz, w=qw),
        )
        msg = t["nav_msgs/msg/Odometry"](
            header=self.header(ns, ODOM_FRAME),
            child_frame_id=BASE_FRAME,
            pose=t["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
            twist=t["geometry_msgs/msg/TwistWithCovariance"](
                twist=self.twist(u), covariance=np.zeros(36)
            ),
        )
        return bytes(self.ts.serialize_cdr(msg, "nav_msgs/msg/Odometry"))

    def twist_stamped(self, ns: int, u: FloatArray) -> bytes:
        msg = self.t["geometry_msgs/msg/TwistStamped"](
            header=self.header(ns, BASE_FRAME), twist=self.twist(u)
        )
        return bytes(self.ts.serialize_cdr(msg, "geometry_msgs/msg/TwistStamped"))

    def twist_bytes(self, u: FloatArray) -> bytes:
        return bytes(self.ts.serialize_cdr(self.twist(u), "geometry_msgs/msg/Twist"))

    def status(self, row: Sequence[float], labels: Sequence[str]) -> bytes:
        t = self.t
        dims = [
            t["std_msgs/msg/MultiArrayDimension"](
                label=",".join(labels), size=len(labels), stride=len(labels)
            )
        ]
        msg = t["std_msgs/msg/Float64MultiArray"](
            layout=t["std_msgs/msg/MultiArrayLayout"](dim=dims, data_offset=0),
            data=np.asarray(row, dtype=np.float64),
        )
        return bytes(self.ts.serialize_cdr(msg, "std_msgs/msg/Float64MultiArray"))

    def clock(self, ns: int) -> bytes:
        msg = self.t["rosgraph_msgs/msg/Clock"](clock=self.time(ns))
        return bytes(self.ts.serialize_cdr(msg, "rosgraph_msgs/msg/Clock"))


def write_simulation_bag(
    path: Path | str,
    result: Any,
    *,
    stamped_cmd: bool = False,
    wall_step_ns: int = 100_000,
    skip: Sequence[str] = (),
    cmd_skew_ns: int = 2,
    trailing_zero_cmd: bool = False,
    system: str | None = None,
    odom_every: int = 1,
    twist: bool = True,
    storage: str = "mcap",
) -> Path:
    """Record an offline closed loop (core SimResult) as the stack would: odom, cmd_vel, ...

    Bag time stamps advance ``wall_step_ns`` per step (a pretend wall clock); a command is
    received ``cmd_skew_ns`` after its odometry (negative: before it, as two readers may);
    ``trailing_zero_cmd`` adds a zero command after the last step (a watchdog's); topics named
    in ``skip`` ('/odom', '/cmd_vel', ...) are left out; ``system`` (its name) goes into the
    bag's custom data. Every input has its prediction_<i>, i = 1..m. ``odom_every`` N writes
    the odometry of every N-th step only; ``twist=False`` leaves its twist zero (pose only); the
    twist is ``result.extra['velocity']`` where given (a lagged plant), else the applied commands;
    ``storage`` is 'mcap' or 'sqlite3'. Returns the bag path.
    """
    path = Path(path)
    rec = BagRecorder(path, fsync=False, storage=storage)
    if system is not None:
        rec.annotate("system", system)
    b = _Msgs(rec.typestore)
    dt_ns = round(result.delays.dt * NS)
    d_ns = [round(s * NS) for s in result.delays.seconds]
    m = len(d_ns)
    labels = status_labels(m)
    clock, odom, cmd, applied, status = (
        bag_topic(t) for t in (CLOCK_TOPIC, ODOM_TOPIC, CMD_TOPIC, APPLIED_TOPIC, STATUS_TOPIC)
    )
    preds = [bag_topic(prediction_topic(i)) for i in range(m)]
    kinds = {
        clock: "rosgraph_msgs/msg/Clock",
        odom: "nav_msgs/msg/Odometry",
        cmd: "geometry_msgs/msg/TwistStamped" if stamped_cmd else "geometry_msgs/msg/Twist",
        applied: "geometry_msgs/msg/TwistStamped",
        **{topic: "nav_msgs/msg/Odometry" for topic in preds},
        status: "std_msgs/msg/Float64MultiArray",
    }
    conns = {t: rec.add_topic(t, ty) for t, ty in kinds.items() if t not in skip}
    errors = result.prediction_errors()
    n_steps = result.u.shape[0]
    velocity = np.asarray(getattr(result, "extra", {}).get("velocity", result.applied)) * (
        1.0 if twist else 0.0
    )

    def put(topic: str, log: int, make: Callable[..., bytes], *args: Any) -> None:
        if topic in conns:
            rec.write(conns[topic], log, make(*args))

    cmd_bytes = b.twist_stamped if stamped_cmd else (lambda _ns, u: b.twist_bytes(u))
    for k in range(n_steps + 1):
        ns, log = k * dt_ns, 1_000_000_000 + k * wall_step_ns
        put(clock, log, b.clock, ns)
        if k % odom_every == 0 or k == n_steps:
            put(odom, log + 1, b.odometry, ns, result.x[k], velocity[k - 1] if k else np.zeros(m))
        if k == n_steps:
            break
        put(applied, log + 2, b.twist_stamped, ns, result.applied[k])
        put(cmd, log + 1 + cmd_skew_ns, cmd_bytes, ns, result.u[k])
        for i in range(m):
            put(
                preds[i],
                log + 4 + i,
                b.odometry,
                ns + d_ns[i],
                result.P[k, i],
                np.zeros(m),
            )
        e = [
            float(errors[i][k - d]) if k >= d else math.nan
            for i, d in enumerate(result.delays.steps)
        ]
        put(status, log + 4 + m, b.status, [ns / NS, 0.05, *e, 0.0], labels)
    if trailing_zero_cmd:
        put(
            cmd,
            2_000_000_000 + n_steps * wall_step_ns,
            cmd_bytes,
            n_steps * dt_ns,
            np.zeros(m),
        )
    rec.close()
    return path


class LaggedPlant(DelayedPlant):
    """A DelayedPlant whose inputs pass a first-order lag after the delays (time constant tau_i).

    On step k the plant moves with z_k = a z_{k-1} + (1 - a) u_{., k-d}, a_i = exp(-dt / tau_i),
    held over the step (tau_i = 0: no lag); ``velocity`` is z_k.
    """

    def __init__(self, *args: Any, lag: Sequence[float] = (), **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        tau = np.broadcast_to(
            np.asarray(lag if len(lag) else 0.0, dtype=np.float64), self.applied.shape
        )
        dt = self.delays.dt
        self.a = np.where(tau > 0, np.exp(-dt / np.where(tau > 0, tau, 1.0)), 0.0)
        self.velocity = np.zeros_like(self.applied)

    def step(self, u: FloatArray, fresh: bool = True) -> FloatArray:
        """Delays, then the lag, then one step of the plant with the lagged inputs."""
        del fresh
        self.applied = self.line.push(self.k, u)
        self.velocity = self.a * self.velocity + (1.0 - self.a) * self.applied
        x = self.system.step(self.x, self.velocity, self.delays.dt)
        if self.noise > 0.0:
            x = x + self.rng.uniform(-self.noise, self.noise, size=self.system.n) * self.delays.dt
        self.x = np.asarray(x, dtype=np.float64)
        self.k += 1
        return self.x


def simulate_lagged(scenario: Scenario, lag: Sequence[float]) -> SimResult:
    """``core.simulate.simulate`` with a first-order lag of ``lag`` s on each plant input.

    The predictor does not know the lag. ``extra['velocity']`` holds the lagged inputs.
    """
    system, controller, delays, predictor = build(scenario)
    fb = PredictorFeedback(system, controller, delays, predictor, scenario.initial_history)
    plant = LaggedPlant(
        system,
        delays,
        scenario.x0 or (),
        scenario.initial_history,
        scenario.noise,
        scenario.seed,
        lag=lag,
    )
    n = scenario.n_steps
    xs = np.empty((n + 1, system.n))
    us, applied, vel = (np.empty((n, system.m)) for _ in range(3))
    ps = np.empty((n, system.m, system.n))
    xs[0] = plant.x
    predictor.warmup()
    for k in range(n):
        u, prediction = fb.step(plant.x, k)
        xs[k + 1] = plant.step(u)
        us[k], applied[k], vel[k], ps[k] = u, plant.applied, plant.velocity, prediction.P
    t = np.arange(n + 1, dtype=np.float64) * delays.dt
    return SimResult(t, xs, us, applied, ps, delays, extra={"velocity": vel})
