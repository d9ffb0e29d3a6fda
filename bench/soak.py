"""Realtime soak of the ROS stack: resident memory of each node and the late-tick rate over time.

Starts the logger (recording ``predictor/status`` and ``/diagnostics`` only), the predictor and
the simulator of the paper scenario in realtime at dt = 1 ms with stamped commands, for
``--minutes`` (default 30), and samples every ``--every`` s: each node's resident memory
(VmRSS), its CPU time, and the simulator's steps, late ticks, missed ticks and too-late
commands (its summary file, written every diagnostics period). Writes ``samples.csv`` and
``soak.md`` (the table printed at the end) into ``--out`` (default results/soak/).

Verdict: RSS growth of each node from the end of the warm-up (``--warmup`` s) to the end, and
the late-tick rate per window with its linear trend (per minute) and first-half / second-half
rates. The machine's load average is printed beside them: the figures depend on it.

    python bench/soak.py [--minutes 30] [--every 10] [--warmup 120] [--out results/soak]
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from delay_comp_ros.cli import run as cli_run
from delay_comp_ros.cli import run_plan
from delay_comp_ros.cli.processes import NodeProcess, cleanup_shm, in_state, ros_env, shm_files

NODES = ("logger_node", "predictor_node", "simulator_node")
CLK_TCK = os.sysconf("SC_CLK_TCK")


def rss_kb(pid: int) -> int:
    """VmRSS of a process, kB (0 once it is gone)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        pass
    return 0


def cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / CLK_TCK
    except (OSError, IndexError, ValueError):
        return 0.0


def make_plan(minutes: float, bag_dir: Path, extra: list[str]) -> run_plan.Plan:
    parser = argparse.ArgumentParser()
    cli_run.register(parser.add_subparsers())
    argv = ["run", "--mode", "realtime", "--T", str(minutes * 60.0), "--bag-dir", str(bag_dir)]
    argv += ["--bag-name", "soak"]
    for item in (
        "simulator_node:use_stamped_cmd:=true",
        "predictor_node:use_stamped_cmd:=true",
        "simulator_node:wait_for_subscribers:=1",  # the logger does not record odom here
        "logger_node:topics:=['predictor/status:std_msgs/msg/Float64MultiArray',"
        "'/diagnostics:diagnostic_msgs/msg/DiagnosticArray']",
        *extra,
    ):
        argv += ["--param", item]
    return run_plan.make_plan(parser.parse_args(argv))


def trend_per_minute(t: np.ndarray, y: np.ndarray) -> float:
    """Slope of the least-squares line through (t [s], y), per minute."""
    if len(t) < 2:
        return float("nan")
    return float(np.polyfit(t / 60.0, y, 1)[0])


