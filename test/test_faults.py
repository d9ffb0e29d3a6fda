"""Fault injection into running stacks of real processes over real DDS (issue 6 acceptance).

Three stacks, one per test class, each in a ROS domain of its own, each with a logger_node:

* predictor stack: predictor_node + logger_node; this test process is the plant (a core
  DelayedPlant in lockstep with the node: publish odom X_k, take the command, step) and injects
  odometry faults. Every command the node sends is checked against the exact predictor run here
  on the history of what was really sent (to 1e-9): a rejected message must leave no trace.
* lockstep simulator stack: simulator_node + logger_node; this process is the controller and
  injects NaN and missing commands; every odom X_k is checked against a core plant that applies
  the hold policy (hold_last) on the faulty steps.
* realtime simulator stack: simulator_node (dt = 10 ms) + logger_node; the controller goes
  silent for 0.3 s (late commands).

The loggers end by SIGINT (every message in the bag) or SIGKILL after a flush (every message up
to it, read back after ``delay-comp bag recover``). A table of the faults injected and survived
is printed at the end of the session.
"""

from __future__ import annotations

import contextlib
import math
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import conftest
import numpy as np
import pytest
from conftest import Child, cleanup_shm, next_domain_id, ros_environment
from test_supervisor import tiny_fno

from delay_comp_ros.core.delays import CommandHistory, Delays
from delay_comp_ros.core.loop import DelayedPlant
from delay_comp_ros.core.registry import make_controller, make_predictor, make_system
from delay_comp_ros.recording.messages import iter_messages

pytestmark = [pytest.mark.ros, pytest.mark.timing]
shm_files = conftest.shm_files

SYSTEM = make_system("unicycle")
CONTROLLER = make_controller("pomet", SYSTEM)
DELAYS = Delays((0.25, 0.6), 1e-3)
EXACT = make_predictor("exact", SYSTEM, CONTROLLER, DELAYS)
NS = 1_000_000_000
ODOM_TIMEOUT = 1.0  # s; generous, so that a loaded machine does not trip it between steps
TOL = 1e-9
QOS_DEPTH = 1000


# ---------------------------------------------------------------------------------------------
# the table of faults


@dataclass(eq=False)
class FaultTable:
    rows: list[tuple[str, str, str, str]] = field(default_factory=list)  # stack, fault, ok, note

    @contextlib.contextmanager
    def fault(self, stack: str, name: str) -> Iterator[dict[str, str]]:
        note: dict[str, str] = {"note": ""}
        try:
            yield note
        except BaseException:
            self.rows.append((stack, name, "NO", note["note"]))
            raise
        self.rows.append((stack, name, "yes", note["note"]))

    def pytest_terminal_summary(self, terminalreporter: Any) -> None:
        if not self.rows:
            return
        tr = terminalreporter
        tr.section("faults injected and survived")
        width = max(len(r[1]) for r in self.rows)
        tr.write_line(f"{'stack':<10} {'fault':<{width}} survived  reaction")
        for stack, name, ok, note in self.rows:
            tr.write_line(f"{stack:<10} {name:<{width}} {ok:<9} {note}")
        survived = sum(r[2] == "yes" for r in self.rows)
        tr.write_line(f"{len(self.rows)} faults injected, {survived} survived")


@pytest.fixture(scope="session")
def faults(request: pytest.FixtureRequest) -> FaultTable:
    table = FaultTable()
    request.config.pluginmanager.register(table, "delay_comp_fault_table")
    return table


# ---------------------------------------------------------------------------------------------
# processes and the in-process ROS node of the test


class Spawner:
    """Children of one stack, all stopped (bounded) at teardown."""

    def __init__(self, tmp: Path, env: dict[str, str]) -> None:
        self.tmp, self.env, self.children = tmp, env, []

    def __call__(self, cmd: list[str], name: str) -> Child:
        log_path = self.tmp / f"{name}.log"
        with log_path.open("wb") as log:
            proc = subprocess.Popen(
                cmd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                env=self.env, cwd=str(Path(__file__).resolve().parents[1]),
                start_new_session=True,
            )  # fmt: skip
        child = Child(name, proc, log_path)
        self.children.append(child)
        return child

    def stop_all(self) -> None:
        for child in reversed(self.children):
            child.stop(timeout=5.0)


def node(exe: str, *params: str) -> list[str]:
    args = [a for p in params for a in ("-p", p)]
    return [sys.executable, "-m", f"delay_comp_ros.nodes.{exe}", "--ros-args", *args]


def logger_cmd(out: Path, name: str, flush: float = 0.2) -> list[str]:
    return [
        *node("logger_node", f"output_dir:={out}", f"bag_name:={name}", f"flush_period:={flush}"),
        "--log-level", "logger_node:=debug",
    ]  # fmt: skip


