"""A goal reached along a planned path (goal law ``approach``): the robot drives a cubic Hermite
curve from its pose to a point ``lead`` behind the goal, then the straight line into it slower,
from rest to rest within an acceleration, and holds the goal by the tracking law (docs/goals.md).

A skid-steer base cannot turn on the spot about its centre (it pivots and slides); an approach
ends with its heading already the goal's, so no turn is left to make at the goal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from delay_comp_ros.core import references as refs
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.types import FloatArray

#: points of the curve and of the line that the poses are placed on
CURVE_SAMPLES, LINE_SAMPLES = 400, 100
#: s between the path's poses (it is linear between them)
POSE_PERIOD = 0.05
#: below this distance to the goal (m) no path is planned: the goal itself is returned (under
#: goal_law approach the polar law regulates it, turning on the spot to its heading)
MIN_DISTANCE = 0.01


@dataclass(frozen=True)
class ApproachSettings:
    """Cruise speed (m/s), acceleration and deceleration (m/s^2), the straight run into the
    goal (m, at most the distance), the curve's tangent length (times the distance) and the
    speed on the straight run (m/s; 0: the cruise speed)."""

    speed: float = 0.25
    accel: float = 0.3
    lead: float = 1.5
    tangent: float = 1.0
    final_speed: float = 0.1

    def __post_init__(self) -> None:
        if not isinstance(self.final_speed, int | float) or not 0.0 <= self.final_speed <= 10.0:
            raise ConfigError(
                f"approach final_speed: {self.final_speed!r} not accepted; give [0, 10] "
                "(0: the cruise speed)"
            )
        for name, high in (("speed", 10.0), ("accel", 20.0), ("lead", 100.0), ("tangent", 5.0)):
            value = getattr(self, name)
            if not isinstance(value, int | float) or not math.isfinite(value):
                raise ConfigError(f"approach {name}: {value!r} not accepted; give a number")
            if not 0.0 < value <= high:
                raise ConfigError(f"approach {name}: {value!r} not accepted; give (0, {high:g}]")

    @classmethod
    def from_dict(cls, data: dict[str, Any] | None) -> ApproachSettings:
        """From a mapping of the fields (None: the defaults); an unknown key is refused."""
        data = dict(data or {})
        unknown = sorted(set(data) - set(cls.__dataclass_fields__))
        if unknown:
            raise ConfigError(
                f"approach: unknown {', '.join(map(repr, unknown))}; accepted: "
                f"{', '.join(cls.__dataclass_fields__)}"
            )
        return cls(**data)


def hermite(p0: FloatArray, m0: FloatArray, p1: FloatArray, m1: FloatArray) -> FloatArray:
    """CURVE_SAMPLES points of the cubic Hermite curve from p0 (tangent m0) to p1 (m1)."""
    s = np.linspace(0.0, 1.0, CURVE_SAMPLES)[:, None]
    s2, s3 = s * s, s * s * s
    return (
        (2 * s3 - 3 * s2 + 1) * p0
        + (s3 - 2 * s2 + s) * m0
        + (-2 * s3 + 3 * s2) * p1
        + (s3 - s2) * m1
    )


def trapezoid_arc(
    length: float, speed: float, accel: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(times, arc lengths, speeds) every POSE_PERIOD s (and at the end) of a run of
    ``length`` from rest to rest at most ``speed``, accelerating and braking at ``accel``."""
    ramp = speed / accel
    ramp_arc = 0.5 * accel * ramp * ramp
    if 2.0 * ramp_arc > length:  # no cruise: accelerate to the middle, brake from it
        ramp_arc, ramp = 0.5 * length, math.sqrt(length / accel)
        speed = accel * ramp
    total = 2.0 * ramp + (length - 2.0 * ramp_arc) / speed
    times = np.r_[np.arange(0.0, total, POSE_PERIOD), total]
    if times[-1] - times[-2] < 0.5 * POSE_PERIOD:  # no sliver of a last segment
        times = np.delete(times, -2)
    left = total - times
    arc = np.where(
        times <= ramp,
        0.5 * accel * times * times,
        np.where(
            left <= ramp,
            length - 0.5 * accel * left * left,
            ramp_arc + speed * (times - ramp),
        ),
    )
    speeds = np.minimum(np.minimum(accel * times, accel * left), speed)
    return times, np.minimum(arc, length), np.maximum(speeds, 0.0)


