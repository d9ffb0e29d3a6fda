"""rosbag2 storage basics: the Jazzy typestore, message types, the MCAP file of a bag."""

from __future__ import annotations

import os
from pathlib import Path

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

MCAP_MAGIC = b"\x89MCAP0\r\n"


_OP_HEADER, _OP_FOOTER, _OP_CHUNK, _OP_DATA_END = 0x01, 0x02, 0x06, 0x0F


class BagError(Exception):
    """A bag cannot be written, repaired or read; the message says which and why."""


def jazzy_typestore() -> Typestore:
    """Typestore with the ROS 2 Jazzy message definitions."""
    return get_typestore(Stores.ROS2_JAZZY)


def _share_msg_text(msgtype: str) -> str | None:
    """Text of ``share/<pkg>/msg/<Type>.msg`` found through AMENT_PREFIX_PATH, if any."""
    pkg, _, name = msgtype.split("/")
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        path = Path(prefix, "share", pkg, "msg", f"{name}.msg")
        if prefix and path.is_file():
            return path.read_text()
    return None


def ensure_type(typestore: Typestore, msgtype: str, depth: int = 0) -> None:
    """Register ``msgtype`` (and what it uses) from the ament share folders if it is unknown."""
    if msgtype in typestore.types:
        return
    text = _share_msg_text(msgtype)
    if text is None or depth > 32:
        msg = (
            f"message type {msgtype!r} is unknown: not a Jazzy type and no .msg file "
            "on AMENT_PREFIX_PATH"
        )
        raise BagError(msg)
    typs = get_types_from_msg(text, msgtype)
    for _, fields in typs[msgtype][1]:
        for token in str(fields).replace("'", " ").replace(",", " ").replace("(", " ").split():
            if token.count("/") == 2 and token != msgtype:
                ensure_type(typestore, token, depth + 1)
    typestore.register(typs)


def mcap_file(path: Path) -> Path:
    files = sorted(path.glob("*.mcap"))
    if not files:
        msg = f"bag {str(path)!r}: no .mcap file in it"
        raise BagError(msg)
    return files[0]
