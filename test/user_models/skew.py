"""A nonlinear plant with two inputs that the package does not ship, and its controller.

x1' = -0.5 x1 + sin(x2) + u1,  x2' = x3,  x3' = x1 x2 + u2; the controller makes the delay-free
closed loop x1' = -x1, x2'' = -2 x2' - x2. Only f and kappa are given: the numpy path runs it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from delay_comp_ros.core.controllers import Controller
from delay_comp_ros.core.systems import System


class SkewPlant(System):
    """The plant above (n = 3, m = 2), integrated with the generic RK4 step."""

    name = "skew"
    n = 3
    m = 2
    state_names = ("x1", "x2", "x3")
    input_names = ("u1", "u2")
    default_controller = "user_models.skew:SkewController"
    default_delays = (0.2, 0.5)
    default_x0 = (0.6, -0.4, 0.3)
    substeps = 2

    def f(self, x: Any, u: Any) -> Any:
        return np.stack(
            [
                -0.5 * x[..., 0] + np.sin(x[..., 1]) + u[..., 0],
                x[..., 2],
                x[..., 0] * x[..., 1] + u[..., 1],
            ],
            axis=-1,
        )


class SkewController(Controller):
    """u1 = -0.5 x1 - sin(x2), u2 = -x1 x2 - x2 - 2 x3 (time invariant)."""

    name = "skew"
    m = 2

    def __call__(self, x: Any, t: Any) -> Any:
        u1 = -0.5 * x[..., 0] - np.sin(x[..., 1])
        u2 = -x[..., 0] * x[..., 1] - x[..., 1] - 2.0 * x[..., 2]
        return np.stack(np.broadcast_arrays(u1, u2), axis=-1)
