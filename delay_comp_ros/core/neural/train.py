"""Supervised training of one predictor operator (SPEC §4) and its evaluation.

Default recipe = the paper's: AdamW (lr 1e-3, weight decay 1e-4), ExponentialLR (gamma 0.93,
stepped per epoch), batch 32, 30 epochs, MSE over grid points and state components. The split
is the dataset's (70/15/15 by trajectory); the weights with the best validation MSE are kept.
"""

from __future__ import annotations

import copy
import math
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import torch
from torch import Tensor

from delay_comp_ros.core.errors import ConfigError
from delay_comp_ros.core.neural.data_files import OperatorData
from delay_comp_ros.core.neural.device import resolve_device
from delay_comp_ros.core.neural.models import KINDS, FNO1d, OperatorModel, build_model, widen_fields

#: learning-rate schedules of :class:`TrainConfig`
SCHEDULES = ("exponential", "cosine")


@dataclass
class TrainConfig:
    """Hyper-parameters; defaults are the paper's recipe."""

    kind: str = "fno"
    epochs: int = 30
    batch: int = 32
    lr: float = 1e-3
    weight_decay: float = 1e-4
    gamma: float = 0.93
    seed: int = 0
    threads: int = 2
    #: fraction of the training split drawn (anew, without replacement) for each epoch; 1 = all
    epoch_fraction: float = 1.0
    #: samples of steps < early_steps are drawn with weight early_weight (the closed loop's
    #: transient: large commands after a zero history, a small share of the uniform sampling)
    early_weight: float = 1.0
    early_steps: int = 0
    #: start from this checkpoint's weights and normalisation (fine-tuning); "" = fresh
    init: str = ""
    model: dict[str, Any] = field(default_factory=dict)
    #: torch device of the training (auto, cpu, cuda); the checkpoint is saved from the CPU
    device: str = "cpu"
    #: stop after the epoch that ends past this many seconds of training (0 = no limit); the
    #: best validation epoch so far is kept, as at the end
    time_limit: float = 0.0
    #: learning-rate schedule: "exponential" (gamma per epoch) or "cosine" (per batch, from lr
    #: to lr * lr_floor over the run after a linear warm-up over ``warmup`` of its batches)
    schedule: str = "exponential"
    warmup: float = 0.0
    lr_floor: float = 0.0

    def validate(self) -> None:
        """Raise ConfigError naming the first bad field."""
        checks = [
            ("kind", self.kind in KINDS, f"one of {', '.join(KINDS)}"),
            ("epochs", self.epochs >= 1, "an integer >= 1"),
            ("batch", self.batch >= 1, "an integer >= 1"),
            ("lr", self.lr > 0, "a positive number"),
            ("weight_decay", self.weight_decay >= 0, "a number >= 0"),
            ("gamma", 0 < self.gamma <= 1, "a number in (0, 1]"),
            ("threads", self.threads >= 1, "an integer >= 1"),
            ("epoch_fraction", 0 < self.epoch_fraction <= 1, "a number in (0, 1]"),
            ("early_weight", self.early_weight > 0, "a positive number"),
            ("early_steps", self.early_steps >= 0, "an integer >= 0"),
            ("device", self.device in ("auto", "cpu", "cuda"), "auto, cpu or cuda"),
            ("time_limit", self.time_limit >= 0, "a number of seconds >= 0 (0 = no limit)"),
            ("schedule", self.schedule in SCHEDULES, f"one of {', '.join(SCHEDULES)}"),
            ("warmup", 0 <= self.warmup < 1, "a fraction of the batches in [0, 1)"),
            ("lr_floor", 0 <= self.lr_floor <= 1, "a fraction of lr in [0, 1]"),
        ]
        for name, ok, accepted in checks:
            if not ok:
                raise ConfigError(f"{name}: {getattr(self, name)!r} not accepted; give {accepted}")


