"""``delay-comp run --robots N --fleet``: one fleet predictor, one fleet simulator, a logger.

One parameter file is written for the run: a section ``/robot<r>/predictor_node`` and
``/robot<r>/simulator_node`` per robot (the file's sections, the options and ``--param``
overrides, then ``--param robot<r>/NODE:NAME:=VALUE`` for that robot alone) and the fleet
nodes' own. The logger records every robot's topics into one bag, read back per namespace.
The summary lists every robot (its late ticks, steps, counters, max realised errors e_i from
its predictor) and the CPU of each process.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml

from delay_comp_ros.cli.processes import (
    LOGGER_MATCH_TIMEOUT,
    PREDICTOR_TOPICS,
    NodeProcess,
    cleanup_shm,
    in_state,
    ros_env,
    shm_files,
    wait_logger_matched,
)
from delay_comp_ros.cli.run_plan import NODES_PKG, Plan, episode_timeout, make_plan
from delay_comp_ros.conventions import (
    APPLIED_TOPIC,
    CLOCK_TOPIC,
    CMD_TOPIC,
    ODOM_TOPIC,
    STATUS_TOPIC,
    prediction_topic,
)
from delay_comp_ros.core.defaults import DT
from delay_comp_ros.core.errors import ConfigError

PREDICTOR, SIMULATOR, LOGGER = "fleet_predictor_node", "fleet_simulator_node", "logger_node"
#: s between the end of the episode and stopping the predictor
END_GRACE_S = 0.05
CLK_TCK = os.sysconf("SC_CLK_TCK")


def _typed(value: str) -> Any:
    """A ``-p`` value as the parameter file's YAML value."""
    return yaml.safe_load(value) if value else value


def fleet_params(plan: Plan, labels: list[str], log_dir: Path) -> dict[str, Any]:
    """The run's parameter file: every robot's two sections, the fleet nodes' and the logger's."""
    out: dict[str, Any] = {}
    for label in labels:
        for node in ("predictor_node", "simulator_node"):
            values = dict(plan.params.get(node, {}))
            values.pop("use_sim_time", None)
            for where in (node, f"{label}/{node}"):
                values.update({k: _typed(v) for k, v in plan.overrides.get(where, {}).items()})
            values["summary_file"] = str(log_dir / label / f"{node}.json")
            out[f"/{label}/{node}"] = {"ros__parameters": values}
    for node in (PREDICTOR, SIMULATOR):
        values = {"robots": labels, "summary_file": str(log_dir / f"{node}.json")}
        values.update({k: _typed(v) for k, v in plan.overrides.get(node, {}).items()})
        out[node] = {"ros__parameters": values}
    if plan.logger:
        values = dict(plan.params.get(LOGGER, {}))
        values.update({k: _typed(v) for k, v in plan.overrides.get(LOGGER, {}).items()})
        values["topics"] = fleet_topics(plan, labels)
        values["summary_file"] = str(log_dir / f"{LOGGER}.json")
        out[LOGGER] = {"ros__parameters": values}
    return out


def fleet_topics(plan: Plan, labels: list[str]) -> list[str]:
    """Every robot's odometry, commands, applied commands, predictions and status, and /clock."""
    system = str(plan.value("predictor_node", "system", "unicycle"))
    from delay_comp_ros.core.registry import make_system

    m = make_system(system).m
    topics = [f"{CLOCK_TOPIC}:rosgraph_msgs/msg/Clock"]
    for label in labels:
        ns = f"/{label}/"
        topics += [f"{ns}{ODOM_TOPIC}:nav_msgs/msg/Odometry", f"{ns}{CMD_TOPIC}"]
        topics.append(f"{ns}{APPLIED_TOPIC}:geometry_msgs/msg/TwistStamped")
        topics += [f"{ns}{prediction_topic(i)}:nav_msgs/msg/Odometry" for i in range(m)]
        topics.append(f"{ns}{STATUS_TOPIC}:std_msgs/msg/Float64MultiArray")
    return topics


