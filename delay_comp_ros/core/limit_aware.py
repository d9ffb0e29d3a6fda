"""The unicycle laws' gains within the robot's actuator limits (docs/goals.md, "Actuator limits").

A feedback law asks command rates that grow with the square of its bandwidth (a rate of change
of a command that is itself a bandwidth times an error). With a rate limit a_i on input i below
what the default gains ask (``DEMANDED_RATE``), every gain is scaled by one bandwidth factor
c = min(1, min_i sqrt(a_i / demanded_i)) to the power of its unit (1/s: c, 1/m^2: c^2; h is
dimensionless), so that the law asks no more than the robot can do; a saturation bound below the
law's speed limit becomes that limit (the law then scales both commands by one factor,
``controllers._scaled``, instead of the actuator clipping one axis).
"""

from __future__ import annotations

import math

from delay_comp_ros.core.actuators import ActuatorModel
from delay_comp_ros.core.controllers import DEFAULT_GAINS

__all__ = ["DEMANDED_RATE", "bandwidth", "limit_aware_gains"]

#: the largest command rates (omega: rad/s^2, v: m/s^2) the default gains ask on the figure-eight
#: of docs/goals.md (size 1 m, 0.5 m/s, from (0, 0, 0.785), exact predictor, dt 10 ms)
DEMANDED_RATE = (8.1, 6.3)
#: each gain's power of the bandwidth factor (its unit: 1/s -> 1, 1/m^2 -> 2, 1/m -> 1)
POWER = {"gamma": 1, "k": 1, "k_rot": 1, "kx": 1, "ky": 2, "ktheta": 1}
#: the speed limit of each input (omega, v)
SPEED_LIMIT = ("w_max", "v_max")


def bandwidth(model: ActuatorModel) -> float:
    """c in (0, 1]: 1 unless a rate limit is below what the default gains ask."""
    c = 1.0
    for actuator, demanded in zip(model.inputs, DEMANDED_RATE, strict=False):
        lim = actuator.limiter
        if (
            lim is not None
            and lim.max_acceleration is not None
            and lim.min_acceleration is not None
        ):
            rate = min(abs(lim.min_acceleration), abs(lim.max_acceleration))
            c = min(c, math.sqrt(rate / demanded))
    return c


def limit_aware_gains(
    model: ActuatorModel | None, gains: dict[str, float] | None = None
) -> dict[str, float]:
    """The laws' gains (the defaults, then ``gains``) within the model's limits (None: as given)."""
    out = {**DEFAULT_GAINS, **(gains or {})}
    if model is None:
        return out
    c = bandwidth(model)
    for key, power in POWER.items():
        out[key] *= c**power
    for key, actuator in zip(SPEED_LIMIT, model.inputs, strict=False):
        lim = actuator.limiter
        if lim is not None and lim.max_velocity is not None and lim.min_velocity is not None:
            bound = min(abs(lim.min_velocity), abs(lim.max_velocity))
            out[key] = bound if out[key] == 0.0 else min(out[key], bound)
    return out
