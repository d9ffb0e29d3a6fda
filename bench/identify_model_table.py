"""Accuracy of `delay-comp identify --robot-model-out` on the kinematic plant with known actuators.

For each set of dead times and actuators (several off the 10 ms grid) `delay-comp excite` drives
the plant open loop for 20 s (seeded steps and chirps, |omega| <= 1.5 rad/s, |v| <= 0.5 m/s) and
writes a bag, once with the odometry's twist and once with the pose only; `delay-comp identify
BAG --robot-model-out` fits each input's model. The goal per input: dead time within 2 ms, gain
within 2 %, tau within 10 % (where the truth has a lag), each limit of the truth found within 3 %
and none where the truth has none.

Prints the commands and the Markdown table and writes results/identify/models.md and
models.json.

    .venv/bin/python bench/identify_model_table.py [--T 20] [--noise 0] [--out results/identify]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml
from tqdm import tqdm

from delay_comp_ros.cli import main

#: name: (dead times omega, v in s; per input its actuator entry)
SETS: dict[str, tuple[tuple[float, float], list[dict[str, float]]]] = {
    "gain and lag": ((0.137, 0.514), [{"gain": 0.8, "tau": 0.05}, {"gain": 1.2, "tau": 0.3}]),
    "all stages": (
        (0.05, 0.2),
        [
            {"gain": 1.0, "tau": 0.1, "max_rate": 6.0, "max_value": 1.2},
            {"gain": 1.1, "tau": 0.2, "max_rate": 1.5, "max_value": 0.4},
        ],
    ),
    "rate limit; lag and saturation": (
        (0.2037, 0.2037),
        [{"gain": 1.2, "max_rate": 4.0}, {"gain": 0.9, "tau": 0.15, "max_value": 0.35}],
    ),
    "dead times only": ((0.137, 0.514), [{}, {}]),
    "lag, 0.5 ms off the grid": (
        (0.2505, 0.6005),
        [{"gain": 0.9, "tau": 0.08}, {"gain": 1.1, "tau": 0.15}],
    ),
    "lag and rate limit": (
        (0.333, 0.333),
        [{"tau": 0.05, "max_rate": 3.0}, {"tau": 0.1, "max_rate": 1.0}],
    ),
    "all stages off the grid": (
        (0.0537, 0.2071),
        [
            {"gain": 1.0, "tau": 0.1, "max_rate": 6.0, "max_value": 1.2},
            {"gain": 1.1, "tau": 0.2, "max_rate": 1.5, "max_value": 0.4},
        ],
    ),
}
LIMITS = ("max_rate", "max_value")
#: the goal: dead time (s), gain and tau (relative), a limit found (relative)
GOAL = {"delay": 0.002, "gain": 0.02, "tau": 0.10, "limit": 0.03}


def _run(argv: list[str]) -> str:
    """``delay-comp`` in this process; its standard output."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(argv)
    if code != 0:
        raise SystemExit(f"delay-comp {' '.join(argv)}: exit code {code}")
    return out.getvalue()


def _errors(model: dict[str, Any], delay: float, truth: dict[str, float]) -> dict[str, Any]:
    """One input's errors against the truth, and whether they meet the goal."""
    value = {k: model[k]["value"] for k in ("delay", "gain", "tau", *LIMITS) if k in model}
    out: dict[str, Any] = {
        "delay_ms": 1e3 * (value["delay"] - delay),
        "gain_pct": 100.0 * (value["gain"] / truth.get("gain", 1.0) - 1.0),
        "tau": value.get("tau", 0.0),
        "limits": {k: value.get(k) for k in LIMITS},
        "notes": model["not_identified"],
    }
    ok = abs(out["delay_ms"]) <= 1e3 * GOAL["delay"] and abs(out["gain_pct"]) <= 100 * GOAL["gain"]
    if truth.get("tau"):
        out["tau_pct"] = 100.0 * (out["tau"] / truth["tau"] - 1.0)
        ok = ok and abs(out["tau_pct"]) <= 100 * GOAL["tau"]
    else:
        ok = ok and "tau" not in value
    for key in LIMITS:
        found = value.get(key)
        if key in truth:
            ok = ok and found is not None and abs(found / truth[key] - 1.0) <= GOAL["limit"]
        else:
            ok = ok and found is None
    out["ok"] = bool(ok)
    return out


