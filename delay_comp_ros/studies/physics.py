"""What model mismatch costs: the predictors on the kinematic plant and on a physics robot."""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from delay_comp_ros.core.metrics import trajectory_l2
from delay_comp_ros.core.references import tracking_summary
from delay_comp_ros.core.registry import make_system
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import SimResult, build, simulate, simulate_delay_free
from delay_comp_ros.core.supervisor import SupervisedPredictor, SupervisorConfig
from delay_comp_ros.core.types import FloatArray
from delay_comp_ros.physics.plant import PhysicsOptions, PhysicsPlant
from delay_comp_ros.physics.plants import make_plant, plant_factory
from delay_comp_ros.recording.plots import plot_errors

#: the rows of the table (``delay_free``: the loop without delays, u = kappa(X(t), t))
PREDICTORS = ("exact", "fno", "equalized", "none")
DELAY_FREE = "delay_free"
PLANTS = ("kinematic", "husky")


@dataclass
class Row:
    """One closed loop: trajectory L2, final |X|, realised e_i (max, mean), wall time."""

    plant: str
    predictor: str
    l2: float
    final_norm: float
    max_error: list[float] = field(default_factory=list)
    mean_error: list[float] = field(default_factory=list)
    wall_s: float = 0.0
    tracking: dict[str, Any] = field(default_factory=dict)  # goal or reference figures


@dataclass
class Loop:
    """A row with its time series: t (N+1,), x (N+1, n), e_i over (t target, value)."""

    row: Row
    t: FloatArray
    x: FloatArray
    errors: list[tuple[FloatArray, FloatArray]]


def realised(result: SimResult) -> list[tuple[FloatArray, FloatArray]]:
    """e_i(t) = |P_i(t - D_i) - X(t)| at the times t it is measured."""
    out = []
    for d, e in zip(result.delays.steps, result.prediction_errors(), strict=True):
        out.append((result.t[d : d + e.size], e))
    return out


def closed_loop(
    scenario: Scenario, plant: str, options: PhysicsOptions | None = None, predictor: Any = None
) -> Loop:
    """One delayed closed loop of ``scenario`` on ``plant``."""
    factory = None if plant == "kinematic" else plant_factory(plant, options)
    start = time.perf_counter()
    result = simulate(scenario, predictor=predictor, plant_factory=factory)
    wall = time.perf_counter() - start
    errors = realised(result)
    row = Row(
        plant,
        scenario.predictor if predictor is None else predictor.name,
        trajectory_l2(result.x, scenario.dt),
        float(np.linalg.norm(result.x[-1])),
        [float(e.max()) if e.size else float("nan") for _, e in errors],
        [float(e.mean()) if e.size else float("nan") for _, e in errors],
        wall,
        tracking(scenario, result.t, result.x),
    )
    return Loop(row, result.t, result.x, errors)


def tracking(scenario: Scenario, t: FloatArray, x: FloatArray) -> dict[str, Any]:
    """The goal's or the reference's figures of a run ({} without either)."""
    reference = scenario.make_reference()
    return {} if reference is None else dict(tracking_summary(reference, t, x))


def delay_free(scenario: Scenario, plant: str, options: PhysicsOptions | None = None) -> Loop:
    """The loop without delays from x0 at t = 0, u_k = kappa(X_k, t_k), on ``plant``."""
    system = make_system(scenario.system)
    controller = scenario.make_controller()
    delays = scenario.make_delays()
    n, dt = scenario.n_steps, scenario.dt
    start = time.perf_counter()
    if plant == "kinematic":
        xs = simulate_delay_free(system, controller, scenario.x0 or (), 0.0, dt, n)
    else:
        robot = make_plant(plant, system, delays, scenario.x0 or (), options=options)
        assert isinstance(robot, PhysicsPlant)
        xs = np.empty((n + 1, system.n))
        xs[0] = robot.x
        for k in range(n):
            xs[k + 1] = robot.advance(np.asarray(controller(robot.x, k * dt), dtype=np.float64))
        robot.close()
    wall = time.perf_counter() - start
    t = np.arange(n + 1, dtype=np.float64) * dt
    row = Row(plant, DELAY_FREE, trajectory_l2(xs, dt), float(np.linalg.norm(xs[-1])), wall_s=wall)
    row.tracking = tracking(scenario, t, xs)
    return Loop(row, t, xs, [])