class Probe:
    """This process's ROS node: publishers and recording subscriptions, spun by hand."""

    def __init__(self, domain: int) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node("fault_probe", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.received: dict[str, list[tuple[float, Any]]] = {}
        self.pubs: dict[str, Any] = {}

    def qos(self) -> Any:
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        return QoSProfile(depth=QOS_DEPTH, reliability=ReliabilityPolicy.RELIABLE)

    def listen(self, topic: str, msg_type: Any) -> list[tuple[float, Any]]:
        store: list[tuple[float, Any]] = []
        self.received[topic] = store
        depth = 10 if topic == "/diagnostics" else None
        qos = self.qos() if depth is None else depth
        self.node.create_subscription(
            msg_type, topic, lambda m: store.append((time.monotonic(), m)), qos
        )
        return store

    def publisher(self, topic: str, msg_type: Any) -> Any:
        self.pubs[topic] = self.node.create_publisher(msg_type, topic, self.qos())
        return self.pubs[topic]

    def spin_until(self, cond: Callable[[], bool], timeout: float, what: str = "") -> None:
        deadline = time.monotonic() + timeout
        while not cond():
            if time.monotonic() > deadline:
                raise TimeoutError(f"no {what or 'condition'} within {timeout} s")
            self.executor.spin_once(timeout_sec=0.002)

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.002)

    def close(self) -> None:
        self.node.destroy_node()
        self.executor.shutdown()
        self.rclpy.try_shutdown(context=self.context)


def diag_values(msg: Any, name: str) -> dict[str, str] | None:
    for status in msg.status:
        if status.name == name:
            return {kv.key: kv.value for kv in status.values} | {
                "_level": str(int.from_bytes(status.level, "little")
                              if isinstance(status.level, bytes) else int(status.level)),
                "_message": status.message,
            }  # fmt: skip
    return None


def wait_diag(
    probe: Probe,
    name: str,
    cond: Callable[[dict[str, str]], bool],
    timeout: float = 3.0,
    since: int | None = None,
) -> dict[str, str]:
    """The first /diagnostics status ``name`` (received from index since, default now) that
    satisfies cond."""
    store = probe.received["/diagnostics"]
    start = len(store) if since is None else since
    found: list[dict[str, str]] = []

    def check() -> bool:
        for _, msg in store[start:]:
            values = diag_values(msg, name)
            if values is not None and cond(values):
                found.append(values)
                return True
        return False

    probe.spin_until(check, timeout, f"/diagnostics {name!r} as expected")
    return found[0]


def read_bag(bag: Path, topics: tuple[str, ...]) -> dict[str, list[Any]]:
    out: dict[str, list[Any]] = {t: [] for t in topics}
    for topic, _, msg in iter_messages(bag, topics):
        out[topic].append(msg)
    return out


def stamp(msg: Any) -> int:
    return int(msg.header.stamp.sec) * NS + int(msg.header.stamp.nanosec)


