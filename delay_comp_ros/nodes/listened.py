"""Publishers that know whether anyone listens: nothing is built or sent for no subscriber.

A message published while no subscription is matched reaches nobody (the nodes' topics are
volatile: a subscriber that matches later does not get it). A ``ListenedPublisher`` asks the
middleware for its matched subscriptions on every ``listened`` while it has none, so the first
message after a subscriber matches goes out as before; once one is matched it asks again only
every RECHECK_S (publishing to nobody in between costs only the wasted publish).
"""

from __future__ import annotations

import time
from typing import Any

from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import QoSProfile

#: s a matched subscription is taken as current before the count is asked again
RECHECK_S = 1.0


class ListenedPublisher(Publisher):
    """A publisher (``create_publisher(..., publisher_class=ListenedPublisher)``) whose
    ``listened`` says whether a subscription is matched, and whose ``publish`` drops a message
    when none is; a caller that checks ``listened`` first skips building the message too."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.matched_until = 0.0  # monotonic time until which the last match is taken as current
        self.published = 0  # messages published
        self.dropped = 0  # messages not published: no subscription was matched

    @property
    def listened(self) -> bool:
        """Whether a subscription is matched (asked now when none was at the last ask)."""
        now = time.monotonic()
        if now < self.matched_until:
            return True
        if self.get_subscription_count() > 0:
            self.matched_until = now + RECHECK_S
            return True
        self.matched_until = 0.0
        return False

    def publish(self, msg: Any) -> None:
        """Publish msg if a subscription is matched; else count it dropped."""
        if self.listened:
            super().publish(msg)
            self.published += 1
        else:
            self.dropped += 1

    def skipped(self) -> None:
        """Count one message the caller did not build (``listened`` was False)."""
        self.dropped += 1


def listened_publisher(
    node: Node, msg_type: Any, topic: str, qos: QoSProfile | int
) -> ListenedPublisher:
    """``node.create_publisher`` of a ListenedPublisher."""
    pub = node.create_publisher(msg_type, topic, qos, publisher_class=ListenedPublisher)
    assert isinstance(pub, ListenedPublisher)
    return pub
