"""Checkpoint format of a trained predictor operator.

A checkpoint is a dict of tensors and plain types (loads with ``torch.load(weights_only=True)``):

    format        "delay_comp_ros.neural/1"
    kind, config  model class name (fno, deeponet, deeponet_compact) and constructor arguments
    state_dict    weights and normalisation buffers (loaded with strict matching)
    system, controller, delays (seconds), dt (of the data), nx (grid), predictor_index (1-based),
    n_predictors, phi (window length, s), time_features (channels among the fields)
    reference_features  (optional) the last channels of the fields are the controller's reference
                  in the measured state's frame (core/invariance.py); absent = none
    parameter_count, ranges (training ranges of states and input fields, for supervision),
    delay_box     (optional) one [lo, hi] per input, seconds: a delay-generic model, accepted for
                  any delays inside the box with D_1 < ... < D_m (``delays`` is then its centre)
    training      record of the run (recipe, per-epoch losses, wall time, seed, command, sizes,
                  train/val/test errors), data (the dataset's generating configuration)
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import torch

from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.neural.models import KINDS, OperatorModel, build_model

FORMAT = "delay_comp_ros.neural/1"
REQUIRED = (
    "format",
    "kind",
    "config",
    "state_dict",
    "system",
    "controller",
    "delays",
    "dt",
    "nx",
    "predictor_index",
    "n_predictors",
    "phi",
    "parameter_count",
    "ranges",
    "training",
)


def plain(value: Any) -> Any:
    """Meta converted to what ``torch.load(weights_only=True)`` accepts (dicts, lists, numbers,
    strings, tensors)."""
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [plain(v) for v in value]
    if isinstance(value, torch.Tensor) or value is None or type(value) in (bool, int, float, str):
        return value
    if hasattr(value, "item"):  # numpy scalars
        return value.item()
    if isinstance(value, bool):
        return bool(value)
    if isinstance(value, int):
        return int(value)
    if isinstance(value, float):
        return float(value)
    return str(value)


def save_checkpoint(path: str | Path, model: OperatorModel, meta: dict[str, Any]) -> Path:
    """Write model + meta (system, controller, delays, dt, predictor_index, ...) to path."""
    meta = plain(meta)
    ckpt = {
        "format": FORMAT,
        "kind": model.kind,
        "config": model.config(),
        "state_dict": {
            k: v.detach().cpu().clone().contiguous() for k, v in model.state_dict().items()
        },
        "nx": model.nx,
        "parameter_count": model.parameter_count(),
        **meta,
    }
    missing = [k for k in REQUIRED if k not in ckpt]
    if missing:
        raise ValueError(f"checkpoint meta lacks {', '.join(missing)}")
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    torch.save(ckpt, out)
    return out


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """The checkpoint dict, or ConfigError saying why the file is not one."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(
            f"model: {str(p)!r} does not exist; train one with `delay-comp train` "
            f"or give the path of a checkpoint"
        )
    try:
        ckpt = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several types for damaged files
        raise ConfigError(
            f"model: {str(p)!r} is corrupt or not a checkpoint "
            f"({type(exc).__name__}: {str(exc).splitlines()[0][:120]})"
        ) from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise ConfigError(f"model: {str(p)!r} is not a delay_comp_ros checkpoint (format {FORMAT})")
    missing = [k for k in REQUIRED if k not in ckpt]
    if missing:
        raise ConfigError(f"model: {str(p)!r} is incomplete (missing {', '.join(missing)})")
    return ckpt


def check_compatible(
    ckpt: dict[str, Any],
    path: str | Path,
    *,
    system: str | None = None,
    controller: str | None = None,
    delays: tuple[float, ...] | None = None,
    predictor_index: int | None = None,
    nx: int | None = None,
    kind: str | None = None,
) -> None:
    """ConfigError naming the first item where the checkpoint differs from what is asked."""
    where = f"model: {str(path)!r}"
    if kind is not None and ckpt["kind"] != kind:
        raise ConfigError(f"{where} is a {ckpt['kind']!r} model, {kind!r} was asked")
    if system is not None and ckpt["system"] != system:
        raise ConfigError(f"{where} was trained for system {ckpt['system']!r}, not {system!r}")
    if controller is not None and ckpt["controller"] != controller:
        raise ConfigError(
            f"{where} was trained for controller {ckpt['controller']!r}, not {controller!r}"
        )
    box = ckpt.get("delay_box") or []
    if delays is not None and box:
        check_in_box(box, delays, where)
    elif delays is not None:
        trained = [float(d) for d in ckpt["delays"]]
        if len(trained) != len(delays) or any(
            not math.isclose(a, b, abs_tol=1e-9) for a, b in zip(trained, delays, strict=False)
        ):
            raise ConfigError(
                f"{where} was trained for delays {trained} s, not {list(delays)} s; "
                f"train a model for these delays"
            )
    if predictor_index is not None and ckpt["predictor_index"] != predictor_index:
        raise ConfigError(
            f"{where} is the model of P_{ckpt['predictor_index']}, P_{predictor_index} was asked"
        )
    if nx is not None and ckpt["nx"] != nx and ckpt["kind"] == "deeponet":
        raise ConfigError(
            f"{where} has a grid of {ckpt['nx']} points, {nx} was asked "
            f"(the paper's DeepONet is tied to its grid)"
        )


def in_box(box: list[list[float]], delays: tuple[float, ...]) -> bool:
    """True when the delays lie inside the box (1e-9 s tolerance) and increase strictly."""
    if len(box) != len(delays):
        return False
    inside = all(lo - 1e-9 <= d <= hi + 1e-9 for (lo, hi), d in zip(box, delays, strict=True))
    return inside and all(b > a for a, b in zip(delays, delays[1:], strict=False))


def box_text(box: list[list[float]]) -> str:
    """D_1 in [0.1, 0.4] s, D_2 in [0.3, 0.9] s."""
    return ", ".join(f"D_{i + 1} in [{lo:g}, {hi:g}] s" for i, (lo, hi) in enumerate(box))


def check_in_box(box: list[list[float]], delays: tuple[float, ...], where: str) -> None:
    """ConfigError (one line, with the box) when the delays are outside a generic model's box."""
    if not in_box(box, delays):
        order = " < ".join(f"D_{i + 1}" for i in range(len(box)))
        raise ConfigError(
            f"{where} covers delays {box_text(box)} with {order}; "
            f"{[round(d, 9) for d in delays]} s is outside; give delays inside the box "
            "or train a model for these delays"
        )


def load_checkpoint(path: str | Path, **expect: Any) -> tuple[OperatorModel, dict[str, Any]]:
    """Model (eval mode, strict state-dict match) and the checkpoint dict; see check_compatible."""
    ckpt = read_checkpoint(path)
    check_compatible(ckpt, path, **expect)
    if ckpt["kind"] not in KINDS:
        raise ConfigError(f"model: {str(path)!r} has unknown kind {ckpt['kind']!r}")
    try:
        model = build_model(ckpt["kind"], dict(ckpt["config"]))
        model.load_state_dict(ckpt["state_dict"], strict=True)
    except (RuntimeError, TypeError, ValueError) as exc:
        raise ConfigError(
            f"model: {str(path)!r} does not match its own configuration "
            f"({str(exc).splitlines()[0][:160]})"
        ) from None
    model.eval()
    return model, ckpt
