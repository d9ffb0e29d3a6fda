"""Closed-loop simulation, one trajectory (the control-step loop the ROS nodes run) or a batch."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from delay_comp_ros.core import kernels
from delay_comp_ros.core.actuators import ActuatorModel
from delay_comp_ros.core.controllers import Controller
from delay_comp_ros.core.delays import Delays, initial_history_array, require_grid
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.loop import DelayedPlant, PredictorFeedback
from delay_comp_ros.core.metrics import (
    prediction_errors,
    prediction_errors_within,
    trajectory_l2,
    trajectory_l2_published,
)
from delay_comp_ros.core.predictors import Predictor
from delay_comp_ros.core.registry import SCHEDULE_PREDICTORS, make_predictor
from delay_comp_ros.core.retargeting import estimating
from delay_comp_ros.core.scenario import Scenario
from delay_comp_ros.core.systems import System
from delay_comp_ros.core.timing import MeasurementBuffer, OdomSchedule, OdomStream, lookback_steps
from delay_comp_ros.core.types import FloatArray
from delay_comp_ros.core.varying import VaryingDelayedPlant, arrival_errors


@dataclass
class SimResult:
    """A closed-loop run: t (N+1,), x (N+1, n), u and applied (N, m), P (N, m, n)."""

    t: FloatArray
    x: FloatArray
    u: FloatArray
    applied: FloatArray
    P: FloatArray
    delays: Delays
    wall_time: float = 0.0
    iterations: NDArray[np.int64] | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def prediction_errors(self) -> list[FloatArray]:
        """e_i,k = |P_i,k - X(t_k + D_i)| per predictor (off the grid: against the plant's
        state inside the step, ``extra['within']``; under a delay schedule against
        X(t_k + D_i(t_k)), ``extra['arrived']``)."""
        arrived = self.extra.get("arrived")
        if arrived is not None:
            return arrival_errors(self.P, arrived)
        within = self.extra.get("within")
        online = self.extra.get("realised")
        if not self.delays.on_grid and within is None and online is not None:
            return [col[np.isfinite(col)] for col in np.asarray(online).T]  # measured by the loop
        if self.delays.on_grid or within is None:
            return prediction_errors(self.x, self.P, self.delays.steps)
        return prediction_errors_within(self.x, within, self.P, self.delays)

    def summary(self) -> dict[str, Any]:
        """SPEC §5 figures of the run."""
        errors = self.prediction_errors()
        controlled = self.extra.get("controlled")
        if controlled is not None:  # steps that sent no command made no prediction
            errors = [e[controlled[: e.size]] for e in errors]
        out: dict[str, Any] = {
            "l2": trajectory_l2(self.x, self.delays.dt),
            "l2_published_convention": trajectory_l2_published(self.x),
            "final_norm": float(np.linalg.norm(self.x[-1])),
            "max_prediction_error": [float(e.max()) if e.size else 0.0 for e in errors],
            "steps": int(self.u.shape[0]),
            "wall_time_s": self.wall_time,
        }
        if self.iterations is not None and self.iterations.size:
            out["fixed_point_iterations_mean"] = float(self.iterations.mean())
        if "dropped" in self.extra:  # a delay schedule: commands that arrived after a newer one
            out["dropped_commands"] = int(self.extra["dropped"])
        if controlled is not None:
            out["controlled_steps"] = int(controlled.sum())
            out["max_realised_error"] = self.extra["max_realised_error"]
        return out


def build(scenario: Scenario) -> tuple[System, Controller, Delays, Predictor]:
    """The parts a scenario names."""
    system = scenario.make_system()
    controller = scenario.make_controller()
    delays = scenario.make_delays()
    options = {"dx": scenario.dx, **scenario.options}
    if scenario.predictor in SCHEDULE_PREDICTORS:
        options["delay_schedule"] = scenario.make_schedule(system.m)
    actuators = scenario.make_actuators(system.m)
    predictor = make_predictor(scenario.predictor, system, controller, delays, actuators, **options)
    return system, controller, delays, estimating(predictor, scenario.estimate_delays)


def model_actuators(predictor: Predictor, scenario: Scenario, m: int) -> ActuatorModel | None:
    """The actuator model the loop carries its measurements with: the predictor's (its model
    of the plant, as the predictor node takes it from its robot model), else the scenario's."""
    own = getattr(predictor, "actuators", None)
    return own if isinstance(own, ActuatorModel) else scenario.make_actuators(m)


