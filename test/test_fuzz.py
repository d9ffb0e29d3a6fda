"""Fuzzing the predictor node's inputs (issue 6 acceptance), with a real PredictorNode in-process.

* odometry: sequences of nav_msgs/Odometry with arbitrary floats (NaN, inf, huge, subnormal)
  in every pose and twist field, arbitrary stamps and frame ids, fed to the node's handler both
  as messages and as the CDR bytes its raw subscription delivers;
* parameters: arbitrary names, types and values set the way the parameter service does
  (``set_parameters_atomically``, only ParameterNotDeclaredException is caught there), each
  followed by sane odometry.

Every command the node publishes is recorded (its publisher is wrapped, messages still go out):
the node must never raise, never publish a non-finite command and never exceed the magnitude
and rate limits in force. Bounded: ``max_examples`` per test, no deadline, derandomised.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from conftest import rclpy_in_process
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

pytestmark = pytest.mark.ros

LIMITS = {"max_omega": 3.0, "max_v": 1.0, "max_omega_rate": 200.0, "max_v_rate": 50.0}
FUZZ = settings(
    max_examples=300,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
DT = 1e-3
NS = 1_000_000_000


class Recorder:
    """Stands in front of the node's cmd_vel publisher: records, then publishes."""

    def __init__(self, pub: Any) -> None:
        self.pub, self.sent = pub, []

    def publish(self, msg: Any) -> None:
        if isinstance(msg, bytes):  # the node publishes its per-step command as CDR bytes
            from rclpy.serialization import deserialize_message

            msg_read = deserialize_message(msg, self.pub.msg_type)
        else:
            msg_read = msg
        twist = getattr(msg_read, "twist", msg_read)
        self.sent.append((twist.angular.z, twist.linear.x))
        self.pub.publish(msg)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.pub, name)


@pytest.fixture(scope="module")
def rclpy_ready(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    args = ["predictor_node", "--ros-args"]
    for key, val in LIMITS.items():
        args += ["-p", f"{key}:={val}"]
    with rclpy_in_process(tmp_path_factory.mktemp("ros_log"), args):
        yield


def new_node() -> tuple[Any, Recorder]:
    from delay_comp_ros.nodes.predictor_node import PredictorNode

    node = PredictorNode()
    node.get_logger().set_level(40)  # errors only: the fuzz makes the node warn a lot
    recorder = Recorder(node.cmd_pub)
    node.cmd_pub = recorder
    return node, recorder


def check_commands(node: Any, sent: list[tuple[float, float]], prev: np.ndarray) -> np.ndarray:
    """Every command finite, within |omega|, |v| limits and the rate limits; returns the last."""
    limits = node.limits
    for omega, v in sent:
        u = np.array([omega, v])
        assert np.isfinite(u).all(), u
        for i in range(2):
            if limits[i] > 0:
                assert abs(u[i]) <= limits[i] + 1e-12, (u, limits)
            if limits[2 + i] > 0:
                step = limits[2 + i] * DT
                assert abs(u[i] - prev[i]) <= step * (1 + 1e-9) + 1e-12, (u, prev, limits)
        prev = u
    return prev


# ---------------------------------------------------------------------------------------------
# odometry

any_float = st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True, width=64)
weird_float = st.one_of(
    any_float,
    st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324, -0.0, 1e-300]),
    st.floats(-3.0, 3.0),  # mostly sane values too, so that the controller runs
)
frames = st.one_of(
    st.sampled_from(["odom", "base_link", "map", "", "odom ", "ODOM"]), st.text(max_size=12)
)


@st.composite
def odometry(draw: st.DrawFn) -> dict[str, Any]:
    sane = draw(st.booleans())
    value = st.floats(-2.0, 2.0) if sane else weird_float
    return {
        "pose": [draw(value) for _ in range(3)]
        + [draw(weird_float if not sane else st.floats(-1.0, 1.0)) for _ in range(4)],
        "twist": [draw(value) for _ in range(6)],
        "dk": draw(
            st.one_of(st.integers(-3, 3), st.integers(-(10**9), 10**12), st.integers(0, 3))
        ),  # fmt: skip
        "sub_ns": draw(st.sampled_from([0, 0, 0, 1, 400_000, 499_999, 500_000, 999_999])),
        "frame": draw(frames) if draw(st.integers(0, 4)) == 0 else "odom",
        "child": draw(frames) if draw(st.integers(0, 4)) == 0 else "base_link",
        "raw": draw(st.booleans()),
    }


