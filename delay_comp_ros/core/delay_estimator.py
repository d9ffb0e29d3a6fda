"""Online dead-time estimation: per input, the delay that maps the commands sent onto the inputs
measured, fitted on a sliding window and updated incrementally (docs/timing.md, "Estimating the
delays online").

Model: the input measured over plant step j (its mean over [t_j, t_{j+1}), e.g. from two poses,
``unicycle_inputs``) is the commands' zero-order hold shifted by D = (n + a) dt, 0 <= a < 1:

    y_j = (1 - a) u_{j-n} + a u_{j-n-1}

For each lag n in 0..N (N dt = ``max_delay``) the least-squares a over the window has a closed
form in six running sums (sum y^2, sum y u_{j-l}, sum u_{j-l}^2, sum u_{j-l} u_{j-l-1} per lag
l), so a new row costs O(N m) and the fit O(N m), whatever the window's length; the sums are
recomputed from the rows every ``REFRESH_WINDOWS`` windows so that round-off cannot build up.
A twist sampled at the step's end (rather than averaged over it) gives the same model with a = 0:
it resolves D to the dt grid only (the estimate is floor(D / dt) dt).

Per input the fit gives an estimate, an interval (the D whose cost is within ``Z2`` noise
variances of the minimum, over every lag: two minima make it wide), and a state: ``ok``, or why
the last good estimate is kept (warming up, no excitation: the input is standing still, a poor
fit: the delay is changing inside the window, ambiguous: the interval is wider than
``max_width``; kept moving along its drift for up to ``max_delay`` while the window's own fit
stays within ``drift_tolerance`` of it, else back at the last good estimate). A drifting delay
is extrapolated from the fit's stamp (the rows' mean, weighted as the fit weighs them) to the
newest with its slope over the latest good fits (core/delay_drift.py). A change of the good
estimate by more than ``change_threshold`` for ``change_hold`` s is flagged once (hysteresis).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from delay_comp_ros.core.delay_drift import DelayDrift
from delay_comp_ros.core.positive_settings import PositiveSettings
from delay_comp_ros.core.types import FloatArray

__all__ = ["DelayEstimate", "DelayEstimator", "EstimatorConfig", "unicycle_inputs"]

#: the chi-square 95 % quantile of one parameter: the interval's cost margin in noise variances
Z2 = 3.84
#: the running sums are recomputed from the window's rows every this many windows
REFRESH_WINDOWS = 8
#: the fit runs at most this often (s): every step at dt >= 10 ms
FIT_PERIOD = 0.01
#: the drift of a delay is fitted over the good fits of this span (s), once it holds all of it
TREND_SPAN = 0.1
#: the fit's states per input, in order of precedence
OK, WARMING, STANDING, POOR_FIT, AMBIGUOUS, SETTLING = 0, 1, 2, 3, 4, 5
STATES = {
    OK: "ok",
    WARMING: "warming up: the window is not full yet",
    STANDING: "no excitation: the input is standing still; the last good estimate is kept",
    POOR_FIT: "poor fit: the delay is changing inside the window; the last good estimate is kept",
    AMBIGUOUS: "ambiguous: the interval is too wide; the last good estimate is kept",
    SETTLING: "settling: the fit is good but not for long enough or still moving",
}


@dataclass(frozen=True)
class EstimatorConfig(PositiveSettings):
    """The estimator's settings (seconds unless stated)."""

    window: float = 0.1  # length of the sliding window
    max_delay: float = 1.0  # the longest dead time considered
    resolution: float = 1e-3  # noise of the measured inputs (their units): the residual floor
    excitation: float = 2e-4  # rms command change per step an input needs (its units)
    max_width: float = 0.02  # a wider interval is not trusted
    max_residual: float = 3.0  # a residual rms above this many resolutions is a poor fit
    change_threshold: float = 0.005  # a change of the good estimate flagged beyond this ...
    change_hold: float = 0.2  # ... when it lasts this long
    settle: float = 0.05  # a fit is taken once it has been good for this long ...
    stability: float = 0.001  # ... and has moved less than this meanwhile
    max_drift: float = 0.5  # s/s: the drift of a delay extrapolated over the window, at most
    drift_tolerance: float = 5e-4  # a held estimate leaves its drift once the fit is this off it

    @classmethod
    def from_dict(cls, mapping: Mapping[str, Any]) -> EstimatorConfig:
        """From the mapping's keys that are settings of the estimator."""
        return cls(**{k: mapping[k] for k in cls.names() if k in mapping})


