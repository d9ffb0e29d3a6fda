"""The command line a result was made with, as a user would type it again."""

from __future__ import annotations

import shlex
import sys
from collections.abc import Sequence


def command_line(argv: Sequence[str] | None = None) -> str:
    """``delay-comp ARGS...`` for the running command (or ``argv``), each argument shell-quoted."""
    args = sys.argv[1:] if argv is None else list(argv)
    return " ".join(["delay-comp", *(shlex.quote(a) for a in args)])
