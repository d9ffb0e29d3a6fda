"""Message conversions and parameter helpers of the nodes (no processes)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from geometry_msgs.msg import Twist
from hypothesis import given, settings
from hypothesis import strategies as st
from nav_msgs.msg import Odometry
from rclpy.serialization import serialize_message

from delay_comp_ros.conventions import dt_to_ns, unwrap
from delay_comp_ros.nodes.convert import (
    OdometryWriter,
    fill_odometry,
    fill_twist,
    make_odometry,
    odom_sample,
    parse_odometry_cdr,
    set_stamp,
    stamp_ns,
    step_of,
    twist_vector,
)
from delay_comp_ros.nodes.params import NodeConfigError, config_call

finite = st.floats(-1e6, 1e6, allow_nan=False)
anything = st.floats(allow_nan=True, allow_infinity=True)
frames = st.text(st.characters(min_codepoint=32, max_codepoint=126), max_size=12)


@settings(max_examples=200, deadline=None)
@given(
    st.integers(0, 2**40), frames, frames, st.lists(anything, min_size=13, max_size=13),
)  # fmt: skip
def test_cdr_parse_equals_deserialised(
    ns: int, frame: str, child: str, values: list[float]
) -> None:
    msg = Odometry()
    set_stamp(msg.header.stamp, ns)
    msg.header.frame_id, msg.child_frame_id = frame, child
    p, q, t = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist
    p.x, p.y, p.z, q.x, q.y, q.z, q.w = values[:7]
    t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z = values[7:]
    msg.pose.covariance[5] = 7.0
    parsed = parse_odometry_cdr(serialize_message(msg))
    reference = odom_sample(msg)
    assert (parsed.stamp_ns, parsed.frame_id, parsed.child_frame_id) == (ns, frame, child)
    np.testing.assert_array_equal(parsed.pose, reference.pose)
    np.testing.assert_array_equal(parsed.twist, reference.twist)
    assert parsed.finite() == all(math.isfinite(v) for v in values)


@settings(max_examples=200, deadline=None)
@given(finite, finite, st.floats(-50.0, 50.0), st.floats(-3.0, 3.0))
def test_state_roundtrip_with_unwrapping(x: float, y: float, theta: float, step: float) -> None:
    msg = make_odometry("odom", "base_link")
    fill_odometry(msg, 0, np.array([x, y, theta]))
    back = odom_sample(msg).state(previous_theta=theta - step)
    assert back[0] == x and back[1] == y
    assert abs(back[2] - theta) <= 1e-12 * max(1.0, abs(theta))


@pytest.mark.parametrize("bad", [math.inf, -math.inf, math.nan])
def test_a_diverged_state_fills_an_odometry_not_finite(bad: float) -> None:
    """A prediction whose heading diverged is published as not finite, never raised on."""
    msg = make_odometry("odom", "base_link")
    fill_odometry(msg, 0, np.array([bad, 1.0, bad]))
    q = msg.pose.pose.orientation
    assert math.isnan(q.z) and math.isnan(q.w) and not math.isfinite(msg.pose.pose.position.x)
    data = OdometryWriter("odom", "base_link").write(0, np.array([bad, 1.0, bad]))
    assert parse_odometry_cdr(data) is not None


def test_stamp_and_step() -> None:
    dt_ns = dt_to_ns(1e-3)
    msg = Odometry()
    for k in (0, 1, 999, 10_000, 123_456_789):
        set_stamp(msg.header.stamp, k * dt_ns)
        assert step_of(msg.header.stamp, dt_ns) == k
        assert stamp_ns(msg.header.stamp) == k * dt_ns


def test_twist_mapping() -> None:
    twist = Twist()
    fill_twist(twist, [0.5, -2.0])
    assert twist.angular.z == 0.5 and twist.linear.x == -2.0
    np.testing.assert_array_equal(twist_vector(twist, 2), [0.5, -2.0])
    fill_twist(twist, [1.0, 2.0, 3.0])
    assert twist.linear.y == 3.0


def test_unwrap() -> None:
    assert unwrap(-math.pi + 0.1, math.pi - 0.1) == pytest.approx(math.pi + 0.1)
    assert unwrap(0.2, 4 * math.pi) == pytest.approx(4 * math.pi + 0.2)


def test_config_call_names_parameter() -> None:
    from delay_comp_ros.core.delays import Delays

    with pytest.raises(NodeConfigError, match=r"^parameter 'delays': .*must be sorted"):
        config_call(lambda: Delays((0.6005, 0.25), 1e-3), "delays")


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2**40), finite, finite, st.floats(-50.0, 50.0), finite, finite, frames)
def test_odometry_writer_equals_serialised_message(
    ns: int, x: float, y: float, theta: float, omega: float, v: float, frame: str
) -> None:
    from rclpy.serialization import deserialize_message

    writer = OdometryWriter(frame, "base_link")
    state, twist = np.array([x, y, theta]), np.array([omega, v])
    raw = writer.write(ns, state, twist)
    reference = make_odometry(frame, "base_link")
    fill_odometry(reference, ns, state, twist)
    assert deserialize_message(raw, Odometry) == reference
