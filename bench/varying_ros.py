"""A realtime run over ROS behind a delay schedule against the offline study's ``estimated``
(studies/varying.py): the figures of a row of results/varying/ros_realtime.md.

Run the stack first (one episode; the schedule's YAML from results/varying), e.g. the ramp:

    delay-comp run --mode realtime --T 40 --reference figure8 --bag-dir /tmp/vrt/bags \\
      --bag-name ramp_realtime --json /tmp/vrt/ramp.json --keep-logs \\
      --param=simulator_node:dt:=0.01 --param=predictor_node:dt:=0.01 \\
      --param=simulator_node:delay_schedule:=results/varying/schedule_ramp.yaml \\
      --param=simulator_node:use_stamped_cmd:=true --param=predictor_node:use_stamped_cmd:=true \\
      --param=predictor_node:estimate_delays:=true
    python bench/varying_ros.py --schedule ramp --bag /tmp/vrt/bags/ramp_realtime \\
      --summary /tmp/vrt/ramp.json [--json OUT]

Prints the figures (JSON) and the table's row: the simulator's counters (commands received,
missed and late ticks, commands too late, dropped), the largest difference of the commands sent
from the offline run's (by the step that computed them), the RMS position error after lap 1
from the bag's odometry and the offline run's, the node's own e_2 (``predictor/status``) below
1e-3 from (s after the new delays hold) and its largest after t = 30 s, the predictor's compute
per step (mean, median, 99th percentile, max; steps over dt), the round trip and the retargets
(the node's last ``/diagnostics``, and offline).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from delay_comp_ros.core.references import tracking_summary
from delay_comp_ros.recording.messages import read_bag_topics
from delay_comp_ros.recording.run import read_run
from delay_comp_ros.studies import varying


def node_retargets(bag: Path) -> int | None:
    """The predictor's retarget count in the bag's last ``/diagnostics`` that has it."""
    count = None
    for msg in read_bag_topics(bag, ["diagnostics"])["diagnostics"]:
        for status in msg.status:
            values = {v.key: v.value for v in status.values}
            if "retargets" in values:
                count = int(values["retargets"])
    return count


def compare(
    schedule: str, bag: Path, summary: dict[str, Any], dt: float = 0.01, duration: float = 40.0
) -> dict[str, Any]:
    """The figures of the run in ``bag`` (``summary``: ``delay-comp run --json``) against the
    offline ``estimated`` on the same schedule."""
    result, recorder, scen = varying.run_method(schedule, "estimated", dt, duration, {})
    offline = varying.analyse(schedule, "estimated", result, recorder, scen)
    ref = scen.make_reference()
    assert ref is not None
    run = read_run(bag, require=("odom", "cmd", "status"))
    k = np.rint(run.cmd.t / dt).astype(np.int64)
    ok = (k >= 0) & (k < result.u.shape[0])
    labels = run.status_labels
    st, ts = run.status.values, run.status.t
    e2 = st[:, labels.index("e_2")]
    compute = st[:, labels.index("compute_ms")]
    compute = compute[np.isfinite(compute)]
    new = varying.SCHEDULES[schedule][2]
    counters = summary.get("simulator_counters", {})
    track = tracking_summary(ref, run.odom.t, run.odom.values)
    return {
        "schedule": schedule,
        "steps": summary.get("steps"),
        "wall_s": summary.get("wall_s"),
        "commands_received": counters.get("commands"),
        "missed_ticks": counters.get("missed_ticks"),
        "late": counters.get("late"),
        "too_late": counters.get("too_late"),
        "dropped": counters.get("dropped"),
        "dropped_offline": offline.figures["dropped_commands"],
        "commands_compared": int(ok.sum()),
        "max_command_difference": float(np.abs(run.cmd.values[ok] - result.u[k[ok]]).max()),
        "rms_after_lap_1_ros": track.get("rms_position_error_after_first_lap"),
        "rms_after_lap_1_offline": offline.figures["rms_position_error_after_first_lap"],
        "node_e2_below_1e-3_s": varying.settle_time(ts, np.nan_to_num(e2, nan=1.0) < 1e-3, new),
        "node_e2_max_after_30s": float(np.nanmax(e2[ts >= 30.0])),
        "compute_ms_mean": float(compute.mean()),
        "compute_ms_median": float(np.median(compute)),
        "compute_ms_p99": float(np.percentile(compute, 99)),
        "compute_ms_max": float(compute.max()),
        "compute_steps_over_dt": int((compute > dt * 1e3).sum()),
        "round_trip_ms_mean": summary.get("round_trip_ms_mean"),
        "round_trip_ms_max": summary.get("round_trip_ms_max"),
        "retargets_ros": node_retargets(bag),
        "retargets_offline": offline.figures.get("retargets"),
    }


def row_markdown(f: dict[str, Any]) -> str:
    """One row of the ROS table."""
    recovery = f["node_e2_below_1e-3_s"]
    return (
        f"| {f['schedule']} | {f['steps']}, {f['commands_received']} | {f['missed_ticks']}, "
        f"{f['late']} | {f['too_late']} | {f['dropped']} ({f['dropped_offline']}) | "
        f"{f['max_command_difference']:.2g} | {f['rms_after_lap_1_ros']:.5g} "
        f"({f['rms_after_lap_1_offline']:.5g}) | "
        f"{'never' if recovery is None else f'{recovery:.3g}'} | "
        f"{f['node_e2_max_after_30s']:.2g} | {f['compute_ms_mean']:.2f} / "
        f"{f['compute_ms_median']:.2f} / {f['compute_ms_p99']:.2f} / {f['compute_ms_max']:.1f} "
        f"({f['compute_steps_over_dt']}) | {f['round_trip_ms_mean']:.2f} / "
        f"{f['round_trip_ms_max']:.1f} | {f['retargets_ros']} ({f['retargets_offline']}) |"
    )


def main() -> None:
    """Compare one run and print its figures and row."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    p.add_argument("--schedule", choices=tuple(varying.SCHEDULES), required=True)
    p.add_argument("--bag", type=Path, required=True, help="the run's bag folder")
    p.add_argument("--summary", type=Path, required=True, help="delay-comp run --json's file")
    p.add_argument("--dt", type=float, default=0.01)
    p.add_argument("--T", type=float, default=40.0)
    p.add_argument("--json", type=Path, default=None, help="write the figures here too")
    args = p.parse_args()
    summary = json.loads(args.summary.read_text())
    figures = compare(args.schedule, args.bag, summary, args.dt, args.T)
    text = json.dumps(figures, indent=2)
    if args.json is not None:
        args.json.write_text(text + "\n")
    print(text)
    print(row_markdown(figures))


if __name__ == "__main__":
    main()