def comparison(
    scenario: Scenario,
    predictors: Sequence[str] = PREDICTORS,
    plants: Sequence[str] = PLANTS,
    options: PhysicsOptions | None = None,
    progress: bool = False,
) -> list[Loop]:
    """Every predictor and the delay-free loop on every plant (the table's rows, plant-major)."""
    loops = []
    for plant in plants:
        for name in (*predictors, DELAY_FREE):
            if name == DELAY_FREE:
                loop = delay_free(scenario, plant, options)
            else:
                loop = closed_loop(replace(scenario, predictor=name), plant, options)
            loops.append(loop)
            if progress:
                r = loop.row
                print(f"  {plant:9s} {name:10s} L2 {r.l2:.6g}  ({r.wall_s:.1f} s)", flush=True)
    return loops


def plant_speed(
    dt: float = 1e-3, seconds: float = 5.0, options: PhysicsOptions | None = None
) -> dict[str, float]:
    """Simulated s per wall s (and per CPU s of this process, which a loaded machine does not
    change) of the physics plant alone (a constant command through the queues) and of the
    closed loop with the exact predictor, at step dt."""
    scenario = Scenario(dt=dt, T=seconds)
    options = replace(options or PhysicsOptions(), physics_dt=dt)
    system, _, delays, _ = build(scenario)
    robot = make_plant("husky", system, delays, scenario.x0 or (), options=options)
    u = np.array([0.5, 0.5])
    start, cpu = time.perf_counter(), time.process_time()
    for _ in range(scenario.n_steps):
        robot.step(u)
    plant_wall, plant_cpu = time.perf_counter() - start, time.process_time() - cpu
    assert isinstance(robot, PhysicsPlant)
    robot.close()
    cpu = time.process_time()
    loop = closed_loop(scenario, "husky", options)
    loop_cpu = time.process_time() - cpu
    return {
        "dt": dt,
        "simulated_s": seconds,
        "plant_wall_s": plant_wall,
        "plant_sim_s_per_wall_s": seconds / plant_wall,
        "plant_sim_s_per_cpu_s": seconds / plant_cpu,
        "closed_loop_wall_s": loop.row.wall_s,
        "closed_loop_sim_s_per_wall_s": seconds / loop.row.wall_s,
        "closed_loop_sim_s_per_cpu_s": seconds / loop_cpu,
    }


def window_means(e: FloatArray, window: int) -> FloatArray:
    """Running mean of e over the last ``window`` samples (fewer at the start)."""
    c = np.concatenate([[0.0], np.cumsum(e)])
    idx = np.arange(1, e.size + 1)
    lo = np.maximum(idx - window, 0)
    return np.asarray((c[idx] - c[lo]) / (idx - lo), dtype=np.float64)


def model_error_floor(loop: Loop, window: int) -> float:
    """The largest window mean of the exact predictor's e_i on a plant: the model error."""
    return max(float(window_means(e, window).max()) for _, e in loop.errors if e.size)


