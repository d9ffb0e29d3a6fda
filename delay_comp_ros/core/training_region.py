"""The training region of a neural predictor: per predictor the box of its states and of its
inputs, and for a delay-generic model the box of delays it was trained for."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.predictors import Predictor
from delay_comp_ros.core.types import FloatArray


@dataclass(frozen=True)
class Box:
    """Component-wise bounds lo <= v <= hi."""

    lo: FloatArray
    hi: FloatArray

    def widened(self, margin: float) -> Box:
        """The box grown by margin times its span on both sides."""
        pad = margin * (self.hi - self.lo)
        return Box(self.lo - pad, self.hi + pad)

    def first_outside(self, values: FloatArray) -> int | None:
        """Index (last axis) of the first component outside the box anywhere in values."""
        bad = (values < self.lo) | (values > self.hi)
        if not bad.any():
            return None
        return int(np.argwhere(bad)[0][-1])


@dataclass(frozen=True)
class TrainingRegion:
    """Per predictor i: the box of its states (Q and P_i) and of its inputs i..m-1; for a
    delay-generic model also the box of delays (one (lo, hi) per input, seconds)."""

    states: tuple[Box, ...]
    inputs: tuple[Box, ...]
    delays: tuple[tuple[float, float], ...] = ()

    def delays_outside(self, seconds: Sequence[float]) -> str | None:
        """Why these delays are outside the delay box (None inside it, or without a box)."""
        if not self.delays:
            return None
        box = ", ".join(
            f"D_{i + 1} in [{lo:g}, {hi:g}] s" for i, (lo, hi) in enumerate(self.delays)
        )
        inside = len(seconds) == len(self.delays) and all(
            lo - 1e-9 <= d <= hi + 1e-9 for (lo, hi), d in zip(self.delays, seconds, strict=True)
        )
        if inside and all(b > a for a, b in zip(seconds, seconds[1:], strict=False)):
            return None
        return f"delays {[round(float(d), 9) for d in seconds]} s outside the model's {box}"

    @classmethod
    def from_ranges(cls, ranges: Sequence[Mapping[str, Sequence[float]]], m: int) -> TrainingRegion:
        """From the checkpoints' ``ranges`` (state_min/max, field_min/max), one per predictor.

        The fields of predictor i start with the inputs i..m-1 (then time features, not used).
        """
        if len(ranges) != m:
            raise ConfigError(f"supervisor: {len(ranges)} training ranges given, {m} predictors")
        states, inputs = [], []
        for i, r in enumerate(ranges):
            try:
                states.append(Box(_vec(r["state_min"]), _vec(r["state_max"])))
                inputs.append(Box(_vec(r["field_min"])[: m - i], _vec(r["field_max"])[: m - i]))
            except (KeyError, TypeError, ValueError) as err:
                raise ConfigError(
                    f"supervisor: training ranges of P_{i + 1} unreadable ({err}); "
                    "retrain the model with the current training code"
                ) from None
        return cls(tuple(states), tuple(inputs))

    def widened(self, margin: float) -> TrainingRegion:
        """Every box grown by margin times its span."""
        return TrainingRegion(
            tuple(b.widened(margin) for b in self.states),
            tuple(b.widened(margin) for b in self.inputs),
            self.delays,
        )


def _vec(values: Sequence[float]) -> FloatArray:
    return np.asarray(values, dtype=np.float64).reshape(-1)


def training_region(predictor: Predictor) -> TrainingRegion | None:
    """The training region a predictor carries (``training_ranges`` or checkpoints), or None."""
    m = predictor.system.m
    ranges = getattr(predictor, "training_ranges", None)
    ckpts = getattr(predictor, "checkpoints", None)
    if ranges is None and ckpts:
        ranges = [c["ranges"] for c in ckpts]
    if ranges is None:
        return None
    region = TrainingRegion.from_ranges(list(ranges), m)
    box = ckpts[0].get("delay_box") if ckpts else None
    if box:
        region = TrainingRegion(
            region.states, region.inputs, tuple((float(lo), float(hi)) for lo, hi in box)
        )
    return region
