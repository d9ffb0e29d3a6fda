"""``delay-comp run``: bring up logger, predictor and simulator as separate processes.

The three nodes run with the same parameter file (``--ros-args --params-file``); options given
here override it. The logger starts first (when its module is installed), then the predictor,
then the simulator, which waits for its subscribers before step 0. The episode ends when the
simulator exits (t >= T); the predictor and the logger are then stopped with SIGINT (SIGTERM,
then SIGKILL if they hang), and a summary of the recorded bag is printed.

``--robots N`` runs N such stacks in one domain, robot r under the namespace ``/robot<r>`` (its
/clock remapped to ``/robot<r>/clock``), each with its own bag ``<bag-name>_robot<r>``;
``--param robot<r>/NODE:NAME:=VALUE`` overrides a key for one robot. ``--buffer B`` puts a
command_buffer_node between the predictor (stamped commands, told D_i = B + the simulator's
delays) and the simulator (plain Twist): docs/real-robot.md.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import json
import math
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from delay_comp_ros.cli.processes import (
    NodeProcess,
    cleanup_shm,
    in_state,
    ros_env,
    shm_files,
)
from delay_comp_ros.conventions import CMD_TOPIC, STATUS_TOPIC, quaternion_yaw, unwrap
from delay_comp_ros.core.defaults import DT
from delay_comp_ros.core.defaults import T as DEFAULT_T
from delay_comp_ros.core.errors import ConfigError

NODES_PKG = "delay_comp_ros.nodes"


MODES = ("lockstep", "realtime")


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``run``."""
    p = sub.add_parser(
        "run",
        help="run the ROS stack (simulator, predictor, logger) for one episode",
        description="Start logger_node, predictor_node and simulator_node as separate processes "
        "with one parameter file, wait for the episode to end, stop them cleanly and print a "
        "summary of the recorded bag.",
    )
    p.add_argument(
        "--config",
        type=Path,
        default=default_config(),
        help="parameter file with simulator_node, predictor_node and logger_node "
        "sections (default: the paper scenario)",
    )
    p.add_argument("--mode", choices=MODES, help="simulator mode (default: from the file)")
    p.add_argument("--T", type=float, help="episode length in s (default: from the file)")
    p.add_argument("--predictor", help="predictor name (default: from the file)")
    p.add_argument("--goal", help="the predictor drives to the pose x,y,theta (odometry frame)")
    p.add_argument(
        "--reference", help="the predictor tracks figure8[,size[,speed]] or circle[,radius[,speed]]"
    )
    p.add_argument("--x0", help="the simulator's initial state, e.g. 0,0,0.785")
    p.add_argument(
        "--bag-dir",
        type=Path,
        default=Path("runs/bags"),
        help="folder for the bag of this run (default runs/bags)",
    )
    p.add_argument("--bag-name", default="", help="bag folder name (default: a UTC time stamp)")
    p.add_argument("--no-logger", action="store_true", help="do not record a bag")
    p.add_argument("--json", type=Path, help="write the summary as JSON")
    p.add_argument(
        "--timeout",
        type=float,
        default=0.0,
        help="wall seconds before the run is abandoned (default: from T and mode)",
    )
    p.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NODE:NAME:=VALUE",
        help="extra parameter override, e.g. predictor_node:odom_timeout:=1.0",
    )
    p.add_argument("--keep-logs", action="store_true", help="keep the nodes' output files")
    p.add_argument(
        "--robots",
        type=int,
        default=0,
        help="N stacks under the namespaces /robot1 .. /robotN in one domain (default 0: one "
        "stack, no namespace)",
    )
    p.add_argument(
        "--buffer",
        type=float,
        default=0.0,
        help="B in s: a command_buffer_node releases the predictor's stamped commands at "
        "stamp + B to the simulator (plain Twist); the predictor is told D_i = B + delays",
    )
    p.set_defaults(func=run_stack)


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