@dataclass
class DelayEstimate:
    """Per input: the good estimate (the nominal before any) and its interval, this window's
    fit (``raw``), excitation, state code (``STATES``), residual rms and flagged changes."""

    k: int
    delay: FloatArray
    lower: FloatArray
    upper: FloatArray
    raw: FloatArray
    excited: NDArray[np.bool_]
    state: NDArray[np.int64]
    residual: FloatArray
    changes: NDArray[np.int64]
    changed: NDArray[np.bool_]

    def reason(self, i: int) -> str:
        """What the state of input i means."""
        return STATES[int(self.state[i])]

    @property
    def good(self) -> NDArray[np.bool_]:
        """Inputs whose fit on this window was trusted."""
        return np.asarray(self.state == OK)


def unicycle_inputs(x0: ArrayLike, x1: ArrayLike, dt: float) -> FloatArray:
    """(omega, v) averaged over a step from the poses at its ends: exact for inputs constant
    over the step (the closed-form unicycle), second order in the step otherwise."""
    a, b = np.asarray(x0, dtype=np.float64), np.asarray(x1, dtype=np.float64)
    turn = float(b[2] - a[2])
    half = 0.5 * turn
    mid = float(a[2]) + half
    along = float((b[0] - a[0]) * math.cos(mid) + (b[1] - a[1]) * math.sin(mid))
    sinc = math.sin(half) / half if abs(half) > 1e-8 else 1.0 - half * half / 6.0
    return np.array([turn / dt, along / (dt * sinc)])


