"""What model mismatch costs: the predictors on the kinematic plant and on a physics robot."""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from delay_comp_ros.core.actuator_track import ActuatorTrack
from delay_comp_ros.core.actuators import ActuatorModel
from delay_comp_ros.core.delays import CommandHistory, Delays
from delay_comp_ros.core.metrics import trajectory_l2
from delay_comp_ros.core.references import tracking_summary
from delay_comp_ros.core.registry import make_predictor, make_system
from delay_comp_ros.core.robot_model import RobotModel
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.simulate import SimResult, build, simulate, simulate_delay_free
from delay_comp_ros.core.supervisor import SupervisedPredictor, SupervisorConfig
from delay_comp_ros.core.systems import System
from delay_comp_ros.core.timing import Carry
from delay_comp_ros.core.types import FloatArray
from delay_comp_ros.physics.plant import PhysicsOptions, PhysicsPlant
from delay_comp_ros.physics.plants import make_plant, plant_factory

#: the rows of the table (``delay_free``: the loop without delays, u = kappa(X(t), t))
PREDICTORS = ("exact", "fno", "equalized", "none")
#: the predictors that take a robot model (its dead times and actuator model)
MODEL_PREDICTORS = ("exact", "published", "learned")
DELAY_FREE = "delay_free"
#: the model a run with a robot model is compared with on that run (``Row.same_run``)
UNIT_GAIN = "unit-gain unicycle"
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
    #: the robot model's and the unit-gain unicycle's own errors on this run (``same_run``)
    same_run: dict[str, Any] = field(default_factory=dict)


@dataclass
class Loop:
    """A row with its time series: t (N+1,), x (N+1, n), e_i over (t target, value)."""

    row: Row
    t: FloatArray
    x: FloatArray
    errors: list[tuple[FloatArray, FloatArray]]


def realised(result: SimResult) -> list[tuple[FloatArray, FloatArray]]:
    """e_i(t) = |P_i(t - D_i) - X(t)| at the times t it is measured (off the dt grid: as the
    loop measured them, at the grid step after t - D_i + D_i)."""
    online = result.extra.get("realised")
    if not result.delays.on_grid and online is not None:
        return [(result.t[:-1][np.isfinite(c)], c[np.isfinite(c)]) for c in np.asarray(online).T]
    out = []
    for d, e in zip(result.delays.steps, result.prediction_errors(), strict=True):
        out.append((result.t[d : d + e.size], e))
    return out


def model_errors(
    result: SimResult,
    system: System,
    delays: Delays,
    actuators: ActuatorModel | None = None,
    initial_history: Any = None,
) -> list[tuple[FloatArray, FloatArray]]:
    """A model's own error on a run, whoever drove it: e_i at t_k + d_i dt is |X^ - X| there,
    X^ the model (system, dead times, actuators) run from X_k over d_i steps with the commands
    the run sent (those that acted; no controller in it). For the model that drove the run this
    is its realised e_i (core/realised.py) but with the commands it did send in place of those
    it predicted it would; off the dt grid both carry X(t_k + D_i) on to the grid step."""
    n_steps = result.u.shape[0]
    history = CommandHistory(delays, initial_history, capacity=n_steps + 1, keep=n_steps + 1)
    for k in range(n_steps):
        history.record(k, result.u[k])
    track = ActuatorTrack(actuators, delays) if actuators is not None else None
    carry = Carry(system, delays, actuators)
    out = []
    for d in delays.steps:
        t, e = [], []
        for k in range(n_steps + 1 - d):
            state = None if track is None else track.at(k, history)
            x = carry(history, result.x[k], k, 0.0, k + d, state)
            t.append(float(result.t[k + d]))
            diff = x - result.x[k + d]
            e.append(math.sqrt(float(diff.dot(diff))))
        out.append((np.array(t), np.array(e)))
        if track is not None:
            track.reset()
    return out


