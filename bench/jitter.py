"""Link jitter: realised prediction error and trajectory L2 with and without stamped commands.

For each link jitter J (default 0 / 10 / 50 / 100 ms; each command held back by a uniform draw
in [0, J], seeded) one short realtime episode of the paper scenario at dt = 10 ms for each of

* (a) plain Twist, no buffer: the simulator applies the latest command received;
* (b) stamped commands into the simulator's stamp queue (input i acts at stamp + D_i);
* (c) a plain driver behind command_buffer_node: the predictor's stamped commands cross the
  link into the buffer, which releases them at stamp + B (B = J + margin, default 100 ms, on
  the dt grid: a loaded machine adds tens of ms per hop) to
  the simulator as plain Twist; the predictor is told D_i = B + the simulator's delays.

Prints a Markdown table: max realised prediction errors e_1, e_2, trajectory L2, the
simulator's late ticks and too-late commands (and the buffer's), and the load average. The
episode-to-episode spread on a loaded machine is large: read the orders of magnitude.

    python bench/jitter.py [--T 5] [--jitter 0 0.01 0.05 0.1] [--out results/real_robot/jitter.md]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
DT = 0.01


def ten_ms_config(folder: Path) -> Path:
    text = (REPO / "config" / "paper_scenario.yaml").read_text()
    text = text.replace("dt: 0.001 ", "dt: 0.01  ").replace("dt: 0.001\n", "dt: 0.01\n")
    path = folder / "scenario_10ms.yaml"
    path.write_text(text.replace("dx: 0.001", "dx: 0.01"))
    return path


def variant_args(variant: str, jitter: float, margin: float) -> tuple[list[str], float]:
    """delay-comp run options of a variant at a jitter; the buffer B (0 without)."""
    params: list[str] = ["predictor_node:odom_timeout:=5.0"]
    buffer = 0.0
    if variant == "a":
        params += [f"simulator_node:link_jitter:={jitter!r}"]
    elif variant == "b":
        params += [
            "simulator_node:use_stamped_cmd:=true",
            "predictor_node:use_stamped_cmd:=true",
            f"simulator_node:link_jitter:={jitter!r}",
        ]
    else:
        buffer = round(math.ceil((jitter + margin) / DT - 1e-9) * DT, 9)
        params += [f"command_buffer_node:link_jitter:={jitter!r}"]
    args: list[str] = []
    for item in params:
        args += ["--param", item]
    if buffer:
        args += ["--buffer", repr(buffer)]
    return args, buffer


def run_once(
    config: Path,
    folder: Path,
    variant: str,
    jitter: float,
    T: float,  # noqa: N803
    margin: float,
) -> dict[str, Any]:
    out = folder / f"{variant}_{jitter:g}.json"
    extra, buffer = variant_args(variant, jitter, margin)
    cmd = [sys.executable, "-m", "delay_comp_ros.cli", "run", "--config", str(config)]
    cmd += ["--mode", "realtime", "--T", str(T), "--json", str(out)]
    cmd += ["--bag-dir", str(folder / "bags"), *extra]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300 + 5 * T)
    if proc.returncode != 0:
        return {"failed": proc.stderr[-500:] or proc.stdout[-500:], "buffer": buffer}
    result: dict[str, Any] = json.loads(out.read_text())
    result["buffer"] = buffer
    return result


def row(variant: str, jitter: float, r: dict[str, Any]) -> str:
    label = {
        "a": "(a) plain Twist",
        "b": "(b) stamped, stamp queue",
        "c": f"(c) buffer B = {r['buffer'] * 1e3:.0f} ms",
    }[variant]
    if "failed" in r:
        return f"| {jitter * 1e3:.0f} | {label} | failed: {r['failed'].splitlines()[-1:]} |||||"
    errs = r.get("max_prediction_error") or [None, None]
    e = " / ".join("n/a" if x is None else f"{x:.2e}" for x in errs)
    c = r.get("simulator_counters", {})
    b = r.get("buffer_counters", {})
    too_late = c.get("too_late", b.get("too_late", "-"))
    return (
        f"| {jitter * 1e3:.0f} | {label} | {e} | {r.get('l2', float('nan')):.6f} | "
        f"{c.get('late', 0)} / {r.get('steps', 0)} | {too_late} | {r.get('final_norm', 0):.3e} |"
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--T", type=float, default=5.0, help="episode length, s (default 5)")
    parser.add_argument("--jitter", type=float, nargs="+", default=[0.0, 0.01, 0.05, 0.1])
    parser.add_argument("--variants", default="abc")
    parser.add_argument("--margin", type=float, default=0.1, help="B - jitter, s (0.1)")
    parser.add_argument("--out", type=Path, help="also write the table to this file")
    args = parser.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="jitter_bench_"))
    config = ten_ms_config(folder)
    lines = [
        f"# Link jitter, paper scenario, realtime, dt = 10 ms, T = {args.T:g} s",
        "",
        "| jitter (ms) | variant | max realised error e_1 / e_2 | trajectory L2 | late ticks | "
        "too-late commands | final abs(X) |",
        "|---|---|---|---|---|---|---|",
    ]
    print("\n".join(lines), flush=True)
    for jitter in args.jitter:
        for variant in args.variants:
            line = row(
                variant, jitter, run_once(config, folder, variant, jitter, args.T, args.margin)
            )
            lines.append(line)
            print(line, flush=True)
    from delay_comp_ros.core.metrics import trajectory_l2
    from delay_comp_ros.core.scenario import Scenario
    from delay_comp_ros.core.simulate import simulate

    offline = trajectory_l2(simulate(Scenario(dt=DT, T=args.T)).x, DT)
    buffered = []
    if "c" in args.variants:  # (c) closes the loop with the delays raised by B
        for jitter in args.jitter:
            _, b = variant_args("c", jitter, args.margin)
            sc = Scenario(dt=DT, T=args.T, delays=(round(0.25 + b, 9), round(0.6 + b, 9)))
            buffered.append(f"B = {b * 1e3:.0f} ms: {trajectory_l2(simulate(sc).x, DT):.6f}")
    load = os.getloadavg()
    tail = (
        f"\nLoad average at the end: {load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f} (1 / 5 / 15 "
        f"min) on {os.cpu_count()} cores. The offline loop of the same scenario: L2 "
        f"{offline:.6f}"
        + (f"; with the delays raised by B as in (c): {', '.join(buffered)}." if buffered else ".")
    )
    lines.append(tail)
    print(tail)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