@dataclass
class Tensors:
    """One split as float32 tensors."""

    q: Tensor
    fields: Tensor
    phi: Tensor
    target: Tensor
    step: Tensor | None = None

    @classmethod
    def of(cls, data: OperatorData) -> Tensors:
        return cls(
            torch.as_tensor(data.q, dtype=torch.float32),
            torch.as_tensor(data.fields, dtype=torch.float32),
            torch.as_tensor(data.phi, dtype=torch.float32),
            torch.as_tensor(data.target, dtype=torch.float32),
            torch.as_tensor(data.step),
        )

    def __len__(self) -> int:
        return int(self.q.shape[0])

    def to(self, device: torch.device) -> Tensors:
        """The same split on ``device``."""
        return Tensors(
            self.q.to(device),
            self.fields.to(device),
            self.phi.to(device),
            self.target.to(device),
            None if self.step is None else self.step.to(device),
        )


def normalisation(data: Tensors) -> dict[str, Tensor]:
    """Input means/stds and the output scale (rms of (P(s) - Q)/s at s = 1) from training data."""

    def std(x: Tensor, dims: tuple[int, ...]) -> Tensor:
        s = x.std(dim=dims)
        return torch.where(s > 1e-6, s, torch.ones_like(s))

    flat = data.fields.reshape(-1, data.fields.shape[-1])
    dev = data.target[:, -1] - data.q
    scale = dev.pow(2).mean(0).sqrt()
    return {
        "q_mean": data.q.mean(0),
        "q_std": std(data.q, (0,)),
        "f_mean": flat.mean(0),
        "f_std": std(flat, (0,)),
        "phi_mean": data.phi.mean().reshape(1),
        "phi_std": std(data.phi.reshape(-1, 1), (0,)),
        "out_scale": torch.where(scale > 1e-9, scale, torch.ones_like(scale)),
    }


def ranges(data: OperatorData) -> dict[str, list[float]]:
    """Training ranges of the states (Q and targets) and of the in-flight inputs (supervision)."""
    states = np.concatenate([data.q, data.target.reshape(-1, data.target.shape[-1])], 0)
    return {
        "state_min": states.min(0).tolist(),
        "state_max": states.max(0).tolist(),
        "field_min": data.fields.reshape(-1, data.fields.shape[-1]).min(0).tolist(),
        "field_max": data.fields.reshape(-1, data.fields.shape[-1]).max(0).tolist(),
    }


@torch.no_grad()
def evaluate(
    model: OperatorModel, data: Tensors, batch: int = 1024, early: tuple[int, float] = (0, 1.0)
) -> dict[str, float]:
    """MSE over samples, grid points and state components (the paper's unit), relative L2 of
    P - Q (sqrt of the summed squared error over summed squared (P - Q)), and ``select``: the
    MSE with samples of steps < early[0] weighted by early[1] (= mse when unweighted)."""
    model.eval()
    sq, ref, count = 0.0, 0.0, 0
    wsq, wsum = 0.0, 0.0
    for a in range(0, len(data), batch):
        q, f, phi, y = (
            data.q[a : a + batch],
            data.fields[a : a + batch],
            data.phi[a : a + batch],
            data.target[a : a + batch],
        )
        err = model(q, f, phi) - y
        per = err.double().pow(2).mean(dim=(1, 2))
        sq += float(err.double().pow(2).sum())
        ref += float((y - q.unsqueeze(1)).double().pow(2).sum())
        count += err.numel()
        w = torch.ones_like(per)
        if early[0] > 0 and data.step is not None:
            w = torch.where(data.step[a : a + batch] < early[0], early[1], 1.0).double()
        wsq += float((w * per).sum())
        wsum += float(w.sum())
    return {
        "mse": sq / max(count, 1),
        "rel_l2": (sq / ref) ** 0.5 if ref > 0 else float("nan"),
        "select": wsq / max(wsum, 1e-300),
    }


