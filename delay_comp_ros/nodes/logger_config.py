"""The logger's configuration: parameters, topic entries, QoS, the bag folder; its error."""

from __future__ import annotations

import importlib
import shutil
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from delay_comp_ros.conventions import (
    APPLIED_TOPIC,
    CLOCK_TOPIC,
    CMD_TOPIC,
    DIAGNOSTICS_TOPIC,
    ESTIMATE_TOPIC,
    FOLLOWED_TOPIC,
    GOAL_TOPIC,
    ODOM_TOPIC,
    REFERENCE_PATH_TOPIC,
    STATUS_TOPIC,
    prediction_topic,
)
from delay_comp_ros.nodes.params import SUMMARY_FILE_PARAM, Param

EXIT_CONFIG, EXIT_WRITE = 2, 1
RELIABILITY = ("reliable", "best_effort")


def default_topics(m: int) -> list[str]:
    """The stack's topics for m inputs: 'name:type', or 'name' where the type varies."""
    return [
        f"{CLOCK_TOPIC}:rosgraph_msgs/msg/Clock",
        f"{ODOM_TOPIC}:nav_msgs/msg/Odometry",
        CMD_TOPIC,  # Twist or TwistStamped (the simulator's use_stamped_cmd)
        f"{APPLIED_TOPIC}:geometry_msgs/msg/TwistStamped",
        *(f"{prediction_topic(i)}:nav_msgs/msg/Odometry" for i in range(m)),
        f"{DIAGNOSTICS_TOPIC}:diagnostic_msgs/msg/DiagnosticArray",
        f"{STATUS_TOPIC}:std_msgs/msg/Float64MultiArray",
        f"{ESTIMATE_TOPIC}:std_msgs/msg/Float64MultiArray",  # with estimate_delays
        f"{GOAL_TOPIC}:geometry_msgs/msg/PoseStamped",
        f"{REFERENCE_PATH_TOPIC}:nav_msgs/msg/Path",
        f"{FOLLOWED_TOPIC}:nav_msgs/msg/Path",
    ]


def logger_params(m: int) -> tuple[Param, ...]:
    """The logger's parameters (after ``system``) for a system of m inputs."""
    return (
        Param("output_dir", "runs/bags", "folder that receives one bag folder per run"),
        Param("bag_name", "", "bag folder name; empty: UTC time stamp"),
        Param(
            "topics",
            default_topics(m),
            "topics to record: 'name' (type discovered from the graph) or 'name:pkg/msg/Type'",
        ),
        Param("flush_period", 1.0, "seconds between flushes to disk", float_range=(0.01, 60.0)),
        Param("fsync", True, "fsync the bag file at every flush"),
        Param(
            "min_free_mb",
            10.0,
            "refuse to start with less free space in output_dir (MB)",
            float_range=(0.0, 1e7),
        ),
        Param("qos_depth", 10000, "subscription history depth", int_range=(1, 1000000)),
        Param("reliability", "reliable", "subscription reliability", choices=RELIABILITY),
        Param(
            "poll_period",
            0.01,
            "seconds between takes of the queued messages",
            float_range=(0.0005, 1.0),
        ),
        Param(
            "discovery_period",
            0.1,
            "seconds between graph queries for topics of unknown type",
            float_range=(0.01, 10.0),
        ),
        SUMMARY_FILE_PARAM,
    )


class LoggerError(Exception):
    """A configuration or write error that ends the node with a clear message."""

    def __init__(self, message: str, code: int) -> None:
        super().__init__(message)
        self.code = code


def parse_topic_entry(entry: str) -> tuple[str, str | None]:
    """Split 'name' or 'name:pkg/msg/Type' into (name, type or None)."""
    name, _, msgtype = entry.strip().partition(":")
    if not name or (msgtype and msgtype.count("/") != 2):
        msg = f"parameter 'topics': bad entry {entry!r}; expected 'name' or 'name:pkg/msg/Type'"
        raise LoggerError(msg, EXIT_CONFIG)
    return name, msgtype or None


def import_msg_class(msgtype: str) -> Any:
    """The Python class of 'pkg/msg/Type'."""
    pkg, sub, name = msgtype.split("/")
    try:
        return getattr(importlib.import_module(f"{pkg}.{sub}"), name)
    except (ImportError, AttributeError) as err:
        msg = f"message type {msgtype!r} cannot be imported: {err}"
        raise LoggerError(msg, EXIT_CONFIG) from err


def check_free(folder: Path, min_mb: float) -> None:
    """LoggerError when ``folder`` has less than ``min_mb`` MB free."""
    free_mb = shutil.disk_usage(folder).free / 1e6
    if free_mb < min_mb:
        msg = (
            f"parameter 'output_dir': {str(folder)!r} has {free_mb:.1f} MB free, less than "
            f"min_free_mb = {min_mb:g}"
        )
        raise LoggerError(msg, EXIT_CONFIG)


def make_qos(depth: int, reliability: str) -> QoSProfile:
    """The recorded subscriptions' QoS: keep last ``depth``, volatile, of this reliability."""
    policies = {
        "reliable": ReliabilityPolicy.RELIABLE,
        "best_effort": ReliabilityPolicy.BEST_EFFORT,
    }
    if reliability not in policies:
        msg = f"parameter 'reliability': {reliability!r}; accepted: 'reliable', 'best_effort'"
        raise LoggerError(msg, EXIT_CONFIG)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=policies[reliability],
        durability=DurabilityPolicy.VOLATILE,
    )


def bag_path(output_dir: str, bag_name: str) -> Path:
    """``output_dir/bag_name`` (a UTC time stamp if empty), the folder created if missing."""
    base = Path(output_dir).expanduser()
    if not bag_name:
        bag_name = datetime.now(UTC).strftime("%Y%m%dT%H%M%S_%fZ")
    if "/" in bag_name:
        msg = f"parameter 'bag_name': {bag_name!r} must not contain '/'"
        raise LoggerError(msg, EXIT_CONFIG)
    try:
        base.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        msg = f"parameter 'output_dir': cannot create {str(base)!r}: {err.strerror or err}"
        raise LoggerError(msg, EXIT_CONFIG) from err
    return base / bag_name
