"""``train --from-bags``: recorded pairs of the robot's own bags -> learned corrections of a base
predictor, a checkpoint and a card beside it (command, seed, data, measured errors)."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from delay_comp_ros.core.actuators import ActuatorModel
from delay_comp_ros.core.delays import Delays
from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.neural.correction import (
    BASES,
    CorrectionConfig,
    fit_corrections,
    save_corrections,
)
from delay_comp_ros.core.registry import make_system
from delay_comp_ros.core.robot_model import RobotModel
from delay_comp_ros.recording.recorded_pairs import RecordedPairs, recorded_pairs


def bag_folders(paths: Sequence[Path | str]) -> list[Path]:
    """Every bag in ``paths``: a bag folder itself, or a folder of bag folders (sorted)."""
    out: list[Path] = []
    for given in paths:
        path = Path(given)
        if (path / "metadata.yaml").is_file():
            out.append(path)
            continue
        inner = sorted(p.parent for p in path.glob("*/metadata.yaml"))
        if not inner:
            raise ConfigError(
                f"from-bags: {str(path)!r} is neither a bag nor a folder of bags; give folders "
                "that delay-comp run, record or the logger wrote"
            )
        out.extend(inner)
    return out


def split_runs(count: int, val_fraction: float, seed: int) -> np.ndarray:
    """True for the validation runs: a seeded draw of round(count * val_fraction), >= 1."""
    n_val = min(max(int(round(count * val_fraction)), 1), count - 1)
    chosen = np.random.default_rng(seed).permutation(count)[:n_val]
    val = np.zeros(count, dtype=bool)
    val[chosen] = True
    return val


def _subset(pairs: RecordedPairs, runs: np.ndarray, i: int) -> tuple[np.ndarray, np.ndarray]:
    sel = runs[pairs.run]
    return pairs.features[i][sel], pairs.targets[i][sel]


def train_from_bags(
    paths: Sequence[Path | str],
    out: Path,
    base: str,
    model: RobotModel | None,
    model_path: str,
    system_name: str,
    dt: float,
    cfg: CorrectionConfig,
    every: int = 2,
    block: int = 4,
    motion_steps: int = 2,
    val_fraction: float = 0.15,
    command: str = "",
    progress: bool = True,
) -> dict[str, Any]:
    """Train one correction per P_i; writes ``out`` and ``out`` with .json (the card)."""
    if base not in BASES:
        raise ConfigError(f"base: {base!r} not accepted; give one of {', '.join(BASES)}")
    if model is None:
        raise ConfigError(
            "robot-model: none given; give the YAML of identify --robot-model-out (its dead "
            "times are the horizons; base model also predicts with its actuators)"
        )
    bags = bag_folders(paths)
    if len(bags) < 2:
        raise ConfigError(f"from-bags: {len(bags)} bag found; give at least 2 (one validates)")
    system = model.predictor_system(make_system(system_name))  # skid-steer with an icr_offset
    delays = Delays(tuple(model.delays), dt)
    actuators = model.actuators if (base == "model" and model.actuators.active) else None
    pairs = recorded_pairs(bags, system, delays, actuators, base, every, block, motion_steps)
    val = split_runs(len(bags), val_fraction, cfg.seed)
    train_sets = [_subset(pairs, ~val, i) for i in range(delays.m)]
    val_sets = [_subset(pairs, val, i) for i in range(delays.m)]
    weights = cfg.weights(pairs.step[~val[pairs.run]])
    nets, records = fit_corrections(train_sets, val_sets, cfg, progress, weights)
    meta = {
        "system": system.name,
        "delays": list(delays.seconds),
        "dt": dt,
        "base": base,
        "actuators": (actuators or ActuatorModel.identity(system.m)).to_dict(),
        "robot_model": model_path,
        "icr_offset": model.icr_offset,
        "history_steps": delays.max_steps,
        "command": command,
        "bags": len(bags),
        "val_bags": [str(b) for b, v in zip(bags, val, strict=True) if v],
        "samples": pairs.size,
        "every": every,
        "history_block": block,
        "motion_steps": motion_steps,
        "records": records,
    }
    save_corrections(out, nets, meta, cfg)
    card = {**meta, "train_config": cfg.__dict__, "checkpoint": str(out)}
    out.with_suffix(".json").write_text(json.dumps(card, indent=2, default=float) + "\n")
    return card


def summary(card: dict[str, Any]) -> str:
    """A few lines: the data and each predictor's validation RMSE against the base's."""
    lines = [
        f"wrote {card['checkpoint']}: base {card['base']}, {card['bags']} bags, "
        f"{card['samples']} samples"
    ]
    for i, rec in enumerate(card["records"]):
        got = ", ".join(f"{v:.4g}" for v in rec["rmse_val"])
        was = ", ".join(f"{v:.4g}" for v in rec["rmse_val_base"])
        ratio = math.sqrt(sum(v * v for v in rec["rmse_val"])) / max(
            math.sqrt(sum(v * v for v in rec["rmse_val_base"])), 1e-300
        )
        lines.append(
            f"  P_{i + 1}: validation RMSE per state [{got}] (base alone [{was}]; "
            f"ratio {ratio:.3f}), best epoch {rec['best_epoch']}, {rec['wall_s']:.0f} s"
        )
    return "\n".join(lines)
