"""What ``delay-comp run`` starts: the parameter file, the overrides per node and robot, the
nodes' command lines and the episode's timeout."""

from __future__ import annotations

import argparse
import importlib.util
import math
import sys
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from delay_comp_ros.conventions import CMD_TOPIC
from delay_comp_ros.core.defaults import T as DEFAULT_T
from delay_comp_ros.core.errors import ConfigError

NODES_PKG = "delay_comp_ros.nodes"


MODES = ("lockstep", "realtime")


def default_config() -> Path:
    """config/paper_scenario.yaml of the source tree or of the installed share folder."""
    here = Path(__file__).resolve().parents[2] / "config" / "paper_scenario.yaml"
    if here.exists():
        return here
    try:
        from ament_index_python.packages import get_package_share_directory

        return (
            Path(get_package_share_directory("delay_comp_ros")) / "config" / "paper_scenario.yaml"
        )
    except Exception:  # noqa: BLE001 - no ament index: fall back to the relative path
        return Path("config/paper_scenario.yaml")


def load_config(path: Path) -> dict[str, dict[str, Any]]:
    """The ros__parameters of each node section of a parameter file."""
    import yaml

    if not path.is_file():
        raise ConfigError(
            f"--config: {path} does not exist; give a parameter file such as "
            "config/paper_scenario.yaml"
        )
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as err:
        raise ConfigError(f"--config: {path} is not valid YAML: {err}".splitlines()[0]) from None
    if not isinstance(data, dict):
        raise ConfigError(f"--config: {path} must map node names to sections")
    out: dict[str, dict[str, Any]] = {}
    for node, section in data.items():
        params = (section or {}).get("ros__parameters", {}) if isinstance(section, dict) else None
        if not isinstance(params, dict):
            raise ConfigError(f"--config: section {node!r} has no ros__parameters mapping")
        out[str(node).lstrip("/")] = params
    for node in ("simulator_node", "predictor_node"):
        if node not in out:
            raise ConfigError(f"--config: {path} has no {node} section")
    return out


def _ros_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, list | tuple):
        return "[" + ",".join(_ros_value(v) for v in value) + "]"
    return str(value)


def _parse_param(text: str) -> tuple[str, str, str]:
    node, sep, rest = text.partition(":")
    name, sep2, value = rest.partition(":=")
    if not (sep and sep2 and node and name):
        raise ConfigError(
            f"--param: {text!r} not accepted; expected NODE:NAME:=VALUE, e.g. "
            "predictor_node:odom_timeout:=1.0"
        )
    return node, name, value


@dataclass
class Plan:
    """What to start: parameter overrides per node, episode length, timeouts."""

    config: Path
    params: dict[str, dict[str, Any]]
    overrides: dict[str, dict[str, str]] = field(default_factory=dict)
    logger: bool = True
    bag_path: Path | None = None
    namespace: str = ""
    remaps: dict[str, list[str]] = field(default_factory=dict)
    buffer: bool = False

    @property
    def sim(self) -> dict[str, Any]:
        return self.params["simulator_node"]

    def value(self, node: str, name: str, default: Any) -> Any:
        if name in self.overrides.get(node, {}):
            return self.overrides[node][name]
        return self.params.get(node, {}).get(name, default)


def make_plan(args: argparse.Namespace) -> Plan:
    """Validate the options against the file and collect the overrides."""
    params = load_config(args.config)
    plan = Plan(args.config, params)
    ov: dict[str, dict[str, str]] = {"simulator_node": {}, "predictor_node": {}, "logger_node": {}}
    if args.mode:
        ov["simulator_node"]["mode"] = args.mode
    if args.T is not None:
        if not math.isfinite(args.T) or args.T <= 0:
            raise ConfigError(f"--T: {args.T!r} not accepted; give a positive duration in seconds")
        ov["simulator_node"]["T"] = _ros_value(float(args.T))
    elif float(plan.sim.get("T", DEFAULT_T)) <= 0:
        raise ConfigError("--T: the file's simulator_node T is 0 (no end); give --T for a run")
    if args.predictor:
        ov["predictor_node"]["predictor"] = args.predictor
    if getattr(args, "goal", None):  # goals and references (docs/goals.md)
        ov["predictor_node"]["goal"] = str(args.goal)
    if getattr(args, "reference", None):
        ov["predictor_node"]["reference"] = str(args.reference)
    if getattr(args, "x0", None):
        try:
            x0 = [float(v) for v in str(args.x0).replace(",", " ").split()]
        except ValueError:
            raise ConfigError(f"--x0: {args.x0!r} not accepted; give numbers, e.g. 0,0,0") from None
        ov["simulator_node"]["x0"] = "[" + ",".join(repr(v) for v in x0) + "]"
    plan.logger = (
        not args.no_logger and importlib.util.find_spec(f"{NODES_PKG}.logger_node") is not None
    )
    if plan.logger:
        name = args.bag_name or "run_" + datetime.now(UTC).strftime("%Y%m%dT%H%M%S_%fZ")
        plan.bag_path = args.bag_dir.resolve() / name
        _check_new_bag(plan.bag_path)
        ov["logger_node"]["output_dir"] = str(args.bag_dir.resolve())
        ov["logger_node"]["bag_name"] = name
        if "system" not in params.get("logger_node", {}):  # the bag records the stack's system
            ov["logger_node"]["system"] = str(plan.value("predictor_node", "system", "unicycle"))
        waiting = int(plan.sim.get("wait_for_subscribers", 1))
        ov["simulator_node"]["wait_for_subscribers"] = str(max(waiting, 2))
    for text in args.param:
        node, name, value = _parse_param(text)
        ov.setdefault(node, {})[name] = value
    plan.overrides = ov
    buffer = float(getattr(args, "buffer", 0.0) or 0.0)
    if buffer:
        add_buffer(plan, buffer)
    return plan