def _start(exe: str, config: Path, log_dir: Path, env: dict[str, str]) -> NodeProcess:
    cmd = [sys.executable, "-m", f"{NODES_PKG}.{exe}", "--ros-args", "--params-file"]
    cmd.append(str(config))
    return NodeProcess(exe, cmd, log_dir / f"{exe}.log", env, log_dir / f"{exe}.json")


def cpu_seconds(pid: int) -> float | None:
    """CPU seconds (user + system) a running process has used; None once it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / CLK_TCK
    except (OSError, IndexError, ValueError):
        return None


def run_fleet(args: argparse.Namespace) -> int:
    """Start the fleet's processes, wait for the episode, stop them, print the summary."""
    n = int(args.robots or 1)
    if n < 1 or n > 1000:
        raise ConfigError(f"--robots: {n!r} not accepted with --fleet; give 1 .. 1000")
    if getattr(args, "buffer", 0.0):
        raise ConfigError("--buffer: not accepted with --fleet; give one or the other")
    plan = make_plan(args)
    if not plan.logger:
        plan.overrides["simulator_node"]["wait_for_subscribers"] = "1"
    env = ros_env()
    log_dir = Path(tempfile.mkdtemp(prefix="delay_comp_fleet_"))
    labels = [f"robot{r}" for r in range(1, n + 1)]
    for label in labels:
        (log_dir / label).mkdir()
    config = log_dir / "fleet_params.yaml"
    # fresh objects throughout: rcl's parameter-file parser refuses YAML aliases
    config.write_text(yaml.safe_dump(json.loads(json.dumps(fleet_params(plan, labels, log_dir)))))
    print(
        f"delay-comp run: {plan.config}, fleet of {n} (ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}, "
        f"node output in {log_dir})",
        flush=True,
    )
    procs: dict[str, NodeProcess] = {}
    shm_before = shm_files()
    fleet: dict[str, Any] = {}
    try:
        code = _episode(plan, config, log_dir, env, procs, fleet, args, labels)
    finally:
        for exe in (PREDICTOR, LOGGER, SIMULATOR):
            if exe in procs:
                fleet.setdefault("exit_codes", {})[exe] = procs[exe].stop()
        cleanup_shm(shm_before)
    if code == 0:
        bad = {exe: rc for exe, rc in fleet["exit_codes"].items() if rc != 0}
        if bad:
            for exe in bad:
                print(f"delay-comp run: {exe} exited with {bad[exe]}:\n{procs[exe].tail()}")
            return 1
        robots = [robot_result(plan, log_dir, label) for label in labels]
        print_fleet(robots, fleet)
        if args.json:
            out = {"robots": robots, "fleet": fleet}
            args.json.write_text(json.dumps(out, indent=2, default=str) + "\n")
        if not args.keep_logs:
            shutil.rmtree(log_dir, ignore_errors=True)
    return code


