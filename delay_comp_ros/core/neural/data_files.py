"""The dataset's files: one ``p{i}.npz`` per predictor, written, read and joined for training.

File format (``numpy.savez``, one file per predictor, ``p{i}.npz`` with i from 1):
    q (S, n) float64, fields (S, NX, c) float32, phi (S,) float64, t0 (S,) float64 (time of the
    window start), target (S, NX, n) float32, traj (S,) int64, step (S,) int64, split (S,) int8
    (0 train, 1 val, 2 test, by trajectory), config: JSON string of the generating configuration;
    with a delay box also delays (S, m) float64, the delays of each pair's trajectory.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.types import FloatArray

SPLITS = {"train": 0, "val": 1, "test": 2}


def save(
    parts: list[dict[str, Any]], out_dir: str | Path, extra: dict[str, Any] | None = None
) -> list[Path]:
    """Write p{i}.npz files under out_dir; extra goes into each file's config JSON."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for i, part in enumerate(parts, start=1):
        arrays = dict(part)
        if extra:
            arrays["config"] = json.dumps({**json.loads(part["config"]), **extra})
        path = out / f"p{i}.npz"
        np.savez(path, **arrays)
        paths.append(path)
    return paths


@dataclass
class OperatorData:
    """One predictor's samples, loaded."""

    q: FloatArray
    fields: NDArray[np.float32]
    phi: FloatArray
    t0: FloatArray
    target: NDArray[np.float32]
    traj: NDArray[np.int64]
    step: NDArray[np.int64]
    split: NDArray[np.int8]
    config: dict[str, Any]

    def subset(self, name: str) -> OperatorData:
        """The train, val or test part."""
        mask = self.split == SPLITS[name]
        return OperatorData(
            self.q[mask],
            self.fields[mask],
            self.phi[mask],
            self.t0[mask],
            self.target[mask],
            self.traj[mask],
            self.step[mask],
            self.split[mask],
            self.config,
        )

    def __len__(self) -> int:
        return int(self.q.shape[0])


def load(path: str | Path) -> OperatorData:
    """Read a p{i}.npz file (ConfigError naming the file if it is not one)."""
    keys = ("q", "fields", "phi", "t0", "target", "traj", "step", "split")
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in keys}
            config = json.loads(str(z["config"]))
    except (OSError, KeyError, ValueError) as exc:
        raise ConfigError(
            f"data: {str(path)!r} is not a dataset file written by `delay-comp dataset` "
            f"({type(exc).__name__}: {exc})"
        ) from None
    return OperatorData(**arrays, config=config)


#: configuration keys that must agree for datasets to be trained on together
COMPATIBLE_KEYS = (
    "system",
    "controller",
    "delays",
    "dt",
    "nx",
    "predictor_index",
    "window_steps",
    "input_resampling",
    "delay_box",
)


def concatenate(parts: list[OperatorData], names: list[str]) -> OperatorData:
    """Several files of one predictor as one dataset (each keeps its own split); ConfigError
    naming the file and key when their generating configurations disagree."""
    first = parts[0].config
    for part, name in zip(parts[1:], names[1:], strict=True):
        for key in COMPATIBLE_KEYS:
            if part.config.get(key) != first.get(key):
                raise ConfigError(
                    f"data: {name!r} has {key} = {part.config.get(key)!r}, {names[0]!r} has "
                    f"{first.get(key)!r}; train together only files of the same predictor, "
                    "grid and delays"
                )
    if len(parts) == 1:
        return parts[0]
    arrays = {
        key: np.concatenate([getattr(p, key) for p in parts])
        for key in ("q", "fields", "phi", "t0", "target", "traj", "step", "split")
    }
    config = {
        **first,
        "sources": [
            {"path": n, "rollout": p.config.get("rollout", "exact"), "size": len(p)}
            for p, n in zip(parts, names, strict=True)
        ],
    }
    return OperatorData(**arrays, config=config)