def make_plant(
    scenario: Scenario,
    system: System,
    delays: Delays,
    plant_factory: Callable[..., Any] | None = None,
) -> Any:
    """The scenario's plant (DelayedPlant, or what ``plant_factory`` builds) behind ``delays``;
    the scenario's actuator model acts in DelayedPlant only. A delay schedule: the plant
    follows it (VaryingDelayedPlant, in place of ``delays``)."""
    actuators = scenario.make_actuators(system.m)
    schedule = scenario.make_schedule(system.m)
    if schedule is not None:
        if plant_factory is not None:
            raise ConfigError(
                "delay_schedule: not accepted with another plant than the kinematic one without "
                "drive limits; give the kinematic plant"
            )
        x0, history = scenario.x0 or (), scenario.initial_history
        return VaryingDelayedPlant(system, schedule, x0, history, scenario.noise, scenario.seed)
    if plant_factory is None:
        return DelayedPlant(
            system,
            delays,
            scenario.x0 or (),
            scenario.initial_history,
            scenario.noise,
            scenario.seed,
            actuators=actuators,
        )
    if actuators is not None and actuators.active:
        raise ConfigError(
            "actuators: not accepted with another plant than the kinematic one without drive "
            "limits; give the limits in the actuator model, or no actuator model"
        )
    return plant_factory(
        system, delays, scenario.x0 or (), scenario.initial_history, scenario.noise, scenario.seed
    )


def simulate(
    scenario: Scenario,
    predictor: Predictor | None = None,
    progress: bool = False,
    plant_delays: Delays | None = None,
    plant_factory: Callable[..., Any] | None = None,
) -> SimResult:
    """Run the closed loop step by step with PredictorFeedback and DelayedPlant.

    ``plant_factory`` (default DelayedPlant, same arguments) builds another plant behind the
    delays, e.g. a physics-engine robot (``delay_comp_ros.physics.plants.plant_factory``).

    ``plant_delays`` (default: the scenario's) are the plant's true delays, for mismatch studies;
    the predictor and the reported prediction errors use the scenario's.
    """
    system, controller, delays, default_predictor = build(scenario)
    predictor = predictor or default_predictor
    schedule = OdomSchedule(delays.dt, scenario.odom_period, scenario.odom_latency)
    if scenario.trigger != "odom" or not schedule.every_step:
        return simulate_timed(scenario, predictor, schedule, progress, plant_delays, plant_factory)
    model_system = getattr(predictor, "system", system)  # the predictor's model of the plant
    fb = PredictorFeedback(
        model_system,
        controller,
        delays,
        predictor,
        scenario.initial_history,
        actuators=model_actuators(predictor, scenario, system.m),
    )
    plant = make_plant(scenario, system, plant_delays or delays, plant_factory)
    n_steps = scenario.n_steps
    xs = np.empty((n_steps + 1, system.n))
    us, applied = np.empty((n_steps, system.m)), np.empty((n_steps, system.m))
    ps = np.empty((n_steps, system.m, system.n))
    iters = np.zeros(n_steps, dtype=np.int64)
    xs[0] = plant.x
    predictor.warmup()
    steps: Any = range(n_steps)
    if progress:
        from tqdm import tqdm

        steps = tqdm(steps, desc=f"simulate {scenario.predictor}", unit="step", mininterval=0.5)
    start = time.perf_counter()
    within = _within(plant, n_steps)
    arrived = np.full((n_steps, system.m, system.n), np.nan) if scenario.delay_schedule else None
    online = np.full((n_steps, system.m), np.nan)  # e_i measured by the loop at step k
    for k in steps:
        step = fb.step(plant.x, k)
        u, prediction, online[k] = step.u, step.prediction, step.errors
        xs[k + 1] = plant.step(u)
        us[k], applied[k], ps[k], iters[k] = u, plant.applied, prediction.P, prediction.iterations
        if within is not None:
            within[k] = plant.within
        if arrived is not None:
            for i, q, x in plant.arrived:
                if q >= 0:  # not the initial history's
                    arrived[q, i] = x
    wall = time.perf_counter() - start
    t = np.arange(n_steps + 1, dtype=np.float64) * delays.dt
    extra: dict[str, Any] = {"realised": online}
    if within is not None:
        extra["within"] = within
    if arrived is not None:
        extra["arrived"], extra["dropped"] = arrived, plant.line.dropped
    return SimResult(t, xs, us, applied, ps, delays, wall, iters if iters.any() else None, extra)