def recover(bag: Path) -> str:
    res = subprocess.run(
        [sys.executable, "-m", "delay_comp_ros.cli", "bag", "recover", str(bag)],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    return res.stdout.strip()


@contextlib.contextmanager
def stack_env(tmp: Path) -> Iterator[tuple[int, dict[str, str], Spawner]]:
    shm = shm_files()
    domain = next_domain_id()
    env = ros_environment(tmp / "ros_log", domain)
    spawner = Spawner(tmp, env)
    try:
        yield domain, env, spawner
    finally:
        spawner.stop_all()
        cleanup_shm(shm)


# ---------------------------------------------------------------------------------------------
# predictor stack: this process is the plant


class PlantSide:
    """The lockstep plant beside a running predictor_node, with the exact predictor as twin."""

    def __init__(self, probe: Probe) -> None:
        from geometry_msgs.msg import Twist
        from nav_msgs.msg import Odometry
        from std_msgs.msg import Float64MultiArray

        from delay_comp_ros.nodes.convert import make_odometry

        self.probe = probe
        self.odom_pub = probe.publisher("odom", Odometry)
        self.cmds = probe.listen("cmd_vel", Twist)
        self.status = probe.listen("predictor/status", Float64MultiArray)
        self.plant = DelayedPlant(SYSTEM, DELAYS, (1.0, 1.0, 1.0))
        self.history = CommandHistory(DELAYS)
        self.msg = make_odometry("odom", "base_link")
        self.published = 0
        self.theta: float | None = None
        self.last_sane_wall = 0.0

    def publish(self, k: int, x: np.ndarray, **fields: Any) -> None:
        from delay_comp_ros.nodes.convert import fill_odometry

        msg = self.msg
        fill_odometry(msg, k * 1_000_000, x)
        msg.header.frame_id, msg.child_frame_id = "odom", "base_link"
        msg.twist.twist.linear.x = msg.twist.twist.angular.z = 0.0
        for path, value in fields.items():
            obj = msg
            *head, last = path.split(".")
            for part in head:
                obj = getattr(obj, part)
            setattr(obj, last, value)
        self.odom_pub.publish(msg)
        self.published += 1

    def state_as_seen(self) -> np.ndarray:
        """The state as the node decodes it from the message (yaw through the quaternion)."""
        from delay_comp_ros.nodes.convert import odometry_state

        return odometry_state(self.msg, self.theta)

    def step(self, check: bool = True, predictor: Any = EXACT) -> np.ndarray:
        """One sane lockstep step; the command must equal the twin's (if check)."""
        k, n0 = self.plant.k, len(self.cmds)
        self.publish(k, self.plant.x)
        x = self.state_as_seen()
        self.probe.spin_until(lambda: len(self.cmds) > n0, 5.0, f"cmd_vel for step {k}")
        self.last_sane_wall = time.monotonic()
        twist = self.cmds[n0][1]
        u = np.array([twist.angular.z, twist.linear.x])
        if check:
            ref = predictor.control(x, k, self.history)[0]
            assert np.abs(u - ref).max() <= TOL, (k, u, ref)
        self.history.record(k, u)
        self.theta = float(x[2])
        self.plant.step(u)
        return u

    def run(self, n: int, **kw: Any) -> None:
        for _ in range(n):
            self.step(**kw)

    def reject(self, **fields: Any) -> None:
        """Publish a faulty odom for the current step: no command may come back."""
        n0 = len(self.cmds)
        self.publish(fields.pop("k", self.plant.k), self.plant.x, **fields)
        self.probe.spin_for(0.1)
        assert len(self.cmds) == n0, "a command was sent for a rejected odometry message"

    def settled(self) -> int:
        """Number of status rows once the last step's row has arrived (one per step)."""
        self.probe.spin_for(0.05)
        return len(self.status)

    def status_rows(self, since: int, count: int) -> list[list[float]]:
        """The count status rows from index since (waits for the last ones to arrive)."""
        self.probe.spin_until(lambda: len(self.status) >= since + count, 5.0, "status rows")
        return [list(m.data) for _, m in self.status[since : since + count]]


@pytest.fixture(scope="class")
def pstack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Any]]:
    from diagnostic_msgs.msg import DiagnosticArray

    models = tiny_fno(tmp_path_factory)  # a real neural predictor for the supervision fault
    tmp = tmp_path_factory.mktemp("predictor_stack")
    EXACT.warmup()  # compile here first: a slow first twin step would trip the odom timeout
    with stack_env(tmp) as (domain, _env, spawn):
        probe = Probe(domain)
        side = PlantSide(probe)
        probe.listen("/diagnostics", DiagnosticArray)
        logger = spawn(logger_cmd(tmp / "bags", "run"), "logger")
        pred = spawn(
            node(
                "predictor_node", f"odom_timeout:={ODOM_TIMEOUT}", "diagnostics_period:=0.1",
                "publish_predictions:=false", "supervisor.error_bound:=1000.0",
                "supervisor.quiet_period:=0.0", f"model_paths:=[{','.join(map(str, models))}]",
            ),
            "predictor",
        )  # fmt: skip
        try:
            pred.wait_for("predictor_node ready", 60)
            logger.wait_for(r"recording \d+ topics", 30)
            probe.spin_until(
                lambda: side.odom_pub.get_subscription_count() >= 2
                and probe.node.count_publishers("cmd_vel") >= 1,
                20, "predictor and logger on odom",
            )  # fmt: skip
            for topic in ("/odom", "/cmd_vel", "/predictor/status"):  # the bag must hold them all
                logger.wait_for(rf"{topic}: 1 publisher", 20)
            probe.spin_for(0.3)
            yield {"probe": probe, "side": side, "pred": pred, "logger": logger, "tmp": tmp}
        finally:
            probe.close()


