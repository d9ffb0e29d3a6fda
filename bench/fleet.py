"""A fleet from one machine: N robots in one fleet predictor and one fleet simulator process.

For each rate and N runs ``delay-comp run --robots N --fleet --mode realtime`` (paper scenario
with delays D = (0.24, 0.6) s, multiples of both steps, stamped commands, no logger) and prints
one row: the CPU of the predictor and of the simulator process while the episode ticks (% of one
core, from /proc), the largest share of late ticks over the robots (ticks without a new
command), the largest max realised e_1 / e_2 over the robots (from each robot's predictor),
commands too late for their step, and the commands per second the simulator received in all.
The largest N at which every robot stays within ``--limit`` late ticks (in every run) is printed
per rate, with the load average; a rate's sweep stops after an N past ``--give-up``. Each row
gives the 1-minute load average at its start. With ``--trees A B`` each (rate, N) runs once on
every source tree (``PYTHONPATH`` set to it; a tree is labelled by its commit), the trees
alternating, ``--repeats`` times: a side by side of two commits in one session.

    python bench/fleet.py [--rates 50 100] [--robots 1 10 25 50 100] [--T 10] [--out FILE]
        [--param predictor_node:publish_predictions:=false] [--trees OLD NEW] [--repeats 1]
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
from trees import environment, label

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


def run_fleet(
    config: Path,
    n: int,
    T: float,  # noqa: N803
    extra: list[str],
    tree: Path | None = None,
) -> dict[str, Any]:
    """One fleet episode (of the source tree ``tree``, else this one): the run's JSON, or the
    tail of its output when it failed."""
    folder = Path(tempfile.mkdtemp(prefix=f"fleet_{n}_"))
    out = folder / "fleet.json"
    cmd = [sys.executable, "-m", "delay_comp_ros.cli", "run", "--config", str(config)]
    cmd += ["--robots", str(n), "--fleet", "--mode", "realtime", "--T", str(T)]
    cmd += ["--no-logger", "--json", str(out), *extra]
    env = environment(tree)
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False, env=env, cwd=tree)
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


def row(rate: float, n: int, name: str, f: dict[str, Any], load: float) -> str:
    """One table row."""
    return (
        f"| {rate:g} | {n} | {name} | {load:.2f} | {100 * f['predictor']:.1f} | "
        f"{100 * f['simulator']:.1f} | {100 * f['late']:.2f} % ({100 * f['late_mean']:.2f} %) | "
        f"{f['e1']:.1e} / {f['e2']:.1e} | {f['too_late']} | {f['rate']:.0f} |"
    )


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
    parser.add_argument("--trees", type=Path, nargs="+", help="source trees run side by side")
    parser.add_argument("--repeats", type=int, default=1, help="runs of each tree per row")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    extra = [item for p in args.param for item in ("--param", p)]
    folder = Path(tempfile.mkdtemp(prefix="fleet_cfg_"))
    trees: list[Path | None] = [t.resolve() for t in args.trees] if args.trees else [None]
    names = {str(t): label(t) for t in trees}
    load = os.getloadavg()
    lines = [
        f"# Fleet, realtime, stamped commands, D = {DELAYS} s, T = {args.T:g} s, no logger; "
        f"load average at the start {load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f} on "
        f"{os.cpu_count()} cores" + (f"; {' '.join(args.param)}" if args.param else ""),
        "",
        "| rate (Hz) | N | tree | load (1 min) | predictor CPU (% of a core) | simulator CPU "
        "(% of a core) | late ticks, worst robot (mean) | max e_1 / e_2 over robots | too late "
        "| commands per s |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    print("\n".join(lines), flush=True)
    best: dict[tuple[float, str], int] = {}
    held: dict[tuple[float, str, int], bool] = {}  # every run of the row within the limit
    for rate in args.rates:
        config = scenario(folder, 1.0 / rate)
        live = list(trees)  # the trees whose sweep of this rate goes on
        for n in args.robots:
            for _ in range(args.repeats):
                for tree in list(live):
                    name = names[str(tree)]
                    best.setdefault((rate, name), 0)
                    start_load = os.getloadavg()[0]
                    data = run_fleet(config, n, args.T, extra, tree)
                    if "failed" in data:
                        tail = data["failed"].splitlines()[-1:]
                        lines.append(
                            f"| {rate:g} | {n} | {name} | {start_load:.2f} | failed: {tail} |"
                        )
                        print(lines[-1], flush=True)
                        live.remove(tree)
                        continue
                    f = figures(data)
                    lines.append(row(rate, n, name, f, start_load))
                    print(lines[-1], flush=True)
                    held[(rate, name, n)] = held.get((rate, name, n), True) and (
                        f["late"] <= args.limit
                    )
                    if f["late"] > args.give_up:
                        live.remove(tree)
            if not live:
                break
    for (rate, name, n), ok in held.items():
        if ok:
            best[(rate, name)] = max(best[(rate, name)], n)
    load = os.getloadavg()
    for (rate, name), n in best.items():
        lines.append(
            f"\nLargest N with every robot at <= {100 * args.limit:g} % late ticks at "
            f"{rate:g} Hz ({name}): {n or 'none'}."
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