def _within(plant: Any, n_steps: int) -> FloatArray | None:
    """Off the dt grid: room for the plant's states inside each step (``DelayedPlant.within``)."""
    if plant.delays.on_grid or not hasattr(plant, "within"):
        return None
    return np.full((n_steps, *plant.within.shape), np.nan)


def simulate_timed(
    scenario: Scenario,
    predictor: Predictor,
    schedule: OdomSchedule,
    progress: bool = False,
    plant_delays: Delays | None = None,
    plant_factory: Callable[..., Any] | None = None,
) -> SimResult:
    """The closed loop with odometry on its own schedule (period, latency) and a trigger.

    ``odom``: one control step per sample, at the sample's step. ``timer``: a control step
    every dt from the latest sample that has arrived (t_m <= t_k, at most ``max_odom_age``
    old), carried to t_k (``PredictorFeedback.step_measured``). A step without such a sample
    sends nothing: the plant holds the last command (as the node and the simulator do), and its
    row of P is NaN. ``extra``: ``controlled`` (steps with a command), ``max_realised_error``.
    """
    system, controller, delays, _ = build(scenario)
    lookback = lookback_steps(scenario.max_odom_age, delays.dt)
    fb = PredictorFeedback(
        getattr(predictor, "system", system),  # the predictor's model of the plant
        controller,
        delays,
        predictor,
        scenario.initial_history,
        lookback=lookback,
        actuators=model_actuators(predictor, scenario, system.m),
    )
    plant = make_plant(scenario, system, plant_delays or delays, plant_factory)
    n_steps = scenario.n_steps
    xs = np.empty((n_steps + 1, system.n))
    us, applied = np.empty((n_steps, system.m)), np.empty((n_steps, system.m))
    ps = np.full((n_steps, system.m, system.n), np.nan)
    iters = np.zeros(n_steps, dtype=np.int64)
    controlled = np.zeros(n_steps, dtype=bool)
    xs[0] = plant.x
    stream, buffer = OdomStream(schedule), MeasurementBuffer()
    within = _within(plant, n_steps)
    predictor.warmup()
    steps: Any = range(n_steps)
    if progress:
        from tqdm import tqdm

        steps = tqdm(steps, desc=f"simulate {scenario.predictor}", unit="step", mininterval=0.5)
    dt = delays.dt
    start = time.perf_counter()
    for k in steps:
        stream.sample(k, plant.x)
        arrived = stream.due(k)
        for t_m, x_m in arrived:
            buffer.push(t_m, x_m)
        sample = buffer.latest(k * dt, dt)
        if scenario.trigger == "odom":
            sample = sample if arrived and sample is not None and not sample.used else None
        elif sample is not None and k * dt - sample.t > scenario.max_odom_age + 1e-9 * dt:
            sample = None
        if sample is None:
            u = fb.history.last().copy()  # nothing sent: the plant holds the last command
        else:
            step = fb.step_measured(sample.x, sample.t, k, new=not sample.used)
            sample.used = True
            u, controlled[k] = step.u, True
            ps[k], iters[k] = step.prediction.P, step.prediction.iterations
        xs[k + 1] = plant.step(u)
        us[k], applied[k] = u, plant.applied
        if within is not None:
            within[k] = plant.within
    wall = time.perf_counter() - start
    t = np.arange(n_steps + 1, dtype=np.float64) * dt
    extra: dict[str, Any] = {
        "controlled": controlled,
        "max_realised_error": fb.realised.max.tolist(),
    }
    if within is not None:
        extra["within"] = within
    return SimResult(t, xs, us, applied, ps, delays, wall, iters if iters.any() else None, extra)


