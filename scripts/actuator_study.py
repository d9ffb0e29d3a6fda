"""The actuator study: how the lag and gain are treated (results/actuators: table, plot)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from delay_comp_ros.cli.provenance import command_line
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.studies import actuators


def main(out: Path) -> int:
    """Every model of actuators.MODELS on the figure-eight; the first one's plot."""
    out.mkdir(parents=True, exist_ok=True)
    scenario = Scenario(dt=0.01, T=30.0, reference="figure8", x0=(0.0, 0.0, 0.785))
    table = {}
    for i, (name, model) in enumerate(actuators.MODELS.items()):
        results = actuators.runs(scenario, model)
        table[name] = actuators.figures(scenario, results)
        if i == 0:
            title = f"actuators: {name} ({model['inputs']}); delays 0.25 / 0.6 s, dt 10 ms"
            actuators.plot(scenario, results, out / "figure8_gain_lag.png", title)
        print(
            name,
            [(r["row"], round(r["rms_position_error_after_first_lap"], 4)) for r in table[name]],
        )
    meta = {"command": command_line(sys.argv[1:]), "scenario": scenario.to_dict()}
    (out / "results.json").write_text(
        json.dumps({"meta": meta, "models": actuators.MODELS, "rows": table}, indent=2, default=str)
        + "\n"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1] if len(sys.argv) > 1 else "results/actuators")))