def same_run(result: SimResult, scenario: Scenario, model: RobotModel) -> dict[str, Any]:
    """The robot model's and the unit-gain unicycle's own errors (``model_errors``, max and
    mean) on a run the robot model drove: the scenario's system at the plant's delays."""
    system = make_system(scenario.system)
    plant = scenario.make_delays()
    acting = model.actuators if model.actuators.active else None
    model_delays = Delays(tuple(model.delays), scenario.dt)
    out: dict[str, Any] = {}
    for name, args in (
        ("robot model", (model.predictor_system(system), model_delays, acting)),
        (UNIT_GAIN, (system, plant, None)),
    ):
        errors = model_errors(result, *args, initial_history=scenario.initial_history)
        out[name] = {
            "max_error": [float(e.max()) if e.size else math.nan for _, e in errors],
            "mean_error": [float(e.mean()) if e.size else math.nan for _, e in errors],
        }
    return out


def loop_result(
    scenario: Scenario,
    plant: str,
    options: PhysicsOptions | None = None,
    predictor: Any = None,
    model: RobotModel | None = None,
) -> tuple[SimResult, str]:
    """One delayed closed loop of ``scenario`` on ``plant`` and its predictor's name;
    ``model``: the predictor's robot model (its dead times and actuators), the plant behind the
    scenario's delays."""
    factory = None if plant == "kinematic" else plant_factory(plant, options)
    plant_delays = None
    if model is not None and predictor is None and scenario.predictor in MODEL_PREDICTORS:
        plant_delays = scenario.make_delays()
        scenario = replace(scenario, delays=tuple(model.delays))
        # simulate builds the scenario's own predictor too: the plain exact one, never used
        plain = replace(scenario, predictor="exact", options={})
        system, controller, delays, _ = build(plain)
        system = model.predictor_system(system)
        actuators = model.actuators if model.actuators.active else None
        predictor = make_predictor(
            scenario.predictor, system, controller, delays, actuators, **scenario.options
        )
        scenario = plain
    result = simulate(
        scenario, predictor=predictor, plant_factory=factory, plant_delays=plant_delays
    )
    return result, scenario.predictor if predictor is None else str(predictor.name)


def closed_loop(
    scenario: Scenario,
    plant: str,
    options: PhysicsOptions | None = None,
    predictor: Any = None,
    model: RobotModel | None = None,
) -> Loop:
    """One delayed closed loop of ``scenario`` on ``plant`` as a row with its series
    (``loop_result``)."""
    start = time.perf_counter()
    result, name = loop_result(scenario, plant, options, predictor, model)
    wall = time.perf_counter() - start
    errors = realised(result)
    with_model = model is not None and predictor is None and scenario.predictor in MODEL_PREDICTORS
    row = Row(
        plant,
        name,
        trajectory_l2(result.x, scenario.dt),
        float(np.linalg.norm(result.x[-1])),
        [float(e.max()) if e.size else float("nan") for _, e in errors],
        [float(e.mean()) if e.size else float("nan") for _, e in errors],
        wall,
        tracking(scenario, result.t, result.x),
        same_run(result, scenario, model) if with_model and model is not None else {},
    )
    return Loop(row, result.t, result.x, errors)


def tracking(scenario: Scenario, t: FloatArray, x: FloatArray) -> dict[str, Any]:
    """The goal's or the reference's figures of a run ({} without either)."""
    reference = scenario.make_reference()
    if reference is None:
        return {}
    return dict(tracking_summary(reference, t, x, *scenario.goal_tolerance))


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
    model: RobotModel | None = None,
) -> list[Loop]:
    """Every predictor and the delay-free loop on every plant (the table's rows, plant-major)."""
    loops = []
    for plant in plants:
        for name in (*predictors, DELAY_FREE):
            if name == DELAY_FREE:
                loop = delay_free(scenario, plant, options)
            else:
                loop = closed_loop(replace(scenario, predictor=name), plant, options, None, model)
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
