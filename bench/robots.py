"""Many robots on one machine: late ticks and CPU per robot at dt = 10 ms in realtime.

For N = 1, 2, 4, ... runs ``delay-comp run --robots N --mode realtime`` (paper scenario at
dt = 10 ms, no logger, plain Twist) and prints one row per N: late ticks (ticks without a new
command) and missed ticks summed over the robots, as a share of all ticks, and the CPU the
nodes used during the episode (from /proc, sampled while it runs), per robot in % of one core.
The sweep stops after the first N at or above 1 % late ticks (``--limit``); the largest N
below it is printed at the end with the machine's load average.

    python bench/robots.py [--T 10] [--robots 1 2 4 6 8 12] [--out results/real_robot/robots.md]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
CLK_TCK = os.sysconf("SC_CLK_TCK")


def ten_ms_config(folder: Path) -> Path:
    text = (REPO / "config" / "paper_scenario.yaml").read_text()
    text = text.replace("dt: 0.001 ", "dt: 0.01  ").replace("dt: 0.001\n", "dt: 0.01\n")
    path = folder / "scenario_10ms.yaml"
    path.write_text(text.replace("dx: 0.001", "dx: 0.01"))
    return path


def node_cpu(marker: str) -> dict[int, float]:
    """CPU seconds of every process whose command line contains marker."""
    out: dict[int, float] = {}
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            if marker not in (proc / "cmdline").read_bytes().decode(errors="replace"):
                continue
            fields = (proc / "stat").read_text().rsplit(")", 1)[1].split()
            out[int(proc.name)] = (int(fields[11]) + int(fields[12])) / CLK_TCK
        except (OSError, IndexError, ValueError):
            continue
    return out


def sims_running(folder: Path, n: int) -> bool:
    """Whether every robot's simulator has written a summary past 'ready'."""
    found = 0
    for path in folder.glob("delay_comp_run_*/robot*/simulator_node.json"):
        try:
            if json.loads(path.read_text()).get("state") in ("running", "done"):
                found += 1
        except (OSError, ValueError):
            continue
    return found >= n


def run_n(config: Path, n: int, T: float) -> dict[str, Any]:  # noqa: N803
    folder = Path(tempfile.mkdtemp(prefix=f"robots_{n}_"))
    out = folder / "summary.json"
    cmd = [sys.executable, "-m", "delay_comp_ros.cli", "run", "--config", str(config)]
    cmd += ["--robots", str(n), "--mode", "realtime", "--T", str(T), "--no-logger"]
    cmd += ["--json", str(out), "--param", "predictor_node:odom_timeout:=5.0"]
    env = {**os.environ, "TMPDIR": str(folder)}  # the run's log folder, named in node cmdlines
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    first: dict[int, float] = {}
    last: dict[int, float] = {}
    t_first = t_last = 0.0
    while proc.poll() is None:
        if sims_running(folder, n):
            now = node_cpu(str(folder))
            if not first:
                first, t_first = now, time.monotonic()
            elif len(now) >= len(first):
                last, t_last = now, time.monotonic()
        time.sleep(0.5)
    text = proc.stdout.read().decode(errors="replace") if proc.stdout else ""
    if proc.returncode != 0:
        return {"n": n, "failed": text[-800:]}
    robots = json.loads(out.read_text())["robots"]
    steps = sum(int(r["steps"]) for r in robots)
    late = sum(int(r["simulator_counters"].get("late", 0)) for r in robots)
    missed = sum(int(r["simulator_counters"].get("missed_ticks", 0)) for r in robots)
    used = sum(last[p] - first[p] for p in last if p in first)
    wall = max(t_last - t_first, 1e-9)
    return {
        "n": n,
        "steps": steps,
        "late": late,
        "missed": missed,
        "late_share": late / max(steps, 1),
        "cpu_per_robot": used / wall / n if last else float("nan"),
        "window_s": t_last - t_first,
        "final_norms": [r.get("final_norm") for r in robots],
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--T", type=float, default=10.0)
    parser.add_argument("--robots", type=int, nargs="+", default=[1, 2, 4, 6, 8, 12])
    parser.add_argument("--limit", type=float, default=0.01, help="late-tick share (0.01)")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    config = ten_ms_config(Path(tempfile.mkdtemp(prefix="robots_cfg_")))
    lines = [
        f"# N robots, paper scenario, realtime, dt = 10 ms, T = {args.T:g} s, no logger",
        "",
        "| N | ticks | late ticks | missed ticks | CPU per robot (% of a core) | "
        "max final abs(X) |",
        "|---|---|---|---|---|---|",
    ]
    print("\n".join(lines), flush=True)
    best = 0
    for n in args.robots:
        r = run_n(config, n, args.T)
        if "failed" in r:
            line = f"| {n} | failed: {r['failed'].splitlines()[-1:]} |||||"
        else:
            norms = [x for x in r["final_norms"] if isinstance(x, int | float)]
            line = (
                f"| {n} | {r['steps']} | {r['late']} ({100 * r['late_share']:.2f} %) | "
                f"{r['missed']} | {100 * r['cpu_per_robot']:.1f} | "
                f"{max(norms) if norms else float('nan'):.3e} |"
            )
        lines.append(line)
        print(line, flush=True)
        if "failed" in r or r["late_share"] >= args.limit:
            break
        best = n
    load = os.getloadavg()
    tail = (
        f"\nLargest N with under {100 * args.limit:g} % late ticks: {best or 'none'}. Load "
        f"average at the end: {load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f} (1 / 5 / 15 min) "
        f"on {os.cpu_count()} cores."
    )
    lines.append(tail)
    print(tail)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
