"""Where torch runs: ``auto`` (CUDA when torch sees a GPU, else the CPU), ``cpu`` or ``cuda``."""

from __future__ import annotations

from typing import TYPE_CHECKING

from delay_comp_ros.core.errors import ConfigError

if TYPE_CHECKING:
    import torch

DEVICES = ("auto", "cpu", "cuda")
CUDA_INSTALL = (
    "install a CUDA build of torch, e.g. `.venv/bin/pip install torch "
    "--index-url https://download.pytorch.org/whl/cu126` (see docs/neural.md)"
)


def check_name(name: str) -> None:
    """ConfigError (one line) unless ``name`` is one of DEVICES (no torch import)."""
    if name not in DEVICES:
        raise ConfigError(f"device: {name!r} not accepted; give one of {', '.join(DEVICES)}")


def resolve_device(name: str) -> torch.device:
    """The torch device for ``name``, or ConfigError (one line) when it cannot be used."""
    check_name(name)
    import torch  # here, not at the top: `delay-comp dataset` checks names without torch

    if name == "cpu":
        return torch.device("cpu")
    if torch.cuda.is_available():
        return torch.device("cuda")
    if name == "auto":
        return torch.device("cpu")
    if torch.version.cuda is None:
        raise ConfigError(
            f"device: 'cuda' not accepted; this torch ({torch.__version__}) is built for the CPU "
            f"only; {CUDA_INSTALL}, or give --device cpu"
        )
    raise ConfigError(
        f"device: 'cuda' not accepted; torch {torch.__version__} (CUDA {torch.version.cuda}) "
        "sees no GPU (check the driver and CUDA_VISIBLE_DEVICES), or give --device cpu"
    )
