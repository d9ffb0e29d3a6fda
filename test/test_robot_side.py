"""The robot side: the stamp-indexed queue, odometry rate and latency, link jitter, the buffer."""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from conftest import Child, RosProbe

from delay_comp_ros.core.delays import Delays
from delay_comp_ros.core.loop import DelayLine
from delay_comp_ros.core.stamp_queue import StampQueue

DELAY_COMP = [sys.executable, "-m", "delay_comp_ros.cli"]
DOMAIN = "31"


def ten_ms_config(repo_root: Path, tmp_path: Path) -> Path:
    """The paper scenario at dt = 10 ms."""
    text = (repo_root / "config" / "paper_scenario.yaml").read_text()
    text = text.replace("dt: 0.001 ", "dt: 0.01  ").replace("dt: 0.001\n", "dt: 0.01\n")
    text = text.replace("dx: 0.001", "dx: 0.01")
    assert text.count("dt: 0.01") == 2
    path = tmp_path / "scenario_10ms.yaml"
    path.write_text(text)
    return path


# -- the queue (core) ------------------------------------------------------------------------
def test_stamp_queue_in_order_is_the_delay_line() -> None:
    delays = Delays((0.03, 0.05), 0.01)
    line, queue = DelayLine(delays, [0.1, 0.2]), StampQueue(delays, [0.1, 0.2])
    rng = np.random.default_rng(1)
    for k in range(40):
        u = rng.normal(size=2)
        queue.receive(k, u)
        assert np.array_equal(line.push(k, u), queue.push(k, u))
    assert queue.too_late == 0


def test_stamp_queue_any_arrival_before_application_costs_nothing() -> None:
    delays = Delays((0.05, 0.08), 0.01)  # d = 5, 8 steps
    rng = np.random.default_rng(2)
    u = rng.normal(size=(60, 2))
    lag = rng.integers(0, 5, size=60)  # arrival step k + lag <= k + d_1 - 1: in time, reordered
    line, queue = DelayLine(delays), StampQueue(delays)
    arrivals: dict[int, list[int]] = {}
    for k in range(60):
        arrivals.setdefault(k + int(lag[k]), []).append(k)
    for k in range(60):
        expected = line.push(k, u[k])
        got = queue.push(k, u[k])
        assert np.array_equal(expected, got), k
        for j in reversed(arrivals.get(k, [])):  # received during step k, after its tick
            queue.receive(j, u[j])
    assert queue.too_late == 0 and queue.dropped == 0


def test_stamp_queue_too_late_acts_at_once_and_older_is_dropped() -> None:
    delays = Delays((0.02, 0.03), 0.01)  # d = 2, 3
    queue = StampQueue(delays)
    for k in range(10):
        queue.push(k, np.zeros(2))
    assert queue.receive(5, np.array([1.0, 2.0]))  # due at 7 and 8, now at 10: too late
    assert queue.too_late == 1
    assert queue.push(10, np.zeros(2)).tolist() == [1.0, 2.0]
    queue.receive(9, np.array([3.0, 4.0]))  # due at 11, 12: in time
    assert queue.push(11, np.zeros(2)).tolist() == [3.0, 2.0]
    assert queue.push(12, np.zeros(2)).tolist() == [3.0, 4.0]
    assert queue.receive(6, np.array([9.0, 9.0]))  # too late and older than what acts: dropped
    assert queue.dropped == 2
    assert queue.push(13, np.zeros(2)).tolist() == [3.0, 4.0]


# -- over ROS ----------------------------------------------------------------------------------
@pytest.fixture
def env31(ros_env: dict[str, str]) -> dict[str, str]:
    return {**ros_env, "ROS_DOMAIN_ID": DOMAIN}


@pytest.mark.ros
@pytest.mark.timing
def test_realtime_stamped_commands_through_a_jittery_link_are_exact(
    spawn: Callable[..., Child], tmp_path: Path, repo_root: Path, env31: dict[str, str]
) -> None:
    config = ten_ms_config(repo_root, tmp_path)
    out = tmp_path / "summary.json"
    args = ["run", "--config", str(config), "--mode", "realtime", "--T", "1.5", "--json", str(out)]
    args += ["--bag-dir", str(tmp_path / "bags")]
    for item in (
        "simulator_node:use_stamped_cmd:=true",
        "predictor_node:use_stamped_cmd:=true",
        "simulator_node:link_delay:=0.02",
        "simulator_node:link_jitter:=0.05",  # up to 70 ms behind: 180 ms to spare below D_1
        "predictor_node:odom_timeout:=5.0",
    ):
        args += ["--param", item]
    child = spawn([*DELAY_COMP, *args], name="run", env=env31)
    assert child.wait(150) == 0, child.tail(60)
    summary = json.loads(out.read_text())
    counters = summary["simulator_counters"]
    assert summary["steps"] == 150
    assert counters["too_late"] == 0, counters
    assert counters["late"] > 0, counters  # the link holds every command back past its tick
    assert max(summary["max_prediction_error"]) <= 1e-9, summary


