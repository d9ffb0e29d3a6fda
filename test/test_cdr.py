"""The nodes' per-step messages written as CDR bytes equal rclpy's messages (nodes/cdr.py)."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

pytest.importorskip("rclpy")

from geometry_msgs.msg import Twist, TwistStamped  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from std_msgs.msg import Float64MultiArray, MultiArrayDimension  # noqa: E402

from delay_comp_ros.nodes.cdr import (  # noqa: E402
    ArrayWriter,
    ClockWriter,
    TwistWriter,
    parse_twist_cdr,
)
from delay_comp_ros.nodes.convert import fill_twist, set_stamp, stamp_ns  # noqa: E402


@pytest.mark.parametrize("stamped", [False, True])
@pytest.mark.parametrize("frame", ["", "base_link", "odom1"])
def test_twist_writer_equals_the_message(stamped: bool, frame: str) -> None:
    rng = np.random.default_rng(0)
    writer = TwistWriter(2, stamped, frame)
    kind = TwistStamped if stamped else Twist
    for _ in range(20):
        u, ns = rng.normal(size=2), int(rng.integers(0, 10**13))
        got = deserialize_message(writer.write(u.tolist(), ns), kind)
        want = kind()
        if isinstance(want, TwistStamped):
            want.header.frame_id = frame
            set_stamp(want.header.stamp, ns)
            fill_twist(want.twist, u)
        else:
            fill_twist(want, u)
        assert got == want
        assert parse_twist_cdr(serialize_message(want), 2, stamped) == (
            ns if stamped else 0,
            tuple(u.tolist()),
        )


def test_array_and_clock_writers_equal_the_messages() -> None:
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label="t,compute_ms,e_1,e_2,fault_flags", size=5)]
    writer = ArrayWriter(msg, 5)
    values = [0.25, 0.125, math.nan, 3.5e-16, 16.0]
    got = deserialize_message(writer.write(values), Float64MultiArray)
    assert got.layout == msg.layout and np.array_equal(got.data, values, equal_nan=True)
    clock = deserialize_message(ClockWriter().write(12_345_678_901), Clock)
    assert stamp_ns(clock.clock) == 12_345_678_901


def test_twist_of_three_inputs_and_wrong_length() -> None:
    stamped = TwistWriter(3, True, "base_link").write([1.0, 2.0, 3.0], 7_000_000)
    assert parse_twist_cdr(stamped, 3, True) == (7_000_000, (1.0, 2.0, 3.0))
    with pytest.raises(struct.error):  # the data has its fixed length
        ArrayWriter(Float64MultiArray(), 3).write([1.0, 2.0])
