"""Learned corrections of a base predictor, one small MLP per P_i, trained on recorded pairs
(docs/learned.md): the network maps the features of ``core.correction_features`` to the error
of the base, both normalised by the training split's mean and spread."""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn
from tqdm import tqdm

from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.types import FloatArray

KIND = "correction"
#: how the base prediction is made: the robot model from the recorded commands, or none (the
#: network learns the whole displacement from the measured state)
BASES = ("model", "none")


@dataclass(frozen=True)
class CorrectionConfig:
    """Training settings."""

    width: int = 128
    depth: int = 2
    epochs: int = 150
    batch: int = 256
    lr: float = 1e-3
    lr_floor: float = 1e-2  # final lr as a fraction of lr (cosine)
    weight_decay: float = 1e-5
    seed: int = 0
    threads: int = 2
    #: training samples of command steps < early_steps (a recording's start) weigh
    #: early_weight in the loss (1: all alike)
    early_weight: float = 1.0
    early_steps: int = 0

    def __post_init__(self) -> None:
        for name in ("width", "depth", "epochs", "batch", "threads"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ConfigError(f"{name}: {value!r} not accepted; give an integer >= 1")
        for name in ("lr", "lr_floor", "weight_decay"):
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0 or (name == "lr" and value == 0):
                raise ConfigError(f"{name}: {value!r} not accepted; give a number > 0")
        if not math.isfinite(self.early_weight) or self.early_weight <= 0:
            raise ConfigError(
                f"early_weight: {self.early_weight!r} not accepted; give a number > 0 (1 = none)"
            )
        if not isinstance(self.early_steps, int) or self.early_steps < 0:
            raise ConfigError(
                f"early_steps: {self.early_steps!r} not accepted; give an integer >= 0"
            )

    def weights(self, steps: NDArray[np.int64]) -> FloatArray | None:
        """Each sample's weight in the loss from its command step (None: all alike)."""
        if self.early_weight == 1.0 or self.early_steps == 0:
            return None
        return np.where(steps < self.early_steps, self.early_weight, 1.0)


class CorrectionNet(nn.Module):
    """x -> (MLP((x - mean) / std)) * scale + offset."""

    mean: torch.Tensor
    std: torch.Tensor
    offset: torch.Tensor
    scale: torch.Tensor

    def __init__(self, features: int, outputs: int, width: int = 128, depth: int = 2) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        size = features
        for _ in range(depth):
            layers += [nn.Linear(size, width), nn.Tanh()]
            size = width
        layers.append(nn.Linear(size, outputs))
        self.mlp = nn.Sequential(*layers)
        self.register_buffer("mean", torch.zeros(features, dtype=torch.float64))
        self.register_buffer("std", torch.ones(features, dtype=torch.float64))
        self.register_buffer("offset", torch.zeros(outputs, dtype=torch.float64))
        self.register_buffer("scale", torch.ones(outputs, dtype=torch.float64))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        z = ((x - self.mean) / self.std).to(torch.float32)
        return self.mlp(z).to(torch.float64) * self.scale + self.offset

    def layers(self) -> list[tuple[FloatArray, FloatArray]]:
        """(W, b) of every linear layer as float64 arrays, normalisation folded in."""
        linear = [m for m in self.mlp if isinstance(m, nn.Linear)]
        out = []
        for i, lin in enumerate(linear):
            w = lin.weight.detach().to(torch.float64).numpy().T.copy()
            b = lin.bias.detach().to(torch.float64).numpy().copy()
            if i == 0:
                std, mean = self.std.numpy(), self.mean.numpy()
                w = w / std[:, None]
                b = b - mean @ w
            if i == len(linear) - 1:
                w = w * self.scale.numpy()[None, :]
                b = b * self.scale.numpy() + self.offset.numpy()
            out.append((w, b))
        return out


def _spread(a: FloatArray) -> FloatArray:
    s = a.std(axis=0)
    return np.where(s > 1e-9, s, 1.0)


def _rmse(pred: FloatArray, target: FloatArray) -> list[float]:
    return [float(v) for v in np.sqrt(np.mean((pred - target) ** 2, axis=0))]


def fit_one(
    x: FloatArray,
    y: FloatArray,
    x_val: FloatArray,
    y_val: FloatArray,
    cfg: CorrectionConfig,
    label: str,
    progress: bool,
    weights: FloatArray | None = None,
) -> tuple[CorrectionNet, dict[str, Any]]:
    """One correction network; the epoch with the lowest validation loss is kept. ``weights``
    (S,): each training sample's weight in the loss (a batch's weighted mean)."""
    torch.manual_seed(cfg.seed)
    gen = torch.Generator().manual_seed(cfg.seed)
    net = CorrectionNet(x.shape[1], y.shape[1], cfg.width, cfg.depth)
    net.mean.copy_(torch.from_numpy(x.mean(axis=0)))
    net.std.copy_(torch.from_numpy(_spread(x)))
    net.offset.copy_(torch.from_numpy(y.mean(axis=0)))
    net.scale.copy_(torch.from_numpy(_spread(y)))
    xt, yt = torch.from_numpy(x), torch.from_numpy(y)
    wt = None if weights is None else torch.from_numpy(np.asarray(weights, dtype=x.dtype))
    xv, yv = torch.from_numpy(x_val), torch.from_numpy(y_val)
    scale = net.scale.clone()
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    batches = max(math.ceil(x.shape[0] / cfg.batch), 1)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(
        opt, T_max=cfg.epochs * batches, eta_min=cfg.lr * cfg.lr_floor
    )
    best, best_state, best_epoch = math.inf, None, -1
    bar = tqdm(range(cfg.epochs), desc=label, unit="epoch", disable=not progress)
    for epoch in bar:
        net.train()
        order = torch.randperm(x.shape[0], generator=gen)
        for b in range(batches):
            sel = order[b * cfg.batch : (b + 1) * cfg.batch]
            loss = batch_loss(net(xt[sel]), yt[sel], scale, None if wt is None else wt[sel])
            opt.zero_grad()
            loss.backward()  # type: ignore[no-untyped-call]
            opt.step()
            sched.step()
        net.eval()
        with torch.no_grad():
            val = float((((net(xv) - yv) / scale) ** 2).mean())
        if val < best:
            best, best_epoch = val, epoch
            best_state = {k: v.clone() for k, v in net.state_dict().items()}
        bar.set_postfix_str(f"val {val:.3e}")
    if best_state is not None:
        net.load_state_dict(best_state)
    net.eval()
    with torch.no_grad():
        pred_val = net(xv).numpy()
        pred_train = net(xt).numpy()
    record = {
        "samples_train": int(x.shape[0]),
        "samples_val": int(x_val.shape[0]),
        "best_epoch": best_epoch,
        "val_loss": best,
        "rmse_train": _rmse(pred_train, y),
        "rmse_val": _rmse(pred_val, y_val),
        "rmse_val_base": _rmse(np.zeros_like(y_val), y_val),  # the base alone
    }
    return net, record


def batch_loss(
    out: torch.Tensor, target: torch.Tensor, scale: torch.Tensor, weights: torch.Tensor | None
) -> torch.Tensor:
    """The batch's mean squared scaled error, weighted per sample when ``weights`` is given."""
    squared = ((out - target) / scale) ** 2
    if weights is None:
        return squared.mean()  # as before the weights, to the last bit
    return (squared.mean(dim=1) * weights).sum() / weights.sum()


def fit_corrections(
    train: Sequence[tuple[FloatArray, FloatArray]],
    val: Sequence[tuple[FloatArray, FloatArray]],
    cfg: CorrectionConfig,
    progress: bool = True,
    weights: FloatArray | None = None,
) -> tuple[list[CorrectionNet], list[dict[str, Any]]]:
    """One network per predictor from (features, targets) of the training and validation runs
    (``weights``: the training samples' weights in the loss, the same for every predictor)."""
    torch.set_num_threads(cfg.threads)
    nets, records = [], []
    for i, ((x, y), (xv, yv)) in enumerate(zip(train, val, strict=True)):
        start = time.perf_counter()
        net, rec = fit_one(x, y, xv, yv, cfg, f"P_{i + 1}", progress, weights)
        rec["wall_s"] = time.perf_counter() - start
        nets.append(net)
        records.append(rec)
    return nets, records


def save_corrections(
    path: Path, nets: Sequence[CorrectionNet], meta: dict[str, Any], cfg: CorrectionConfig
) -> None:
    """One checkpoint for the cascade: every network's weights and what they were made from."""
    torch.save(
        {
            "kind": KIND,
            **meta,
            "train_config": asdict(cfg),
            "networks": [
                {
                    "features": int(n.mean.numel()),
                    "outputs": int(n.offset.numel()),
                    "state": n.state_dict(),
                }
                for n in nets
            ],
        },
        path,
    )


def load_corrections(path: Path | str) -> tuple[dict[str, Any], list[CorrectionNet]]:
    """The checkpoint's metadata and its networks (ConfigError for another kind of file)."""
    try:
        ck = torch.load(Path(path), map_location="cpu", weights_only=True)
    except (OSError, RuntimeError, EOFError) as err:
        raise ConfigError(
            f"model_paths: {str(path)!r} cannot be read ({err}); give a file written by "
            "delay-comp train --from-bags"
        ) from None
    if not isinstance(ck, dict) or ck.get("kind") != KIND:
        raise ConfigError(
            f"model_paths: {str(path)!r} is not a learned correction; give a file written by "
            "delay-comp train --from-bags"
        )
    cfg = ck["train_config"]
    nets = []
    for entry in ck["networks"]:
        net = CorrectionNet(entry["features"], entry["outputs"], cfg["width"], cfg["depth"])
        net.load_state_dict(entry["state"])
        net.eval()
        nets.append(net)
    return ck, nets