@dataclass
class BatchResult:
    """B closed loops: x (B, N+1, n), u and applied (B, N, m), P (B, N, m, n)."""

    x: FloatArray
    u: FloatArray
    applied: FloatArray
    P: FloatArray
    delays: Delays
    wall_time: float


def disturbance(
    n_traj: int, n_steps: int, n: int, amplitude: float, seeds: ArrayLike
) -> FloatArray:
    """w_k ~ U(-a, a)^n per trajectory, drawn exactly as DelayedPlant(seed=seeds[b]) draws them."""
    out = np.zeros((n_traj, n_steps, n))
    if amplitude > 0:
        for b, seed in enumerate(np.asarray(seeds).tolist()):
            out[b] = np.random.default_rng(seed).uniform(-amplitude, amplitude, size=(n_steps, n))
    return out


def simulate_batch(
    system: System,
    controller: Controller,
    delays: Delays,
    x0: ArrayLike,
    n_steps: int,
    noise: float = 0.0,
    seeds: ArrayLike | None = None,
    initial_history: ArrayLike | None = None,
    published: bool = False,
    plant_delays: Delays | None = None,
) -> BatchResult:
    """B closed loops at once under the compiled exact (or published) predictor.

    ``plant_delays`` (default: ``delays``) are the plant's true delays, for mismatch studies.
    Trajectory b uses ``seeds[b]`` (default 0..B-1) for its disturbance, so it equals
    ``simulate`` with the same seed to round-off.
    """
    if system.step_kernel is None or controller.kappa_kernel is None:
        raise ConfigError(
            f"system: {system.name!r} has no numba kernels; "
            "batched runs need step and kappa kernels"
        )
    x0 = np.atleast_2d(np.asarray(x0, dtype=np.float64))
    n_traj = x0.shape[0]
    seeds = np.arange(n_traj) if seeds is None else np.asarray(seeds)
    plant_delays = plant_delays or delays
    require_grid(delays, "the batched closed loop")
    require_grid(plant_delays, "the batched closed loop")
    longest = Delays((max(delays.seconds[-1], plant_delays.seconds[-1]),) * delays.m, delays.dt)
    hist0 = np.broadcast_to(
        initial_history_array(initial_history, longest), (n_traj, longest.max_steps, delays.m)
    )
    w = disturbance(n_traj, n_steps, system.n, noise, seeds)
    xs = np.empty((n_traj, n_steps + 1, system.n))
    us, applied = np.empty((n_traj, n_steps, system.m)), np.empty((n_traj, n_steps, system.m))
    ps = np.empty((n_traj, n_steps, system.m, system.n))
    k = kernels.build(system.step_kernel, controller.kappa_kernel)
    mode = kernels.FUTURE_ZERO if published else kernels.FUTURE_KAPPA
    start = time.perf_counter()
    k.closed_loop(
        x0,
        np.ascontiguousarray(hist0),
        w,
        delays.steps_array(),
        delays.seconds_array(),
        plant_delays.steps_array(),
        delays.dt,
        mode,
        xs,
        us,
        applied,
        ps,
        kernels.params_of(controller),
    )
    return BatchResult(xs, us, applied, ps, delays, time.perf_counter() - start)


def simulate_delay_free(
    system: System, controller: Controller, x0: ArrayLike, t0: float, dt: float, n_steps: int
) -> FloatArray:
    """The delay-free sampled loop X_{k+1} = step(X_k, kappa(X_k, t_k)) from x0 at t0: (N+1, n)."""
    xs = np.empty((n_steps + 1, system.n))
    xs[0] = x0
    for k in range(n_steps):
        xs[k + 1] = system.step(xs[k], controller(xs[k], t0 + k * dt), dt)
    return xs
