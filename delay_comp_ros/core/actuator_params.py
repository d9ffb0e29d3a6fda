"""An actuator model as the numbers the compiled cascade reads (``cascade_actuated``)."""

from __future__ import annotations

import numpy as np

from delay_comp_ros.core.actuators import ActuatorModel
from delay_comp_ros.core.types import FloatArray

#: columns: gain, has lag, pole a, has rate limit, min rate, max rate, has saturation, min, max,
#: tau (the pole of a piece shorter than dt off the grid)
COLUMNS = 10


def actuator_params(model: ActuatorModel, dt: float) -> FloatArray:
    """(m, COLUMNS): each input's gain, lag pole exp(-dt / tau), rate limit and saturation."""
    out = np.zeros((model.m, COLUMNS))
    for i, actuator in enumerate(model.inputs):
        out[i, 0] = actuator.gain
        out[i, 1], out[i, 2] = float(actuator.tau > 0.0), actuator.pole(dt)
        out[i, 9] = actuator.tau
        lim = actuator.limiter
        if lim is not None and lim.max_acceleration is not None:
            out[i, 3:6] = 1.0, lim.min_acceleration, lim.max_acceleration
        if lim is not None and lim.max_velocity is not None:
            out[i, 6:9] = 1.0, lim.min_velocity, lim.max_velocity
    return out