def profile_arc(
    along: FloatArray, line_start: float, speed: float, final: float, accel: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(times, arc lengths, speeds) every POSE_PERIOD s of a run along the points at arc lengths
    ``along``, from rest to rest: at most ``speed`` before ``line_start`` and ``final`` after,
    accelerating and braking at ``accel`` (each piece between points at constant acceleration)."""
    limit = np.where(along < line_start, speed, final)
    ds = np.diff(along)
    v = limit.astype(np.float64)
    v[0] = 0.0
    for i in range(1, v.size):  # forward: as fast as the acceleration allows
        v[i] = min(v[i], math.sqrt(v[i - 1] ** 2 + 2.0 * accel * ds[i - 1]))
    v[-1] = 0.0
    for i in range(v.size - 2, -1, -1):  # backward: able to brake for what follows
        v[i] = min(v[i], math.sqrt(v[i + 1] ** 2 + 2.0 * accel * ds[i]))
    at = np.r_[0.0, np.cumsum(ds / np.maximum(0.5 * (v[1:] + v[:-1]), 1e-12))]
    times = np.r_[np.arange(0.0, at[-1], POSE_PERIOD), at[-1]]
    if times[-1] - times[-2] < 0.5 * POSE_PERIOD:  # no sliver of a last segment
        times = np.delete(times, -2)
    arc = np.asarray(np.interp(times, at, along), dtype=np.float64)
    speeds = np.asarray(np.interp(times, at, v), dtype=np.float64)
    return times, arc, speeds


def approach_path(
    start: ArrayLike,
    goal: ArrayLike,
    t0: float,
    settings: ApproachSettings | None = None,
) -> refs.Reference:
    """The approach from the pose ``start`` (x, y, theta) to ``goal`` starting at time t0: a
    reference of kind KIND_APPROACH, or the goal itself when it is closer than MIN_DISTANCE."""
    cfg = settings or ApproachSettings()
    x0 = np.asarray(start, dtype=np.float64)
    xg = np.asarray(goal, dtype=np.float64)
    if x0.shape != (3,) or xg.shape != (3,) or not np.all(np.isfinite(np.r_[x0, xg])):
        raise ConfigError(
            f"approach: start {x0.tolist()} and goal {xg.tolist()} not accepted; give two "
            "finite poses x, y, theta"
        )
    distance = float(np.hypot(*(xg[:2] - x0[:2])))
    if distance < MIN_DISTANCE:
        return refs.goal(*xg.tolist())
    heading = np.array([math.cos(xg[2]), math.sin(xg[2])])
    lead = min(cfg.lead, distance)
    pre = xg[:2] - lead * heading
    span = cfg.tangent * float(np.hypot(*(pre - x0[:2])))
    curve = hermite(
        x0[:2], span * np.array([math.cos(x0[2]), math.sin(x0[2])]), pre, span * heading
    )
    line = pre + np.linspace(0.0, 1.0, LINE_SAMPLES)[1:, None] * (xg[:2] - pre)
    points = np.vstack([curve, line])
    steps = np.hypot(*np.diff(points, axis=0).T)
    points = points[np.r_[True, steps > 1e-12]]  # no repeated points
    along = np.r_[0.0, np.cumsum(np.hypot(*np.diff(points, axis=0).T))]
    if 0.0 < cfg.final_speed < cfg.speed:  # slower on the straight run
        line_start = float(along[-1]) - lead
        times, arc, speeds = profile_arc(along, line_start, cfg.speed, cfg.final_speed, cfg.accel)
    else:
        times, arc, speeds = trapezoid_arc(float(along[-1]), cfg.speed, cfg.accel)
    xy = np.stack([np.interp(arc, along, points[:, k]) for k in (0, 1)], axis=1)
    times = t0 + times
    chord = np.arctan2(*np.diff(xy, axis=0).T[::-1])
    theta = np.unwrap(np.r_[x0[2], chord[1:], xg[2]])  # the poses' own headings at both ends
    theta[-1] = theta[-2] + refs.wrap(float(xg[2] - theta[-2]))
    path = refs.sampled_path(times, xy[:, 0], xy[:, 1], theta)
    turn = np.gradient(theta, times)
    turn[[0, -1]] = 0.0  # at rest at both ends
    label = (
        f"approach to ({xg[0]:g}, {xg[1]:g}, {xg[2]:g}), {along[-1]:.2f} m, "
        f"{times[0]:g}..{times[-1]:.2f} s"
    )
    return refs.Reference(refs.KIND_APPROACH, (*path.data, *speeds, *turn), label)