def run_stack(args: argparse.Namespace) -> int:
    """Start the nodes, wait for the episode, stop them, print the summary."""
    plan = make_plan(args)
    env = ros_env()
    log_dir = Path(tempfile.mkdtemp(prefix="delay_comp_run_"))
    plans = robot_plans(plan, int(getattr(args, "robots", 0) or 0), log_dir)
    stacks = [Stack(p, log_dir / p.namespace.strip("/") if p.namespace else log_dir) for p in plans]
    print(
        f"delay-comp run: {plan.config} (ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}, "
        f"{len(stacks)} stack(s), node output in {log_dir})",
        flush=True,
    )
    code = 0
    shm_before = shm_files()
    try:
        code = _run_stacks(stacks, env, args)
    finally:
        for exe in ("predictor_node", "command_buffer_node", "logger_node", "simulator_node"):
            for stack in stacks:
                if exe in stack.procs:
                    rc = stack.procs[exe].stop()
                    stack.result.setdefault("exit_codes", {})[exe] = rc
        cleanup_shm(shm_before)
    if code == 0:
        for stack in stacks:
            for exe, rc in stack.result.get("exit_codes", {}).items():
                if rc != 0:
                    print(
                        f"delay-comp run: {_label(stack.plan)}{exe} exited with {rc}:\n"
                        f"{stack.procs[exe].tail()}",
                        file=sys.stderr,
                    )
                    code = 1
    if code == 0:
        for stack in stacks:
            stack.result.update(summarise(stack.plan, stack.result))
            if stack.plan.namespace:
                stack.result["namespace"] = stack.plan.namespace
                print(f"robot {stack.plan.namespace}")
            print_summary(stack.result)
        if args.json:
            out = (
                stacks[0].result
                if len(stacks) == 1 and not plans[0].namespace
                else {"robots": [s.result for s in stacks]}
            )
            args.json.write_text(json.dumps(out, indent=2, default=str) + "\n")
    if not args.keep_logs and code == 0:
        for stack in stacks:
            for proc in stack.procs.values():
                proc.log_path.unlink(missing_ok=True)
                if proc.summary_path is not None:
                    proc.summary_path.unlink(missing_ok=True)
            _rmdir(stack.log_dir)
        for p in plans:
            if p.namespace:
                p.config.unlink(missing_ok=True)
        _rmdir(log_dir)
    return code


@dataclass
class Stack:
    """One robot's nodes: its plan, its processes, its figures."""

    plan: Plan
    log_dir: Path
    procs: dict[str, NodeProcess] = field(default_factory=dict)
    result: dict[str, Any] = field(default_factory=dict)


def _rmdir(path: Path) -> None:
    with contextlib.suppress(OSError):
        path.rmdir()


def _start(
    exe: str, plan: Plan, env: dict[str, str], log_dir: Path, procs: dict[str, NodeProcess]
) -> NodeProcess:
    summary = log_dir / f"{exe}.json"
    cmd = node_command(exe, plan, summary)
    proc = NodeProcess(exe, cmd, log_dir / f"{exe}.log", env, summary)
    procs[exe] = proc
    return proc


#: the predictor's topics the logger must have matched before step 0, or it misses the first steps
PREDICTOR_TOPICS = (CMD_TOPIC, STATUS_TOPIC)


def _names(topic: str, names: Any) -> list[str]:
    """The names among ``names`` that are ``topic`` itself or it under a namespace."""
    return [str(n) for n in names if str(n).lstrip("/") == topic or str(n).endswith("/" + topic)]


def _publishers(summary: dict[str, Any], topic: str) -> int:
    """Publishers the logger's summary counts on a topic (any namespace); 0 if none or unknown."""
    matched = summary.get("matched")
    if not isinstance(matched, dict):
        return 0
    counts = [matched[n] for n in _names(topic, matched)]
    return max((int(c) for c in counts if isinstance(c, int | float)), default=0)


def _wait_logger_matched(logger: NodeProcess, topics: tuple[str, ...], timeout: float) -> None:
    """Wait until the logger's summary counts a publisher on each of the topics it records."""
    recorded = (logger.summary() or {}).get("topics") or []
    wanted = [t for t in topics if not recorded or _names(t, recorded)]

    def all_matched(summary: dict[str, Any]) -> bool:
        return all(_publishers(summary, t) > 0 for t in wanted)

    last = logger.wait_summary(all_matched, timeout) or logger.summary() or {}
    for topic in wanted:
        if _publishers(last, topic) <= 0:
            print(
                f"delay-comp run: warning: the logger has not matched {topic} after "
                f"{timeout:g} s; the first steps may be missing from the bag",
                file=sys.stderr,
            )