def supervised_run(
    scenario: Scenario,
    plant: str,
    bound: float,
    options: PhysicsOptions | None = None,
    primary: str = "fno",
) -> dict[str, Any]:
    """``primary`` supervised by the exact predictor at an error bound: switches, fallback time."""
    _, _, _, first = build(replace(scenario, predictor=primary))
    _, _, _, exact = build(replace(scenario, predictor="exact"))
    sp = SupervisedPredictor(first, exact, SupervisorConfig(error_bound=bound))
    fallback_steps = 0
    loop = closed_loop(scenario, plant, options, predictor=sp)
    events = list(sp.events)
    to_fallback = [e for e in events if e.to == "fallback"]
    # time on the fallback: from each switch to it until the next switch back (or the end)
    t_end = scenario.T
    on = None
    for e in events:
        if e.to == "fallback" and on is None:
            on = e.t
        elif e.to == "primary" and on is not None:
            fallback_steps += round((e.t - on) / scenario.dt)
            on = None
    if on is not None:
        fallback_steps += round((t_end - on) / scenario.dt)
    return {
        "plant": plant,
        "error_bound": bound,
        "switches_to_fallback": len(to_fallback),
        "reasons": sorted({e.reason for e in to_fallback}),
        "fallback_fraction": fallback_steps / scenario.n_steps,
        "on_fallback_at_end": bool(sp.using_fallback),
        "l2": loop.row.l2,
        "final_norm": loop.row.final_norm,
    }


def _fmt(v: float) -> str:
    return "—" if not np.isfinite(v) else f"{v:.4g}"


def tracking_keys(rows: Sequence[Row]) -> list[str]:
    """The numerical tracking figures the rows share, in the order they report them."""
    keys: list[str] = []
    for r in rows:
        for k, v in r.tracking.items():
            if k not in keys and (isinstance(v, float | int) or v is None) and k != "diverged_at_s":
                keys.append(k)
    return keys


