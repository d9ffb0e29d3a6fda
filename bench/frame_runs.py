"""Goals and the figure-eight under a (supervised) predictor: errors, hand-overs, fallback share.

    .venv/bin/python bench/frame_runs.py goals --predictor fno_frame
    .venv/bin/python bench/frame_runs.py figure8 --predictor fno_frame

Goals: the 10 seeded start/goal pairs of test/test_goals.py (goal up to 3 m away, any heading),
15 s. Figure-eight: size 1 m, 0.5 m/s from (0, 0, pi/4), one lap + 4 s. The paper's delays, dt
1 ms by default. A non-exact predictor is supervised with the exact one as fallback (the node's
defaults); the table gives its hand-overs and the share of steps the fallback was in charge.
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import numpy as np

from delay_comp_ros.core import references as refs
from delay_comp_ros.core.delays import CommandHistory
from delay_comp_ros.core.registry import make_predictor
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import build, simulate
from delay_comp_ros.core.supervisor import SupervisedPredictor


class Counted(SupervisedPredictor):
    """A supervised predictor that counts the steps its fallback was in charge."""

    fallback_steps = 0

    def control(self, x: Any, k: int, history: CommandHistory) -> Any:
        out = super().control(x, k, history)
        self.fallback_steps += int(self.using_fallback)
        return out


def run(scenario: Scenario) -> tuple[Any, Counted | None, float]:
    system, controller, delays, predictor = build(scenario)
    sup = None
    if scenario.predictor != "exact":
        sup = Counted(predictor, make_predictor("exact", system, controller, delays))
        predictor = sup
    start = time.perf_counter()
    res = simulate(scenario, predictor=predictor)
    return res, sup, time.perf_counter() - start


def handovers(sup: Counted | None, steps: int) -> dict[str, Any]:
    if sup is None:
        return {"handovers": 0, "fallback_share": 0.0, "events": []}
    events = [e.text() for e in sup.events]
    to_fb = sum(e.to == "fallback" for e in sup.events)
    return {"handovers": to_fb, "fallback_share": sup.fallback_steps / steps, "events": events}


def _opts(args: argparse.Namespace) -> dict[str, Any]:
    """model_paths: the given checkpoints (comma list), else the predictor's own."""
    return {"model_paths": args.model_paths.split(",")} if args.model_paths else {}


def goals(args: argparse.Namespace) -> list[dict[str, Any]]:
    rows = []
    for j, (x0, g) in enumerate(refs.goal_pairs()):
        sc = Scenario(
            goal=g, x0=tuple(x0), T=15.0, dt=args.dt, predictor=args.predictor, options=_opts(args)
        )
        res, sup, wall = run(sc)
        pos = np.hypot(res.x[:, 0] - g[0], res.x[:, 1] - g[1])
        head = np.degrees(np.abs((res.x[:, 2] - g[2] + np.pi) % (2 * np.pi) - np.pi))
        ok = (pos < 0.01) & (head < 1.0)
        bad = np.nonzero(~ok)[0]
        within = float(res.t[bad[-1] + 1]) if bad.size and bad[-1] + 1 < ok.size else None
        errs = res.prediction_errors()
        row = {
            "pair": j,
            "distance_m": float(np.hypot(g[0] - x0[0], g[1] - x0[1])),
            "final_pos_cm": float(pos[-1] * 100),
            "final_head_deg": float(head[-1]),
            "within_1cm_1deg_from_s": within if bad.size else 0.0,
            "max_pred_error": [float(e.max()) for e in errs],
            "wall_s": wall,
            **handovers(sup, res.u.shape[0]),
        }
        rows.append(row)
        print(
            f"pair {j}: {row['distance_m']:.2f} m  final {row['final_pos_cm']:.3f} cm "
            f"{row['final_head_deg']:.2e} deg  within from {row['within_1cm_1deg_from_s']} s  "
            f"hand-overs {row['handovers']}  fallback {100 * row['fallback_share']:.1f} %  "
            f"max e {[round(e, 4) for e in row['max_pred_error']]}  ({wall:.0f} s)",
            flush=True,
        )
        for e in row["events"]:
            print("    " + e, flush=True)
    return rows


def figure8(args: argparse.Namespace) -> list[dict[str, Any]]:
    ref = refs.figure_eight(1.0, 0.5)
    lap = refs.lap_time(ref)
    sc = Scenario(
        reference="figure8,1,0.5",
        x0=(0.0, 0.0, float(np.pi / 4)),
        T=round((lap + 4.0) / args.dt) * args.dt,
        dt=args.dt,
        predictor=args.predictor,
        options=_opts(args),
    )
    res, sup, wall = run(sc)
    r = ref.at(res.t)
    err = np.hypot(res.x[:, 0] - r[:, 0], res.x[:, 1] - r[:, 1])
    errs = res.prediction_errors()
    row = {
        "rms_after_first_lap_m": float(np.sqrt(np.mean(err[res.t >= lap] ** 2))),
        "max_after_first_lap_m": float(err[res.t >= lap].max()),
        "final_m": float(err[-1]),
        "max_pred_error": [float(e.max()) for e in errs],
        "mean_pred_error": [float(e.mean()) for e in errs],
        "wall_s": wall,
        **handovers(sup, res.u.shape[0]),
    }
    print(json.dumps(row, indent=1), flush=True)
    return [row]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("what", choices=("goals", "figure8"))
    p.add_argument("--predictor", default="fno_frame")
    p.add_argument("--dt", type=float, default=0.001)
    p.add_argument("--json", default=None, help="also write the rows here")
    p.add_argument(
        "--model-paths",
        default="",
        help="checkpoints, one per P_i, comma list (e.g. the shipped fno_p1.pt,fno_p2.pt)",
    )
    args = p.parse_args()
    rows = goals(args) if args.what == "goals" else figure8(args)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump({"predictor": args.predictor, "dt": args.dt, "rows": rows}, f, indent=1)


if __name__ == "__main__":
    main()
