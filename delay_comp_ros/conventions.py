"""Conventions of the ROS interface without rclpy: topics, frames, status rows, stamps, yaw, Twist.

Every topic name and frame the nodes, the recordings and the command line use is defined here.
Topic names are relative (namespace and remap them as usual) except ``/clock`` and
``/diagnostics``. State X = (x, y, theta) <-> nav_msgs/Odometry pose (yaw quaternion); command
u <-> Twist: u_1 = angular.z, u_2 = linear.x, then the fields of ``CMD_FIELDS`` in order.
"""

from __future__ import annotations

import math

TWO_PI = 2.0 * math.pi
NS = 1_000_000_000

# -- topics ----------------------------------------------------------------------------------
ODOM_TOPIC = "odom"
CMD_TOPIC = "cmd_vel"
APPLIED_TOPIC = "applied_cmd"
STATUS_TOPIC = "predictor/status"
ESTIMATE_TOPIC = "predictor/delay_estimate"  # Float64MultiArray: the delay estimate rows
CLOCK_TOPIC = "/clock"
DIAGNOSTICS_TOPIC = "/diagnostics"
GOAL_TOPIC = "goal_pose"  # geometry_msgs/PoseStamped: a goal pose (RViz's "2D Goal Pose")
REFERENCE_PATH_TOPIC = "reference_path"  # nav_msgs/Path: a timed path to follow
FOLLOWED_TOPIC = "predictor/reference"  # nav_msgs/Path: the goal (1 pose) or reference followed

# -- frames (REP-105) --------------------------------------------------------------------------
ODOM_FRAME = "odom"
BASE_FRAME = "base_link"

# -- predictor/status: fault_flags bits --------------------------------------------------------
FLAG_LIMITED = 1  # the command was clipped by a magnitude or rate limit
FLAG_NONFINITE_CMD = 2  # the predictor gave a non-finite command: zero sent instead
FLAG_GAP = 4  # steps were missing since the previous odometry
FLAG_RESUMED = 8  # first step after an odometry timeout
FLAG_FALLBACK = 16  # the fallback (exact) predictor computed this step's command
FLAG_SWITCH = 32  # the supervisor switched on this step

#: Twist fields carrying u_1, u_2, ... (u_1 = omega, u_2 = v for the unicycle).
CMD_FIELDS: tuple[tuple[str, str], ...] = (
    ("angular", "z"),
    ("linear", "x"),
    ("linear", "y"),
    ("linear", "z"),
    ("angular", "x"),
    ("angular", "y"),
)


def prediction_topic(i: int) -> str:
    """Topic of P_{i+1} (i counts from 0): ``prediction_1``, ``prediction_2``, ..."""
    return f"prediction_{i + 1}"


def status_labels(m: int) -> list[str]:
    """Column labels of a predictor/status row for m inputs."""
    return ["t", "compute_ms", *(f"e_{i + 1}" for i in range(m)), "fault_flags"]


def dt_to_ns(dt: float) -> int:
    """The step length in integer nanoseconds (stamps are exact multiples of it)."""
    return int(round(dt * NS))


def yaw_quaternion(yaw: float) -> tuple[float, float]:
    """(z, w) of the rotation by yaw about z; NaN for a heading that is not finite (a diverged
    prediction is published as not finite, never raised on)."""
    if not math.isfinite(yaw):
        return math.nan, math.nan
    half = 0.5 * yaw
    return math.sin(half), math.cos(half)


def quaternion_yaw(x: float, y: float, z: float, w: float) -> float:
    """Yaw of a quaternion in (-pi, pi]."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def unwrap(yaw: float, previous: float) -> float:
    """The angle equal to yaw modulo 2 pi that is nearest to previous."""
    return yaw + TWO_PI * round((previous - yaw) / TWO_PI)


#: states an Odometry carries: position x, y and the yaw (n of every recorded state)
ODOM_STATES = 3