def table_markdown(rows: Sequence[Row]) -> str:
    """The comparison as a Markdown table, one line per (plant, predictor)."""
    m = max((len(r.max_error) for r in rows), default=2)
    extra = tracking_keys(rows)
    head = ["plant", "predictor", "trajectory L2", "final abs(X)", *extra]
    head += [f"max e_{i + 1}" for i in range(m)] + [f"mean e_{i + 1}" for i in range(m)]
    head += ["wall s"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        pad = [float("nan")] * m
        l2 = f"{r.l2:.6f}" if abs(r.l2) < 1e6 else f"{r.l2:.3e}"  # a diverged loop
        cells = [r.plant, r.predictor, l2, f"{r.final_norm:.3e}"]
        for k in extra:
            v = r.tracking.get(k)
            cells.append("—" if v is None else _fmt(float(v)))
        cells += [_fmt(v) for v in (r.max_error or pad)] + [_fmt(v) for v in (r.mean_error or pad)]
        cells += [f"{r.wall_s:.1f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot_realised(loops: Sequence[Loop], path: Path, bound: float | None = None) -> Path:
    """e_i(t) of each predictor, one panel per plant and input (log scale)."""
    from delay_comp_ros.recording.figures import pyplot

    plt = pyplot()
    plants = list(dict.fromkeys(lp.row.plant for lp in loops))
    m = max((len(lp.errors) for lp in loops), default=1)
    fig, axes = plt.subplots(
        len(plants), m, figsize=(5 * m, 3.2 * len(plants)), sharex=True, squeeze=False
    )
    for a, plant in enumerate(plants):
        for lp in loops:
            if lp.row.plant != plant:
                continue
            for i, (t, e) in enumerate(lp.errors):
                axes[a][i].semilogy(t, np.maximum(e, 1e-17), lw=1, label=lp.row.predictor)
        for i in range(m):
            ax = axes[a][i]
            if bound is not None and plant != "kinematic":
                ax.axhline(bound, color="k", ls=":", lw=1, label=f"bound {bound:.3g}")
            ax.set_title(f"{plant}: e_{i + 1}(t) = |P_{i + 1}(t - D_{i + 1}) - X(t)|", fontsize=9)
            ax.grid(alpha=0.3, which="both")
            ax.legend(loc="best", fontsize=7)
        axes[a][0].set_ylabel("realised error")
    for i in range(m):
        axes[-1][i].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def write_results(
    out_dir: Path,
    loops: Sequence[Loop],
    speed: dict[str, float] | None,
    supervision: Sequence[dict[str, Any]],
    meta: dict[str, Any],
    bound: float | None = None,
) -> list[Path]:
    """table.md, results.json and realised_errors.png into ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = [lp.row for lp in loops]
    table = table_markdown(rows)
    data = {
        **meta,
        "rows": [asdict(r) for r in rows],
        "speed": speed,
        "supervision": list(supervision),
    }
    files = [out_dir / "table.md", out_dir / "results.json"]
    files[0].write_text(table)
    files[1].write_text(json.dumps(data, indent=2, default=float) + "\n")
    files.append(
        plot_realised([lp for lp in loops if lp.errors], out_dir / "realised_errors.png", bound)
    )
    for lp in loops:  # the report's plot of a run, for the exact predictor on a physics plant
        if lp.row.predictor == "exact" and lp.row.plant != "kinematic":
            path = out_dir / f"realised_errors_exact_{lp.row.plant}.png"
            files.append(plot_errors(lp.errors, path, bound=bound))
    return files


def _target(sc: dict[str, Any]) -> str:
    if sc.get("goal") is not None:
        return f", goal {sc['goal']} ({sc.get('goal_law', 'polar')} law)"
    return f", reference {sc['reference']}" if sc.get("reference") else ""


def readme(
    meta: dict[str, Any],
    rows: Sequence[Row],
    speed: dict[str, float] | None,
    supervision: Sequence[dict[str, Any]],
) -> str:
    """The results page: command, wall time, table, speed, supervision."""
    sc = meta["scenario"]
    lines = [
        "# Predictors on the kinematic plant and on the physics robot",
        "",
        f"Command: `{meta['command']}` (wall time {meta['wall_s']:.0f} s).",
        "",
        f"Scenario: {sc['system']}, delays {sc['delays']} s, dt {sc['dt']} s, T {sc['T']} s, "
        f"x0 {sc['x0']}{_target(sc)}. Physics plant: {meta['physics']}. "
        "e_i = |P_i(t - D_i) - X(t)|, the realised prediction error; on the kinematic plant "
        "it is the predictor's own error, on the physics plant it includes the model error. "
        "`delay_free`: u = kappa(X(t), t) without delays.",
        "",
        table_markdown(rows),
    ]
    if speed:
        lines += [
            f"Speed at dt = {speed['dt']:g} s over {speed['simulated_s']:g} simulated s: "
            f"{speed['plant_sim_s_per_wall_s']:.2f} simulated s per wall s (physics plant alone, "
            f"a constant command), {speed['closed_loop_sim_s_per_wall_s']:.2f} (closed loop with "
            "the exact predictor)"
            + (
                f"; per CPU second of the process: {speed['plant_sim_s_per_cpu_s']:.2f} and "
                f"{speed['closed_loop_sim_s_per_cpu_s']:.2f}."
                if "plant_sim_s_per_cpu_s" in speed
                else "."
            ),
            "",
        ]
    if supervision:
        lines += [
            "Supervision of the primary by the exact predictor on the physics plant "
            f"(largest {SupervisorConfig().window}-step mean of the exact predictor's e_i: "
            f"{supervision[0]['exact_window_mean_max']:.4g}):",
            "",
            "| error_bound | switches to fallback | steps on fallback | on it at the end | L2 |",
            "|---|---|---|---|---|",
        ]
        for s in supervision:
            lines.append(
                f"| {s['error_bound']:g} | {s['switches_to_fallback']} | "
                f"{100 * s['fallback_fraction']:.1f} % | {s['on_fallback_at_end']} | "
                f"{s['l2']:.4f} |"
            )
        lines.append("")
    lines.append("![realised errors](realised_errors.png)")
    return "\n".join(lines) + "\n"


def rerender(out_dir: Path) -> None:
    """table.md and README.md again from results.json (after a change of their layout)."""
    data = json.loads((out_dir / "results.json").read_text())
    rows = [Row(**r) for r in data["rows"]]
    meta = {k: data[k] for k in ("command", "wall_s", "scenario", "physics")}
    (out_dir / "table.md").write_text(table_markdown(rows))
    text = readme(meta, rows, data.get("speed"), data.get("supervision") or [])
    (out_dir / "README.md").write_text(text)
