"""Source trees run side by side by the benches (``--trees OLD NEW``): a tree's label and the
environment that runs it (``PYTHONPATH`` set to it)."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path


def label(tree: Path | None) -> str:
    """A tree's short commit (``git rev-parse``), else its path; ``this`` for this tree."""
    if tree is None:
        return "this"
    proc = subprocess.run(
        ["git", "-C", str(tree), "rev-parse", "--short", "HEAD"],
        capture_output=True,
        text=True,
        check=False,
    )
    return proc.stdout.strip() or str(tree)


def environment(tree: Path | None, **extra: str) -> dict[str, str]:
    """This process's environment with ``extra``, and the tree's sources first on the path."""
    env = {**os.environ, **extra}
    if tree is not None:
        env["PYTHONPATH"] = str(tree)
    return env
