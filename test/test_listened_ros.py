"""The predictor node publishes predictions and status rows only to topics someone subscribes to.

A real PredictorNode in-process is fed odometry step by step: with no subscriber nothing goes out
on ``prediction_1``, ``prediction_2`` or ``predictor/status`` (each message counted dropped, not
built); once a subscriber matches, every later step's message is published and received, stamped
as before; after the subscriber leaves (and the publisher's next ask) nothing goes out again.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import pytest
from conftest import rclpy_in_process

pytestmark = pytest.mark.ros

NS = 1_000_000_000
TOPICS = ("prediction_1", "prediction_2", "predictor/status")
STEPS = 20
WAIT_S = 30.0  # the most a match or a delivery may take on a loaded machine


@pytest.fixture(scope="module")
def rclpy_ready(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    args = ["predictor_node", "--ros-args", "-p", "odom_timeout:=60.0"]
    with rclpy_in_process(tmp_path_factory.mktemp("ros_log"), args):
        yield


def odometry(k: int, dt_ns: int) -> Any:
    """Odometry at the origin stamped t_k, in the node's default frames."""
    from nav_msgs.msg import Odometry

    msg = Odometry()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * dt_ns, NS)
    msg.header.frame_id, msg.child_frame_id = "odom", "base_link"
    msg.pose.pose.orientation.w = 1.0
    return msg


def publishers(node: Any) -> list[Any]:
    """The node's prediction_1, prediction_2 and status publishers (ListenedPublisher)."""
    return [*node.predictions.pubs, node.status.pub]


def wait_until(done: Any, spin: Any) -> bool:
    """Spin until done() (True) or WAIT_S pass (False)."""
    import rclpy

    deadline = time.monotonic() + WAIT_S
    while not done():
        if time.monotonic() > deadline:
            return False
        rclpy.spin_once(spin, timeout_sec=0.01)
    return True


def test_predictions_published_only_when_subscribed(rclpy_ready: None) -> None:
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.serialization import deserialize_message

    from delay_comp_ros.nodes.listened import ListenedPublisher
    from delay_comp_ros.nodes.predictor_node import QOS_DEPTH, PredictorNode

    node = PredictorNode()
    listener = rclpy.create_node("listener")
    try:
        pubs = publishers(node)
        assert [type(p) for p in pubs] == [ListenedPublisher] * 3
        assert [p.topic_name for p in pubs] == [f"/{t}" for t in TOPICS]
        dt_ns, delay_ns = node.dt_ns, node.delay_ns
        for k in range(1, STEPS + 1):  # nobody subscribes: nothing published, nothing built
            node.on_odom(odometry(k, dt_ns))
        assert node.counters["steps"] == STEPS
        assert [(p.published, p.dropped) for p in pubs] == [(0, STEPS)] * 3

        qos = QoSProfile(depth=QOS_DEPTH, reliability=ReliabilityPolicy.RELIABLE)
        got: dict[str, list[bytes]] = {t: [] for t in TOPICS}
        subs = [
            listener.create_subscription(p.msg_type, t, got[t].append, qos, raw=True)
            for p, t in zip(pubs, TOPICS, strict=True)
        ]
        assert wait_until(
            lambda: all(p.get_subscription_count() == 1 for p in pubs)
            and all(s.get_publisher_count() == 1 for s in subs),
            listener,
        )
        for k in range(STEPS + 1, 2 * STEPS + 1):  # subscribed: every step's messages go out
            node.on_odom(odometry(k, dt_ns))
        assert [(p.published, p.dropped) for p in pubs] == [(STEPS, STEPS)] * 3
        assert wait_until(lambda: all(len(got[t]) >= STEPS for t in TOPICS), listener)
        rclpy.spin_once(listener, timeout_sec=0.2)  # nothing more arrives
        assert [len(got[t]) for t in TOPICS] == [STEPS] * 3
        steps = range(STEPS + 1, 2 * STEPS + 1)
        for i, topic in enumerate(TOPICS[:2]):
            msgs = [deserialize_message(raw, pubs[i].msg_type) for raw in got[topic]]
            stamps = [m.header.stamp.sec * NS + m.header.stamp.nanosec for m in msgs]
            assert stamps == [k * dt_ns + delay_ns[i] for k in steps]
        rows = [deserialize_message(raw, pubs[2].msg_type).data for raw in got[TOPICS[2]]]
        assert [round(row[0] * NS) for row in rows] == [k * dt_ns for k in steps]

        for sub in subs:  # the subscriber leaves: after the next ask, nothing goes out again
            listener.destroy_subscription(sub)
        assert wait_until(lambda: all(p.get_subscription_count() == 0 for p in pubs), listener)
        for pub in pubs:
            pub.matched_until = 0.0  # the recheck (every RECHECK_S) is due
        for k in range(2 * STEPS + 1, 2 * STEPS + 6):
            node.on_odom(odometry(k, dt_ns))
        assert [(p.published, p.dropped) for p in pubs] == [(STEPS, STEPS + 5)] * 3
        assert node.counters["steps"] == 2 * STEPS + 5
    finally:
        listener.destroy_node()
        node.destroy_node()