def _check_new_bag(path: Path) -> None:
    """ConfigError if the bag folder exists (the logger never overwrites a bag)."""
    if path.exists():
        raise ConfigError(
            f"--bag-name: {path} exists already; give another --bag-name or remove that folder "
            "(the logger never overwrites a bag)"
        )


def add_buffer(plan: Plan, buffer: float) -> None:
    """A command_buffer_node between predictor and simulator; the predictor's delays + B."""
    if not math.isfinite(buffer) or buffer < 0:
        raise ConfigError(f"--buffer: {buffer!r} not accepted; give seconds >= 0")
    ov = plan.overrides
    delays = plan.value("simulator_node", "delays", None)
    if isinstance(delays, str):
        import yaml

        delays = yaml.safe_load(delays)
    if not isinstance(delays, list) or not delays:
        raise ConfigError("--buffer: the simulator_node's delays are not known; give them")
    told = [round(float(d) + buffer, 9) for d in delays]
    ov.setdefault("predictor_node", {}).update(use_stamped_cmd="true", delays=_ros_value(told))
    ov.setdefault("simulator_node", {})["use_stamped_cmd"] = "false"
    buf = ov.setdefault("command_buffer_node", {})
    buf.setdefault("buffer", _ros_value(float(buffer)))
    buf.setdefault("system", str(plan.value("predictor_node", "system", "unicycle")))
    sim_time = plan.value("predictor_node", "use_sim_time", False)
    buf.setdefault("use_sim_time", _ros_value(sim_time in (True, "true", "True")))
    plan.remaps["predictor_node"] = [f"{CMD_TOPIC}:={BUFFER_IN_TOPIC}"]
    plan.remaps["command_buffer_node"] = [
        f"{CMD_TOPIC}:={BUFFER_IN_TOPIC}",
        f"cmd_vel_buffered:={CMD_TOPIC}",
    ]
    plan.buffer = True


#: the predictor's stamped commands, on their way to the command buffer
BUFFER_IN_TOPIC = "cmd_vel_stamped"


def robot_plans(plan: Plan, n: int, folder: Path) -> list[Plan]:
    """N copies of a plan, robot r under /robot<r> with its own bag and overrides."""
    if n < 0 or n > 1000:
        raise ConfigError(f"--robots: {n!r} not accepted; give 0 (one stack) .. 1000")
    if n == 0:
        return [plan]
    import yaml

    plans = []
    raw = yaml.safe_load(plan.config.read_text()) or {}
    for r in range(1, n + 1):
        label = f"robot{r}"
        # a parameter file's node names match the node's full name: key the sections by it
        config = folder / f"{label}_params.yaml"
        config.write_text(
            yaml.safe_dump({f"/{label}/{str(k).lstrip('/')}": v for k, v in raw.items()})
        )
        ov = {node: dict(values) for node, values in plan.overrides.items() if "/" not in node}
        for node, values in plan.overrides.items():
            prefix, _, name = node.partition("/")
            if prefix == label:
                ov.setdefault(name, {}).update(values)
        bag_path = None
        if plan.logger and plan.bag_path is not None:
            bag_path = plan.bag_path.with_name(f"{plan.bag_path.name}_{label}")
            _check_new_bag(bag_path)
            ov["logger_node"]["bag_name"] = bag_path.name
        remaps = {node: list(items) for node, items in plan.remaps.items()}
        plans.append(
            Plan(
                config,
                plan.params,
                ov,
                plan.logger,
                bag_path,
                namespace="/" + label,
                remaps=remaps,
                buffer=plan.buffer,
            )
        )
    return plans


def node_command(exe: str, plan: Plan, summary: Path | None = None) -> list[str]:
    """The command line of one node: the parameter file, the overrides, its summary file."""
    cmd = [
        sys.executable,
        "-m",
        f"{NODES_PKG}.{exe}",
        "--ros-args",
        "--params-file",
        str(plan.config.resolve()),
    ]
    for name, value in plan.overrides.get(exe, {}).items():
        cmd += ["-p", f"{name}:={value}"]
    if plan.namespace:
        cmd += ["-r", f"__ns:={plan.namespace}", "-r", f"/clock:={plan.namespace}/clock"]
    for remap in plan.remaps.get(exe, []):
        cmd += ["-r", remap]
    if summary is not None:
        cmd += ["-p", f"summary_file:={summary}"]
    return cmd


def episode_timeout(plan: Plan, given: float) -> float:
    if given > 0:
        return given
    length = float(plan.value("simulator_node", "T", DEFAULT_T))
    mode = plan.value("simulator_node", "mode", "lockstep")
    return 60.0 + (2.0 * length if mode == "realtime" else 10.0 * length)
