"""The exact prediction under delays on a line: every stamp in flight and every future one at
D_i(t_q) = d_i + s_i (t_q - t_k), clipped to [dt, ``max_delay``] (``in_flight: current`` of
core/retargeting.py while an estimate drifts).

The arrival model of core/varying_exact.py (``VaryingExactPredictor`` with that schedule: the
same pieces and arithmetic) without its per-call schedule and queue: the arrivals of every stamp
are computed at once. ``predict_on_line`` runs it in Python (the plant's rule for a command that
arrives after a newer one kept: the same floats as the oracle's), ``LineKernel`` compiled (numba,
``_line_kernels.py`` bound to the system's step kernel and the controller's kappa kernel, cached
on disk as the cascade kernels are: kernels.py) where every drift is above
-1 s/s, so that no command overtakes another: the same pieces, equal to the Python path to
round-off (bench/drift_predict.py).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from delay_comp_ros.core.controllers import Controller
from delay_comp_ros.core.delays import GRID_RTOL
from delay_comp_ros.core.kernels import line_kernel, params_of, takes_params
from delay_comp_ros.core.systems import System
from delay_comp_ros.core.types import FloatArray
from delay_comp_ros.core.varying import CUT_TOLERANCE

__all__ = ["LineKernel", "line_arrivals", "predict_on_line"]

#: per input: (step of arrival, offset into it, arrival time) of each stamp
Arrivals = list[tuple[list[int], list[float], list[float]]]


def line_arrivals(
    k: int, first: int, last: int, delays: Sequence[float], drift: FloatArray, dt: float,
    max_delay: float,
) -> Arrivals:  # fmt: skip
    """Per input, the arrivals of the stamps ``first`` .. ``last`` (``dead_time_steps``'s
    placement of each D_i(t_q), as ``DelaySchedule.arrival`` gives it)."""
    stamps = np.arange(first, last + 1)
    ahead = stamps - k
    out: Arrivals = []
    for i, d0 in enumerate(delays):
        d = np.minimum(np.maximum(d0 + float(drift[i]) * ahead * dt, dt), max_delay)
        near = np.rint(d / dt)
        on = (near >= 1) & (np.abs(near * dt - d) <= GRID_RTOL * np.maximum(1.0, d))
        steps = np.floor(d / dt) + 1
        j = np.where(on, stamps + near, stamps + steps - 1).astype(np.int64)
        offset = np.where(on, 0.0, d - (steps - 1) * dt)
        out.append((j.tolist(), offset.tolist(), (stamps * dt + d).tolist()))
    return out


def predict_on_line(
    system: System,
    controller: Controller,
    x: FloatArray,
    k: int,
    window: FloatArray,
    arrivals: Arrivals,
    dt: float,
) -> FloatArray:
    """P_i,k = X(t_k + D_i(t_k)) from x at t_k; ``window`` (L, m): the commands of steps
    k - L .. k - 1; ``arrivals``: ``line_arrivals`` of the stamps k - L .. k + L."""
    length, m = window.shape
    base = k - length
    value = np.array(window[0], dtype=np.float64)
    stamp = [base - 1] * m
    due: list[dict[int, list[tuple[float, int, float | None]]]] = [{} for _ in range(m)]
    for i, (js, offsets, _) in enumerate(arrivals):
        for row in range(length):
            q, j = base + row, js[row]
            if j < k:
                if q > stamp[i]:
                    value[i], stamp[i] = window[row, i], q
            else:
                due[i].setdefault(j, []).append((offsets[row], q, float(window[row, i])))
    p = np.full((m, system.n), np.nan)
    state = np.array(x, dtype=np.float64)
    found, tol = 0, CUT_TOLERANCE * dt
    for j in range(k, k + length + 1):
        for i, (js, offsets, _) in enumerate(arrivals):
            due[i].setdefault(js[j - base], []).append((offsets[j - base], j, None))
        events = sorted(
            ((e[0], i, e[1], e[2]) for i in range(m) for e in due[i].pop(j, ())),
            key=lambda e: e[0],
        )
        starts: list[float] = [0.0]
        groups: list[list[tuple[int, int, float | None]]] = [[]]
        for offset, i, q, v in events:
            if offset > starts[-1] + tol:
                starts.append(offset)
                groups.append([])
            groups[-1].append((i, q, v))
        for start, end, group in zip(starts, [*starts[1:], dt], groups, strict=True):
            for i, q, _ in group:
                if q == k and math.isnan(p[i, 0]):
                    p[i], found = state, found + 1
            decided: set[int] = set()
            for i, q, v in sorted(group, key=lambda e: e[1], reverse=True):
                if q >= stamp[i] and i not in decided:
                    if v is None:
                        v = float(controller(state, arrivals[i][2][q - base])[i])
                    value[i], stamp[i] = v, q
                decided.add(i)
            if end > start:
                state = np.asarray(system.step(state, value, end - start), dtype=np.float64)
        if found == m:
            break
    return p


class LineKernel:
    """The compiled ``predict_on_line`` for one system and controller; ``ok``: both have
    kernels and the controller's kappa kernel takes its parameter array."""

    def __init__(self, system: System, controller: Controller) -> None:
        self.system, self.controller = system, controller
        step_fn, kappa_fn = system.step_kernel, controller.kappa_kernel
        self.ok = step_fn is not None and kappa_fn is not None and takes_params(kappa_fn)
        self._on_line = line_kernel(step_fn, kappa_fn) if self.ok else None

    def usable(self, arrivals: Arrivals) -> bool:
        """Whether it predicts these arrivals: a kernel pair, and on every input the stamps
        arrive in their order (none overtakes another)."""
        return self.ok and all(bool(np.all(np.diff(a[2]) > 0)) for a in arrivals)

    def warmup(self, delays: Sequence[float], dt: float, max_delay: float) -> None:
        """Compile it (one short call), so that the first drift does not wait for it."""
        if self.ok:
            m = len(delays)
            line = line_arrivals(2, 0, 4, delays, np.zeros(m), dt, max_delay)
            self.predict(np.zeros(self.system.n), 2, np.zeros((2, m)), line, dt)

    def predict(
        self, x: FloatArray, k: int, window: FloatArray, arrivals: Arrivals, dt: float
    ) -> FloatArray:
        """As ``predict_on_line`` (the arrivals in stamp order on every input)."""
        m = window.shape[1]
        js = np.array([a[0] for a in arrivals], dtype=np.int64)
        offsets = np.array([a[1] for a in arrivals], dtype=np.float64)
        times = np.array([a[2] for a in arrivals], dtype=np.float64)
        p = np.full((m, self.system.n), np.nan)
        params = np.asarray(params_of(self.controller), dtype=np.float64)
        assert self._on_line is not None, "LineKernel.predict: no kernel pair (ok is False)"
        self._on_line(
            np.array(x, dtype=np.float64), int(k),
            np.ascontiguousarray(window, dtype=np.float64), js, offsets, times, dt,
            CUT_TOLERANCE * dt, params, p,
        )  # fmt: skip
        return p
