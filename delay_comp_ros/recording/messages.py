"""The messages of a bag: its topics and counts, custom data, messages in order, their rows."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from delay_comp_ros.conventions import CMD_FIELDS, NS, quaternion_yaw
from delay_comp_ros.core.types import FloatArray
from delay_comp_ros.recording.series import YAW, unwrap_yaw
from delay_comp_ros.recording.storage import BagError, jazzy_typestore, mcap_file


def iter_messages(
    path: Path,
    topics: Sequence[str],
    backend: str = "rosbags",
) -> Iterable[tuple[str, int, Any]]:
    """(topic, bag time ns, message) in bag order; backend 'rosbags' (AnyReader) or 'mcap'."""
    if backend == "mcap":
        yield from _iter_mcap(path, topics)
        return
    from rosbags.highlevel import AnyReader

    with AnyReader([path], default_typestore=jazzy_typestore()) as reader:
        conns = [c for c in reader.connections if c.topic in topics]
        for conn, stamp, raw in reader.messages(connections=conns):
            yield conn.topic, stamp, reader.deserialize(raw, conn.msgtype)


def _iter_mcap(path: Path, topics: Sequence[str]) -> Iterable[tuple[str, int, Any]]:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with mcap_file(path).open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, channel, message, decoded in reader.iter_decoded_messages(topics=list(topics)):
            yield channel.topic, message.log_time, decoded


def read_bag_topics(path: Path, topics: list[str]) -> dict[str, list[Any]]:
    """Deserialised messages of some topics (names with or without '/') of a bag, in log order."""
    names = {"/" + t.lstrip("/"): t for t in topics}
    out: dict[str, list[Any]] = {t: [] for t in topics}
    for topic, _, msg in iter_messages(Path(path), list(names)):
        out[names[topic]].append(msg)
    return out


def bag_custom_data(path: Path | str) -> dict[str, str]:
    """The custom data of a bag's metadata.yaml (e.g. ``system``); empty when it has none."""
    import yaml

    try:
        info = yaml.safe_load((Path(path) / "metadata.yaml").read_text())
        custom = info["rosbag2_bagfile_information"].get("custom_data") or {}
    except (OSError, yaml.YAMLError, KeyError, TypeError, AttributeError):
        return {}  # no or an unreadable metadata.yaml: bag_topics reports it
    return {str(k): str(v) for k, v in custom.items()} if isinstance(custom, dict) else {}


def bag_topics(path: Path | str) -> dict[str, tuple[str, int]]:
    """Topic -> (message type, message count) of a bag (AnyReader)."""
    from rosbags.highlevel import AnyReader

    path = Path(path)
    if not path.exists():
        raise BagError(f"bag {str(path)!r} does not exist")
    try:
        with AnyReader([path], default_typestore=jazzy_typestore()) as reader:
            out: dict[str, tuple[str, int]] = {}
            for c in reader.connections:
                n = out.get(c.topic, (c.msgtype, 0))[1]
                out[c.topic] = (c.msgtype, n + c.msgcount)
            return out
    except Exception as err:  # rosbags raises its own error classes for unreadable bags
        msg = (
            f"bag {str(path)!r} cannot be read: {err} "
            "(for a recording whose logger was killed: delay-comp bag recover PATH)"
        )
        raise BagError(msg) from err


def labels_of(msg: Any) -> list[str]:
    """Column labels a status message carries: one dimension 't,compute_ms,...' or one each."""
    dims = [str(d.label) for d in msg.layout.dim]
    return dims[0].split(",") if len(dims) == 1 else dims


def stamp_seconds(stamp: Any) -> float:
    """A message's header stamp in seconds."""
    return (int(stamp.sec) * NS + int(stamp.nanosec)) / NS


def pose_row(msg: Any) -> tuple[float, float, float]:
    """x, y and yaw of an Odometry message's pose."""
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    return float(p.x), float(p.y), quaternion_yaw(q.x, q.y, q.z, q.w)


def twist_row(twist: Any) -> tuple[float, ...]:
    """Every command field of a Twist, u_1 first (``CMD_FIELDS``)."""
    return tuple(float(getattr(getattr(twist, group), axis)) for group, axis in CMD_FIELDS)


def odom_states(msgs: list[Any]) -> FloatArray:
    """(N, 3) states (x, y, theta) of deserialised Odometry messages in their order, yaw
    unwrapped."""
    xs = np.asarray([pose_row(msg) for msg in msgs], dtype=np.float64).reshape(-1, 3)
    xs[:, YAW] = unwrap_yaw(xs[:, YAW])
    return xs
