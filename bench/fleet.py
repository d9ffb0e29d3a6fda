"""A fleet from one machine: N robots in one fleet predictor and one fleet simulator process.

For each rate and N runs ``delay-comp run --robots N --fleet --mode realtime`` (paper scenario
with delays D = (0.24, 0.6) s, multiples of both steps, stamped commands, no logger) and prints
one row: the CPU of the predictor and of the simulator process while the episode ticks (% of one
core, from /proc), the largest share of late ticks over the robots (ticks without a new
command), the largest max realised e_1 / e_2 over the robots (from each robot's predictor),
commands too late for their step, and the commands per second the simulator received in all.
The largest N at which every robot stays within ``--limit`` late ticks is printed per rate, with
the load average; a rate's sweep stops after an N past ``--give-up``.

    python bench/fleet.py [--rates 50 100] [--robots 1 10 25 50 100] [--T 10] [--out FILE]
        [--param predictor_node:publish_predictions:=false]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import yaml

REPO = Path(__file__).resolve().parents[1]
DELAYS = [0.24, 0.6]


def scenario(folder: Path, dt: float) -> Path:
    """The paper scenario at step dt and delays DELAYS (both nodes)."""
    data = yaml.safe_load((REPO / "config" / "paper_scenario.yaml").read_text())
    for node in ("simulator_node", "predictor_node"):
        params = data[node]["ros__parameters"]
        params.update(dt=dt, delays=DELAYS, use_stamped_cmd=True)
    data["predictor_node"]["ros__parameters"].update(dx=dt, odom_timeout=5.0)
    path = folder / f"fleet_{dt:g}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def run_fleet(config: Path, n: int, T: float, extra: list[str]) -> dict[str, Any]:  # noqa: N803
    """One fleet episode: the run's JSON, or the tail of its output when it failed."""
    folder = Path(tempfile.mkdtemp(prefix=f"fleet_{n}_"))
    out = folder / "fleet.json"
    cmd = [sys.executable, "-m", "delay_comp_ros.cli", "run", "--config", str(config)]
    cmd += ["--robots", str(n), "--fleet", "--mode", "realtime", "--T", str(T)]
    cmd += ["--no-logger", "--json", str(out), *extra]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        return {"failed": (proc.stdout + proc.stderr)[-800:]}
    data: dict[str, Any] = json.loads(out.read_text())
    return data


def figures(data: dict[str, Any]) -> dict[str, Any]:
    """The row's figures from a run's JSON."""
    robots = data["robots"]
    errors = [r.get("max_prediction_error") or [float("nan")] * 2 for r in robots]
    wall = float(data["fleet"].get("episode_wall_s", 0.0))
    commands = sum(int(r["simulator_counters"].get("commands", 0)) for r in robots)
    cpu = data["fleet"].get("cpu_share", {})
    return {
        "late": max(float(r["late_share"]) for r in robots),
        "late_mean": sum(float(r["late_share"]) for r in robots) / len(robots),
        "e1": max(float(e[0]) for e in errors),
        "e2": max(float(e[-1]) for e in errors),
        "too_late": sum(int(r["simulator_counters"].get("too_late", 0)) for r in robots),
        "rate": commands / max(wall, 1e-9),
        "predictor": float(cpu.get("fleet_predictor_node", float("nan"))),
        "simulator": float(cpu.get("fleet_simulator_node", float("nan"))),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rates", type=float, nargs="+", default=[50.0, 100.0])
    parser.add_argument("--robots", type=int, nargs="+", default=[1, 10, 25, 50, 100])
    parser.add_argument("--T", type=float, default=10.0)
    parser.add_argument("--limit", type=float, default=0.01, help="late-tick share (0.01)")
    parser.add_argument(
        "--give-up", type=float, default=0.2, help="late-tick share that ends a rate's sweep"
    )
    parser.add_argument("--param", action="append", default=[], help="passed to delay-comp run")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    extra = [item for p in args.param for item in ("--param", p)]
    folder = Path(tempfile.mkdtemp(prefix="fleet_cfg_"))
    load = os.getloadavg()
    lines = [
        f"# Fleet, realtime, stamped commands, D = {DELAYS} s, T = {args.T:g} s, no logger; "
        f"load average at the start {load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f} on "
        f"{os.cpu_count()} cores" + (f"; {' '.join(args.param)}" if args.param else ""),
        "",
        "| rate (Hz) | N | predictor CPU (% of a core) | simulator CPU (% of a core) | late "
        "ticks, worst robot (mean) | max e_1 / e_2 over robots | too late | commands per s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    print("\n".join(lines), flush=True)
    best: dict[float, int] = {}
    for rate in args.rates:
        config = scenario(folder, 1.0 / rate)
        best[rate] = 0
        for n in args.robots:
            data = run_fleet(config, n, args.T, extra)
            if "failed" in data:
                lines.append(f"| {rate:g} | {n} | failed: {data['failed'].splitlines()[-1:]} |")
                print(lines[-1], flush=True)
                break
            f = figures(data)
            lines.append(
                f"| {rate:g} | {n} | {100 * f['predictor']:.1f} | {100 * f['simulator']:.1f} | "
                f"{100 * f['late']:.2f} % ({100 * f['late_mean']:.2f} %) | "
                f"{f['e1']:.1e} / {f['e2']:.1e} | {f['too_late']} | {f['rate']:.0f} |"
            )
            print(lines[-1], flush=True)
            if f["late"] <= args.limit:
                best[rate] = n
            elif f["late"] > args.give_up:
                break
    load = os.getloadavg()
    for rate, n in best.items():
        lines.append(
            f"\nLargest N with every robot at <= {100 * args.limit:g} % late ticks at "
            f"{rate:g} Hz: {n or 'none'}."
        )
    lines.append(
        f"Load average at the end: {load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f} (1 / 5 / 15 min)."
    )
    print("\n".join(lines[-len(best) - 1 :]))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
