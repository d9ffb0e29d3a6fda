"""A skid-steer base: the unicycle of the point it turns about, seen from its base frame.

A skid-steer base turns about a point on its long axis (near its centre of mass), not about its
base frame. With that point ``icr_offset`` = d behind the base frame (d > 0), the point is a
unicycle and the base frame slides sideways at d omega:

    x' = v cos(theta) - d omega sin(theta),  y' = v sin(theta) + d omega cos(theta),
    theta' = omega.

One step under held inputs is exact: to the point, the unicycle's arc, back to the base frame.
The step kernel is compiled with d in it: ``skid_step_kernel(d)`` writes a module holding d as
a constant into the kernel cache folder (kernels.kernel_cache_dir), so that numba caches it
there, one per d.
"""

from __future__ import annotations

import hashlib
import math
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from delay_comp_ros.core import kernels, systems
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.types import FloatArray

#: the largest |icr_offset| accepted, m
MAX_OFFSET = 2.0

_KERNEL = '''"""A skid-steer step kernel, its offset compiled in (core/skid_steer.py); {digest}."""
import math

import numba

from delay_comp_ros.core.systems import unicycle_step_kernel

OFFSET = {offset!r}


@numba.njit(cache=True)
def skid_step(x, u, dt, out):
    """The turning point's unicycle arc, seen from the base frame; out may alias x."""
    th = x[2]
    out[0] = x[0] - OFFSET * math.cos(th)
    out[1] = x[1] - OFFSET * math.sin(th)
    out[2] = th
    unicycle_step_kernel(out, u, dt, out)
    out[0] += OFFSET * math.cos(out[2])
    out[1] += OFFSET * math.sin(out[2])
'''


def check_offset(value: Any, where: str = "icr_offset") -> float:
    """A finite offset within +/- MAX_OFFSET m (ConfigError otherwise)."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(
            f"{where}: {value!r} not accepted; give metres (> 0: the base frame ahead of the "
            "point the base turns about)"
        )
    if abs(value) > MAX_OFFSET:
        raise ConfigError(f"{where}: {value!r} not accepted; give metres within +/- {MAX_OFFSET:g}")
    return float(value)


def check_system_offset(value: Any, system: str, where: str = "icr_offset") -> float:
    """``check_offset``, and 0 unless the system is the unicycle (ConfigError otherwise)."""
    offset = check_offset(value, where)
    if offset != 0.0 and system != "unicycle":
        raise ConfigError(
            f"{where}: {offset!r} not accepted for the system {system!r}; give it for a "
            "unicycle, or leave it out"
        )
    return offset


@cache
def skid_step_kernel(offset: float) -> Any:
    """The compiled step kernel for one offset (a module of its own in the kernel cache)."""
    base = Path(systems.__file__).read_text()
    digest = hashlib.sha1((repr(offset) + _KERNEL + base).encode()).hexdigest()[:16]
    source = _KERNEL.format(offset=float(offset), digest=digest)
    module = kernels.module_from_file(f"delay_comp_skid_{digest}", source)
    return module.skid_step


class SkidSteer(systems.Unicycle):
    """The unicycle with its base frame ``icr_offset`` m ahead of the point it turns about."""

    def __init__(self, icr_offset: float) -> None:
        self.icr_offset = check_offset(icr_offset)

    def f(self, x: FloatArray, u: FloatArray) -> FloatArray:
        theta, omega, v = x[..., 2], u[..., 0], u[..., 1]
        d = self.icr_offset
        c, s = np.cos(theta), np.sin(theta)
        return np.stack([v * c - d * omega * s, v * s + d * omega * c, omega], axis=-1)

    def step(self, x: FloatArray, u: FloatArray, dt: float) -> FloatArray:
        """Exact after dt with (omega, v) held: the turning point's arc, on arrays."""
        x = np.asarray(x, dtype=np.float64)
        d = self.icr_offset
        c = x.copy()
        c[..., 0] -= d * np.cos(x[..., 2])
        c[..., 1] -= d * np.sin(x[..., 2])
        out = np.array(super().step(c, u, dt), dtype=np.float64)
        out[..., 0] += d * np.cos(out[..., 2])
        out[..., 1] += d * np.sin(out[..., 2])
        return out

    @property
    def step_kernel(self) -> Any:
        return skid_step_kernel(self.icr_offset)

    has_frame = True  # SE(2): the offset is fixed in the body frame, so f(g x, u) = dg f(x, u)
