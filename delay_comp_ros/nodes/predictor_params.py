"""The predictor node's parameter table, its command limits and the names of its counters."""

from __future__ import annotations

from delay_comp_ros.core.defaults import DX, ODOM_TIMEOUT
from delay_comp_ros.core.registry import CONTROLLERS, PREDICTORS
from delay_comp_ros.core.safety import CommandLimits
from delay_comp_ros.core.systems import System
from delay_comp_ros.core.timing import TRIGGERS
from delay_comp_ros.nodes.delay_estimate import estimate_params
from delay_comp_ros.nodes.params import (
    BASE_FRAME_PARAM,
    DIAGNOSTICS_PERIOD_PARAM,
    DT_PARAM,
    ODOM_FRAME_PARAM,
    ROBOT_MODEL_PARAM,
    SUMMARY_FILE_PARAM,
    SYSTEM_PARAM,
    USE_STAMPED_PARAM,
    Param,
    delays_param,
    initial_history_param,
)
from delay_comp_ros.nodes.references import reference_params

#: what the odom trigger does with odometry messages that wait behind the one taken
ODOM_BACKLOG = ("all", "latest")
#: rejected odometry, counted (no status row is published for a rejected message)
ODOM_FAULTS = ("nonfinite", "stamp_not_advancing", "wrong_frame")
#: further odometry faults under trigger ``timer`` (its own clock): too old, from the future
TIMER_FAULTS = ("too_old", "future")


CONTROLLER_TEXT = "delay-free controller kappa: " + ", ".join(CONTROLLERS) + ", or module:Class"


def limit_names(system: System) -> list[tuple[str, str]]:
    """(magnitude, rate) parameter names per input: ``max_<input>``, ``max_<input>_rate``."""
    return [(f"max_{name}", f"max_{name}_rate") for name in system.input_names]


def command_limits(system: System, values: dict[str, float]) -> CommandLimits:
    """The command limits of the limit parameters' values (by name)."""
    names = limit_names(system)
    return CommandLimits(
        tuple(values[mag] for mag, _ in names),
        tuple(values[rate] for _, rate in names),
    )


def parameter_table(system: System) -> list[Param]:
    """The predictor node's parameters (the supervisor's are declared by Supervision)."""
    limits = [
        Param(key, 0.0, f"{what} limit of {unit} (0 = no limit)", float_range=(0.0, 1e9)).live()
        for (mag, rate), name in zip(limit_names(system), system.input_names, strict=True)
        for key, what, unit in ((mag, "magnitude", name), (rate, "rate", f"{name} per s"))
    ]
    return [
        SYSTEM_PARAM,
        Param("controller", system.default_controller, CONTROLLER_TEXT),
        DT_PARAM,
        delays_param(system),
        ROBOT_MODEL_PARAM,
        initial_history_param(system, "commands assumed in flight before the first one"),
        Param("dx", DX, "fixed_point grid spacing (1/N)", float_range=(1e-5, 0.5)).live(),
        Param(
            "model_paths",
            [""],
            "checkpoints of a neural predictor, one per P_i (empty: the shipped models)",
        ).live(),
        Param("predictor", "exact", "predictor, settable live", choices=PREDICTORS).live(),
        USE_STAMPED_PARAM,
        ODOM_FRAME_PARAM.live("expected odometry frame"),
        BASE_FRAME_PARAM.live("expected child frame"),
        Param(
            "odom_timeout",
            ODOM_TIMEOUT,
            "wall seconds without sane odometry before a zero command",
            float_range=(1e-3, 3600.0),
        ).live(),
        *limits,
        Param("publish_predictions", True, "publish prediction_i").live(),
        Param(
            "prediction_period",
            1,
            "publish prediction_i on the steps k that are multiples of this (1: every step)",
            int_range=(1, 1_000_000),
        ).live(),
        Param(
            "status_period",
            1,
            "publish predictor/status on the steps k that are multiples of this; its e_i is then "
            "the largest since the previous row, its fault_flags their union (1: every step)",
            int_range=(1, 1_000_000),
        ),
        Param(
            "trigger",
            "odom",
            "control step per odometry message (odom) or every dt on the node's clock (timer)",
            choices=TRIGGERS,
        ),
        Param(
            "odom_backlog",
            "all",
            "odom trigger: every odometry message is a step (all), or when several wait only "
            "the newest, the older dropped and counted (latest: realtime at a rate the node "
            "cannot sustain)",
            choices=ODOM_BACKLOG,
        ),
        Param(
            "max_odom_age",
            0.5,
            "timer: odometry older than this (s, node's clock) is not used",
            float_range=(1e-3, 60.0),
        ),
        Param(
            "future_tolerance",
            0.05,
            "timer: odometry stamped over dt + this (s) ahead of the node's clock is rejected",
            float_range=(0.0, 3600.0),
        ).live(),
        *reference_params(),
        *estimate_params(),
        DIAGNOSTICS_PERIOD_PARAM,
        SUMMARY_FILE_PARAM,
    ]


def initial_counters(odom_backlog: str, timer_mode: bool, sim_time: bool) -> dict[str, int]:
    """The node's counters, all zero, in the order the summary and diagnostics list them."""
    counters: dict[str, int] = {
        "steps": 0,
        "timeouts": 0,
        "limited": 0,
        "nonfinite_cmd": 0,
        "gaps": 0,
        **{f"odom_{f}": 0 for f in ODOM_FAULTS},
    }
    if odom_backlog == "latest":
        counters["odom_dropped"] = 0
    if timer_mode:
        counters.update({f"odom_{f}": 0 for f in TIMER_FAULTS})
        counters.update(clock_jumps=0, skipped_steps=0)
    elif sim_time:
        counters["clock_jumps"] = 0
    return counters