class DelayEstimator:
    """Per-input dead times from ``command(j, u)`` (every step's command) and ``measure(j, y)``
    (the input measured over step j, NaN where unknown), fitted by ``update(k)``.

    Cost: ``command`` O(1), ``measure`` O(N m) (two rows of lag products, added and removed),
    ``update`` O(N m), N = ceil(max_delay / dt) lags; ``bench/delay_estimator.py`` measures it.
    """

    def __init__(
        self,
        dt: float,
        nominal: ArrayLike,
        config: EstimatorConfig | None = None,
        initial_command: ArrayLike | None = None,
    ) -> None:
        self.config = config or EstimatorConfig()
        self.dt = float(dt)
        self.nominal = np.array(nominal, dtype=np.float64)
        self.m = self.nominal.size
        cfg = self.config
        self.lags = max(math.ceil(cfg.max_delay / self.dt - 1e-9), 1)  # n = 0 .. lags-1
        self.rows = max(round(cfg.window / self.dt), 2)
        self.every = max(round(FIT_PERIOD / self.dt), 1)  # steps between fits
        fit_dt = self.every * self.dt
        self.hold = max(round(cfg.change_hold / fit_dt), 1)  # in fits, as the two below
        self.settle = max(round(cfg.settle / fit_dt), 1)
        self.trend = max(round(TREND_SPAN / fit_dt), 4)
        self._ring = self.rows + self.lags + 4
        self._initial = (
            np.zeros(self.m) if initial_command is None else np.array(initial_command, dtype=float)
        )
        self.reset(keep_estimate=False)

    def reset(self, keep_estimate: bool = True) -> None:
        """A new episode: no commands or rows; the good estimates are kept unless asked not."""
        # every step's command, u^2 and u_j u_{j-1}, twice (rows p and p + ring), so that the
        # lags of a step are one contiguous slice
        self._u = np.tile(self._initial, (2 * self._ring, 1))
        self._sq = self._u * self._u
        self._pr = self._sq.copy()
        self._tmp = np.empty((self.lags + 1, self.m))
        self._last_command: int | None = None
        self._window: deque[tuple[int, FloatArray, FloatArray]] = deque()
        lags2 = self.lags + 1  # products up to lag n + 1
        self._syy = np.zeros(self.m)
        self._syu = np.zeros((lags2, self.m))
        self._suu = np.zeros((lags2, self.m))
        self._su1 = np.zeros((self.lags, self.m))
        self._count = np.zeros(self.m)
        self._added = 0
        self._fine = np.zeros(self.m, dtype=np.int64)  # updates in a row with a good fit
        self._recent: deque[FloatArray] = deque(maxlen=self.settle)  # their raw estimates
        self._trend = DelayDrift(
            self.m, self.trend, self.settle, self.config.max_width, self.config.max_drift
        )
        if keep_estimate and hasattr(self, "estimate"):
            return
        half = np.full(self.m, np.inf)
        self.estimate = DelayEstimate(
            -1,
            self.nominal.copy(),
            self.nominal - half,
            self.nominal + half,
            np.full(self.m, np.nan),
            np.zeros(self.m, dtype=bool),
            np.full(self.m, WARMING, dtype=np.int64),
            np.full(self.m, np.nan),
            np.zeros(self.m, dtype=np.int64),
            np.zeros(self.m, dtype=bool),
        )
        self._level = self.nominal.copy()
        self._run = np.zeros(self.m, dtype=np.int64)
        self._good_k = np.zeros(self.m, dtype=np.int64)  # the last update with a good fit
        self._good = self.nominal.copy()  # the good estimate then
        self._off = np.zeros(self.m, dtype=bool)  # held off the drift since (the fit left it)

    @property
    def drift(self) -> FloatArray:
        """dD/dt per input (s per s) from its run of good fits; 0 until there is one."""
        return self._trend.slope.copy()

    # -- data ------------------------------------------------------------------------------
    def command(self, j: int, u: ArrayLike) -> None:
        """The command of step j (steps skipped since the last one hold it, as the plant does)."""
        row = np.asarray(u, dtype=np.float64)
        last = self._last_command
        if last is not None and j <= last:
            raise ValueError(f"command for step {j} after step {last}")
        self._evict(j - self._ring + self.lags + 1)  # rows whose commands are overwritten
        if last is not None:
            held = self._u[last % self._ring].copy()
            for s in range(max(last + 1, j - self._ring), j):
                self._write(s, held)
        self._write(j, row)
        self._last_command = j

    def _write(self, j: int, row: FloatArray) -> None:
        ring = self._ring
        p = j % ring
        before = self._u[(j - 1) % ring]
        for at in (p, p + ring):
            self._u[at] = row
            self._sq[at] = row * row
            self._pr[at] = row * before

    def measure(self, j: int, y: ArrayLike) -> None:
        """The inputs measured over step j (its command must be in: ``command(j, ...)``)."""
        if self._last_command is None or j > self._last_command:
            raise ValueError(f"measured step {j} before its command")
        y = np.asarray(y, dtype=np.float64)
        w = np.isfinite(y).astype(np.float64)
        row = (j, np.where(w > 0, y, 0.0), w)
        self._evict(j - self.rows + 1)
        self._window.append(row)
        self._add(row, 1.0)
        self._added += 1
        if self._added >= REFRESH_WINDOWS * self.rows:
            self._refresh()

    def _evict(self, first: int) -> None:
        """Remove the rows of steps before ``first`` from the sums."""
        while self._window and self._window[0][0] < first:
            self._add(self._window.popleft(), -1.0)

    def _add(self, row: tuple[int, FloatArray, FloatArray], sign: float) -> None:
        """Add (sign 1) or remove (-1) a row: its products with the commands of steps
        j, j-1, .., j-N (views of the doubled buffers, newest first)."""
        j, y, w = row
        end = j % self._ring + self._ring + 1
        start = end - self.lags - 1
        ws = sign * w
        tmp = self._tmp
        self._syy += ws * y * y
        np.multiply(self._u[start:end][::-1], ws * y, out=tmp)
        self._syu += tmp
        np.multiply(self._sq[start:end][::-1], ws, out=tmp)
        self._suu += tmp
        np.multiply(self._pr[start + 1 : end][::-1], ws, out=tmp[:-1])
        self._su1 += tmp[:-1]
        self._count += ws

    def _refresh(self) -> None:
        """The sums again from the rows in the window (no round-off carried over)."""
        rows = list(self._window)
        for total in (self._syy, self._syu, self._suu, self._su1, self._count):
            total.fill(0.0)
        for row in rows:
            self._add(row, 1.0)
        self._added = 0

    # -- the fit ---------------------------------------------------------------------------
    def update(self, k: int) -> DelayEstimate:
        """The fit on the window ending at the newest row (``k``: the step it is reported at),
        every ``every`` steps; in between the last estimate (its ``changed`` cleared)."""
        if k % self.every and self.estimate.k >= 0:
            if self.estimate.changed.any():
                self.estimate = replace(self.estimate, changed=np.zeros(self.m, dtype=bool))
            return self.estimate
        cfg, dt = self.config, self.dt
        syu, suu, su1 = self._syu, self._suu, self._su1
        a = self._syy - 2.0 * syu[:-1] + suu[:-1]  # sum (y - u_{j-n})^2
        b = syu[1:] - syu[:-1] - su1 + suu[:-1]  # sum (y - u_{j-n})(u_{j-n-1} - u_{j-n})
        c = np.maximum(suu[1:] - 2.0 * su1 + suu[:-1], 0.0)  # sum (u_{j-n-1} - u_{j-n})^2
        with np.errstate(invalid="ignore", divide="ignore"):
            alpha = np.clip(np.where(c > 0, b / c, 0.0), 0.0, 1.0 - 1e-12)
        cost = np.maximum(a - 2.0 * alpha * b + alpha * alpha * c, 0.0)
        best = np.argmin(cost, axis=0)
        cols = np.arange(self.m)
        j_min = cost[best, cols]
        count = np.maximum(self._count, 1.0)
        raw = (best + alpha[best, cols]) * dt
        residual = np.sqrt(j_min / count)
        variance = np.maximum(j_min / np.maximum(count - 1.0, 1.0), cfg.resolution**2)
        lower, upper = self._interval(a, b, c, j_min + Z2 * variance)
        excited = c[best, cols] / count >= cfg.excitation**2
        state = np.full(self.m, OK, dtype=np.int64)
        state[(upper - lower) > cfg.max_width] = AMBIGUOUS
        state[residual > cfg.max_residual * cfg.resolution] = POOR_FIT
        state[~excited] = STANDING
        state[self._count < 0.5 * self.rows] = WARMING
        ahead = self._ahead(k, best, raw)
        return self._settle(k, raw, ahead, lower, upper, excited, state, residual)

    def _ahead(self, k: int, best: NDArray[np.int64], raw: FloatArray) -> FloatArray:
        """Per input, how far (s) stamp k is past the commands the fit weighs: the mean over the
        rows of their stamps (row j: j + 1/2 - D / dt), weighted as the fit weighs the rows (by
        the squared step of the commands at the lag); uniform weights: rows / 2 + D."""
        if not self._window:
            return 0.5 * self.rows * self.dt + raw
        js = np.fromiter((row[0] for row in self._window), dtype=np.int64)
        ws = np.array([row[2] for row in self._window])
        cols = np.arange(self.m)
        at = js[:, None] - best[None, :]
        step = self._u[(at - 1) % self._ring, cols] - self._u[at % self._ring, cols]
        weight = step * step * ws
        total = weight.sum(axis=0)
        mean = (weight * js[:, None]).sum(axis=0) / np.where(total > 0, total, 1.0)
        mean = np.where(total > 0, mean, js.mean())
        return (k - mean - 0.5) * self.dt + raw

    def _interval(
        self, a: FloatArray, b: FloatArray, c: FloatArray, limit: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """The hull of the D whose cost is within ``limit``, over every lag."""
        slack = b * b - c * (a - limit)  # cost(alpha) <= limit: alpha in (b -+ sqrt) / c
        root = np.sqrt(np.maximum(slack, 0.0))
        flat = c <= 0
        safe = np.where(flat, 1.0, c)
        lo = np.where(flat, 0.0, (b - root) / safe)
        hi = np.where(flat, 1.0, (b + root) / safe)
        inside = np.where(flat, a <= limit, (slack >= 0) & (hi >= 0.0) & (lo <= 1.0))
        lo, hi = np.clip(lo, 0.0, 1.0), np.clip(hi, 0.0, 1.0)
        n = np.arange(self.lags, dtype=np.float64)[:, None]
        dt = self.dt
        lower = np.where(inside, (n + lo) * dt, np.inf).min(axis=0)
        upper = np.where(inside, (n + hi) * dt, -np.inf).max(axis=0)
        return lower, upper

    def _drift(
        self, k: int, raw: FloatArray, ahead: FloatArray, state: NDArray[np.int64]
    ) -> FloatArray:
        """dD/dt per input from its run of good fits against their stamps, ``ahead`` before k
        (core/delay_drift.py; refitted every ``settle`` updates)."""
        broken = (state == POOR_FIT) | (state == WARMING)  # the delay changed: a new run
        stamp = k * self.dt - ahead
        return self._trend.update(k // self.every, stamp, raw, state == OK, broken)

    def _settle(
        self,
        k: int,
        raw: FloatArray,
        ahead: FloatArray,
        lower: FloatArray,
        upper: FloatArray,
        excited: NDArray[np.bool_],
        state: NDArray[np.int64],
        residual: FloatArray,
    ) -> DelayEstimate:
        """Keep the good fits (extrapolated to the newest stamp by their drift), flag lasting
        changes of them (hysteresis). A held estimate moves along the drift while this window's
        fit (untrusted, extrapolated the same) stays within ``drift_tolerance`` of it; once it
        leaves (the drift turned, say) the estimate is the last good one, until the next."""
        last = self.estimate
        self._fine = np.where(state == OK, self._fine + 1, 0)
        shift = self._drift(k, raw, ahead, state) * ahead  # the interval moves with the fit
        raw, lower, upper = raw + shift, lower + shift, upper + shift
        self._recent.append(raw)
        recent = np.array(self._recent)
        moving = recent.max(axis=0) - recent.min(axis=0) > self.config.stability
        young = (self._fine < self.settle) | moving
        state = np.where((state == OK) & young, SETTLING, state)
        good = state == OK
        cfg = self.config
        self._good_k = np.where(good, k, self._good_k)
        fresh = (k - self._good_k) * self.dt <= cfg.max_delay
        moved = np.where(fresh & (last.k >= 0), self._trend.slope * (k - last.k) * self.dt, 0.0)
        held = np.where(moved != 0, np.clip(last.delay + moved, self.dt, cfg.max_delay), last.delay)
        left = (moved != 0) & (np.abs(raw - held) > cfg.drift_tolerance)
        self._off = ~good & (self._off | left)
        held = np.where(self._off, self._good, held)
        moved = np.where(self._off, held - last.delay, moved)
        delay = np.where(good, raw, held)
        self._good = np.where(good, raw, self._good)
        lo = np.where(good, lower, last.lower + moved)
        hi = np.where(good, upper, last.upper + moved)
        away = good & (np.abs(delay - self._level) > self.config.change_threshold)
        self._run = np.where(away, self._run + 1, np.where(good, 0, self._run))
        changed = self._run >= self.hold
        self._level = np.where(changed, delay, self._level)
        self._run[changed] = 0
        changes = last.changes + changed
        self.estimate = DelayEstimate(
            k, delay, lo, hi, raw, excited, state, residual, changes, changed
        )
        return self.estimate
