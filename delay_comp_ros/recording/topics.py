"""The stack's topic names in a bag (:class:`TopicNames`) and the error of a bag lacking one."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

from delay_comp_ros.conventions import (
    APPLIED_TOPIC,
    CMD_TOPIC,
    ODOM_TOPIC,
    STATUS_TOPIC,
    prediction_topic,
)
from delay_comp_ros.recording.storage import BagError

ROLES = ("odom", "cmd", "applied", "status", "predictions")


def prediction_index(name: str) -> int | None:
    """i of a topic named ``prediction_<i>`` (``prediction_topic(i - 1)``), else None."""
    head = prediction_topic(0)[:-1]
    tail = name[len(head) :]
    return int(tail) if name.startswith(head) and tail.isdigit() else None


def bag_topic(name: str) -> str:
    """The name a relative topic of the stack has in a bag recorded in the root namespace."""
    return name if name.startswith("/") else f"/{name}"


@dataclass
class TopicNames:
    """Topic names of the stack in a bag; ``predictions`` empty means 'every prediction_<i>'."""

    odom: str = bag_topic(ODOM_TOPIC)
    cmd: str = bag_topic(CMD_TOPIC)
    applied: str = bag_topic(APPLIED_TOPIC)
    status: str = bag_topic(STATUS_TOPIC)
    predictions: tuple[str, ...] = ()

    @classmethod
    def from_overrides(cls, items: Sequence[str]) -> TopicNames:
        """Names from 'role=/topic' strings (role: odom, cmd, applied, status, prediction_<i>)."""
        names = cls()
        preds: dict[int, str] = {}
        for item in items:
            role, sep, topic = item.partition("=")
            topic = topic if topic.startswith("/") else f"/{topic}"
            index = prediction_index(role)
            if index is not None and sep:
                preds[index] = topic
            elif role in ROLES[:4] and sep and topic != "/":
                setattr(names, role, topic)
            else:
                msg = (
                    f"--topic {item!r}: expected ROLE=TOPIC, ROLE one of odom, cmd, applied, "
                    "status, prediction_<i>"
                )
                raise BagError(msg)
        if preds:
            names.predictions = tuple(preds[i] for i in sorted(preds))
        return names

    def under(self, namespace: str) -> TopicNames:
        """The odom, cmd, applied and status names under a namespace ('/robot1'; '': these)."""
        if not namespace:
            return self
        return replace(self, **{role: namespace + getattr(self, role) for role in ROLES[:4]})


def prediction_topics(found: Mapping[str, tuple[str, int]], names: TopicNames) -> tuple[str, ...]:
    """The P_i topics of a bag: the names given, else every non-empty prediction_<i> beside
    the odometry, in the order of i."""
    if names.predictions:
        return names.predictions
    base = names.odom.rsplit("/", 1)[0]
    pred = {}
    for topic in found:
        head, _, tail = topic.rpartition("/")
        index = prediction_index(tail)
        if head == base and index is not None and found[topic][1]:
            pred[index] = topic
    return tuple(pred[i] for i in sorted(pred))


class MissingTopicsError(BagError):
    """The bag lacks topics a command needs; the message lists what is missing and what is there."""

    def __init__(
        self, path: Path, missing: Sequence[str], found: Mapping[str, tuple[str, int]]
    ) -> None:
        listing = (
            ", ".join(f"{t} [{found[t][0]}, {found[t][1]} messages]" for t in sorted(found))
            or "no topics"
        )
        super().__init__(f"bag {str(path)!r} lacks {', '.join(missing)}; it has: {listing}")
        self.missing = list(missing)
        self.found = dict(found)
