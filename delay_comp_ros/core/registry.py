"""Systems, controllers and predictors by name; a user's own as ``module:Class``."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

from delay_comp_ros.core.actuators import ActuatorModel
from delay_comp_ros.core.controllers import (
    Chain3Controller,
    Controller,
    GuidedController,
    Pomet,
)
from delay_comp_ros.core.delay_schedule import DelaySchedule
from delay_comp_ros.core.delays import Delays, require_grid
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.fixed_point import FixedPointPredictor
from delay_comp_ros.core.invariance import SUFFIX, FramedController, FramePredictor, base_name
from delay_comp_ros.core.predictors import (
    EqualizedPredictor,
    ExactPredictor,
    NoPredictor,
    Predictor,
    PublishedPredictor,
)
from delay_comp_ros.core.references import Reference
from delay_comp_ros.core.systems import Chain3, System, Unicycle
from delay_comp_ros.core.varying_exact import VaryingExactPredictor

SYSTEMS: dict[str, Callable[[], System]] = {"unicycle": Unicycle, "chain3": Chain3}
CONTROLLERS: dict[str, Callable[[], Controller]] = {
    "pomet": Pomet,
    "chain3": Chain3Controller,
    "guided": GuidedController,
}
NUMERICAL_PREDICTORS = ("exact", "fixed_point", "published", "none", "equalized")
NEURAL_PREDICTORS = ("fno", "deeponet", "deeponet_compact", "fno_generic")
#: ``<predictor>_frame``: that predictor in the measured state's frame (core/invariance.py;
#: systems with a group action only)
FRAME_PREDICTORS = tuple(f"{n}{SUFFIX}" for n in ("exact", "fixed_point", *NEURAL_PREDICTORS))
#: predictors given the delay schedule (option ``delay_schedule``, core/delay_schedule.py)
SCHEDULE_PREDICTORS = ("varying_exact",)
#: a base predictor corrected by networks learned from recordings (core/learned.py)
LEARNED_PREDICTORS = ("learned",)
PREDICTORS = (
    NUMERICAL_PREDICTORS
    + NEURAL_PREDICTORS
    + FRAME_PREDICTORS
    + SCHEDULE_PREDICTORS
    + LEARNED_PREDICTORS
)


def _unknown(kind: str, name: str, accepted: tuple[str, ...] | list[str]) -> ConfigError:
    return ConfigError(
        f"{kind}: unknown {name!r}; accepted: {', '.join(accepted)}, or module:Class of your own"
    )


def is_reference(name: str) -> bool:
    """True for a ``module:Class`` name (a user's own system or controller)."""
    return ":" in name


def load_reference(kind: str, name: str, base: type[Any]) -> Any:
    """An instance of the class ``module:Class`` names, which must derive from base."""
    module_name, _, attr = name.partition(":")
    where = f"{kind}: {name!r} not accepted"
    if not module_name or not attr:
        raise ConfigError(f"{where}; give module:Class, e.g. my_robot.models:Plant")
    try:
        module = importlib.import_module(module_name)
    except ImportError as err:
        raise ConfigError(
            f"{where}; module {module_name!r} cannot be imported ({err}); "
            "put it on PYTHONPATH or install it"
        ) from None
    found: Any = module
    for part in attr.split("."):
        found = getattr(found, part, None)
    if not (isinstance(found, type) and issubclass(found, base)):
        raise ConfigError(
            f"{where}; {attr!r} in {module_name!r} is not a subclass of {base.__name__}"
        )
    try:
        return found()
    except Exception as err:  # a user's constructor: report whatever it raised
        raise ConfigError(f"{where}; {attr}() raised {type(err).__name__}: {err}") from None


def make_system(name: str) -> System:
    """A system by name (``unicycle``, ``chain3``) or ``module:Class``."""
    if is_reference(name):
        system: System = load_reference("system", name, System)
        return system
    if name not in SYSTEMS:
        raise _unknown("system", name, list(SYSTEMS))
    return SYSTEMS[name]()


def make_controller(name: str | None, system: System | None = None) -> Controller:
    """A controller by name or ``module:Class``; None picks the system's default."""
    if name is None:
        if system is None:
            raise ConfigError("controller: not given and no system to take a default from")
        name = system.default_controller
    if is_reference(name):
        controller: Controller = load_reference("controller", name, Controller)
    elif name not in CONTROLLERS:
        raise _unknown("controller", name, list(CONTROLLERS))
    else:
        controller = CONTROLLERS[name]()
    return controller


def make_predictor(
    name: str,
    system: System,
    controller: Controller,
    delays: Delays,
    actuators: ActuatorModel | None = None,
    **options: Any,
) -> Predictor:
    """A predictor by name.

    Options: ``dx``, ``tol``, ``max_iter`` (fixed_point); the neural predictors take theirs.
    ``<name>_frame`` (FRAME_PREDICTORS) is ``<name>`` run in the measured state's frame.
    ``actuators``: the plant's actuator model, known to ``exact``, ``published`` and ``learned``
    (option ``model_paths``: its checkpoint); the other
    predictors refuse an active one (``none`` ignores it). ``delay_schedule`` (a DelaySchedule,
    its mapping or a YAML file path): the schedule ``varying_exact`` knows; the others do not
    take it.
    """
    schedule = options.pop("delay_schedule", None)
    if name in SCHEDULE_PREDICTORS:
        return _scheduled(name, system, controller, delays, actuators, schedule)
    if name in LEARNED_PREDICTORS:
        from delay_comp_ros.core.learned import make_learned_predictor

        return make_learned_predictor(system, controller, delays, actuators, options)
    if name not in ("exact", "published", "none"):
        require_grid(delays, f"the predictor {name!r}")
        if actuators is not None and actuators.active:
            raise ConfigError(
                f"actuators: not accepted by the predictor {name!r} (it does not model the "
                "actuators yet); give exact or published, or no actuator model"
            )
    if name in FRAME_PREDICTORS and (inner := base_name(name)) is not None:
        tracking = _tracking_paths(name, inner, delays.m, options)
        track_options = {**options, "model_paths": tracking}

        def goal_inner(framed: FramedController) -> Predictor:
            return _framed(name, inner, framed, delays, options)

        def tracking_inner(framed: FramedController) -> Predictor:
            return _framed(name, inner, framed, delays, track_options)

        return FramePredictor(
            system, controller, delays, goal_inner, tracking_inner if tracking else None
        )
    if name == "exact":
        return ExactPredictor(system, controller, delays, actuators)
    if name == "published":
        return PublishedPredictor(system, controller, delays, actuators)
    if name == "none":
        return NoPredictor(system, controller, delays)
    if name == "equalized":
        return EqualizedPredictor(system, controller, delays)
    if name == "fixed_point":
        keys = ("dx", "tol", "max_iter")
        return FixedPointPredictor(
            system, controller, delays, **{k: options[k] for k in keys if k in options}
        )
    if name in NEURAL_PREDICTORS:
        from delay_comp_ros.core.neural.predictor import make_neural_predictor

        return make_neural_predictor(name, system, controller, delays, **options)
    raise _unknown("predictor", name, PREDICTORS)


def _scheduled(
    name: str,
    system: System,
    controller: Controller,
    delays: Delays,
    actuators: ActuatorModel | None,
    schedule: Any,
) -> Predictor:
    """``varying_exact`` with its delay schedule (no actuator model)."""
    if actuators is not None and actuators.active:
        raise ConfigError(
            f"actuators: not accepted by the predictor {name!r}; give no actuator model"
        )
    if schedule is None or schedule == "":
        raise ConfigError(
            f"predictor: {name!r} needs the delay schedule; give delay_schedule (a YAML file)"
        )
    if not isinstance(schedule, DelaySchedule):
        if isinstance(schedule, str | Path):
            schedule = DelaySchedule.load(schedule, system.m, delays.dt)
        else:
            schedule = DelaySchedule.from_dict(schedule, system.m, delays.dt)
    return VaryingExactPredictor(system, controller, delays, schedule)


def _tracking_paths(name: str, inner: str, m: int, options: dict[str, Any]) -> list[str] | None:
    """The shipped models of ``name`` for timed references: ``<name>_p1.pt`` and
    ``<name>_track_p{i}.pt`` (i >= 2), where those are shipped and no ``model_paths`` are
    given; else None (one set of models serves goals and references)."""
    if inner not in NEURAL_PREDICTORS or options.get("model_paths"):
        return None
    from delay_comp_ros.core.neural.predictor import default_model_paths

    paths = default_model_paths(name, m)
    track = [paths[0], *(p.with_name(f"{name}_track_p{i}.pt") for i, p in enumerate(paths[1:], 2))]
    return [str(p) for p in track] if all(p.is_file() for p in track) else None


def _framed(
    name: str, inner: str, framed: FramedController, delays: Delays, options: dict[str, Any]
) -> Predictor:
    """The inner predictor of ``name`` (``<inner>_frame``) with the controller in the frame; a
    neural one loads the models trained in the frame (``<inner>_frame_p{i}.pt``, trained with
    this controller) where they are shipped and no ``model_paths`` are given; else its own.
    Given ``model_paths`` trained with this controller load with it too."""
    if inner in NEURAL_PREDICTORS:
        from pathlib import Path

        from delay_comp_ros.core.neural.checkpoint import read_checkpoint
        from delay_comp_ros.core.neural.predictor import default_model_paths

        given = options.get("model_paths")
        paths = [Path(p) for p in given] if given else default_model_paths(name, framed.m)
        mine = all(p.is_file() for p in paths) and all(
            read_checkpoint(p)["controller"] == framed.inner.name for p in paths
        )
        if mine:
            options = {**options, "model_paths": paths}
            framed.learned_with = framed.inner.name
    return make_predictor(inner, framed.system, framed, delays, **options)


def make_guided(
    name: str | None,
    system: System,
    reference: Reference | None,
    goal_law: str = "polar",
    without: str = "origin",
    gains: dict[str, float] | None = None,
) -> GuidedController:
    """The unicycle's controller with a goal or reference (``name``: pomet, guided or None);
    ``gains``: its gains (default: controllers.DEFAULT_GAINS; core/limit_aware.py)."""
    if system.name != "unicycle" or (name or "pomet") not in ("pomet", "guided"):
        raise ConfigError(
            f"goal: not accepted with system {system.name!r}, controller {name!r}; goals and "
            "references need the unicycle with controller pomet or guided"
        )
    controller = GuidedController(goal_law, without, gains)
    controller.set_reference(reference)
    return controller
