"""Neural predictor operators in plain torch: FNO1d, the paper's DeepONet, a compact DeepONet.

The models by kind and their folded inference paths; the operator interface they share is in
:mod:`delay_comp_ros.core.neural.operator_model`, the networks in :mod:`.fno` and
:mod:`.deeponet`, their inference paths in :mod:`.fno_inference` and :mod:`.deeponet_inference`.
"""

from __future__ import annotations

from typing import Any

from delay_comp_ros.core.neural.deeponet import DeepONetCompact, DeepONetPaper
from delay_comp_ros.core.neural.deeponet_inference import (
    DeepONetCompactInference,
    DeepONetPaperInference,
)
from delay_comp_ros.core.neural.fno import FNO1d, widen_fields
from delay_comp_ros.core.neural.fno_inference import FNOInference
from delay_comp_ros.core.neural.operator_model import FastInference, OperatorModel

__all__ = [
    "KINDS",
    "DeepONetCompact",
    "DeepONetPaper",
    "FNO1d",
    "FastInference",
    "OperatorModel",
    "build_model",
    "fast_inference",
    "widen_fields",
]

KINDS = ("fno", "deeponet", "deeponet_compact")


def build_model(kind: str, config: dict[str, Any]) -> OperatorModel:
    """A model of ``kind`` from its config dict (as stored in a checkpoint)."""
    classes: dict[str, type[OperatorModel]] = {
        "fno": FNO1d,
        "deeponet": DeepONetPaper,
        "deeponet_compact": DeepONetCompact,
    }
    if kind not in classes:
        raise ValueError(f"model kind: {kind!r} is not one of {', '.join(KINDS)}")
    return classes[kind](**config)


def fast_inference(model: OperatorModel, nx: int) -> FastInference:
    """The folded inference path of ``model`` on an nx-point grid."""
    model.eval()
    if isinstance(model, FNO1d):
        return FNOInference(model, nx)
    if isinstance(model, DeepONetPaper):
        return DeepONetPaperInference(model, nx)
    if isinstance(model, DeepONetCompact):
        return DeepONetCompactInference(model, nx)
    raise TypeError(f"no fast inference path for {type(model).__name__}")
