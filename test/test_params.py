"""Parameter tables and summary files of the nodes (no processes)."""

from __future__ import annotations

import json
import math
import re
from collections.abc import Iterator
from pathlib import Path

import pytest
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter

from delay_comp_ros.core.registry import make_system
from delay_comp_ros.nodes.params import (
    DT_PARAM,
    NodeConfigError,
    Param,
    check,
    check_system,
    declare_all,
    declare_system,
    initial_history_param,
    on_change,
)
from delay_comp_ros.nodes.summary import write_summary

TABLE = (
    DT_PARAM,
    Param("timeout", 1.0, "s", float_range=(1e-3, 10.0), read_only=False),
    Param("window", 5, "steps", int_range=(1, 100), read_only=False),
    Param("policy", "a", "policy", choices=("a", "b"), read_only=False),
    Param("x0", [0.0, 0.0, 0.0], "state", size=3, read_only=False),
)


@pytest.mark.parametrize(
    ("values", "expected"),
    [
        ({"timeout": 2.0, "window": 7, "policy": "b", "x0": [1.0, 2.0, 3.0]}, None),
        ({"other": "anything"}, None),
        ({"dt": 0.01}, "parameter 'dt': 0.01 not accepted; it is read-only"),
        ({"timeout": 2}, "parameter 'timeout': 2 not accepted; expected .* \\(write 2.0, not 2\\)"),
        ({"timeout": 20.0}, "parameter 'timeout': 20.0 not accepted; expected a number in"),
        ({"timeout": math.nan}, "parameter 'timeout': nan not accepted"),
        ({"window": 0}, "parameter 'window': 0 not accepted; expected an integer in \\[1, 100\\]"),
        ({"window": True}, "parameter 'window': True not accepted; expected an integer"),
        ({"policy": "c"}, "parameter 'policy': 'c' not accepted; expected one of: a, b"),
        ({"x0": [1.0, 2.0]}, "parameter 'x0': \\[1.0, 2.0\\] not accepted; expected 3 finite"),
        ({"x0": [1.0, 2.0, math.inf]}, "parameter 'x0': .* expected 3 finite numbers"),
    ],
)
def test_check_gives_one_line_reason(values: dict[str, object], expected: str | None) -> None:
    reason = check(TABLE, values)
    if expected is None:
        assert reason is None
    else:
        assert reason is not None and "\n" not in reason
        assert re.match(expected, reason), reason


def test_check_system_names_the_odometry_state() -> None:
    assert check_system(make_system("chain3")).m == 3

    class Wide:
        name, n, m = "wide", 4, 2

    with pytest.raises(NodeConfigError, match=r"^parameter 'system': 'wide' \(n = 4, m = 2\)"):
        check_system(Wide())  # type: ignore[arg-type]
    with pytest.raises(NodeConfigError, match=r"odometry message carries the state x, y, yaw"):
        check_system(Wide())  # type: ignore[arg-type]


def test_write_summary_is_atomic_and_skips_empty_path(tmp_path: Path) -> None:
    path = tmp_path / "node.json"
    write_summary("", {"node": "x"})
    write_summary(str(path), {"node": "x", "state": "ready"})
    write_summary(str(path), {"node": "x", "state": "done", "steps": 3})
    assert json.loads(path.read_text()) == {"node": "x", "state": "done", "steps": 3}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["node.json"]


@pytest.fixture
def node() -> Iterator[Node]:
    context = rclpy.Context()
    rclpy.init(context=context, args=["--ros-args", "-p", "x0:=[1.0, 2.0, 3.0]"])
    node = rclpy.create_node("params_probe", context=context, start_parameter_services=False)
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def test_declare_all_and_live_changes(node: Node) -> None:
    values = declare_all(node, TABLE)
    assert values["x0"] == [1.0, 2.0, 3.0] and values["dt"] == 1e-3
    applied: list[dict[str, object]] = []
    on_change(node, TABLE, applied.append, lambda v: "no b" if v.get("policy") == "b" else None)
    ok = node.set_parameters([Parameter("window", value=9)])[0]
    assert ok.successful and applied == [{"window": 9}]
    refused = node.set_parameters([Parameter("policy", value="b")])[0]
    assert not refused.successful and refused.reason == "no b"
    refused = node.set_parameters([Parameter("policy", value="z")])[0]
    assert refused.reason == "parameter 'policy': 'z' not accepted; expected one of: a, b"
    assert len(applied) == 1


def test_declare_all_refuses_a_bad_override() -> None:
    context = rclpy.Context()
    rclpy.init(context=context, args=["--ros-args", "-p", "x0:=[1.0, 2.0]", "-p", "system:=x"])
    node = rclpy.create_node("params_probe", context=context, start_parameter_services=False)
    try:
        with pytest.raises(NodeConfigError, match=r"^parameter 'system': unknown 'x'"):
            declare_system(node)
        with pytest.raises(NodeConfigError, match=r"^parameter 'x0': \[1.0, 2.0\] not accepted"):
            declare_all(node, (Param("x0", [0.0, 0.0, 0.0], "state", size=3),))
        history = initial_history_param(make_system("chain3"), "commands")
        assert declare_all(node, (history,)) == {"initial_history": [0.0, 0.0, 0.0]}
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