class TestPredictorFaults:
    """Odometry faults (issue 6 item 1), the supervised predictor (item 3), logger SIGINT."""

    NAME = "predictor"

    def test_sane_start(self, pstack: dict[str, Any], faults: FaultTable) -> None:
        with faults.fault(self.NAME, "none (sane closed loop, 50 steps)") as note:
            pstack["side"].run(50)
            note["note"] = "commands = exact predictor to 1e-9"

    def test_neural_outside_training_range(
        self, pstack: dict[str, Any], faults: FaultTable
    ) -> None:
        """A tiny FNO (trained here) drives while in range; the robot is carried away."""
        side, probe = pstack["side"], pstack["probe"]
        with faults.fault(self.NAME, "neural model outside its range") as note:
            set_params(probe, "predictor_node", supervise=True, predictor="fno")
            s0 = side.settled()
            side.run(20, check=False)  # in the training range: the neural model drives
            rows = side.status_rows(s0, 20)
            assert not any(int(r[-1]) & 16 for r in rows), [r[-1] for r in rows]
            jump = np.array([4.0, -3.0, 0.0])
            side.plant.x = side.plant.x + jump  # sane odometry far outside the range
            s1 = side.settled()
            d0 = len(probe.received["/diagnostics"])
            side.run(30)  # the exact predictor's commands from this very step on
            rows = side.status_rows(s1, 30)
            assert int(rows[0][-1]) & 48 == 48 and all(int(r[-1]) & 16 for r in rows)
            diag = wait_diag(probe, "predictor_node: supervisor",
                             lambda v: v["to"] == "fallback", since=d0)  # fmt: skip
            assert diag["reason"] == "out_of_range" and "x = " in diag["detail"]
            assert int(diag["step"]) == side.plant.k - 30
            set_params(probe, "predictor_node", predictor="exact", supervise=False)
            side.plant.x = side.plant.x - jump
            side.run(10)
            note["note"] = (
                f"switched at the first step outside ({diag['detail'][:34]}...), exact after"
            )

    @pytest.mark.parametrize(
        "field_path,value",
        [
            ("pose.pose.position.x", math.nan),
            ("pose.pose.orientation.w", math.inf),
            ("twist.twist.linear.x", -math.inf),
            ("pose.pose.orientation.z", math.nan),
        ],
        ids=["x=nan", "qw=inf", "v=-inf", "qz=nan"],
    )
    def test_nonfinite_odometry(
        self, pstack: dict[str, Any], faults: FaultTable, field_path: str, value: float
    ) -> None:
        side, probe = pstack["side"], pstack["probe"]
        with faults.fault(self.NAME, f"odom {field_path.removeprefix('pose.')}={value}") as note:
            before = int(self._counter(probe, "odom_nonfinite"))
            side.reject(**{field_path: value})
            wait_diag(probe, "predictor_node: predictor",
                      lambda v: int(v["odom_nonfinite"]) >= before + 1)  # fmt: skip
            side.run(20)  # resumes at the same step, history untouched
            note["note"] = "rejected, no command, counted on /diagnostics, exact after"

    def test_stamp_backwards_and_repeat(self, pstack: dict[str, Any], faults: FaultTable) -> None:
        side, probe = pstack["side"], pstack["probe"]
        k = side.plant.k
        for name, stamp_k in (("stamp backwards", k - 5), ("stamp repeat", k - 1)):
            with faults.fault(self.NAME, name) as note:
                before = int(self._counter(probe, "odom_stamp_not_advancing"))
                side.reject(k=stamp_k)
                wait_diag(
                    probe,
                    "predictor_node: predictor",
                    lambda v, b=before: int(v["odom_stamp_not_advancing"]) >= b + 1,
                )
                side.run(10)
                note["note"] = "rejected, counted, exact after"

    @pytest.mark.parametrize(
        "frames", [("map", "base_link"), ("odom", "base_footprint")], ids=["frame", "child"]
    )
    def test_wrong_frame(
        self, pstack: dict[str, Any], faults: FaultTable, frames: tuple[str, str]
    ) -> None:
        side, probe = pstack["side"], pstack["probe"]
        with faults.fault(self.NAME, f"wrong frame {frames[0]}->{frames[1]}") as note:
            before = int(self._counter(probe, "odom_wrong_frame"))
            side.reject(**{"header.frame_id": frames[0], "child_frame_id": frames[1]})
            wait_diag(probe, "predictor_node: predictor",
                      lambda v: int(v["odom_wrong_frame"]) >= before + 1)  # fmt: skip
            side.run(10)
            note["note"] = "rejected, counted, exact after"

    def test_odometry_gap_gives_zero_command_then_resumes(
        self, pstack: dict[str, Any], faults: FaultTable
    ) -> None:
        side, probe = pstack["side"], pstack["probe"]
        gap = ODOM_TIMEOUT + 0.3
        with faults.fault(self.NAME, f"odom gap {gap:g} s (timeout {ODOM_TIMEOUT:g} s)") as note:
            side.run(5)
            n0 = len(side.cmds)
            start = side.last_sane_wall
            probe.spin_until(lambda: len(side.cmds) > n0, ODOM_TIMEOUT + 1.0, "zero command")
            latency = side.cmds[n0][0] - start
            zero = side.cmds[n0][1]
            assert (zero.angular.z, zero.linear.x) == (0.0, 0.0)
            # never before the timeout; after it, as soon as the watchdog runs (load: later)
            assert ODOM_TIMEOUT - 0.01 <= latency <= ODOM_TIMEOUT + 1.0, latency
            diag = wait_diag(probe, "predictor_node: predictor", lambda v: v["_level"] == "2")
            assert "odometry timed out" in diag["_message"] and int(diag["timeouts"]) >= 1
            probe.spin_for(gap - (time.monotonic() - start))
            assert len(side.cmds) == n0 + 1  # one zero command, not a stream
            # the plant ran on with the zero command for 50 steps (realtime plant)
            k0 = side.plant.k
            side.history.record(k0, np.zeros(2))
            for _ in range(50):
                side.plant.step(np.zeros(2))
            s0 = side.settled()
            side.run(DELAYS.max_steps + 20)  # exact from the first step after the gap
            rows = side.status_rows(s0, DELAYS.max_steps + 20)
            assert int(rows[0][-1]) & 8 and int(rows[0][-1]) & 4  # FLAG_RESUMED, FLAG_GAP
            tail = np.array([r[2:4] for r in rows[-20:]])
            assert np.abs(tail).max() <= TOL  # realised errors back to round-off
            note["note"] = (
                f"zero command after {latency * 1e3:.0f} ms, ERROR diagnostic, resumed exact, "
                f"e_i <= 1e-9 after d_m steps"
            )

    def test_supervised_published_error_bound(
        self, pstack: dict[str, Any], faults: FaultTable
    ) -> None:
        """The realised-error check on a predictor known to be wrong (published, SPEC §3)."""
        side, probe = pstack["side"], pstack["probe"]
        with faults.fault(self.NAME, "wrong predictor (published), supervised") as note:
            set_params(
                probe,
                "predictor_node",
                predictor="published",
                supervise=True,
                **{"supervisor.error_bound": 1e-3, "supervisor.window": 20},
            )
            from delay_comp_ros.core.supervisor import SupervisedPredictor, SupervisorConfig

            twin = SupervisedPredictor(
                make_predictor("published", SYSTEM, CONTROLLER, DELAYS), EXACT,
                SupervisorConfig(1e-3, 20, quiet_period=0.0),
            )  # fmt: skip
            s0 = side.settled()
            d0 = len(probe.received["/diagnostics"])
            k_on = side.plant.k
            side.run(DELAYS.max_steps + 30, predictor=twin)
            rows = side.status_rows(s0, DELAYS.max_steps + 30)
            flags = [int(r[-1]) for r in rows]
            switches = [i for i, f in enumerate(flags) if f & 32]
            assert switches, f"no switch; twin e mean {twin.error_means(side.plant.k - 1)}"
            switch = switches[0]
            assert all(f & 16 for f in flags[switch:]) and not any(f & 16 for f in flags[:switch])
            assert switch == DELAYS.max_steps  # the first step its e_2 is measured
            diag = wait_diag(probe, "predictor_node: supervisor",
                             lambda v: v["to"] == "fallback", since=d0)  # fmt: skip
            assert diag["reason"] == "error_bound" and diag["_level"] == "1"
            assert int(diag["step"]) == k_on + switch
            assert "switched to fallback (error_bound" in pstack["pred"].output()
            # supervisor.reset: the primary drives the next step, its error is still too large
            d1 = len(probe.received["/diagnostics"])
            s1 = side.settled()
            set_params(probe, "predictor_node", **{"supervisor.reset": True})
            twin.reset()
            side.run(5, predictor=twin)
            flags = [int(r[-1]) for r in side.status_rows(s1, 5)]
            assert flags[0] & 48 == 32 and flags[1] & 48 == 48 and all(f & 16 for f in flags[1:])
            back = wait_diag(probe, "predictor_node: supervisor",
                             lambda v: v["to"] == "primary", since=d1)  # fmt: skip
            assert back["reason"] == "reset" and back["_level"] == "0"
            set_params(probe, "predictor_node", predictor="exact", supervise=False)
            side.run(10)
            note["note"] = (
                f"switched at step {k_on + switch} (the first with e_2), exact commands after, "
                "WARN diagnostic; reset: primary for 1 step, then switched again"
            )

    def test_logger_sigint_keeps_every_message(
        self, pstack: dict[str, Any], faults: FaultTable
    ) -> None:
        side, logger = pstack["side"], pstack["logger"]
        with faults.fault(self.NAME, "logger SIGINT") as note:
            side.run(20)
            n0 = len(side.cmds)  # let the odometry timeout's zero command come first
            pstack["probe"].spin_until(lambda: len(side.cmds) > n0, ODOM_TIMEOUT + 1.0, "zero")
            pstack["probe"].spin_for(0.2)
            logger.proc.send_signal(signal.SIGINT)
            probe = pstack["probe"]  # keeps taking what the node sends while the logger drains
            probe.spin_until(lambda: not logger.alive, 15.0, "logger exit")
            probe.spin_for(0.1)
            assert logger.wait(1) == 0, logger.tail()
            bag = pstack["tmp"] / "bags" / "run"
            data = read_bag(bag, ("/odom", "/cmd_vel", "/predictor/status"))
            assert len(data["/odom"]) == side.published  # rejected ones included
            assert len(data["/cmd_vel"]) == len(side.cmds)
            assert len(data["/predictor/status"]) == len(side.status)
            sent = [m.pose.pose.position.x for m in data["/odom"]]
            assert sum(math.isnan(v) for v in sent) == 1
            note["note"] = (
                f"bag holds all {side.published} odom, {len(side.cmds)} cmd_vel, "
                f"{len(side.status)} status messages"
            )

    # helpers
    @staticmethod
    def _counter(probe: Probe, key: str) -> str:
        for _, msg in reversed(probe.received["/diagnostics"]):
            values = diag_values(msg, "predictor_node: predictor")
            if values is not None:
                return values[key]
        return "0"


