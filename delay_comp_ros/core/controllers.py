"""Delay-free controllers kappa_i(X, t) (paper Assumption 1), all m at once."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any

import numba
import numpy as np

from delay_comp_ros.core import references as refs
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.types import FloatArray

#: numba kernel signature: kappa_kernel(x (n,), t, out (m,)) writes kappa_1..kappa_m into out;
#: a controller with ``kappa_params`` has kappa_kernel(x, t, params, out) instead.
KappaKernel = Any


class Controller(ABC):
    """kappa(x, t) -> (..., m): the delay-free feedback for every input."""

    name: str = "controller"
    m: int
    #: number of time-feature channels (what a learned P_i, i >= 2, needs to see of the time)
    n_time_features: int = 0

    @abstractmethod
    def __call__(self, x: FloatArray, t: FloatArray | float) -> FloatArray:
        """All kappa_i at states x (..., n) and times t (broadcast to x's batch shape)."""

    def time_features(self, t: FloatArray | float) -> FloatArray:
        """Channels of t that the controller depends on, shape (..., n_time_features)."""
        return np.zeros((*np.shape(t), 0))

    @property
    def kappa_kernel(self) -> KappaKernel | None:
        """A numba kernel of ``__call__`` for one state, or None to use numpy."""
        return None

    @property
    def kappa_params(self) -> FloatArray | None:
        """The parameter array a 4-argument kappa kernel reads, read at every call; None if
        the kernel takes none (the 3-argument form)."""
        return None


@numba.njit(cache=True)
def pomet_kernel(x: FloatArray, t: float, out: FloatArray) -> None:
    """Pomet's time-varying unicycle controller (SPEC §2) for one state."""
    c, s = np.cos(x[2]), np.sin(x[2])
    p = x[0] * c + x[1] * s
    q = x[0] * s - x[1] * c
    c3, s3 = np.cos(3.0 * t), np.sin(3.0 * t)
    omega = -5.0 * p * p * c3 - p * q * (1.0 + 25.0 * c3 * c3) - x[2]
    out[0] = omega
    out[1] = -p + 5.0 * q * (s3 - c3) + q * omega


class Pomet(Controller):
    """Pomet (1992) controller as in Bekiaris-Liberis & Krstic (2016, §V): (omega, v)."""

    name = "pomet"
    m = 2
    n_time_features = 2

    def __call__(self, x: FloatArray, t: FloatArray | float) -> FloatArray:
        c, s = np.cos(x[..., 2]), np.sin(x[..., 2])
        p = x[..., 0] * c + x[..., 1] * s
        q = x[..., 0] * s - x[..., 1] * c
        c3, s3 = np.cos(3.0 * np.asarray(t)), np.sin(3.0 * np.asarray(t))
        omega = -5.0 * p * p * c3 - p * q * (1.0 + 25.0 * c3 * c3) - x[..., 2]
        v = -p + 5.0 * q * (s3 - c3) + q * omega
        return np.stack(np.broadcast_arrays(omega, v), axis=-1)

    def time_features(self, t: FloatArray | float) -> FloatArray:
        t = np.asarray(t, dtype=np.float64)
        return np.stack([np.cos(3.0 * t), np.sin(3.0 * t)], axis=-1)

    @property
    def kappa_kernel(self) -> KappaKernel:
        return pomet_kernel


@numba.njit(cache=True)
def chain3_kernel(x: FloatArray, t: float, out: FloatArray) -> None:
    """Feedback-linearising controller of Chain3: closed loop x' = -x."""
    out[0] = -x[0]
    out[1] = -x[1] - x[0] * x[2]
    out[2] = -x[2] - np.sin(x[0]) * x[1]


class Chain3Controller(Controller):
    """u1 = -x1, u2 = -x2 - x1 x3, u3 = -x3 - sin(x1) x2 (time invariant)."""

    name = "chain3"
    m = 3

    def __call__(self, x: FloatArray, t: FloatArray | float) -> FloatArray:
        return np.stack(
            [
                -x[..., 0],
                -x[..., 1] - x[..., 0] * x[..., 2],
                -x[..., 2] - np.sin(x[..., 0]) * x[..., 1],
            ],
            axis=-1,
        )

    @property
    def kappa_kernel(self) -> KappaKernel:
        return chain3_kernel


class FunctionController(Controller):
    """A user-supplied kappa(x, t) -> (..., m) in numpy."""

    def __init__(
        self, kappa: Callable[[FloatArray, Any], FloatArray], m: int, name: str = "custom"
    ) -> None:
        self._kappa = kappa
        self.m, self.name = m, name

    def __call__(self, x: FloatArray, t: FloatArray | float) -> FloatArray:
        return np.asarray(self._kappa(x, t), dtype=np.float64)


@numba.njit(cache=True)
def _scaled(v: float, w: float, v_max: float, w_max: float, out: FloatArray) -> None:
    """(omega, v) scaled by one factor so that |v| <= v_max and |omega| <= w_max (0 = off)."""
    c = 1.0
    if v_max > 0.0 and abs(v) > v_max:
        c = v_max / abs(v)
    if w_max > 0.0 and abs(w) * c > w_max:
        c = w_max / abs(w)
    out[0] = w * c
    out[1] = v * c


@numba.njit(cache=True)
def polar_law(xg: float, yg: float, phi: float, params: FloatArray, out: FloatArray) -> None:
    """Aicardi et al. (1995) polar-coordinate law at the pose (xg, yg, phi) in the goal's frame.

    e = |p|, theta = atan2(-y, -x) (bearing of the goal), alpha = theta - phi:
    v = gamma e cos(alpha), omega = k alpha + gamma cos(alpha) sinc(alpha) (alpha + h theta).
    Below e_min it turns on the spot onto the goal heading (omega = -k_rot phi); both commands
    are scaled by one factor to the speed limits, which keeps the Lyapunov decrease.
    """
    e = np.sqrt(xg * xg + yg * yg)
    if e < params[refs.IDX_EMIN]:
        v = 0.0
        w = -params[refs.IDX_KROT] * refs.wrap_kernel(phi)
    else:
        theta = np.arctan2(-yg, -xg)
        alpha = refs.wrap_kernel(theta - phi)
        ca = np.cos(alpha)
        sinc = np.sin(alpha) / alpha if abs(alpha) > 1e-9 else 1.0
        gamma = params[refs.IDX_GAMMA]
        v = gamma * e * ca
        w = params[refs.IDX_K] * alpha + gamma * ca * sinc * (alpha + params[refs.IDX_H] * theta)
    _scaled(v, w, params[refs.IDX_VMAX], params[refs.IDX_WMAX], out)


@numba.njit(cache=True)
def guided_kernel(x: FloatArray, t: float, params: FloatArray, out: FloatArray) -> None:
    """The unicycle's laws with a reference r(t) read at t (layout: core/references.py)."""
    law = int(params[refs.IDX_LAW])
    if law == refs.LAW_BASE:
        pomet_kernel(x, t, out)
        return
    if law == refs.LAW_HOLD:
        out[0] = 0.0
        out[1] = 0.0
        return
    xr, yr, thr, vr, wr, active = refs.reference_at(params, t)
    dx, dy = x[0] - xr, x[1] - yr
    c, s = np.cos(thr), np.sin(thr)
    if law == refs.LAW_KANAYAMA and active > 0.0:
        # Kanayama et al. (1990): the error in the robot's frame, feed-forward plus feedback
        ct, st = np.cos(x[2]), np.sin(x[2])
        ex, ey = -(ct * dx + st * dy), st * dx - ct * dy
        eth = thr - x[2]
        v = vr * np.cos(eth) + params[refs.IDX_KX] * ex
        w = wr + vr * (params[refs.IDX_KY] * ey + params[refs.IDX_KTH] * np.sin(eth))
        _scaled(v, w, params[refs.IDX_VMAX], params[refs.IDX_WMAX], out)
        return
    xg, yg = c * dx + s * dy, -s * dx + c * dy
    if law == refs.LAW_POMET_GOAL:
        pomet_kernel(np.array((xg, yg, x[2] - thr)), t, out)
        return
    polar_law(xg, yg, x[2] - thr, params, out)


#: goal laws by name, and what the node does without a goal or reference. ``approach`` drives a
#: path planned into the goal (core/approach.py, by the caller, who knows the robot's pose); a
#: bare goal under it (no pose yet to plan from) is regulated by the polar law.
GOAL_LAWS = {"polar": refs.LAW_POLAR, "pomet": refs.LAW_POMET_GOAL, "approach": refs.LAW_POLAR}
WITHOUT_REFERENCE = {"origin": refs.LAW_BASE, "hold": refs.LAW_HOLD}
#: default gains: polar law (gamma 1/s, k 1/s, h, e_min m, k_rot 1/s), Kanayama (Kx 1/s,
#: Ky 1/m^2, Ktheta 1/m), speed limits (m/s, rad/s; 0 = off)
DEFAULT_GAINS = {
    "gamma": 1.5,
    "k": 4.0,
    "h": 1.5,
    "e_min": 1e-3,
    "k_rot": 2.0,
    "kx": 10.0,
    "ky": 64.0,
    "ktheta": 16.0,
    "v_max": 1.0,
    "w_max": 3.0,
}
_GAIN_INDEX = {
    "gamma": refs.IDX_GAMMA,
    "k": refs.IDX_K,
    "h": refs.IDX_H,
    "e_min": refs.IDX_EMIN,
    "k_rot": refs.IDX_KROT,
    "kx": refs.IDX_KX,
    "ky": refs.IDX_KY,
    "ktheta": refs.IDX_KTH,
    "v_max": refs.IDX_VMAX,
    "w_max": refs.IDX_WMAX,
}


class GuidedController(Controller):
    """The unicycle's controller with a goal pose or a timed reference r(t) (SPEC §6).

    Without one it is Pomet's law to the origin (``without="origin"``, the paper's) or zero
    commands (``"hold"``). A goal is regulated in its own frame by ``goal_law`` (``polar``, the
    default, or ``pomet``); a timed reference is tracked by Kanayama's law, and held at its
    first / last pose (by the goal law) before it starts and after it ends. kappa(x, t) reads
    r(t), so u_i = kappa_i(P_i, t + D_i) reads the reference D_i ahead, and the cascade reads
    it at every predicted time. ``set_reference`` takes effect at the next call.

    A learned P_i (i >= 2) embeds the steering it was trained with (``learned_with``, Pomet's
    to the origin; its time channels are Pomet's): right without a reference only.
    """

    name = "guided"
    m = 2
    n_time_features = 2
    learned_with = "pomet"

    def __init__(
        self,
        goal_law: str = "polar",
        without: str = "origin",
        gains: dict[str, float] | None = None,
    ) -> None:
        if goal_law not in GOAL_LAWS:
            raise ConfigError(
                f"goal_law: {goal_law!r} not accepted; give one of {', '.join(GOAL_LAWS)}"
            )
        if without not in WITHOUT_REFERENCE:
            raise ConfigError(
                f"without_goal: {without!r} not accepted; give one of "
                f"{', '.join(WITHOUT_REFERENCE)}"
            )
        self.goal_law, self.without = goal_law, without
        self.gains = {**DEFAULT_GAINS, **(gains or {})}
        for key, value in self.gains.items():
            if key not in _GAIN_INDEX:
                raise ConfigError(f"gains: unknown {key!r}; accepted: {', '.join(_GAIN_INDEX)}")
            if not (np.isfinite(value) and value >= 0):
                raise ConfigError(f"{key}: {value!r} not accepted; give a finite number >= 0")
        self.reference: refs.Reference | None = None
        self._params = self._encode(None)

    def _encode(self, reference: refs.Reference | None) -> FloatArray:
        head = np.zeros(refs.IDX_KIND)
        for key, value in self.gains.items():
            head[_GAIN_INDEX[key]] = value
        if reference is None:
            head[refs.IDX_LAW] = WITHOUT_REFERENCE[self.without]
            tail = refs.goal(0.0, 0.0, 0.0).encoded()
        else:
            head[refs.IDX_LAW] = (
                GOAL_LAWS[self.goal_law] if reference.is_goal else refs.LAW_KANAYAMA
            )
            tail = reference.encoded()
        return np.concatenate([head, tail])

    def set_reference(self, reference: refs.Reference | None) -> None:
        """Follow this goal or timed reference from the next call (None: the behaviour without)."""
        self._params = self._encode(reference)
        self.reference = reference

    @property
    def kappa_params(self) -> FloatArray:
        """The parameter array the kernel reads (law, gains, reference)."""
        return self._params

    def __call__(self, x: FloatArray, t: FloatArray | float) -> FloatArray:
        x = np.asarray(x, dtype=np.float64)
        tt = np.asarray(t, dtype=np.float64)
        batch = np.broadcast_shapes(x.shape[:-1], tt.shape)
        xs = np.broadcast_to(x, (*batch, 3)).reshape(-1, 3)
        ts = np.broadcast_to(tt, batch).reshape(-1)
        out = np.empty((xs.shape[0], 2))
        params = self._params
        for j in range(xs.shape[0]):
            guided_kernel(np.ascontiguousarray(xs[j]), float(ts[j]), params, out[j])
        return out.reshape(*batch, 2)

    def time_features(self, t: FloatArray | float) -> FloatArray:
        t = np.asarray(t, dtype=np.float64)
        return np.stack([np.cos(3.0 * t), np.sin(3.0 * t)], axis=-1)

    @property
    def kappa_kernel(self) -> KappaKernel:
        return guided_kernel