def to_msg(spec: dict[str, Any], k: int) -> Any:
    from nav_msgs.msg import Odometry

    msg = Odometry()
    ns = k * 1_000_000 + spec["sub_ns"]
    sec, nanosec = divmod(ns, NS)
    msg.header.stamp.sec = max(min(sec, 2**31 - 1), -(2**31))
    msg.header.stamp.nanosec = nanosec
    msg.header.frame_id, msg.child_frame_id = spec["frame"], spec["child"]
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    p.x, p.y, p.z, q.x, q.y, q.z, q.w = spec["pose"]
    t = msg.twist.twist
    t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z = spec["twist"]
    return msg


@pytest.fixture(scope="module")
def odom_node(rclpy_ready: None) -> Iterator[tuple[Any, Recorder]]:
    node, recorder = new_node()
    yield node, recorder
    node.destroy_node()


@FUZZ
@given(st.lists(odometry(), min_size=1, max_size=25))
def test_odometry_fuzz(odom_node: tuple[Any, Recorder], specs: list[dict[str, Any]]) -> None:
    from rclpy.serialization import serialize_message

    node, recorder = odom_node
    node.new_episode()  # a fresh episode per example (the same node)
    node.fb.history = type(node.fb.history)(node.delays, node.initial_history)
    recorder.sent.clear()
    k = 0
    for spec in specs:
        k = max(k + spec["dk"], 0) if abs(spec["dk"]) < 10**6 else spec["dk"]
        msg = to_msg(spec, k)
        node.on_odom(serialize_message(msg) if spec["raw"] else msg)
    check_commands(node, recorder.sent, node.initial_history.copy())
    counted = sum(v for key, v in node.counters.items() if key.startswith("odom_"))
    assert node.counters["steps"] + counted == len(specs)
    assert len(recorder.sent) == node.counters["steps"]


# ---------------------------------------------------------------------------------------------
# parameters

NAMES = [
    "predictor", "dx", "supervise", "supervisor.error_bound", "supervisor.window",
    "supervisor.quiet_period", "supervisor.range_margin", "supervisor.reset", "max_omega",
    "max_v", "max_omega_rate", "max_v_rate", "odom_timeout", "odom_frame", "base_frame",
    "publish_predictions", "dt", "delays", "system", "model_paths", "use_sim_time", "no_such",
]  # fmt: skip
scalar = st.one_of(
    st.none(), st.booleans(), st.integers(-(2**63), 2**63 - 1), any_float,
    st.text(max_size=10), st.sampled_from(["exact", "published", "fixed_point", "fno", ""]),
    st.floats(0.0, 10.0),
)  # fmt: skip
value = st.one_of(
    scalar,
    st.lists(st.booleans(), max_size=3), st.lists(st.integers(-5, 5), max_size=3),
    st.lists(any_float, max_size=3), st.lists(st.text(max_size=4), max_size=3),
)  # fmt: skip


bad_float = st.one_of(any_float, st.floats(-10.0, 10.0), st.sampled_from([0.0, 1e-12, 1e12]))
TYPED: dict[str, st.SearchStrategy[Any]] = {
    "predictor": st.sampled_from(["exact", "published", "fixed_point", "fno", "magic"]),
    "supervise": st.booleans(), "supervisor.reset": st.booleans(),
    "supervisor.window": st.integers(-5, 200_000), "publish_predictions": st.booleans(),
    "odom_frame": frames, "base_frame": frames,
    "model_paths": st.lists(st.sampled_from(["", "/nonexistent.pt", "README.md"]), max_size=2),
}  # fmt: skip
typed = st.sampled_from(NAMES).flatmap(lambda n: st.tuples(st.just(n), TYPED.get(n, bad_float)))


@FUZZ
@given(st.lists(st.one_of(typed, st.tuples(st.sampled_from(NAMES), value)), min_size=1,
                max_size=4))  # fmt: skip
def test_parameter_fuzz(rclpy_ready: None, changes: list[tuple[str, Any]]) -> None:
    from rclpy.exceptions import ParameterNotDeclaredException
    from rclpy.parameter import Parameter

    from delay_comp_ros.nodes.convert import make_odometry

    node, recorder = new_node()
    try:
        for name, val in changes:
            try:
                param = Parameter(name, value=val)
            except (TypeError, ValueError):
                continue  # not representable as a parameter message: cannot arrive
            try:
                result = node.set_parameters_atomically([param])
            except ParameterNotDeclaredException:
                continue  # the parameter service answers "not declared"
            assert isinstance(result.successful, bool)
        prev = node.prev_u.copy()
        msg = make_odometry(node.odom_frame, node.base_frame)
        for k in range(3):  # sane odometry under whatever was accepted
            msg.header.stamp.nanosec = k * 1_000_000
            msg.pose.pose.position.x = 1.0
            node.on_odom(msg)
        check_commands(node, recorder.sent, prev)
        assert node.predictor_name in ("exact", "published", "fixed_point", "fno", "deeponet",
                                       "deeponet_compact")  # fmt: skip
    finally:
        node.destroy_node()