def set_params(probe: Probe, target: str, **values: Any) -> None:
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    client = AsyncParameterClient(probe.node, target)
    assert client.wait_for_services(timeout_sec=10.0)
    params = [Parameter(k, value=v) for k, v in values.items()]
    future = client.set_parameters_atomically(params)
    probe.spin_until(future.done, 30.0, "set_parameters reply")
    result = future.result().result
    assert result.successful, result.reason


# ---------------------------------------------------------------------------------------------
# lockstep simulator stack: this process is the controller


class ControllerSide:
    """Replies to the simulator's odom with exact predictor-feedback commands (or faults)."""

    def __init__(self, probe: Probe, policy: str = "hold_last") -> None:
        from geometry_msgs.msg import Twist
        from nav_msgs.msg import Odometry

        self.probe = probe
        self.cmd_pub = probe.publisher("cmd_vel", Twist)
        self.odoms = probe.listen("odom", Odometry)
        self.history = CommandHistory(DELAYS)
        self.plant = DelayedPlant(SYSTEM, DELAYS, (1.0, 1.0, 1.0))
        self.last = np.zeros(2)
        self.sent = 0
        self.theta: float | None = None
        self.policy = policy

    def send(self, u: np.ndarray) -> None:
        from geometry_msgs.msg import Twist

        msg = Twist()
        msg.angular.z, msg.linear.x = float(u[0]), float(u[1])
        self.cmd_pub.publish(msg)
        self.sent += 1

    def step(self, fault: str | None = None) -> None:
        """Take odom X_k (checked against the twin plant), reply (or inject), step the twin."""
        from delay_comp_ros.nodes.convert import odometry_state

        k = self.plant.k
        # the first odometry waits for the simulator to start (slow under load)
        first = 30.0 if k == 0 else 5.0
        self.probe.spin_until(lambda: len(self.odoms) > k, first, f"odom {k}")
        msg = self.odoms[k][1]
        assert stamp(msg) == k * 1_000_000
        x = odometry_state(msg, self.theta)
        self.theta = float(x[2])
        pos = np.array([msg.pose.pose.position.x, msg.pose.pose.position.y])
        assert np.abs(pos - self.plant.x[:2]).max() <= TOL, (k, pos, self.plant.x)
        u = EXACT.control(x, k, self.history)[0]
        if fault == "nan":
            self.send(np.array([math.nan, u[1]]))
        if fault is not None:  # rejected or missing: the simulator's hold policy applies
            u = self.last if self.policy == "hold_last" else np.zeros(2)
        else:
            self.send(u)
        self.history.record(k, u)
        self.plant.step(u)
        self.last = u


