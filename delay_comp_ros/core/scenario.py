"""A closed-loop scenario: what to simulate, validated with messages that name the parameter."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

from delay_comp_ros.core import references as refs
from delay_comp_ros.core.actuators import ActuatorModel
from delay_comp_ros.core.approach import ApproachSettings, approach_path
from delay_comp_ros.core.controllers import Controller
from delay_comp_ros.core.defaults import DT, DX
from delay_comp_ros.core.defaults import T as T_END
from delay_comp_ros.core.delay_schedule import DelaySchedule
from delay_comp_ros.core.delays import Delays, validate_dt
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.limit_aware import limit_aware_gains
from delay_comp_ros.core.references import Reference
from delay_comp_ros.core.registry import (
    PREDICTORS,
    SCHEDULE_PREDICTORS,
    make_controller,
    make_guided,
    make_system,
)
from delay_comp_ros.core.retargeting import parse_options
from delay_comp_ros.core.skid_steer import SkidSteer, check_system_offset
from delay_comp_ros.core.systems import System
from delay_comp_ros.core.timing import TRIGGERS, OdomSchedule

__all__ = ["ConfigError", "Scenario"]


def _floats(name: str, values: Any, length: int | None = None) -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in values)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: {values!r} is not a list of numbers") from None
    if length is not None and len(out) != length:
        raise ConfigError(f"{name}: {len(out)} values given, {length} expected")
    if not all(math.isfinite(v) for v in out):
        raise ConfigError(f"{name}: {list(out)} has a value that is not finite")
    return out


@dataclass
class Scenario:
    """The paper's scenario by default: unicycle, Pomet, D = (0.25, 0.6) s, dt = 1 ms, T = 10 s."""

    system: str = "unicycle"
    controller: str | None = None
    predictor: str = "exact"
    delays: tuple[float, ...] | None = None
    dt: float = DT
    T: float = T_END
    x0: tuple[float, ...] | None = None
    initial_history: tuple[float, ...] | None = None
    noise: float = 0.0
    seed: int = 0
    dx: float = DX
    options: dict[str, Any] = field(default_factory=dict)
    goal: tuple[float, ...] | None = None  # x, y, theta: regulate to this pose (docs/goals.md)
    reference: str | None = None  # figure8[,size[,speed]], circle[,radius[,speed]] or a CSV
    goal_law: str = "polar"  # the goal's law: polar, pomet or approach (core/approach.py)
    approach: dict[str, float] | None = None  # goal_law approach: speed, accel, lead, tangent
    goal_tolerance: tuple[float, float] = (0.01, 1.0)  # m, deg: a goal is settled within these
    odom_period: float = 0.0  # s between odometry samples (0 = every step; docs/timing.md)
    odom_latency: float = 0.0  # s from a sample to its arrival at the predictor
    trigger: str = "odom"  # odom: one step per sample at its stamp; timer: a step every dt
    max_odom_age: float = 0.5  # timer: samples older than this at a step are not used (s)
    actuators: dict[str, Any] | None = None  # the plant's actuator model (core/actuators.py)
    delay_schedule: dict[str, Any] | None = None  # time-varying delays (core/delay_schedule.py)
    estimate_delays: bool | dict[str, Any] | None = None  # follow estimated delays (retargeting)
    icr_offset: float = 0.0  # m: a skid-steer base, plant and model (core/skid_steer.py)

    def __post_init__(self) -> None:
        sys_ = make_system(self.system)
        make_controller(self.controller, sys_)  # validates the name
        if self.controller is None:
            self.controller = sys_.default_controller
        if self.predictor not in PREDICTORS:
            raise ConfigError(
                f"predictor: unknown {self.predictor!r}; accepted: {', '.join(PREDICTORS)}"
            )
        self.dt = validate_dt(self.dt)
        if not math.isfinite(self.T) or self.T <= 0:
            raise ConfigError(f"T: {self.T!r} not accepted; give a positive duration in seconds")
        schedule = self.make_schedule(sys_.m)
        if schedule is None and self.predictor in SCHEDULE_PREDICTORS:
            raise ConfigError(
                f"predictor: {self.predictor!r} needs delay_schedule; give the schedule's mapping"
            )
        if schedule is not None and self.delays is None:
            self.delays = schedule.nominal
        self.delays = _floats(
            "delays", self.delays if self.delays is not None else sys_.default_delays, sys_.m
        )
        self.x0 = _floats("x0", self.x0 if self.x0 is not None else sys_.default_x0, sys_.n)
        if self.initial_history is not None:
            self.initial_history = _floats("initial_history", self.initial_history, sys_.m)
        if not math.isfinite(self.noise) or self.noise < 0:
            raise ConfigError(
                f"noise: {self.noise!r} not accepted; give an amplitude >= 0 (0 = off)"
            )
        Delays(self.delays, self.dt)  # validates multiples of dt and the order
        if self.goal is not None:
            self.goal = _floats("goal", self.goal, 3)
        if self.goal is not None and self.reference is not None:
            raise ConfigError("goal: given with a reference; give one of goal and reference")
        tol = _floats("goal_tolerance", self.goal_tolerance, 2)
        if not (tol[0] > 0 and tol[1] > 0):
            raise ConfigError(
                f"goal_tolerance: {list(tol)} not accepted; give a distance (m) and an angle "
                "(deg), both > 0"
            )
        self.goal_tolerance = (tol[0], tol[1])
        if self.approach is not None and self.goal_law != "approach":
            raise ConfigError(
                f"approach: given with goal_law {self.goal_law!r}; give goal_law approach"
            )
        if self.goal is not None or self.reference is not None:
            self.make_controller()  # validates the reference, the law and the system
        self._check_timing()
        self.icr_offset = check_system_offset(self.icr_offset, self.system)
        self.make_actuators(sys_.m)  # validates the actuator model
        if schedule is not None:
            self._check_schedule(schedule.nominal)
        if self.estimate_delays not in (None, False):
            self._check_estimate()

    def _check_estimate(self) -> None:
        """Estimated delays: valid settings; odometry every step (the carry needs the delays)."""
        parse_options(self.estimate_delays)
        if self.trigger != "odom" or self.odom_period or self.odom_latency:
            raise ConfigError(
                "estimate_delays: not accepted with trigger 'timer', odom_period or odom_latency; "
                "give odometry every step"
            )

    def _check_schedule(self, nominal: tuple[float, ...]) -> None:
        """A delay schedule: its nominal delays are the scenario's; lockstep odometry only."""
        if tuple(self.delays or ()) != nominal:
            raise ConfigError(
                f"delays: {list(self.delays or ())} not accepted with delay_schedule (nominal "
                f"{list(nominal)}); give the schedule's nominal delays or none"
            )
        if self.trigger != "odom" or self.odom_period or self.odom_latency:
            raise ConfigError(
                "delay_schedule: not accepted with trigger 'timer', odom_period or odom_latency "
                "(carrying odometry under a schedule is not modelled); give odometry every step"
            )
        if self.actuators is not None:
            raise ConfigError(
                "delay_schedule: not accepted with an actuator model; give one of them"
            )

    def _check_timing(self) -> None:
        if self.trigger not in TRIGGERS:
            raise ConfigError(
                f"trigger: {self.trigger!r} not accepted; give one of {', '.join(TRIGGERS)}"
            )
        schedule = OdomSchedule(self.dt, self.odom_period, self.odom_latency)
        if self.trigger == "odom" and schedule.latency_steps:
            raise ConfigError(
                f"odom_latency: {self.odom_latency!r} not accepted with trigger 'odom' (its step "
                "is the odometry's stamp); give trigger 'timer'"
            )
        if not math.isfinite(self.max_odom_age) or self.max_odom_age <= 0:
            raise ConfigError(f"max_odom_age: {self.max_odom_age!r} not accepted; give seconds > 0")

    @property
    def n_steps(self) -> int:
        """Number of control steps in [0, T)."""
        return round(self.T / self.dt)

    def make_reference(self) -> Reference | None:
        """The goal or timed reference the scenario names, or None. A goal under the law
        ``approach`` is the path into it from x0, from the time the first commands act."""
        if self.goal is not None and self.goal_law == "approach":
            settings = ApproachSettings.from_dict(self.approach)
            return approach_path(self.x0 or (), self.goal, max(self.delays or (0.0,)), settings)
        if self.goal is not None:
            return refs.goal(*self.goal)
        return refs.parse_reference(self.reference) if self.reference is not None else None

    def make_controller(self) -> Controller:
        """The controller, with the goal or reference if one is given."""
        system = make_system(self.system)
        reference = self.make_reference()
        if reference is None:
            return make_controller(self.controller, system)
        gains = limit_aware_gains(self.make_actuators(system.m))  # within the robot's limits
        return make_guided(self.controller, system, reference, self.goal_law, gains=gains)

    def make_system(self) -> System:
        """The plant's system, and the predictors' model of it: the skid-steer base of
        ``icr_offset`` where one is given."""
        return SkidSteer(self.icr_offset) if self.icr_offset else make_system(self.system)

    def make_actuators(self, m: int | None = None) -> ActuatorModel | None:
        """The plant's actuator model (known to the exact predictor), or None."""
        if self.actuators is None:
            return None
        return ActuatorModel.from_dict(self.actuators, m or make_system(self.system).m)

    def make_schedule(self, m: int | None = None) -> DelaySchedule | None:
        """The plant's delay schedule (known to varying_exact), or None: constant delays."""
        if self.delay_schedule is None:
            return None
        m = m or make_system(self.system).m
        return DelaySchedule.from_dict(self.delay_schedule, m, self.dt)

    def make_delays(self) -> Delays:
        """The validated delays."""
        assert self.delays is not None
        return Delays(self.delays, self.dt)

    def to_dict(self) -> dict[str, Any]:
        """Plain-type dictionary (JSON / YAML)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Scenario:
        """Build from a mapping; unknown keys are a ConfigError that lists the accepted ones."""
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(
                f"scenario: unknown key(s) {unknown}; accepted: {', '.join(sorted(known))}"
            )
        return cls(**data)
