"""What identification finds, and what is written from it: the estimates, the parameter file
with the delays, the plot of the cost curves."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from delay_comp_ros.core.robot_model import RobotModel
from delay_comp_ros.core.types import FloatArray
from delay_comp_ros.recording.identify_icr import OffsetEstimate
from delay_comp_ros.recording.identify_model import ModelEstimate


@dataclass
class InputEstimate:
    """The identification of one input: dead time, lag, fit, uncertainty, cost curve."""

    index: int  # 0-based
    name: str
    source: str
    reason: str | None = None  # set when it cannot be identified
    delay: float = math.nan  # on the command grid, s
    steps: int = -1  # delay / h
    delay_fine: float = math.nan  # refined off the grid, s
    lag: float = 0.0  # first-order time constant, s (0: none fitted or none found)
    fit: float = math.nan  # R^2 of the best model
    std: float = math.nan  # bootstrap standard deviation of the dead time, s
    interval: tuple[float, float] = (math.nan, math.nan)  # bootstrap 95 % interval, s
    at_limit: bool = False  # the minimum lies at the longest delay searched
    delays: FloatArray = field(default_factory=lambda: np.zeros(0))
    cost: FloatArray = field(default_factory=lambda: np.zeros(0))

    @property
    def label(self) -> str:
        """'input 1 (omega)'."""
        return f"input {self.index + 1} ({self.name})"

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready figures (the cost curve left out)."""
        return {
            "input": self.index + 1,
            "name": self.name,
            "source": self.source,
            "reason": self.reason,
            "delay_s": self.delay,
            "steps": self.steps,
            "delay_fine_s": self.delay_fine,
            "lag_s": self.lag,
            "fit_r2": self.fit,
            "std_s": self.std,
            "interval_95_s": list(self.interval),
            "at_limit": self.at_limit,
        }


@dataclass
class Identification:
    """Every input's estimate and how the recording was read."""

    path: Path
    h: float
    cmd_times: str
    samples: int
    inputs: list[InputEstimate]
    models: list[ModelEstimate] = field(default_factory=list)  # with identify(model=True)
    offset: OffsetEstimate | None = None  # a unicycle's turning point, with the models

    @property
    def reasons(self) -> list[str]:
        """'input i (name): why' for each input that could not be identified."""
        return [f"{e.label}: {e.reason}" for e in self.inputs if e.reason]

    @property
    def delays(self) -> tuple[float, ...]:
        """The refined dead times D_1..D_m, s."""
        return tuple(e.delay_fine for e in self.inputs)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready figures."""
        return {
            "bag": str(self.path),
            "command_period_s": self.h,
            "command_times": self.cmd_times,
            "samples": self.samples,
            "inputs": [e.to_dict() for e in self.inputs],
            **({"models": [e.to_dict() for e in self.models]} if self.models else {}),
            **({"icr_offset": self.offset.to_dict()} if self.offset is not None else {}),
        }

    @property
    def notes(self) -> list[str]:
        """What the recording did not excite, one sentence per parameter."""
        notes = [note for e in self.models for note in e.notes]
        if self.offset is not None and self.offset.note:
            notes.append(self.offset.note)
        return notes

    def robot_model(self, system: str, provenance: dict[str, Any] | None = None) -> RobotModel:
        """The robot model of the identified actuators (requires ``models``)."""
        identified: dict[str, Any] = {
            **(provenance or {}),
            "bag": str(self.path),
            "command_period_s": self.h,
            "command_times": self.cmd_times,
            "odometry_samples": self.samples,
            "inputs": {e.name: e.to_dict() for e in self.models},
        }
        mapping: dict[str, Any] = {
            "system": system,
            "delays": [float(f"{e.params['delay'].value:.9g}") for e in self.models],
            "inputs": [e.entry() for e in self.models],
        }
        if self.offset is not None:
            identified["icr_offset"] = self.offset.to_dict()
            if self.offset.used:
                mapping["icr_offset"] = float(f"{self.offset.value:.6g}")
        mapping["identified"] = _plain(identified)
        return RobotModel.from_dict(mapping, len(self.models))


def _plain(value: Any) -> Any:
    """Plain YAML types: floats, lists, mappings (numpy scalars and tuples converted)."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, np.floating | float):
        return float(value)
    if isinstance(value, np.integer):
        return int(value)
    return value


