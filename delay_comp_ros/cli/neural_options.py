"""Argument types and options shared by the neural subcommands (dataset, train, evaluate)."""

from __future__ import annotations

import argparse
import json
from typing import Any


def floats(text: str) -> tuple[float, ...]:
    """Numbers separated by commas (or spaces)."""
    try:
        return tuple(float(v) for v in text.replace(",", " ").split())
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give numbers separated by commas") from None


def intervals(text: str) -> tuple[tuple[float, float], ...]:
    """One lo:hi interval of seconds per input, separated by commas."""
    try:
        pairs = [part.split(":") for part in text.replace(" ", "").split(",") if part]
        return tuple((float(lo), float(hi)) for lo, hi in pairs)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r}: give one lo:hi interval of seconds per input, e.g. 0.1:0.4,0.3:0.9"
        ) from None


def kv(text: str) -> tuple[str, Any]:
    """key=value, the value read as JSON where it is JSON (else kept as text)."""
    if "=" not in text:
        raise argparse.ArgumentTypeError(f"{text!r}: give key=value, e.g. width=64")
    key, value = text.split("=", 1)
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        return key, value


def add_device(p: argparse.ArgumentParser, what: str) -> None:
    """The --device option (auto, cpu, cuda)."""
    p.add_argument(
        "--device",
        default="auto",
        help=f"{what}: auto (CUDA when torch sees a GPU, else the CPU; default), cpu or cuda; "
        "checkpoints are saved from CPU tensors and load on the CPU",
    )