def train(
    data: OperatorData,
    cfg: TrainConfig,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
    command: str = "",
) -> tuple[OperatorModel, dict[str, Any]]:
    """Train on data's train split, select on val; returns the best model and the record
    (``command``: the command line recorded in it)."""
    cfg.validate()
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(cfg.threads)
    say = log or (lambda s: print(s, file=sys.stderr, flush=True))
    device = resolve_device(cfg.device)
    tr, va, te = (Tensors.of(data.subset(s)).to(device) for s in ("train", "val", "test"))
    if len(tr) == 0 or len(va) == 0:
        raise ConfigError(
            "data: the train or validation split is empty; generate more trajectories"
        )
    n, c, nx = tr.q.shape[1], tr.fields.shape[2], tr.fields.shape[1]
    if cfg.init:
        from delay_comp_ros.core.neural.checkpoint import load_checkpoint

        model, _ = load_checkpoint(cfg.init, kind=cfg.kind)
        if isinstance(model, FNO1d) and (model.n, model.nx) == (n, nx) and model.c < c:
            # new input channels appended (e.g. the reference's): zero weights, data statistics
            stats = normalisation(tr)
            say(f"init: {cfg.init} widened from {model.c} to {c} input channels (zero weights)")
            model = widen_fields(model, c, stats["f_mean"][model.c :], stats["f_std"][model.c :])
        if (model.n, model.c, model.nx) != (n, c, nx):
            raise ConfigError(
                f"init: {cfg.init!r} reads (n, c, NX) = {(model.n, model.c, model.nx)}, "
                f"the data gives {(n, c, nx)}"
            )
        if cfg.model:
            model = _with_options(model, cfg.model, cfg.init)
        model.set_normalisation(_phi_stats(model, tr))
    else:
        try:
            model = build_model(cfg.kind, {"n": n, "c": c, "nx": nx, **cfg.model})
        except (TypeError, ValueError, RuntimeError) as exc:
            msg = str(exc).splitlines()[0][:120]
            raise ConfigError(
                f"model-opt: {cfg.model} not accepted for {cfg.kind!r} ({msg})"
            ) from None
        model.set_normalisation(normalisation(tr))
    model.to(device)
    weights = None
    if cfg.early_steps > 0 and cfg.early_weight != 1.0 and tr.step is not None:
        weights = torch.where(tr.step < cfg.early_steps, cfg.early_weight, 1.0).double().cpu()
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    count = max(1, round(cfg.epoch_fraction * len(tr)))
    sched, per_batch = _scheduler(opt, cfg, cfg.epochs * -(-count // cfg.batch))
    gen = torch.Generator().manual_seed(cfg.seed)
    best, best_state, best_epoch = float("inf"), copy.deepcopy(model.state_dict()), 0
    epochs: list[dict[str, float]] = []
    start = time.perf_counter()
    for epoch in range(1, cfg.epochs + 1):
        t_ep = time.perf_counter()
        train_mse = _epoch(
            model,
            tr,
            opt,
            cfg.batch,
            gen,
            progress,
            epoch,
            cfg.epochs,
            cfg.epoch_fraction,
            weights,
            sched if per_batch else None,
        )
        val = evaluate(model, va, early=(cfg.early_steps, cfg.early_weight))
        epochs.append(
            {
                "epoch": epoch,
                "train_mse": train_mse,
                "val_mse": val["mse"],
                "lr": opt.param_groups[0]["lr"],
                "seconds": time.perf_counter() - t_ep,
            }
        )
        if not per_batch:
            sched.step()
        if val["select"] < best:
            best, best_epoch = val["select"], epoch
            best_state = copy.deepcopy(model.state_dict())
        say(
            f"epoch {epoch}/{cfg.epochs}  train mse {train_mse:.3e}  val mse {val['mse']:.3e}  "
            f"lr {epochs[-1]['lr']:.2e}  {epochs[-1]['seconds']:.1f} s"
        )
        if cfg.time_limit and time.perf_counter() - start > cfg.time_limit and epoch < cfg.epochs:
            say(f"time limit {cfg.time_limit:g} s reached after epoch {epoch}; best epoch kept")
            break
    model.load_state_dict(best_state)
    wall = time.perf_counter() - start
    record_device = str(device)
    errors = {
        f"{name}_{k}": v
        for name, part in (("train", tr), ("val", va), ("test", te))
        if len(part)
        for k, v in evaluate(model, part).items()
    }
    record = {
        "config": asdict(cfg),
        "epochs": epochs,
        "best_epoch": best_epoch,
        "wall_time_s": wall,
        "errors": errors,
        "samples": {"train": len(tr), "val": len(va), "test": len(te)},
        "command": command,
        "torch": str(torch.__version__),
        "device": record_device,
    }
    return model.cpu(), record


def _scheduler(
    opt: torch.optim.Optimizer, cfg: TrainConfig, batches: int
) -> tuple[torch.optim.lr_scheduler.LRScheduler, bool]:
    """The schedule of cfg and whether it steps per batch (cosine) or per epoch (exponential)."""
    if cfg.schedule == "exponential":
        return torch.optim.lr_scheduler.ExponentialLR(opt, gamma=cfg.gamma), False
    warm = int(cfg.warmup * batches)

    def factor(k: int) -> float:
        if k < warm:
            return (k + 1) / warm
        u = min(1.0, (k - warm) / max(1, batches - warm))
        return cfg.lr_floor + (1.0 - cfg.lr_floor) * 0.5 * (1.0 + math.cos(math.pi * u))

    return torch.optim.lr_scheduler.LambdaLR(opt, factor), True


def _with_options(model: OperatorModel, options: dict[str, Any], init: str) -> OperatorModel:
    """The init model rebuilt with its configuration updated by ``options`` (e.g.
    phi_scale=true), its weights and normalisation copied (the options add no parameters)."""
    try:
        rebuilt = build_model(model.kind, {**model.config(), **options})
        rebuilt.load_state_dict(model.state_dict(), strict=True)
    except (TypeError, ValueError, RuntimeError) as exc:
        msg = str(exc).splitlines()[0][:120]
        raise ConfigError(f"model-opt: {options} not accepted with init {init!r} ({msg})") from None
    return rebuilt


def _phi_stats(model: OperatorModel, data: Tensors) -> dict[str, Tensor]:
    """phi's spread from the data when the init model saw a single window length (phi_std 1,
    so its phi weights never mattered) and the data has many: the model at its own phi is
    unchanged, and phi becomes a usable input (its mean stays, so phi_scale is 1 there)."""
    spread = data.phi.std()
    if float(model.phi_std) == 1.0 and float(spread) > 1e-6:
        return {"phi_std": spread.reshape(1)}
    return {}


def _epoch(
    model: OperatorModel,
    tr: Tensors,
    opt: torch.optim.Optimizer,
    batch: int,
    gen: torch.Generator,
    progress: bool,
    epoch: int,
    total: int,
    fraction: float = 1.0,
    weights: Tensor | None = None,
    sched: torch.optim.lr_scheduler.LRScheduler | None = None,
) -> float:
    """One pass in shuffled mini-batches over a random fraction (drawn without replacement,
    with probabilities proportional to ``weights`` if given), stepping ``sched`` after every
    batch if given; returns the mean training MSE."""
    from tqdm import tqdm

    model.train()
    count = max(1, round(fraction * len(tr)))
    if weights is None:
        perm = torch.randperm(len(tr), generator=gen)[:count]
    else:
        perm = torch.multinomial(weights, count, replacement=False, generator=gen)
    acc, seen = 0.0, 0
    bar = tqdm(
        range(0, perm.numel(), batch),
        desc=f"epoch {epoch}/{total}",
        unit="batch",
        disable=not progress,
        file=sys.stderr,
        mininterval=1.0,
        leave=False,
    )
    for a in bar:
        idx = perm[a : a + batch]
        loss = torch.nn.functional.mse_loss(
            model(tr.q[idx], tr.fields[idx], tr.phi[idx]), tr.target[idx]
        )
        opt.zero_grad(set_to_none=True)
        loss.backward()  # type: ignore[no-untyped-call]
        opt.step()
        if sched is not None:
            sched.step()
        acc += float(loss.detach()) * idx.numel()
        seen += idx.numel()
    return acc / max(seen, 1)