def parameter_file(
    result: Identification, base: dict[str, Any], dt: float | None = None
) -> tuple[str, tuple[float, ...]]:
    """A parameter file (YAML text) for the simulator and predictor nodes with the delays.

    ``base`` is a parameter file's mapping (e.g. config/paper_scenario.yaml); its sections are
    kept and their ``delays`` replaced by the identified dead times rounded to its ``dt``.
    Returns the text and the delays written. Raises ConfigError when the stack cannot take them.
    """
    import copy

    import yaml

    from delay_comp_ros.core.delays import Delays

    data = copy.deepcopy(base) or {}
    sections = [data.setdefault(n, {}) for n in ("simulator_node", "predictor_node")]
    params = [s.setdefault("ros__parameters", {}) for s in sections]
    step = float(dt if dt is not None else params[1].get("dt", params[0].get("dt", result.h)))
    delays = tuple(round(round(d / step) * step, 9) for d in result.delays)
    Delays(delays, step)  # the stack's checks: positive, multiples of dt, non-decreasing
    for p in params:
        p["delays"] = list(delays)
        p.setdefault("dt", step)
    lines = [
        f"# Delays identified by `delay-comp identify` from {result.path}",
        f"# (commands every {result.h:g} s, times from {result.cmd_times}):",
    ]
    for e in result.inputs:
        lag = f", lag {e.lag:.4g} s (not modelled by the stack)" if e.lag > 0 else ""
        lines.append(
            f"#   D_{e.index + 1} ({e.name}) = {e.delay_fine:.6g} s, +/- {e.std:.2g} s, "
            f"fit R^2 {e.fit:.4f}, from the odometry {e.source}{lag}"
        )
    text = "\n".join(lines) + "\n" + yaml.safe_dump(data, sort_keys=False, default_flow_style=None)
    return text, delays


def plot_costs(result: Identification, path: Path | str) -> Path:
    """PNG of the cost 1 - R^2 against the dead time, one panel per input."""
    from delay_comp_ros.recording.figures import pyplot

    plt = pyplot()
    shown = [e for e in result.inputs if e.cost.size]
    fig, axes = plt.subplots(
        len(shown) or 1, 1, figsize=(7, 2.6 * max(len(shown), 1)), squeeze=False
    )
    for ax, e in zip(axes[:, 0], shown, strict=False):
        ax.plot(e.delays, e.cost, lw=1.2)
        ax.axvline(e.delay_fine, color="C3", lw=0.8, ls="--")
        if np.all(np.isfinite(e.interval)):
            ax.axvspan(*e.interval, color="C3", alpha=0.15)
        ax.set_yscale("log" if np.all(e.cost > 0) else "linear")
        lag = f", lag {e.lag:.3g} s" if e.lag > 0 else ""
        ax.set_title(f"{e.label}: D = {e.delay_fine:.4g} s{lag}, R^2 {e.fit:.4f}", fontsize=9)
        ax.set_ylabel("1 - R^2")
    axes[-1, 0].set_xlabel("dead time (s)")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_models(result: Identification, path: Path | str) -> Path:
    """PNG of each input's measurements against its identified actuator model, over time."""
    from delay_comp_ros.recording.figures import pyplot

    plt = pyplot()
    n = max(len(result.models), 1)
    fig, axes = plt.subplots(n, 1, figsize=(9, 2.6 * n), squeeze=False)
    for ax, e in zip(axes[:, 0], result.models, strict=False):
        steps = result.h * np.arange(e.commands.size)
        ax.step(steps, e.commands, where="post", lw=0.6, color="0.6", label="command")
        ax.plot(e.t, e.measured, lw=1.0, label=f"measured ({e.source})")
        ax.plot(e.t, e.modelled, lw=0.9, ls="--", label="model")
        found = ", ".join(f"{k} {p.value:.4g}" for k, p in e.params.items())
        ax.set_title(f"input {e.index + 1} ({e.name}): {found}; R^2 {e.fit:.5f}", fontsize=9)
        ax.set_ylabel(e.name)
        ax.legend(fontsize=8, loc="upper right")
    axes[-1, 0].set_xlabel("time since the first command (s)")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