def _case(
    work: Path, name: str, source: str, duration: float, noise: float, seed: int
) -> dict[str, Any]:
    delays, inputs = SETS[name]
    folder = work / f"{len(list(work.iterdir()))}"
    folder.mkdir()
    actuators = folder / "actuators.yaml"
    actuators.write_text(yaml.safe_dump({"inputs": inputs}))
    bag = folder / "bag"
    excite = ["excite", "--out", str(bag), "--T", f"{duration:g}", "--seed", str(seed)]
    excite += ["--max-omega", "1.5", "--max-v", "0.5", "--delays", f"{delays[0]},{delays[1]}"]
    excite += ["--actuators", str(actuators), "--quiet"]
    excite += ["--noise", f"{noise:g}"] if noise else []
    excite += ["--pose-only"] if source == "pose" else []
    _run(excite)
    figures = folder / "identify.json"
    identify = ["identify", str(bag), "--robot-model-out", str(folder / "model.yaml")]
    identify += ["--json", str(figures)]
    start = time.perf_counter()
    _run(identify)
    seconds = time.perf_counter() - start
    models = json.loads(figures.read_text())["models"]
    errors = [_errors(m, d, t) for m, d, t in zip(models, delays, inputs, strict=True)]
    return {
        "set": name,
        "source": source,
        "delays": list(delays),
        "inputs": inputs,
        "commands": [[a.replace(str(work), "$WORK") for a in c] for c in (excite, identify)],
        "inputs_found": errors,
        "ok": all(e["ok"] for e in errors),
        "identify_s": seconds,
    }


def _truth(delays: tuple[float, float], inputs: list[dict[str, float]]) -> str:
    parts = []
    for d, entry in zip(delays, inputs, strict=True):
        stages = ", ".join(f"{k} {v:g}" for k, v in entry.items()) or "none"
        parts.append(f"{d:g} s; {stages}")
    return " / ".join(parts)


def _limits(row: dict[str, Any]) -> str:
    cells = []
    for found, truth in zip(row["inputs_found"], row["inputs"], strict=True):
        shown = [f"{k} {found['limits'][k]:.4g}" for k in LIMITS if found["limits"][k]]
        missing = [k for k in LIMITS if k in truth and not found["limits"][k]]
        cells.append(", ".join(shown + [f"{k} missing" for k in missing]) or "none")
    return " / ".join(cells)


def _tau(row: dict[str, Any]) -> str:
    cells = []
    for found in row["inputs_found"]:
        if "tau_pct" in found:
            cells.append(_signed(found["tau_pct"], 2))
        else:  # the truth has none
            cells.append(f"{1e3 * found['tau']:.2g} ms found" if found["tau"] else "none")
    return " / ".join(cells)


def _signed(value: float, digits: int) -> str:
    """value with its sign, zero shown without one at this precision."""
    text = f"{value:+.{digits}f}"
    return text[1:] if float(text) == 0.0 else text


def table(rows: list[dict[str, Any]]) -> str:
    """The Markdown table of the rows."""
    lines = [
        "| set: omega / v (dead time; actuator) | from | dead time error, ms | gain error, % "
        "| tau error, % | limits found | goal |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        found = row["inputs_found"]
        delay = " / ".join(_signed(f["delay_ms"], 3) for f in found)
        gain = " / ".join(_signed(f["gain_pct"], 3) for f in found)
        lines.append(
            f"| {row['set']}: {_truth(row['delays'], row['inputs'])} | {row['source']} | {delay} "
            f"| {gain} | {_tau(row)} | {_limits(row)} | {'met' if row['ok'] else 'NOT met'} |"
        )
    return "\n".join(lines) + "\n"


def main_table() -> int:
    """Run every set from the twist and from the pose; print and write the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--T", type=float, default=20.0, help="excitation, s (20)")
    parser.add_argument("--noise", type=float, default=0.0, help="plant disturbance (0)")
    parser.add_argument("--seed", type=int, default=1, help="excitation seed (1)")
    parser.add_argument("--out", type=Path, default=Path("results/identify"))
    args = parser.parse_args()
    rows = []
    cases = [(name, source) for name in SETS for source in ("twist", "pose")]
    with tempfile.TemporaryDirectory() as tmp:
        for name, source in tqdm(cases, desc="identify", unit="case"):
            rows.append(_case(Path(tmp), name, source, args.T, args.noise, args.seed))
    text = table(rows)
    example = rows[0]["commands"]
    print("delay-comp " + " ".join(example[0]) + "\ndelay-comp " + " ".join(example[1]))
    print(text)
    suffix = f"_noise{args.noise:g}" if args.noise else ""
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / f"models{suffix}.md").write_text(text)
    (args.out / f"models{suffix}.json").write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main_table())
