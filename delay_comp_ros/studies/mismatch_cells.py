"""The grid of a delay-mismatch study (relative delay changes per input) and one result per cell.

A run diverges when |X| exceeds ``DIVERGED_NORM`` (core/types.py) or is not finite; such cells
are reported as diverged, not as numbers.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from delay_comp_ros.core.delays import Delays
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.metrics import prediction_errors, trajectory_l2
from delay_comp_ros.core.types import DIVERGED_NORM, FloatArray


@dataclass(frozen=True)
class Cell:
    """One grid point: relative change per input and the delays actually used (whole steps)."""

    scales: tuple[float, ...]
    requested: tuple[float, ...]
    delays: tuple[float, ...] | None  # None: not a valid delay set (e.g. D_1 > D_2)
    note: str = ""

    @property
    def matched(self) -> bool:
        """True for the cell without any change."""
        return all(s == 0.0 for s in self.scales)


def round_to_dt(seconds: float, dt: float) -> float:
    """The nearest whole number of steps (at least one), in seconds."""
    return max(1, round(seconds / dt)) * dt


def make_cells(nominal: Delays, scales: Sequence[Sequence[float]]) -> list[Cell]:
    """The product grid of per-input relative changes; invalid delay sets are kept with a note."""
    if len(scales) != nominal.m:
        raise ConfigError(f"scales: {len(scales)} lists given, {nominal.m} inputs")
    cells = []
    for combo in itertools.product(*scales):
        s = tuple(float(v) for v in combo)
        if any(v <= -1.0 or not math.isfinite(v) for v in s):
            raise ConfigError(f"scales: {list(s)} not accepted; give changes > -1 (e.g. -0.4)")
        req = tuple((1.0 + v) * d for v, d in zip(s, nominal.seconds, strict=True))
        rounded = tuple(round_to_dt(r, nominal.dt) for r in req)
        try:
            actual: tuple[float, ...] | None = Delays(rounded, nominal.dt).seconds
            note = ""
        except ConfigError as exc:
            unsorted = any(b < a for a, b in zip(rounded, rounded[1:], strict=False))
            actual = None
            note = "not run: unsorted delays (D_i > D_i+1)" if unsorted else f"not run: {exc}"
        cells.append(Cell(s, req, actual, note))
    return cells


def parse_scales(text: str, name: str = "scales") -> tuple[float, ...]:
    """'-0.4,-0.2,0,0.2,0.4' (fractions) -> floats; ConfigError naming the option otherwise."""
    try:
        values = tuple(float(v) for v in text.replace(" ", "").split(",") if v)
    except ValueError:
        raise ConfigError(
            f"{name}: {text!r} not accepted; give fractions separated by commas, e.g. -0.4,0,0.4"
        ) from None
    if not values or any(v <= -1.0 or not math.isfinite(v) for v in values):
        raise ConfigError(f"{name}: {text!r} not accepted; give fractions > -1, e.g. -0.4,0,0.4")
    return values


@dataclass
class CellResult:
    """A predictor on a cell, over all initial states (means; errors per predictor P_i)."""

    predictor: str
    scales: tuple[float, ...]
    plant_delays: tuple[float, ...] | None
    assumed_delays: tuple[float, ...]
    l2: float = float("nan")
    l2_rel: float = float("nan")
    diverged: int = 0
    trajectories: int = 0
    pred_err_mean: list[float] = field(default_factory=list)
    pred_err_max: list[float] = field(default_factory=list)
    reference_l2: float = float("nan")  # generalisation: exact at the same delays
    wall_time_s: float = 0.0
    note: str = ""

    @property
    def status(self) -> str:
        """'ok', 'diverged k/B' or the note of a cell that did not run."""
        if self.plant_delays is None or self.trajectories == 0:
            return self.note or "not run"
        return f"diverged {self.diverged}/{self.trajectories}" if self.diverged else "ok"

    def fill(self, xs: FloatArray, ps: FloatArray, steps: tuple[int, ...], dt: float) -> None:
        """Means over the runs xs (B, N+1, n), ps (B, N, m, n) at the assumed steps d_i."""
        l2s, div, means, maxes = run_stats(xs, ps, steps, dt)
        with np.errstate(invalid="ignore"):
            self.l2 = float(np.mean(l2s))
            self.pred_err_mean = np.mean(means, axis=0).tolist()
            self.pred_err_max = np.max(maxes, axis=0).tolist()
        self.diverged, self.trajectories = int(sum(div)), len(l2s)


def run_stats(
    xs: FloatArray, ps: FloatArray, steps: tuple[int, ...], dt: float
) -> tuple[list[float], list[bool], list[list[float]], list[list[float]]]:
    """Per trajectory: L2, diverged, mean and max e_i; xs (B, N+1, n), ps (B, N, m, n)."""
    l2s, div, means, maxes = [], [], [], []
    for x, p in zip(xs, ps, strict=True):
        finite = bool(np.all(np.isfinite(x)))
        div.append(not finite or float(np.max(np.linalg.norm(x, axis=-1))) > DIVERGED_NORM)
        l2s.append(trajectory_l2(x, dt) if finite else float("inf"))
        errs = prediction_errors(x, p, steps)
        means.append([float(np.mean(e)) if e.size else 0.0 for e in errs])
        maxes.append([float(np.max(e)) if e.size else 0.0 for e in errs])
    return l2s, div, means, maxes


def relative_to_matched(results: list[CellResult]) -> None:
    """l2_rel = l2 / l2 of the matched cell (nan when the matched cell is not in the list)."""
    ref = next((r.l2 for r in results if all(s == 0.0 for s in r.scales)), float("nan"))
    for r in results:
        r.l2_rel = r.l2 / ref if r.trajectories and math.isfinite(ref) and ref > 0 else float("nan")