def _fail(message: str, proc: NodeProcess) -> int:
    print(f"delay-comp run: {message}\n{proc.tail()}", file=sys.stderr)
    return 2 if proc.proc.poll() == 2 else 1


def _run_stacks(stacks: list[Stack], env: dict[str, str], args: argparse.Namespace) -> int:
    """Start every stack's logger, predictor (and buffer), then the simulators; wait for all."""
    startup = 60.0 + 5.0 * len(stacks)
    for stack in stacks:
        stack.log_dir.mkdir(parents=True, exist_ok=True)
        plan, procs = stack.plan, stack.procs
        if plan.logger:
            _start("logger_node", plan, env, stack.log_dir, procs)
        _start("predictor_node", plan, env, stack.log_dir, procs)
        if plan.buffer:
            _start("command_buffer_node", plan, env, stack.log_dir, procs)
    for stack in stacks:
        procs = stack.procs
        for exe, states in (
            ("logger_node", ("recording",)),
            ("predictor_node", ("ready",)),
            ("command_buffer_node", ("ready", "running")),
        ):
            if exe in procs and procs[exe].wait_summary(in_state(*states), startup) is None:
                return _fail(f"{_label(stack.plan)}{exe} did not start", procs[exe])
        if "logger_node" in procs:
            _wait_logger_matched(procs["logger_node"], PREDICTOR_TOPICS, 10.0)
    if len(stacks) == 1:
        stack = stacks[0]
        return _run_nodes(stack.plan, env, stack.log_dir, stack.procs, args, stack.result)
    for stack in stacks:
        _start("simulator_node", stack.plan, env, stack.log_dir, stack.procs)
    # Each stack is wound down as soon as its simulator is done (its predictor stopped at once).
    pending = list(stacks)
    deadline = time.monotonic() + episode_timeout(stacks[0].plan, args.timeout)
    while pending and time.monotonic() < deadline:
        for stack in list(pending):
            sim = stack.procs["simulator_node"]
            if sim.proc.poll() is not None or in_state("done")(sim.summary() or {}):
                pending.remove(stack)
                code = _run_nodes(stack.plan, env, stack.log_dir, stack.procs, args, stack.result)
                if code:
                    return code
        time.sleep(0.01)
    for stack in pending:
        return _fail("the episode did not end in time", stack.procs["simulator_node"])
    return 0


def _label(plan: Plan) -> str:
    return plan.namespace.strip("/") + "/" if plan.namespace else ""


def _run_nodes(
    plan: Plan,
    env: dict[str, str],
    log_dir: Path,
    procs: dict[str, NodeProcess],
    args: argparse.Namespace,
    result: dict[str, Any],
) -> int:
    """Start the simulator (unless started), wait for its episode, stop the others."""
    predictor = procs["predictor_node"]
    sim = procs.get("simulator_node") or _start("simulator_node", plan, env, log_dir, procs)
    done = sim.wait_summary(in_state("done"), episode_timeout(plan, args.timeout))
    if done is None:
        return _fail("the episode did not end in time (or the simulator failed)", sim)
    # Stop the predictor at once (before its odometry timeout sends a zero command), let the
    # simulator finish its linger and exit, then stop the logger.
    predictor.stop()
    try:
        sim_rc = sim.proc.wait(30)
    except subprocess.TimeoutExpired:
        sim_rc = sim.stop()
    result["exit_codes"] = {"simulator_node": sim_rc, "predictor_node": predictor.proc.returncode}
    result.update(episode_figures(done))
    if "command_buffer_node" in procs:
        buffer = procs["command_buffer_node"]
        result["buffer_counters"] = dict((buffer.summary() or {}).get("counters") or {})
        result["exit_codes"]["command_buffer_node"] = buffer.stop()
    if sim_rc != 0:
        return _fail(f"simulator_node exited with {sim_rc}", sim)
    if plan.logger:
        procs["logger_node"].stop()
        result["bag"] = str(plan.bag_path)
    return 0


