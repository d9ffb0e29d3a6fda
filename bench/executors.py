"""The nodes' executors side by side: ``single`` (SingleThreadedExecutor) against ``events``.

For one robot (paper scenario, realtime, stamped commands, no logger) at each dt runs
``delay-comp run`` with ``executor`` set on predictor_node and simulator_node, the executors
alternating, ``--repeats`` times each, and prints one row per (dt, executor): the CPU of the
predictor and of the simulator process while the episode ticks (from /proc, % of one core;
median over the repeats), late ticks (ticks without a new command), missed ticks and the
commands the simulator received per second of the episode.

With ``--trees OLD NEW`` each source tree runs instead (``PYTHONPATH`` and the working folder
set to it, labelled by its commit), with its own default executor, the trees alternating: the
same figures for two versions of the package side by side in one run.

    python bench/executors.py [--dt 0.01 0.002] [--T 10] [--repeats 2] [--out FILE]
        [--trees OLD NEW]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from trees import environment, label

REPO = Path(__file__).resolve().parents[1]
CLK_TCK = os.sysconf("SC_CLK_TCK")
EXECUTORS = ("single", "events")
#: the processes whose CPU is reported, by the module in their command line
NODES = ("predictor_node", "simulator_node")


def scenario(folder: Path, dt: float) -> Path:
    """The paper scenario at step dt (predictor and simulator; fixed_point's dx alike)."""
    import yaml

    data = yaml.safe_load((REPO / "config" / "paper_scenario.yaml").read_text())
    for node in ("simulator_node", "predictor_node"):
        data[node]["ros__parameters"]["dt"] = dt
    data["predictor_node"]["ros__parameters"]["dx"] = max(dt, 1e-3)
    path = folder / f"scenario_{dt:g}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def process_cpu(marker: str) -> dict[int, tuple[str, float]]:
    """(node, CPU seconds) of every node process whose command line holds marker."""
    out: dict[int, tuple[str, float]] = {}
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            cmdline = (proc / "cmdline").read_bytes().decode(errors="replace")
            node = next((n for n in NODES if f"nodes.{n}" in cmdline), None)
            if node is None or marker not in cmdline:
                continue
            fields = (proc / "stat").read_text().rsplit(")", 1)[1].split()
            out[int(proc.name)] = (node, (int(fields[11]) + int(fields[12])) / CLK_TCK)
        except (OSError, IndexError, ValueError):
            continue
    return out


def ticking(folder: Path) -> bool:
    """Whether the simulator has written a summary past 'ready' (its episode ticks)."""
    for path in folder.glob("delay_comp_run_*/simulator_node.json"):
        try:
            if json.loads(path.read_text()).get("state") in ("running", "done"):
                return True
        except (OSError, ValueError):
            continue
    return False


def sample_cpu(proc: subprocess.Popen[bytes], folder: Path) -> dict[str, float]:
    """Share of one core per node over the part of the run while the episode ticks."""
    first: dict[int, tuple[str, float]] = {}
    last: dict[int, tuple[str, float]] = {}
    t_first = t_last = 0.0
    while proc.poll() is None:
        if ticking(folder):
            now = process_cpu(str(folder))
            if not first:
                first, t_first = now, time.monotonic()
            elif len(now) >= len(first):
                last, t_last = now, time.monotonic()
        time.sleep(0.25)
    wall = max(t_last - t_first, 1e-9)
    share: dict[str, float] = {}
    for pid, (node, cpu) in last.items():
        if pid in first:
            share[node] = share.get(node, 0.0) + (cpu - first[pid][1]) / wall
    return share


def run_once(
    config: Path,
    executor: str | None,
    T: float,  # noqa: N803
    tree: Path | None = None,
) -> dict[str, Any]:
    """One episode: CPU per node, late and missed ticks, commands per second. ``executor`` None:
    the tree's default; ``tree``: the source tree that runs (None: this one)."""
    folder = Path(tempfile.mkdtemp(prefix=f"executors_{executor or 'default'}_"))
    out = folder / "summary.json"
    cmd = [sys.executable, "-m", "delay_comp_ros.cli", "run", "--config", str(config)]
    cmd += ["--mode", "realtime", "--T", str(T), "--no-logger", "--json", str(out)]
    for node in NODES:
        if executor is not None:
            cmd += ["--param", f"{node}:executor:={executor}"]
        cmd += ["--param", f"{node}:use_stamped_cmd:=true"]
    cmd += ["--param", "predictor_node:odom_timeout:=5.0"]
    env = environment(tree, TMPDIR=str(folder))  # the run's log folder, named in node cmdlines
    proc = subprocess.Popen(
        cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, cwd=tree or REPO
    )
    share = sample_cpu(proc, folder)
    text = proc.stdout.read().decode(errors="replace") if proc.stdout else ""
    if proc.returncode != 0:
        return {"failed": text[-800:]}
    result = json.loads(out.read_text())
    counters = result["simulator_counters"]
    wall = float(result["wall_s"])
    return {
        "steps": int(result["steps"]),
        "late": int(counters.get("late", 0)),
        "missed": int(counters.get("missed_ticks", 0)),
        "commands_per_s": int(counters.get("commands", 0)) / max(wall, 1e-9),
        **{node: share.get(node, float("nan")) for node in NODES},
    }


def row(dt: float, executor: str, runs: list[dict[str, Any]]) -> str:
    """One table row: medians over the repeats (late and missed ticks: summed)."""
    good = [r for r in runs if "failed" not in r]
    if not good:
        why = runs[-1]["failed"].splitlines()[-1:]
        return f"| {dt * 1e3:g} | {executor} | failed: {why} ||||||"
    steps = sum(r["steps"] for r in good)
    late, missed = sum(r["late"] for r in good), sum(r["missed"] for r in good)
    cpu = {node: statistics.median(r[node] for r in good) for node in NODES}
    rate = statistics.median(r["commands_per_s"] for r in good)
    return (
        f"| {dt * 1e3:g} | {executor} | {100 * cpu['predictor_node']:.1f} | "
        f"{100 * cpu['simulator_node']:.1f} | {late} ({100 * late / max(steps, 1):.2f} %) | "
        f"{missed} | {rate:.1f} | {len(good)} |"
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dt", type=float, nargs="+", default=[0.01, 0.002])
    parser.add_argument("--T", type=float, default=10.0)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--out", type=Path)
    parser.add_argument("--trees", type=Path, nargs="+", help="source trees run side by side")
    args = parser.parse_args()
    # (label, executor, tree): this tree's executors, or each tree with its default executor
    variants: list[tuple[str, str | None, Path | None]] = [(e, e, None) for e in EXECUTORS]
    if args.trees:
        variants = [(f"{label(t)} (default)", None, t.resolve()) for t in args.trees]
    folder = Path(tempfile.mkdtemp(prefix="executors_cfg_"))
    load = os.getloadavg()
    lines = [
        f"# Executors, one robot, paper scenario, realtime, stamped commands, T = {args.T:g} s, "
        f"no logger; load average at the start {load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f} "
        f"on {os.cpu_count()} cores",
        "",
        "| dt (ms) | executor (or tree) | predictor CPU (% of a core) | "
        "simulator CPU (% of a core) | late ticks | missed ticks | commands per s | runs |",
        "|---|---|---|---|---|---|---|---|",
    ]
    print("\n".join(lines), flush=True)
    for dt in args.dt:
        config = scenario(folder, dt)
        runs: dict[str, list[dict[str, Any]]] = {name: [] for name, _, _ in variants}
        for _ in range(args.repeats):  # alternating, so that a change of load hits both
            for name, executor, tree in variants:
                runs[name].append(run_once(config, executor, args.T, tree))
        for name, _, _ in variants:
            lines.append(row(dt, name, runs[name]))
            print(lines[-1], flush=True)
    load = os.getloadavg()
    lines.append(
        f"\nLoad average at the end: {load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f} "
        "(1 / 5 / 15 min)."
    )
    print(lines[-1])
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
