"""The command line a result was made with, as a user would type it again."""

from __future__ import annotations

import shlex
import sys
from collections.abc import Sequence

#: the arguments ``delay-comp``'s main() was given (None: take them from sys.argv)
_RUNNING: list[list[str] | None] = [None]


def running(argv: Sequence[str] | None) -> None:
    """Record the arguments of the command being run (main() calls it)."""
    _RUNNING[0] = None if argv is None else list(argv)


def command_line(argv: Sequence[str] | None = None) -> str:
    """``delay-comp ARGS...`` for the running command (or ``argv``), each argument shell-quoted."""
    given = _RUNNING[0] if argv is None else list(argv)
    args = sys.argv[1:] if given is None else given
    return " ".join(["delay-comp", *(shlex.quote(a) for a in args)])