#: long enough that a reply never misses it beside two busy processes (the two faults wait it out)
LOCKSTEP_TIMEOUT = 1.0


@pytest.fixture(scope="class")
def sstack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Any]]:
    from diagnostic_msgs.msg import DiagnosticArray

    tmp = tmp_path_factory.mktemp("simulator_stack")
    with stack_env(tmp) as (domain, _env, spawn):
        probe = Probe(domain)
        side = ControllerSide(probe)
        probe.listen("/diagnostics", DiagnosticArray)
        logger = spawn(logger_cmd(tmp / "bags", "run", flush=0.2), "logger")
        logger.wait_for(r"recording \d+ topics", 30)
        sim = spawn(
            node(
                "simulator_node", "mode:=lockstep", "T:=0.4",
                f"lockstep_timeout:={LOCKSTEP_TIMEOUT}", "hold_policy:=hold_last",
                "diagnostics_period:=0.1", "wait_for_subscribers:=2",
            ),
            "simulator",
        )  # fmt: skip
        try:
            yield {"probe": probe, "side": side, "sim": sim, "logger": logger, "tmp": tmp}
        finally:
            probe.close()


class TestLockstepSimulatorFaults:
    """NaN and missing commands into a lockstep simulator (item 4); logger SIGKILL (item 5)."""

    NAME = "lockstep"

    def test_nan_and_missing_commands(self, sstack: dict[str, Any], faults: FaultTable) -> None:
        side, probe, sim = sstack["side"], sstack["probe"], sstack["sim"]
        for _ in range(100):
            side.step()
        with faults.fault(self.NAME, "NaN command into the simulator") as note:
            t0 = time.monotonic()
            side.step("nan")
            side.step()  # X_101 arrives after the lockstep timeout, the hold applied
            assert time.monotonic() - t0 >= 0.95 * LOCKSTEP_TIMEOUT
            diag = wait_diag(
                probe,
                "simulator_node: plant",
                lambda v: int(v["rejected"]) >= 1 and int(v["misses"]) >= 1,
            )
            assert diag["_level"] == "1"
            for _ in range(30):
                side.step()
            note["note"] = "rejected, hold_last applied, counted, states = twin to 1e-9"
        with faults.fault(self.NAME, "missing command (lockstep)") as note:
            side.step("missing")
            for _ in range(30):
                side.step()
            wait_diag(probe, "simulator_node: plant", lambda v: int(v["misses"]) >= 2)
            note["note"] = (
                f"hold_last after {LOCKSTEP_TIMEOUT:g} s, miss counter 2, states = twin to 1e-9"
            )
        assert "cmd_vel: non-finite command rejected" in sim.output()
        assert f"no command for step 100 within {LOCKSTEP_TIMEOUT:g} s; hold_last" in sim.output()
        while side.plant.k < 250:
            side.step()

    def test_logger_sigkill_mid_run_keeps_flushed_messages(
        self, sstack: dict[str, Any], faults: FaultTable
    ) -> None:
        side, logger, sim = sstack["side"], sstack["logger"], sstack["sim"]
        with faults.fault(self.NAME, "logger SIGKILL mid-run") as note:
            # what the logger has reported flushed is on disk, however late its flush ran: wait
            # until it reports at least 400 messages (the stack is past step 160, 4 topics)
            logger.wait_for(r"flushed (4\d\d|[5-9]\d\d|\d{4,}) messages", 30)
            flushed = max(int(v) for v in re.findall(r"flushed (\d+) messages", logger.output()))
            logger.proc.send_signal(signal.SIGKILL)
            k_kill = side.plant.k
            while side.plant.k < 400:  # the stack runs on without its logger
                side.step()
            assert sim.wait(10) == 0, sim.tail()
            assert "'misses': 2, 'rejected': 1" in sim.output()
            logger.wait(5)
            bag = sstack["tmp"] / "bags" / "run"
            assert not (bag / "metadata.yaml").exists()
            recover(bag)
            data = read_bag(bag, ("/odom", "/cmd_vel", "/clock", "/applied_cmd"))
            got = len(data["/odom"])
            assert [stamp(m) for m in data["/odom"]] == [k * 1_000_000 for k in range(got)]
            from rosbags.highlevel import AnyReader

            with AnyReader([bag]) as reader:  # every topic the logger records, as flushed counts
                total = sum(1 for _ in reader.messages())
            assert total >= flushed >= 400 and got >= 50
            note["note"] = (
                f"killed at step {k_kill}: {got} odom read back after recover "
                f"(all {flushed} messages reported flushed before), stack ran on to step 400"
            )


