"""The ``delay-comp`` command line: one module per group of subcommands.

Each module in SUBCOMMAND_MODULES exposes ``register(subparsers)``, which adds its subcommands
and sets ``func`` on them; ``func(args)`` returns the exit code. Bad configuration is reported
as one line naming the parameter, with exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from delay_comp_ros.cli.provenance import running
from delay_comp_ros.core.errors import ConfigError

SUBCOMMAND_MODULES = (
    "simulate",
    "bench",
    "run",
    "report",
    "identify",
    "excite",
    "record",
    "compare_learned",
    "neural",
    "reproduce",
    "study",
    "physics",
    "varying",
)


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every available subcommand."""
    parser = argparse.ArgumentParser(
        prog="delay-comp",
        description="Predictor feedback for distinct input delays: simulate, run the ROS stack, "
        "train and evaluate neural predictors, report on recordings.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in SUBCOMMAND_MODULES:
        try:
            module = importlib.import_module(f"{__name__}.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"{__name__}.{name}":
                continue  # subcommand group not installed in this build
            raise
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``delay-comp``."""
    parser = build_parser()
    args = parser.parse_args(argv)
    running(argv)
    try:
        return int(args.func(args) or 0)
    except ConfigError as exc:
        print(f"delay-comp {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"delay-comp {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
