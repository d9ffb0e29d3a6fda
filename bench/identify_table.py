"""Accuracy of `delay-comp identify` over delay pairs recorded from the simulator.

For each pair (D_1, D_2) the paper's closed loop (unicycle, Pomet, exact predictor, dt = 1 ms,
from (1, 1, 1)) is run offline and written as a bag with the stack's topics
(recording/synthetic.py; the prediction topics left out), then identified from the bag:

* (a) odometry at 1 kHz with its twist filled, no noise: the exact step is required;
* (b) odometry at 50 Hz, pose only (twist zeroed), the SPEC disturbance (0.2) on: within 2 dt;
* (c) a first-order lag of 50 ms on both plant inputs, twist filled, ``--lag``: dead time within
  2 dt and the lag within 20 %;
* (d) the paper pair of (a) in SQLite 3 storage: the same result as MCAP.

Prints the Markdown table and writes results/identify/table.md and table.json.

    .venv/bin/python bench/identify_table.py [--T 10] [--out results/identify]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path
from typing import Any

from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import simulate
from delay_comp_ros.recording.identify import identify
from delay_comp_ros.recording.identify_report import Identification
from delay_comp_ros.recording.run import read_run
from delay_comp_ros.recording.synthetic import simulate_lagged, write_simulation_bag

PAIRS = (
    (0.25, 0.6),
    (0.05, 0.15),
    (0.1, 0.3),
    (0.12, 0.2),
    (0.15, 0.45),
    (0.2, 0.5),
    (0.2, 0.2),
    (0.3, 0.8),
    (0.35, 0.9),
    (0.4, 0.7),
    (0.08, 0.95),
    (0.5, 1.0),
)
DT = 0.001
LAG = 0.05
NOISE = 0.2
SKIP = ("/prediction_1", "/prediction_2")


def _identify(bag: Path, **options: Any) -> tuple[Identification, float]:
    start = time.perf_counter()
    result = identify(read_run(bag), **options)
    return result, time.perf_counter() - start


def _row(case: str, pair: tuple[float, float], res: Identification, secs: float) -> dict[str, Any]:
    est = res.inputs
    d_err = [abs(e.delay_fine - d) / DT for e, d in zip(est, pair, strict=True)]
    step_ok = [e.steps == round(d / DT) for e, d in zip(est, pair, strict=True)]
    lag_err = [abs(e.lag - LAG) / LAG for e in est]
    if case in ("a", "d"):
        ok = all(step_ok)
    elif case == "b":
        ok = all(v <= 2.0 for v in d_err)
    else:
        ok = all(v <= 2.0 for v in d_err) and all(v <= 0.2 for v in lag_err)
    return {
        "case": case,
        "D": list(pair),
        "steps": [e.steps for e in est],
        "delay_fine": [e.delay_fine for e in est],
        "error_dt": d_err,
        "lag": [e.lag for e in est],
        "lag_error": lag_err if case == "c" else None,
        "fit": [e.fit for e in est],
        "std": [e.std for e in est],
        "source": [e.source for e in est],
        "reasons": res.reasons,
        "seconds": secs,
        "pass": ok and not res.reasons,
    }


def run_table(t_end: float, work: Path, cases: str = "abcd") -> list[dict[str, Any]]:
    rows = []
    for j, pair in enumerate(PAIRS):
        before = len(rows)
        if "a" in cases or ("d" in cases and j == 0):
            clean = simulate(Scenario(delays=pair, dt=DT, T=t_end))
        if "a" in cases:
            bag = write_simulation_bag(work / f"a{j}", clean, skip=SKIP)
            rows.append(_row("a", pair, *_identify(bag)))
        if "d" in cases and j == 0:
            db3 = write_simulation_bag(work / f"d{j}", clean, skip=SKIP, storage="sqlite3")
            rows.append(_row("d", pair, *_identify(db3)))
        if "b" in cases:
            noisy = simulate(Scenario(delays=pair, dt=DT, T=t_end, noise=NOISE, seed=j))
            bag = write_simulation_bag(
                work / f"b{j}", noisy, skip=SKIP, odom_every=20, twist=False, stamped_cmd=True
            )
            rows.append(_row("b", pair, *_identify(bag)))
        if "c" in cases:
            lagged = simulate_lagged(Scenario(delays=pair, dt=DT, T=t_end), (LAG, LAG))
            bag = write_simulation_bag(work / f"c{j}", lagged, skip=SKIP)
            rows.append(_row("c", pair, *_identify(bag, lag=True)))
        for r in rows[before:]:
            print(_line(r), flush=True)
    return rows


CASES = {
    "a": "1 kHz twist, no noise (exact step)",
    "b": "50 Hz pose only, disturbance 0.2 (within 2 dt)",
    "c": "50 ms lag, twist, --lag (2 dt, lag 20 %)",
    "d": "SQLite 3 storage, as (a)",
}


def _line(r: dict[str, Any]) -> str:
    f = "{:.4f}".format
    lag = " / ".join(f"{v * 1e3:.2f}" for v in r["lag"]) if r["case"] == "c" else "-"
    return (
        f"| {r['case']} | {r['D'][0]:g}, {r['D'][1]:g} | {r['steps'][0]}, {r['steps'][1]} | "
        f"{f(r['delay_fine'][0])}, {f(r['delay_fine'][1])} | "
        f"{r['error_dt'][0]:.2f}, {r['error_dt'][1]:.2f} | {lag} | "
        f"{r['fit'][0]:.5f}, {r['fit'][1]:.5f} | {r['std'][0] * 1e3:.2g}, "
        f"{r['std'][1] * 1e3:.2g} | {r['seconds']:.1f} | {'yes' if r['pass'] else 'NO'} |"
    )


HEADER = (
    "| case | D_1, D_2 (s) | steps found | dead time (s) | error (dt) | lag (ms) | fit R^2 | "
    "std (ms) | identify (s) | pass |\n|---|---|---|---|---|---|---|---|---|---|"
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--T", type=float, default=10.0, help="seconds per recording")
    parser.add_argument("--out", type=Path, default=Path("results/identify"))
    parser.add_argument(
        "--cases",
        default="abcd",
        help="cases to run (default abcd); the rows of the others are kept from the "
        "existing table.json",
    )
    args = parser.parse_args()
    print(HEADER, flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        rows = run_table(args.T, Path(tmp), args.cases)
    old = args.out / "table.json"
    if args.cases != "abcd" and old.is_file():
        rows += [r for r in json.loads(old.read_text()) if r["case"] not in args.cases]
    rows.sort(key=lambda r: ("adbc".index(r["case"]), PAIRS.index(tuple(r["D"]))))
    passed = sum(r["pass"] for r in rows)
    legend = "\n".join(f"* ({k}) {v}" for k, v in CASES.items())
    text = (
        f"# Identification accuracy\n\n`.venv/bin/python bench/identify_table.py --T {args.T:g}`"
        f": the paper's closed loop at each delay pair (dt = 1 ms, T = {args.T:g} s), written "
        "as a bag and identified from it.\n\n"
        + (
            f"The rows of case(s) {args.cases} were rerun with `--cases {args.cases}`.\n\n"
            if args.cases != "abcd"
            else ""
        )
        + f"{legend}\n\nerror: |identified - true| dead time in steps of dt; std: bootstrap "
        "over 20 segments. identify: wall seconds to read the bag and identify (a shared, busy "
        "2-core machine).\n\n"
        f"{HEADER}\n" + "\n".join(_line(r) for r in rows) + f"\n\n{passed} of {len(rows)} pass.\n"
    )
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "table.md").write_text(text)
    (args.out / "table.json").write_text(json.dumps(rows, indent=2) + "\n")
    print(f"{passed} of {len(rows)} pass; {args.out / 'table.md'}")


if __name__ == "__main__":
    main()
