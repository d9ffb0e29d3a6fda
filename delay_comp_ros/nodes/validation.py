"""Start-up validation of the nodes' inputs (issue 6 item 6).

* ``check_ros_args``: every ``--params-file`` named after ``--ros-args`` must exist, be readable
  and be a ROS 2 parameter file (YAML: node name -> ``ros__parameters`` -> mapping); otherwise
  one line naming the file and the fix (rcl itself would abort with a traceback).
* ``warn_unknown_parameters``: keys given to a node (parameter file or ``-p``) that it does not
  declare are ignored by ROS; each gets one warning naming it and the nearest declared name.
* ``type_hint``: the fix for the most common wrong type in a parameter file (``2`` where a
  floating-point number is expected).

Wrong types and out-of-range values are refused by ``params.declare_all`` (exit code 2); model files
are checked by the neural core (``core.neural.checkpoint``: missing, corrupt, other system,
controller, delays, predictor or grid).
"""

from __future__ import annotations

import difflib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rclpy.node import Node

#: parameters rclpy declares on every node, and ``executor``, which nodes/spin.py declares when
#: the node starts to spin
IMPLICIT = frozenset({"use_sim_time", "start_type_description_service", "executor"})


def params_files(args: Sequence[str]) -> list[str]:
    """The paths given with ``--params-file`` in the ROS part of a command line."""
    out: list[str] = []
    in_ros = False
    items = list(args)
    for i, arg in enumerate(items):
        if arg == "--ros-args":
            in_ros = True
        elif arg == "--":
            in_ros = False
        elif in_ros and arg == "--params-file" and i + 1 < len(items):
            out.append(items[i + 1])
    return out


def check_params_file(path: str) -> str | None:
    """One-line reason why path is not a usable ROS 2 parameter file, else None."""
    import yaml

    where = f"--params-file {path!r}"
    p = Path(path)
    if not p.is_file():
        return f"{where}: no such file; give the path of a YAML parameter file"
    try:
        data = yaml.safe_load(p.read_text())
    except OSError as err:
        return f"{where}: cannot be read ({err.strerror}); check its permissions"
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        line = f" at line {mark.line + 1}" if mark is not None else ""
        problem = getattr(err, "problem", None) or type(err).__name__
        return f"{where}: not valid YAML{line} ({problem}); fix the syntax"
    if not isinstance(data, dict) or not data:
        return f"{where}: expected a mapping of node names to {{ros__parameters: ...}}"
    for node, section in data.items():
        if not isinstance(section, dict) or not isinstance(section.get("ros__parameters"), dict):
            return (
                f"{where}: section {node!r} has no 'ros__parameters' mapping; write "
                f"'{node}:\\n  ros__parameters:\\n    key: value'"
            )
    return None


def check_ros_args(args: Sequence[str]) -> str | None:
    """The first problem with the parameter files of a command line, else None."""
    for path in params_files(args):
        if reason := check_params_file(path):
            return reason
    return None


def unknown_parameters(node: Node) -> list[tuple[str, str | None]]:
    """(key, nearest declared name or None) for each override the node does not declare."""
    overrides: dict[str, Any] = getattr(node, "_parameter_overrides", {})
    declared = set(node.get_parameters_by_prefix("")) | IMPLICIT
    out = []
    for name in sorted(set(overrides) - declared):
        near = difflib.get_close_matches(name, sorted(declared), n=1, cutoff=0.6)
        out.append((name, near[0] if near else None))
    return out


def warn_unknown_parameters(node: Node) -> list[str]:
    """Warn once per unknown key (see module docstring); returns the warnings."""
    lines = []
    for name, near in unknown_parameters(node):
        fix = f"did you mean '{near}'?" if near else "remove it or check the node name"
        lines.append(f"parameter '{name}' is not a parameter of {node.get_name()}: ignored; {fix}")
    for line in lines:
        node.get_logger().warn(line)
    return lines


def type_hint(given: Any, default: Any) -> str:
    """' (write 2.0, not 2)' where an integer was given for a floating-point parameter."""
    if isinstance(default, float) and isinstance(given, int) and not isinstance(given, bool):
        return f" (write {float(given)!r}, not {given!r})"
    floats = isinstance(default, list) and bool(default) and isinstance(default[0], float)
    if floats and isinstance(given, list) and any(isinstance(v, int) for v in given):
        return f" (write {[float(v) for v in given]!r}: floating-point numbers)"
    return ""