def report(rows: list[dict[str, Any]], warmup: float, load: tuple[float, ...]) -> str:
    t = np.array([r["t"] for r in rows])
    lines = ["# Realtime soak, paper scenario, dt = 1 ms, stamped commands", ""]
    lines.append(
        f"{t[-1] / 60:.1f} min of samples, load average at the end {load[0]:.2f} / "
        f"{load[1]:.2f} / {load[2]:.2f} (1 / 5 / 15 min) on {os.cpu_count()} cores."
    )
    lines += [
        "",
        "| node | RSS after warm-up (MB) | RSS at end (MB) | growth | CPU (% of a core) |",
    ]
    lines.append("|---|---|---|---|---|")
    after = [r for r in rows if r["t"] >= warmup] or rows
    for node in NODES:
        start, end = after[0][f"{node}_rss_kb"], after[-1][f"{node}_rss_kb"]
        if not start:
            continue
        cpu = (after[-1][f"{node}_cpu_s"] - after[0][f"{node}_cpu_s"]) / max(
            after[-1]["t"] - after[0]["t"], 1e-9
        )
        lines.append(
            f"| {node} | {start / 1024:.1f} | {end / 1024:.1f} | "
            f"{100.0 * (end - start) / start:+.2f} % | {100.0 * cpu:.1f} |"
        )
    steps = np.array([r["steps"] for r in rows], dtype=float)
    late = np.array([r["late"] for r in rows], dtype=float)
    missed = np.array([r["missed_ticks"] for r in rows], dtype=float)
    d_steps = np.diff(steps)
    ok = d_steps > 0
    rate = np.where(ok, np.diff(late) / np.where(ok, d_steps, 1.0), np.nan)
    t_mid = 0.5 * (t[1:] + t[:-1])
    use = ok & (t_mid >= warmup)
    half = len(rate[use]) // 2
    r_use = rate[use]
    lines += [
        "",
        "| late ticks | figure |",
        "|---|---|",
        f"| steps | {int(steps[-1])} |",
        f"| late ticks (no new command at the tick) | {int(late[-1])} "
        f"({100.0 * late[-1] / max(steps[-1], 1):.3f} %) |",
        f"| missed ticks (started > dt late) | {int(missed[-1])} |",
        f"| too-late commands | {int(rows[-1]['too_late'])} |",
        f"| late-tick rate after warm-up, first half | {100.0 * np.nanmean(r_use[:half]):.3f} % |"
        if half
        else "| late-tick rate, first half | n/a |",
        f"| late-tick rate after warm-up, second half | {100.0 * np.nanmean(r_use[half:]):.3f} % |"
        if half
        else "| late-tick rate, second half | n/a |",
        f"| late-tick rate trend | {100.0 * trend_per_minute(t_mid[use], r_use):+.4f} "
        "percentage points per minute |",
    ]
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=30.0)
    parser.add_argument("--every", type=float, default=10.0, help="s between samples")
    parser.add_argument("--warmup", type=float, default=120.0, help="s of warm-up")
    parser.add_argument("--out", type=Path, default=Path("results/soak"))
    parser.add_argument("--bag-dir", type=Path, default=None, help="default: a temp folder")
    parser.add_argument("--param", action="append", default=[], metavar="NODE:NAME:=VALUE")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    bag_dir = args.bag_dir or Path(tempfile.mkdtemp(prefix="soak_bag_"))
    plan = make_plan(args.minutes, bag_dir, args.param)
    env = ros_env()
    log_dir = Path(tempfile.mkdtemp(prefix="soak_logs_"))
    procs: dict[str, NodeProcess] = {}
    shm_before = shm_files()
    rows: list[dict[str, Any]] = []
    print(f"soak: {args.minutes:g} min, logs in {log_dir}, bag in {bag_dir}", flush=True)
    try:
        for exe in ("logger_node", "predictor_node"):
            cmd = run_plan.node_command(exe, plan, log_dir / f"{exe}.json")
            procs[exe] = NodeProcess(exe, cmd, log_dir / f"{exe}.log", env, log_dir / f"{exe}.json")
        for exe, state in (("logger_node", "recording"), ("predictor_node", "ready")):
            if procs[exe].wait_summary(in_state(state), 120.0) is None:
                print(f"soak: {exe} did not start\n{procs[exe].tail()}", file=sys.stderr)
                return 1
        exe = "simulator_node"
        cmd = run_plan.node_command(exe, plan, log_dir / f"{exe}.json")
        sim = procs[exe] = NodeProcess(
            exe, cmd, log_dir / f"{exe}.log", env, log_dir / f"{exe}.json"
        )
        if sim.wait_summary(in_state("running", "done"), 120.0) is None:
            print(f"soak: the simulator did not start\n{sim.tail()}", file=sys.stderr)
            return 1
        t0 = time.monotonic()
        while True:
            summary = sim.summary() or {}
            counters = summary.get("counters") or {}
            row: dict[str, Any] = {
                "t": round(time.monotonic() - t0, 3),
                "steps": int(summary.get("steps", 0)),
                "late": int(counters.get("late", 0)),
                "missed_ticks": int(
                    summary.get("missed_ticks", counters.get("missed_ticks", 0)) or 0
                ),
                "too_late": int(counters.get("too_late", 0)),
                "load1": os.getloadavg()[0],
            }
            for node in NODES:
                pid = procs[node].proc.pid
                row[f"{node}_rss_kb"] = rss_kb(pid)
                row[f"{node}_cpu_s"] = round(cpu_s(pid), 3)
            if summary.get("state") == "done" or sim.proc.poll() is not None:
                break
            rows.append(row)
            if len(rows) % 6 == 1:
                print(json.dumps(row), flush=True)
            time.sleep(args.every)
        done = sim.summary() or {}
        if done.get("state") == "done":  # the final counters
            c = done.get("counters") or {}
            rows.append(
                {
                    **rows[-1],
                    "t": round(time.monotonic() - t0, 3),
                    "steps": int(done.get("steps", 0)),
                    "late": int(c.get("late", 0)),
                    "missed_ticks": int(c.get("missed_ticks", 0)),
                    "too_late": int(c.get("too_late", 0)),
                }
            )
    finally:
        for exe in ("predictor_node", "logger_node", "simulator_node"):
            if exe in procs:
                procs[exe].stop()
        cleanup_shm(shm_before)
    with (args.out / "samples.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    text = report(rows, args.warmup, os.getloadavg())
    bag = plan.bag_path
    if bag is not None and bag.exists():
        try:
            from delay_comp_ros.recording.run import read_run

            status = read_run(bag, require=()).status.values
            if len(status):
                errs = [float(np.nanmax(c)) for c in status[:, 2:-1].T if np.isfinite(c).any()]
                text += f"\nmax realised prediction errors over the soak: {errs}\n"
        except Exception as err:  # noqa: BLE001 - the bag is a bonus; the table stands
            text += f"\n(bag not read: {err})\n"
    (args.out / "soak.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
