"""The simulator node's parameters (after ``system``): stepping, episode, realism, start-up."""

from __future__ import annotations

from delay_comp_ros.core import defaults
from delay_comp_ros.core.systems import System
from delay_comp_ros.nodes.params import (
    BASE_FRAME_PARAM,
    DIAGNOSTICS_PERIOD_PARAM,
    DT_PARAM,
    ODOM_FRAME_PARAM,
    ROBOT_MODEL_PARAM,
    STARTUP_TIMEOUT_PARAM,
    SUMMARY_FILE_PARAM,
    USE_STAMPED_PARAM,
    Param,
    delays_param,
    initial_history_param,
)
from delay_comp_ros.nodes.physics_params import PLANT_PARAMS

MODES = ("lockstep", "realtime")
HOLD_POLICIES = ("hold_last", "zero")


def simulator_params(system: System) -> tuple[Param, ...]:
    """The simulator's parameters (after ``system``) for a system."""
    return (
        Param("mode", "lockstep", "stepping", choices=MODES),
        DT_PARAM,
        delays_param(system),
        ROBOT_MODEL_PARAM,
        Param(
            "delay_schedule",
            "",
            "YAML file of time-varying delays D_i(t) the plant follows (empty: the delays)",
        ),
        Param("T", defaults.T, "episode length, s (0: no end)", float_range=(0.0, 1e9)),
        Param("x0", list(system.default_x0), "initial state", size=system.n),
        initial_history_param(system, "commands applied before the first"),
        Param(
            "noise",
            0.0,
            "uniform disturbance amplitude on dX/dt (0 = off)",
            float_range=(0.0, 1e3),
        ),
        Param("seed", 0, "disturbance (and link jitter) seed", int_range=(0, 2**31 - 1)),
        Param(
            "odom_rate",
            0.0,
            "odometry rate, Hz (0: every step)",
            float_range=(0.0, 1e6),
        ),
        Param(
            "odom_latency",
            0.0,
            "s from an odometry sample to its publication (rounded to steps)",
            float_range=(0.0, 3600.0),
        ),
        Param(
            "link_delay",
            0.0,
            "realtime: wall s each received command is held back",
            float_range=(0.0, 3600.0),
        ),
        Param(
            "link_jitter",
            0.0,
            "realtime: extra hold-back |U(-j, j)| s per command (seeded)",
            float_range=(0.0, 3600.0),
        ),
        USE_STAMPED_PARAM,
        ODOM_FRAME_PARAM,
        BASE_FRAME_PARAM,
        Param(
            "lockstep_timeout",
            1.0,
            "lockstep: wall seconds to wait for the command of a step",
            float_range=(1e-4, 3600.0),
            read_only=False,
        ),
        Param(
            "hold_policy",
            "hold_last",
            "command used on a lockstep miss or a rejected command",
            choices=HOLD_POLICIES,
            read_only=False,
        ),
        Param(
            "wait_for_subscribers",
            1,
            "odom subscribers (and a cmd_vel publisher) to wait for before step 0",
            int_range=(0, 100),
        ),
        STARTUP_TIMEOUT_PARAM,
        Param("publish_clock", True, "publish /clock (sim time = k dt)"),
        DIAGNOSTICS_PERIOD_PARAM,
        SUMMARY_FILE_PARAM,
        *PLANT_PARAMS,
    )
