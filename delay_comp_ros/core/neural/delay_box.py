"""Delay boxes of delay-generic data: the intervals checked, their centre, the delays drawn."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from delay_comp_ros.core.errors import ConfigError


def check_box(box: Any, m: int, dt: float) -> tuple[tuple[float, float], ...]:
    """The delay box as m (lo, hi) pairs, or ConfigError naming it: 0 < lo <= hi, and room for
    D_1 < ... < D_m on the dt grid."""
    try:
        pairs = tuple((float(lo), float(hi)) for lo, hi in box)
    except (TypeError, ValueError):
        pairs = ()
    ok = len(pairs) == m and all(0 < lo <= hi for lo, hi in pairs)
    if ok:
        ok = all(
            pairs[i + 1][1] - pairs[i][0] >= dt - 1e-12 and pairs[i + 1][1] > pairs[i][0]
            for i in range(m - 1)
        ) and all(math.floor(hi / dt + 1e-9) >= math.ceil(lo / dt - 1e-9) for lo, hi in pairs)
    if not ok:
        raise ConfigError(
            f"delay_box: {list(box)!r} not accepted; give {m} intervals lo:hi of seconds with "
            "0 < lo <= hi, one per input, that leave room for D_1 < ... < D_m"
        )
    return pairs


def check_sub_box(sub: Any, box: Any, m: int, dt: float) -> tuple[tuple[float, float], ...]:
    """The draw box as m (lo, hi) pairs inside ``box``, or ConfigError naming it."""
    pairs = check_box(sub, m, dt)
    if not box or any(
        lo < a - 1e-12 or hi > b + 1e-12 for (lo, hi), (a, b) in zip(pairs, box, strict=True)
    ):
        given = "no delay box" if not box else f"the delay box {[list(b) for b in box]!r}"
        raise ConfigError(
            f"draw_box: {[list(p) for p in pairs]!r} not accepted with {given}; give intervals "
            "inside --delay-box"
        )
    return pairs


def box_centre(box: tuple[tuple[float, float], ...], dt: float) -> tuple[float, ...]:
    """The centre of the box on the dt grid (strictly increasing where the box allows)."""
    steps: list[int] = []
    for lo, hi in box:
        k = round(0.5 * (lo + hi) / dt)
        if steps and k <= steps[-1]:
            k = steps[-1] + 1
        steps.append(k)
    return tuple(k * dt for k in steps)


def draw_delays(
    box: tuple[tuple[float, float], ...], dt: float, n: int, rng: np.random.Generator
) -> NDArray[np.int64]:
    """(n, m) delay steps drawn uniformly on the dt grid inside the box with d_1 < ... < d_m
    (rejection sampling)."""
    lo = np.array([math.ceil(a / dt - 1e-9) for a, _ in box], dtype=np.int64)
    hi = np.array([math.floor(b / dt + 1e-9) for _, b in box], dtype=np.int64)
    out = np.empty((n, len(box)), dtype=np.int64)
    filled = 0
    while filled < n:
        cand = rng.integers(lo, hi + 1, size=(2 * (n - filled) + 8, len(box)))
        cand = cand[(np.diff(cand, axis=1) > 0).all(axis=1)][: n - filled]
        out[filled : filled + cand.shape[0]] = cand
        filled += cand.shape[0]
    return out
