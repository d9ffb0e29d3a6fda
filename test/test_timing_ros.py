"""The predictor's timer trigger over real ROS: lockstep equals the offline loop; bad timing."""

from __future__ import annotations

import ast
import json
import math
import re
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from conftest import Child, RosProbe

from delay_comp_ros.conventions import FLAG_RESUMED
from delay_comp_ros.core.delays import Delays
from delay_comp_ros.core.loop import DelayedPlant, PredictorFeedback
from delay_comp_ros.core.registry import make_controller, make_predictor, make_system
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import simulate
from delay_comp_ros.core.timing import lookback_steps
from delay_comp_ros.recording.messages import odom_states, read_bag_topics

pytestmark = [pytest.mark.ros, pytest.mark.timing]
DELAY_COMP = [sys.executable, "-m", "delay_comp_ros.cli"]
DT = 0.01
DT_NS = 10_000_000


def test_lockstep_timer_with_late_sparse_odometry_equals_offline(
    spawn: Callable[..., Child], tmp_path: Path
) -> None:
    # odometry at 50 Hz, 30 ms late; a control step every 10 ms on /clock; D = 0.25 / 0.6 s
    out = tmp_path / "summary.json"
    params = [
        "simulator_node:dt:=0.01",
        "predictor_node:dt:=0.01",
        "simulator_node:odom_rate:=50.0",
        "simulator_node:odom_latency:=0.03",
        "predictor_node:trigger:=timer",
        "predictor_node:odom_timeout:=5.0",
    ]
    args = ["run", "--T", "2", "--bag-dir", str(tmp_path / "bags"), "--json", str(out)]
    args += ["--keep-logs"]  # the nodes' own output, for the message of a failed check
    child = spawn([*DELAY_COMP, *args, *(f"--param={p}" for p in params)], name="run")
    assert child.wait(240) == 0, child.tail(60)
    summary = json.loads(out.read_text())
    reference = simulate(
        Scenario(dt=DT, T=2.0, odom_period=0.02, odom_latency=0.03, trigger="timer")
    )
    node_logs = re.search(r"node output in (\S+)\)", child.output())
    node_tails = "".join(
        f"\n--- {log.name}:\n" + "\n".join(log.read_text().splitlines()[-25:])
        for log in sorted(Path(node_logs.group(1)).glob("*.log") if node_logs else [])
    )
    n = reference.u.shape[0]
    controlled = np.flatnonzero(reference.extra["controlled"])
    assert summary["steps"] == n == 200 and controlled.tolist() == list(range(3, n))
    data = read_bag_topics(
        Path(summary["bag"]), ["odom", "cmd_vel", "applied_cmd", "predictor/status"]
    )
    # odometry: the samples of every second step, stamped with their sample time
    stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in data["odom"]]
    assert stamps[:20] == [2 * j * DT_NS for j in range(20)]
    xs = odom_states(data["odom"])
    assert np.abs(xs - reference.x[[s // DT_NS for s in stamps]]).max() <= 1e-9
    # the predictor's steps: t_c = k dt for every k from the first sample's arrival on
    # (the row of the last step may miss the bag: the predictor is stopped as soon as the
    # simulator has that step's command, as in test_nodes_ros)
    status = np.array([m.data for m in data["predictor/status"]])
    steps = np.round(status[: n - 3, 0] / DT).astype(int).tolist()
    counts = {topic: len(messages) for topic, messages in data.items()}
    why = f"bag counts {counts}, summary {summary}\n{child.tail(30)}{node_tails}"
    assert steps == list(range(3, n))[: len(steps)] and len(steps) >= n - 4, why
    u = np.array([[m.angular.z, m.linear.x] for m in data["cmd_vel"][: n - 3]])
    assert len(u) >= n - 4
    difference = np.abs(u - reference.u[controlled][: len(u)]).max()
    applied = np.array([[m.twist.angular.z, m.twist.linear.x] for m in data["applied_cmd"]])
    assert difference <= 1e-9 and np.abs(applied - reference.applied).max() <= 1e-9
    realised = summary["max_prediction_error"]
    assert max(realised) <= 1e-9 and max(reference.summary()["max_realised_error"]) <= 1e-9
    assert summary["simulator_counters"]["misses"] == 3  # steps 0..2: no odometry yet
    print(f"lockstep vs offline: max |u| difference {difference:.3e}, realised e {realised}")


class ClockAndOdometry:
    """The probe as the robot: /clock, odometry (any stamp) and a plant stepped by the node's
    commands; a reference PredictorFeedback makes the very calls the node should make."""

    def __init__(self, probe: RosProbe) -> None:
        from geometry_msgs.msg import Twist
        from nav_msgs.msg import Odometry
        from rosgraph_msgs.msg import Clock
        from std_msgs.msg import Float64MultiArray

        self.probe = probe
        self.clock_pub = probe.node.create_publisher(Clock, "/clock", 100)
        self.odom_pub = probe.node.create_publisher(Odometry, "odom", 100)
        self.cmds = probe.collect(Twist, "cmd_vel")
        self.status = probe.collect(Float64MultiArray, "predictor/status")
        self.system = make_system("unicycle")
        self.controller = make_controller(None, self.system)
        self.delays = Delays((0.25, 0.6), DT)
        self.restart()

    def restart(self) -> None:
        predictor = make_predictor("exact", self.system, self.controller, self.delays)
        lookback = lookback_steps(0.1, DT)
        self.ref = PredictorFeedback(
            self.system, self.controller, self.delays, predictor, lookback=lookback
        )
        self.plant = DelayedPlant(self.system, self.delays, (1.0, 1.0, 1.0))
        self.pending = np.zeros(2)  # the command the plant applies on its current step
        self.sample: tuple[float, np.ndarray] | None = None  # the node's latest sane sample

    def publish_odom(self, t_m: float, x: np.ndarray) -> None:
        from delay_comp_ros.nodes.convert import fill_odometry, make_odometry

        msg = make_odometry("odom", "base_link")
        fill_odometry(msg, round(t_m * 1e9), x)
        self.odom_pub.publish(msg)
        self.probe.spin(0.02)  # before the /clock that follows it

    def publish_clock(self, k: int) -> None:
        from rosgraph_msgs.msg import Clock

        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(k * DT_NS, 10**9)
        self.clock_pub.publish(msg)

    def tick(self, k: int, odom_offset: float | None = -0.37) -> np.ndarray | None:
        """The plant's step k - 1, optionally its sample of time (k + offset) dt (off the grid),
        then /clock t_k; the node's command, checked against the reference's, is returned."""
        x_prev = self.plant.x.copy()
        self.plant.step(self.pending)  # plant.applied: what acted on [t_(k-1), t_k)
        if odom_offset is not None:
            x_m = np.asarray(self.system.step(x_prev, self.plant.applied, (1 + odom_offset) * DT))
            self.sample = ((k + odom_offset) * DT, x_m)
            self.publish_odom(*self.sample)
        before = len(self.cmds)
        self.publish_clock(k)
        if self.sample is None or k * DT - self.sample[0] > 0.1 + 1e-9:  # none, or too old
            self.probe.spin(0.02)
            self.pending = self.ref.history.last().copy()
            return None
        expected = self.ref.step_measured(self.sample[1], self.sample[0], k).u
        assert self.probe.spin_until(lambda: len(self.cmds) > before, 10), k
        got = self.cmds[-1]
        self.pending = np.array([got.angular.z, got.linear.x])
        assert np.abs(self.pending - expected).max() <= 1e-9, (k, self.pending, expected)
        return expected


def test_timer_trigger_bad_timing_is_counted_and_recovered(
    spawn: Callable[..., Child], node_cmd: Callable[..., list[str]], ros_probe: RosProbe
) -> None:
    settings = {
        "use_sim_time": "true",
        "trigger": "timer",
        "dt": "0.01",
        "odom_timeout": "3.0",  # wall: the silent ticks below never reach it, even beside load
        "max_odom_age": "0.1",
        "future_tolerance": "0.05",
        "publish_predictions": "false",
    }
    args = [a for key, value in settings.items() for a in ("-p", f"{key}:={value}")]
    child = spawn(node_cmd("predictor_node", "--ros-args", *args), name="predictor")
    child.wait_for(r"predictor_node ready", timeout=60)
    robot = ClockAndOdometry(ros_probe)
    assert ros_probe.spin_until(lambda: robot.odom_pub.get_subscription_count() > 0, 30)
    assert ros_probe.spin_until(lambda: robot.clock_pub.get_subscription_count() > 0, 30)
    ros_probe.spin(1.0)  # the node's side of both matches (a sample sent before it is lost)
    # stamps off the grid, 3.7 ms late: carried over 0.37 dt, exactly the core's step
    robot.publish_clock(0)  # step 0: no odometry yet, nothing sent
    for k in range(1, 31):
        assert robot.tick(k) is not None
    # a stamp 1 s in the future: rejected, the steps go on from the last sane sample
    robot.publish_odom(31 * DT + 1.0, robot.plant.x)
    sent = [robot.tick(k, odom_offset=None) is not None for k in range(31, 46)]
    # silent link: sent while the sample is at most max_odom_age old, then nothing
    assert sent == [True] * 9 + [False] * 6
    n_sent = len(robot.cmds)
    robot.publish_odom(34 * DT, robot.plant.x)  # 0.11 s old on arrival: too old
    for k in range(46, 60):  # sim time moves past the last odometry, nothing sent
        assert robot.tick(k, odom_offset=None) is None
    assert len(robot.cmds) == n_sent
    # then sim time stands at step 59 (the plant too) and wall time runs: zero after 3 s
    assert ros_probe.spin_until(lambda: len(robot.cmds) > n_sent, 3.0 + 10.0)
    k = 60
    zero = robot.cmds[-1]
    assert zero.angular.z == 0.0 and zero.linear.x == 0.0
    found = child.wait_for(r"zero command sent \(from step (\d+)\)", timeout=10)
    assert 46 <= int(found.group(1)) < k  # the node's clock when it was sent
    robot.ref.send_between(np.zeros(2), int(found.group(1)))
    robot.pending, robot.sample = np.zeros(2), None
    # recovery from the next sane sample, flagged as resumed
    rows = len(robot.status)
    for j in range(k, k + 10):
        assert robot.tick(j) is not None
    assert ros_probe.spin_until(lambda: len(robot.status) >= rows + 10, 5)
    assert int(robot.status[rows].data[-1]) & FLAG_RESUMED
    # the clock jumps back (a simulation reset): a new history, exact again from t = 0
    robot.restart()
    robot.publish_clock(0)
    ros_probe.spin(0.05)
    for j in range(1, 20):
        assert robot.tick(j) is not None
    assert all(math.isfinite(c.angular.z) and math.isfinite(c.linear.x) for c in robot.cmds)
    assert child.stop(10) == 0, child.tail()
    output = child.output()
    match = ast.literal_eval(output.rsplit("counters ", 1)[1].splitlines()[0])
    for key, least in (
        ("odom_future", 1),
        ("odom_too_old", 1),
        ("skipped_steps", 1),
        ("timeouts", 1),
        ("clock_jumps", 1),
    ):
        assert match[key] >= least, match
    for text in (
        "odom rejected: future",  # (the too old one within the same second is throttled)
        "latest odometry is 0.104 s old; nothing sent",
        "no sane odometry for 3 s: zero command sent (from step",
        "clock jumped back to 0.000000 s: command history restarted",
    ):
        assert text in output, output[-3000:]


def test_odom_trigger_clock_back_restarts_the_history(
    spawn: Callable[..., Child], node_cmd: Callable[..., list[str]], ros_probe: RosProbe
) -> None:
    from diagnostic_msgs.msg import DiagnosticArray

    settings = {
        "use_sim_time": "true",
        "dt": "0.01",
        "odom_timeout": "30.0",
        "diagnostics_period": "0.05",  # stamped with the node's clock: when it has seen /clock
    }
    args = [a for key, value in settings.items() for a in ("-p", f"{key}:={value}")]
    child = spawn(node_cmd("predictor_node", "--ros-args", *args), name="predictor")
    child.wait_for(r"predictor_node ready", timeout=60)
    robot = ClockAndOdometry(ros_probe)
    diagnostics = ros_probe.collect(DiagnosticArray, "/diagnostics")

    def node_clock_is(k: int) -> bool:
        """/clock t_k once more (best effort, depth 1: one may be lost or overwritten), then
        whether the node's latest diagnostics carry t_k."""
        robot.publish_clock(k)
        ros_probe.spin(0.02)
        if not diagnostics:
            return False
        stamp = diagnostics[-1].header.stamp
        return bool(stamp.sec * 10**9 + stamp.nanosec == k * DT_NS)

    def restarted() -> bool:
        robot.publish_clock(0)  # a simulation reset: the same odometry stamps again
        ros_probe.spin(0.05)
        return "command history restarted" in child.output()

    assert ros_probe.spin_until(
        lambda: robot.clock_pub.get_subscription_count() > 0
        and robot.odom_pub.get_subscription_count() > 0,
        30,
    )
    ros_probe.spin(1.0)  # the node's side of both matches (a sample sent before it is lost)
    x = np.array([1.0, 1.0, 1.0])

    def episode(steps: int) -> list[tuple[float, float]]:
        start = len(robot.cmds)
        for k in range(steps):
            robot.publish_clock(k)
            robot.publish_odom(k * DT, x)
        assert ros_probe.spin_until(lambda: len(robot.cmds) == start + steps, 10)
        return [(c.angular.z, c.linear.x) for c in robot.cmds[start:]]

    first = episode(8)
    # the node's clock has reached the episode's end before the reset (it serves /clock beside
    # its odometry loop, so the last /clock may still wait in its queue of one)
    assert ros_probe.spin_until(lambda: node_clock_is(7), 30), diagnostics[-1:]
    # the node sees the clock go back (however long that takes beside load)
    assert ros_probe.spin_until(restarted, 30), child.tail()
    assert episode(8) == first  # from a new history: the very same commands
    assert child.stop(10) == 0, child.tail()
    output = child.output()
    assert "clock jumped back to 0.000000 s: command history restarted" in output
    counters = ast.literal_eval(output.rsplit("counters ", 1)[1].splitlines()[0])
    assert counters["clock_jumps"] == 1 and counters["odom_stamp_not_advancing"] == 0, counters