@pytest.mark.ros
@pytest.mark.timing
def test_odometry_rate_and_latency(
    spawn: Callable[..., Child],
    node_cmd: Callable[..., list[str]],
    tmp_path: Path,
    repo_root: Path,
    env31: dict[str, str],
) -> None:
    from geometry_msgs.msg import Twist
    from nav_msgs.msg import Odometry
    from rosgraph_msgs.msg import Clock

    probe = RosProbe(env31)
    try:
        probe.node.create_publisher(Twist, "cmd_vel", 10)  # the simulator waits for one
        odom = probe.collect(Odometry, "odom")
        # (publisher's source timestamp, clock or stamp ns): the order in which the simulator
        # published, whatever order this process takes them in (load, two topics)
        clocks: list[tuple[int, int]] = []
        odoms: list[tuple[int, int]] = []

        def on_clock(msg: Clock, info: dict) -> None:
            clocks.append((info["source_timestamp"], msg.clock.sec * 10**9 + msg.clock.nanosec))

        def on_odom(msg: Odometry, info: dict) -> None:
            t = msg.header.stamp
            odoms.append((info["source_timestamp"], t.sec * 10**9 + t.nanosec))

        probe.node.create_subscription(Clock, "/clock", on_clock, 1000)
        probe.node.create_subscription(Odometry, "odom", on_odom, 1000)
        config = ten_ms_config(repo_root, tmp_path)
        cmd = node_cmd("simulator_node", "--ros-args", "--params-file", str(config))
        for item in ("mode:=realtime", "T:=1.0", "wait_for_subscribers:=1", "odom_rate:=20.0"):
            cmd += ["-p", item]
        cmd += ["-p", "odom_latency:=0.03"]
        sim = spawn(cmd, name="sim", env=env31)
        assert probe.spin_until(lambda: sim.proc.poll() is not None, 60), sim.tail()
        probe.spin(0.3)
    finally:
        probe.close()
    assert sim.proc.returncode == 0, sim.tail()
    stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in odom]
    # sampled every 5 steps (50 ms); the last samples are still in the 30 ms latency at the end
    assert stamps == [k * 50_000_000 for k in range(len(stamps))]
    assert len(stamps) == 20, stamps  # the samples of steps 0 .. 95 (step 100's is due at 103)
    # published 3 steps after its sample, before that step's /clock: the clock published last
    # before it is the step before's, 20 ms after the sample
    clocks.sort()
    ages = []
    for published, stamp in sorted(odoms):
        before = [c for t, c in clocks if t < published]
        ages.append(before[-1] - stamp if before else None)
    assert len(ages) == 20 and ages == [20_000_000] * 20, ages


@pytest.mark.ros
@pytest.mark.timing
def test_command_buffer_node(
    spawn: Callable[..., Child],
    node_cmd: Callable[..., list[str]],
    tmp_path: Path,
    env31: dict[str, str],
) -> None:
    from geometry_msgs.msg import Twist, TwistStamped

    from delay_comp_ros.nodes.convert import set_stamp

    summary = tmp_path / "buffer.json"
    cmd = node_cmd("command_buffer_node", "--ros-args")
    for item in (
        "buffer:=0.3",
        "timeout:=0.6",
        "silence_policy:=zero",
        "max_future:=2.0",
        "diagnostics_period:=0.05",
        f"summary_file:={summary}",
    ):
        cmd += ["-p", item]
    node = spawn(cmd, name="buffer", env=env31)
    probe = RosProbe(env31)
    try:
        got: list[tuple[float, float, float]] = []  # (wall receive time, omega, v)
        probe.node.create_subscription(
            Twist,
            "cmd_vel_buffered",
            lambda m: got.append((time.time(), m.angular.z, m.linear.x)),
            100,
        )
        pub = probe.node.create_publisher(TwistStamped, "cmd_vel", 100)
        assert probe.spin_until(
            lambda: pub.get_subscription_count() > 0 and summary.exists(), 60
        ), node.tail()
        probe.spin(0.5)

        def send(offset: float, omega: float, v: float) -> float:
            msg = TwistStamped()
            now = time.time()
            set_stamp(msg.header.stamp, round((now + offset) * 1e9))
            msg.twist.angular.z, msg.twist.linear.x = omega, v
            pub.publish(msg)
            return now + offset

        stamp = send(0.0, 0.5, 1.0)  # in time: released at stamp + 0.3
        probe.spin(0.1)
        send(-2.0, 7.0, 7.0)  # too late, older than nothing released yet: at once
        send(10.0, 8.0, 8.0)  # 10 s ahead: clocks disagree, rejected
        assert probe.spin_until(lambda: len(got) >= 3, 10), got  # + one zero after silence
        probe.spin(0.3)
    finally:
        probe.close()
    late, timely, zero = got[:3]
    assert late[1:] == (7.0, 7.0)
    # the too-late one acts at once; the in-time one (a newer stamp) is released at stamp + B
    assert timely[1:] == (0.5, 1.0) and timely[0] - stamp >= 0.29, (timely, stamp)
    assert zero[1:] == (0.0, 0.0) and zero[0] - timely[0] >= 0.55
    assert len(got) == 3, got
    node.stop()
    counters = json.loads(summary.read_text())["counters"]
    assert counters["too_late"] == 1 and counters["future"] == 1 and counters["silences"] == 1
    assert counters["released"] == 2 and counters["received"] == 3