def episode_figures(done: dict[str, Any]) -> dict[str, Any]:
    """Steps, wall time, rate, counters, round trip and final |X| of the simulator's summary."""
    steps = int(done.get("steps", 0))
    wall = float(done.get("wall_s", 0.0))
    out: dict[str, Any] = {
        "steps": steps,
        "wall_s": wall,
        "steps_per_s": float(done.get("steps_per_s", steps / max(wall, 1e-9))),
        "final_norm_log": _number(done.get("final_norm")),
        "simulator_counters": dict(done.get("counters") or {}),
    }
    mean, peak = _number(done.get("round_trip_ms_mean")), _number(done.get("round_trip_ms_max"))
    if mean is not None and peak is not None:
        out["round_trip_ms_mean"], out["round_trip_ms_max"] = mean, peak
    return out


def _number(value: Any) -> float | None:
    return float(value) if isinstance(value, int | float) else None


def read_bag_topics(path: Path, topics: list[str]) -> dict[str, list[Any]]:
    """Deserialised messages of some topics (names with or without '/') of a bag, in log order."""
    from delay_comp_ros.recording.run import iter_messages

    names = {"/" + t.lstrip("/"): t for t in topics}
    out: dict[str, list[Any]] = {t: [] for t in topics}
    for topic, _, msg in iter_messages(Path(path), list(names)):
        out[names[topic]].append(msg)
    return out


def odom_states(msgs: list[Any]) -> np.ndarray:
    """(N, 3) states (x, y, theta) of deserialised Odometry messages, yaw unwrapped."""
    xs = np.empty((len(msgs), 3))
    theta: float | None = None
    for i, msg in enumerate(msgs):
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        yaw = quaternion_yaw(q.x, q.y, q.z, q.w)
        theta = yaw if theta is None else unwrap(yaw, theta)
        xs[i] = (p.x, p.y, theta)
    return xs


def summarise(plan: Plan, result: dict[str, Any]) -> dict[str, Any]:
    """Final |X|, trajectory L2, max realised prediction error from the bag (``read_run``)."""
    from delay_comp_ros.core.metrics import trajectory_l2
    from delay_comp_ros.recording.run import TopicNames, read_run

    out: dict[str, Any] = {}
    if plan.bag_path is None or not plan.bag_path.exists():
        out["final_norm"] = result.get("final_norm_log")
        return out
    names = TopicNames()
    if plan.namespace:
        names = TopicNames(
            **{
                role: plan.namespace + getattr(names, role)
                for role in ("odom", "cmd", "applied", "status")
            }
        )
    run = read_run(plan.bag_path, names, require=())
    xs = run.odom.values
    dt = float(plan.value("simulator_node", "dt", DT))
    out.update(
        odom_messages=len(xs),
        final_norm=float(np.linalg.norm(xs[-1])) if len(xs) else None,
        l2=trajectory_l2(xs, dt, run.odom.t) if len(xs) > 1 else None,  # at any odometry rate
    )
    table = run.status.values
    if len(table):
        errors = table[:, 2:-1]
        out["max_prediction_error"] = [
            float(np.nanmax(col)) if np.isfinite(col).any() else None for col in errors.T
        ]
        out["compute_ms_mean"] = float(table[:, 1].mean())
        out["status_messages"] = len(table)
    return out


def print_summary(result: dict[str, Any]) -> None:
    """Human-readable summary of a run."""
    print("episode summary")
    print(
        f"  steps                     {result.get('steps')}  ({result.get('steps_per_s', 0):.0f} "
        f"steps/s, {result.get('wall_s', 0):.3f} s wall)"
    )
    if result.get("final_norm") is not None:
        print(f"  final |X|                 {result['final_norm']:.6e}")
    if result.get("l2") is not None:
        print(f"  trajectory L2             {result['l2']:.6f}")
    if result.get("max_prediction_error"):
        errs = ", ".join(
            f"e_{i + 1}: {e:.3e}" if e is not None else f"e_{i + 1}: n/a"
            for i, e in enumerate(result["max_prediction_error"])
        )
        print(f"  max realised pred. error  {errs}")
    if result.get("round_trip_ms_mean") is not None:
        print(
            f"  odom -> cmd_vel round trip {result['round_trip_ms_mean']:.3f} ms mean, "
            f"{result['round_trip_ms_max']:.1f} ms max"
        )
    if result.get("compute_ms_mean") is not None:
        print(f"  predictor compute         {result['compute_ms_mean']:.4f} ms/step (mean)")
    print(f"  bag                       {result.get('bag', '(not recorded)')}")
