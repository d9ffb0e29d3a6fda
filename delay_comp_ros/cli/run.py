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
delays) and the simulator (plain Twist): docs/real-robot.md. ``--robots N --fleet`` runs all N
robots in one fleet predictor and one fleet simulator process (``cli/run_fleet.py``).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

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
from delay_comp_ros.cli.run_plan import (
    MODES,
    Plan,
    default_config,
    episode_timeout,
    make_plan,
    node_command,
    robot_plans,
)
from delay_comp_ros.core.defaults import DT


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
    p.add_argument(
        "--fleet",
        action="store_true",
        help="with --robots N: one fleet_predictor_node and one fleet_simulator_node for all "
        "robots (and one logger, one bag) instead of N stacks",
    )
    p.set_defaults(func=run_stack)


def run_stack(args: argparse.Namespace) -> int:
    """Start the nodes, wait for the episode, stop them, print the summary."""
    if getattr(args, "fleet", False):
        from delay_comp_ros.cli.run_fleet import run_fleet

        return run_fleet(args)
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


#: s between the end of the episode and stopping the predictor (below any odometry timeout)
END_GRACE_S = 0.05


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
            wait_logger_matched(procs["logger_node"], PREDICTOR_TOPICS, LOGGER_MATCH_TIMEOUT)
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
    # Stop the predictor soon (before its odometry timeout sends a zero command), let the
    # simulator finish its linger and exit, then stop the logger. The grace first lets the
    # predictor publish what follows the last command (its status row, predictions): a SIGINT
    # between the two would lose them.
    time.sleep(END_GRACE_S)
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


def summarise(plan: Plan, result: dict[str, Any]) -> dict[str, Any]:
    """Final |X|, trajectory L2, max realised prediction error from the bag (``read_run``)."""
    from delay_comp_ros.recording.run import read_run
    from delay_comp_ros.recording.run_figures import run_summary
    from delay_comp_ros.recording.topics import TopicNames

    if plan.bag_path is None or not plan.bag_path.exists():
        return {"final_norm": result.get("final_norm_log")}
    run = read_run(plan.bag_path, TopicNames().under(plan.namespace), require=())
    return run_summary(run, float(plan.value("simulator_node", "dt", DT)))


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