# ---------------------------------------------------------------------------------------------
# realtime simulator stack


class TestRealtimeSimulatorFaults:
    NAME = "realtime"

    def test_late_commands_are_counted(
        self, tmp_path_factory: pytest.TempPathFactory, faults: FaultTable
    ) -> None:
        from geometry_msgs.msg import Twist
        from nav_msgs.msg import Odometry

        from delay_comp_ros.nodes.convert import odometry_state

        tmp = tmp_path_factory.mktemp("realtime_stack")
        dt = 0.01
        delays = Delays((0.25, 0.6), dt)
        exact = make_predictor("exact", SYSTEM, CONTROLLER, delays)
        with (
            stack_env(tmp) as (domain, _env, spawn),
            faults.fault(self.NAME, "controller silent 0.3 s (late commands)") as note,
        ):
            probe = Probe(domain)
            try:
                pub = probe.publisher("cmd_vel", Twist)
                odoms = probe.listen("odom", Odometry)
                logger = spawn(logger_cmd(tmp / "bags", "run"), "logger")
                logger.wait_for(r"recording \d+ topics", 30)
                sim = spawn(
                    node(
                        "simulator_node", "mode:=realtime", f"dt:={dt}", "T:=1.5",
                        "wait_for_subscribers:=2", "diagnostics_period:=0.1",
                    ),
                    "simulator",
                )  # fmt: skip
                history = CommandHistory(delays)
                seen = 0
                silent = (0.5, 0.8)  # sim-time window without replies
                deadline = time.monotonic() + 30.0
                while sim.alive or seen < len(odoms):
                    if time.monotonic() > deadline:
                        raise TimeoutError(f"realtime episode did not end:\n{sim.tail()}")
                    probe.spin_for(0.002)
                    while seen < len(odoms):
                        msg = odoms[seen][1]
                        seen += 1
                        k = round(stamp(msg) / (dt * NS))
                        if silent[0] <= k * dt < silent[1] or k < history.next_step:
                            continue
                        u = exact.control(odometry_state(msg, None), k, history)[0]
                        history.record(k, u)
                        tw = Twist()
                        tw.angular.z, tw.linear.x = float(u[0]), float(u[1])
                        pub.publish(tw)
                assert sim.wait(10) == 0, sim.tail()
                counters = eval_counters(sim.output())
                # 30 silent ticks are late; under load any other may be too (150 ticks)
                assert 25 <= counters["late"] <= 150, counters
                final = odometry_state(odoms[-1][1], None)
                assert np.isfinite(final).all() and np.linalg.norm(final) < 2 * np.sqrt(3.0)
                logger.proc.send_signal(signal.SIGINT)
                assert logger.wait(15) == 0
                data = read_bag(tmp / "bags" / "run", ("/odom",))
                assert len(data["/odom"]) == len(odoms) == 151
                note["note"] = (
                    f"late = {counters['late']} of 150 ticks, |X| {np.linalg.norm(final):.3f}, "
                    f"bag holds all {len(odoms)} odom"
                )
            finally:
                probe.close()


