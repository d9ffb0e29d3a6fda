"""The goal table of results/physics/approach: python scripts/approach_table.py FOLDER.

FOLDER holds one ``delay-comp physics --out`` folder per goal (``goal_*``, predictors exact and
none, with the identified robot model) and, where made, ``goal_*_unit`` (the unit-gain model).
The last column: both models' own max e_2 on the run the identified model drove (``same_run``).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

GOALS = ("goal_2_1_0", "goal_1_m1_1p57", "goal_1p5_0p5_m0p8", "goal_m1_1_3p14")
HEADER = (
    "| goal from (0, 0, 0) | exact, identified model: final / heading / settled | "
    "exact, unit-gain model | none | delay-free | max e_2: identified / unit-gain (ratio) | "
    "models' own max e_2 on the identified model's run: identified / unit-gain (ratio) |"
)


def results(folder: Path) -> dict[str, Any]:
    data: dict[str, Any] = json.loads((folder / "results.json").read_text())
    return data


def cell(folder: Path, predictor: str) -> tuple[str, float]:
    """'final mm / heading deg / settled s' of one row, and its max e_2 (nan: delay-free)."""
    row = next(r for r in results(folder)["rows"] if r["predictor"] == predictor)
    track, settled = row["tracking"], row["tracking"]["settled_s"]
    when = "—" if settled is None else f"{settled:.2f} s"
    text = (
        f"{1000 * track['final_position_error']:.1f} mm / "
        f"{track['final_heading_error_deg']:.2f} deg / {when}"
    )
    return text, float(row["max_error"][1]) if predictor != "delay_free" else float("nan")


def main() -> int:
    root = Path(sys.argv[1])
    print(HEADER)
    print("|---|---|---|---|---|---|---|")
    for goal in GOALS:
        folder = root / goal
        if not (folder / "results.json").exists():
            continue
        identified, e_identified = cell(folder, "exact")
        unit_folder = root / f"{goal}_unit"
        unit, ratio = "—", f"{e_identified:.3f}"
        if (unit_folder / "results.json").exists():
            unit, e_unit = cell(unit_folder, "exact")
            ratio = f"{e_identified:.3f} / {e_unit:.3f} ({e_identified / e_unit:.2f})"
        pose = ", ".join(f"{v:g}" for v in results(folder)["scenario"]["goal"])
        none, free = cell(folder, "none")[0], cell(folder, "delay_free")[0]
        row = next(r for r in results(folder)["rows"] if r["predictor"] == "exact")
        same = row.get("same_run") or {}
        own = "—"
        if same:
            a, b = same["robot model"]["max_error"][1], same["unit-gain unicycle"]["max_error"][1]
            own = f"{a:.3f} / {b:.3f} ({a / b:.2f})"
        print(f"| ({pose}) | {identified} | {unit} | {none} | {free} | {ratio} | {own} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