def _episode(
    plan: Plan,
    config: Path,
    log_dir: Path,
    env: dict[str, str],
    procs: dict[str, NodeProcess],
    fleet: dict[str, Any],
    args: argparse.Namespace,
    labels: list[str],
) -> int:
    """Logger, predictor (ready, its topics matched by the logger), simulator; the episode; the
    CPU of each process."""
    startup = 60.0 + 0.5 * int(args.robots or 1)
    if plan.logger:
        procs[LOGGER] = _start(LOGGER, config, log_dir, env)
        if procs[LOGGER].wait_summary(in_state("recording"), startup) is None:
            return _fail(f"{LOGGER} did not start", procs[LOGGER])
    procs[PREDICTOR] = _start(PREDICTOR, config, log_dir, env)
    if procs[PREDICTOR].wait_summary(in_state("ready"), startup) is None:
        return _fail(f"{PREDICTOR} did not start", procs[PREDICTOR])
    if plan.logger:  # each robot's commands and status matched, or the bag misses the first steps
        topics = tuple(f"{label}/{t}" for label in labels for t in PREDICTOR_TOPICS)
        wait_logger_matched(procs[LOGGER], topics, LOGGER_MATCH_TIMEOUT + 0.1 * len(labels))
    sim = procs[SIMULATOR] = _start(SIMULATOR, config, log_dir, env)
    if sim.wait_summary(in_state("ready"), startup) is None:
        return _fail(f"{SIMULATOR} did not start", sim)
    pids = {exe: p.proc.pid for exe, p in procs.items()}
    first = {exe: cpu_seconds(pid) for exe, pid in pids.items()}
    t_first = time.monotonic()
    done = sim.wait_summary(in_state("done"), episode_timeout(plan, args.timeout))
    last = {exe: cpu_seconds(pid) for exe, pid in pids.items()}
    wall = time.monotonic() - t_first
    if done is None:
        return _fail("the episode did not end in time (or the simulator failed)", sim)
    fleet["cpu_share"] = {
        exe: (last[exe] - first[exe]) / max(wall, 1e-9)  # type: ignore[operator]
        for exe in pids
        if first[exe] is not None and last[exe] is not None
    }
    fleet["episode_wall_s"] = float(done.get("wall_s", wall))
    time.sleep(END_GRACE_S)
    procs[PREDICTOR].stop()
    try:
        sim.proc.wait(30)
    except subprocess.TimeoutExpired:
        sim.stop()
    fleet["predictor"] = procs[PREDICTOR].summary() or {}
    if plan.logger:
        procs[LOGGER].stop()
        fleet["bag"] = str(plan.bag_path)
    return 0


def _fail(message: str, proc: NodeProcess) -> int:
    print(f"delay-comp run: {message}\n{proc.tail()}")
    return 2 if proc.proc.poll() == 2 else 1


def robot_result(plan: Plan, log_dir: Path, label: str) -> dict[str, Any]:
    """One robot's figures: its simulator's episode, its predictor's counters and errors, and
    from the bag (if recorded) its trajectory figures."""
    from delay_comp_ros.cli.run import episode_figures

    sim = _read(log_dir / label / "simulator_node.json")
    pred = _read(log_dir / label / "predictor_node.json")
    out: dict[str, Any] = {"namespace": f"/{label}", **episode_figures(sim)}
    counters = out["simulator_counters"]
    out["late_ticks"] = int(counters.get("late", 0))
    out["late_share"] = out["late_ticks"] / max(int(out["steps"]), 1)
    out["predictor_steps"] = int(pred.get("steps", 0))
    out["predictor_counters"] = dict(pred.get("counters") or {})
    out["max_prediction_error"] = pred.get("max_prediction_error")
    out["final_norm"] = out.get("final_norm_log")
    if plan.bag_path is not None and plan.bag_path.exists():
        from delay_comp_ros.recording.run import read_run
        from delay_comp_ros.recording.run_figures import run_summary
        from delay_comp_ros.recording.topics import TopicNames

        run = read_run(plan.bag_path, TopicNames().under(f"/{label}"), require=())
        dt = float(plan.value("simulator_node", "dt", DT))
        out["bag_figures"] = run_summary(run, dt)
    return out


def _read(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def print_fleet(robots: list[dict[str, Any]], fleet: dict[str, Any]) -> None:
    """One line per robot, then the processes' CPU."""
    print("fleet summary")
    for r in robots:
        errors = r.get("max_prediction_error") or []
        text = ", ".join(f"e_{i + 1} {e:.3e}" for i, e in enumerate(errors) if e is not None)
        print(
            f"  {r['namespace']:<10} {r['steps']} steps, late ticks {r['late_ticks']} "
            f"({100 * r['late_share']:.2f} %), commands {r['simulator_counters'].get('commands')}"
            f", max realised {text or 'n/a'}"
        )
    for exe, share in fleet.get("cpu_share", {}).items():
        print(f"  cpu {exe:<22} {100 * share:.1f} % of a core")
    print(f"  bag                       {fleet.get('bag', '(not recorded)')}")