def eval_counters(text: str) -> dict[str, int]:
    match = re.findall(r"counters \{([^}]*)\}", text)
    assert match, text[-2000:]
    return {k.strip(" '"): int(v) for k, v in (p.split(":") for p in match[-1].split(","))}


# ---------------------------------------------------------------------------------------------
# start-up validation (issue 6 item 6): one line naming the item and the fix, exit code 2


class TestStartupValidation:
    NAME = "start-up"

    def test_bad_start_inputs_are_refused_with_one_line(
        self, tmp_path_factory: pytest.TempPathFactory, faults: FaultTable
    ) -> None:
        models = tiny_fno(tmp_path_factory)
        tmp = tmp_path_factory.mktemp("startup")
        (tmp / "corrupt.pt").write_bytes(b"\x80\x02not a checkpoint" * 10)
        (tmp / "bad.yaml").write_text("predictor_node:\n  ros__parameters:\n    dt: [1\n")
        (tmp / "flat.yaml").write_text("predictor_node:\n  dt: 0.001\n")
        (tmp / "int.yaml").write_text("predictor_node:\n  ros__parameters:\n    max_v: 2\n")
        fno = ["-p", "predictor:=fno"]
        cases = {
            "model file missing": (
                [*fno, "-p", f"model_paths:=[{tmp / 'none_p1.pt'},{tmp / 'none_p2.pt'}]"],
                r"parameter 'predictor': model: '.*none_p1.pt' does not exist; train one",
            ),
            "model file corrupt": (
                [*fno, "-p", f"model_paths:=[{tmp / 'corrupt.pt'},{models[1]}]"],
                r"model: '.*corrupt.pt' is corrupt or not a checkpoint",
            ),
            "model for other delays": (
                [*fno, "-p", f"model_paths:=[{models[0]},{models[1]}]", "-p", "delays:=[0.25,0.5]"],
                r"was trained for delays \[0.25, 0.6\] s, not \[0.25, 0.5\] s; train a model",
            ),  # fmt: skip
            "params file missing": (
                ["--params-file", str(tmp / "none.yaml")],
                r"--params-file '.*none.yaml': no such file",
            ),
            "params file not YAML": (
                ["--params-file", str(tmp / "bad.yaml")],
                r"--params-file '.*bad.yaml': not valid YAML at line \d+",
            ),
            "params file without ros__parameters": (
                ["--params-file", str(tmp / "flat.yaml")],
                r"section 'predictor_node' has no 'ros__parameters' mapping",
            ),
            "integer for a float parameter": (
                ["--params-file", str(tmp / "int.yaml")],
                r"parameter 'max_v': 2 not accepted; .* \(write 2.0, not 2\)",
            ),
        }
        with stack_env(tmp) as (_domain, _env, spawn):
            children = {
                name: spawn([*node("predictor_node"), *args], name.replace(" ", "_"))
                for name, (args, _) in cases.items()
            }
            for name, (_args, pattern) in cases.items():
                with faults.fault(self.NAME, name) as note:
                    child = children[name]
                    rc = child.wait(90)
                    text = child.output()
                    errors = [line for line in text.splitlines() if line.startswith("error:")]
                    assert rc == 2 and len(errors) == 1, text[-1500:]
                    assert re.search(pattern, errors[0]), errors[0]
                    assert "Traceback" not in text
                    short = re.sub(r"'/[^']*/([^'/]+)'", r"'\1'", errors[0][7:])
                    note["note"] = f"exit 2: {short[:80]}" + ("..." if len(short) > 80 else "")

    def test_unknown_key_warns_and_the_node_runs(
        self, tmp_path_factory: pytest.TempPathFactory, faults: FaultTable
    ) -> None:
        tmp = tmp_path_factory.mktemp("unknown_key")
        (tmp / "typo.yaml").write_text(
            "predictor_node:\n  ros__parameters:\n    odom_timout: 0.5\n    max_v: 2.0\n"
        )
        with (
            stack_env(tmp) as (_domain, _env, spawn),
            faults.fault(self.NAME, "unknown key in the parameter file") as note,
        ):
            child = spawn([*node("predictor_node"), "--params-file", str(tmp / "typo.yaml")],
                          "predictor")  # fmt: skip
            child.wait_for("predictor_node ready", 60)
            child.wait_for(
                r"parameter 'odom_timout' is not a parameter of "
                r"predictor_node: ignored; did you mean 'odom_timeout'\?",
                5,
            )
            assert child.stop(10) == 0
            note["note"] = "warning naming the key and 'odom_timeout', the node runs"
