"""The predictor node's ``prediction_i`` topics: P_i stamped t_k + D_i, built only when heard."""

from __future__ import annotations

from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.qos import QoSProfile

from delay_comp_ros.conventions import prediction_topic
from delay_comp_ros.core.types import FloatArray
from delay_comp_ros.nodes.convert import OdometryWriter
from delay_comp_ros.nodes.listened import listened_publisher


class PredictionOut:
    """``prediction_1`` .. ``prediction_m`` (Odometry of P_i stamped t_k + D_i) on the steps k
    that are multiples of ``period`` while ``enabled``; a topic's message is built and published
    only while a subscription to it is matched (``ListenedPublisher``)."""

    def __init__(
        self,
        node: Node,
        frames: tuple[str, str],
        delay_ns: list[int],
        qos: QoSProfile,
        enabled: bool,
        period: int,
    ) -> None:
        self.pubs = [
            listened_publisher(node, Odometry, prediction_topic(i), qos)
            for i in range(len(delay_ns))
        ]
        self.writers = [OdometryWriter(*frames) for _ in delay_ns]
        self.delay_ns = delay_ns
        self.enabled, self.period = enabled, period

    def publish(self, k: int, ns: int, p: FloatArray) -> None:
        """The predictions P (m, n) of step k stamped ns, on the topics someone subscribes to."""
        if not self.enabled or k % self.period:
            return
        for i, pub in enumerate(self.pubs):
            if pub.listened:
                pub.publish(self.writers[i].write(ns + self.delay_ns[i], p[i]))
            else:
                pub.skipped()
