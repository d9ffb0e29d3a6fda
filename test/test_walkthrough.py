"""docs/your-robot.md end to end: its commands, run as written, give its expected output.

Record (a short lockstep run whose plant has delays the stack does not know), identify ->
parameter file, configure, run the stack with that file. The commands are read from the doc's
blocks marked ``<!-- walkthrough -->``; the lines of their expected output that carry the
identified figures must match. The training step (``<!-- walkthrough: train -->``: a dataset at
the identified delays, one tiny FNO per predictor, a short lockstep run with them) runs too; its
lines carrying checkpoints and the run's summary must appear as well (their figures vary).
"""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

DOC = Path(__file__).resolve().parents[1] / "docs" / "your-robot.md"
MARK = re.compile(r"<!-- walkthrough(: (\w+))? -->\s*\n```\w*\n(.*?)```", re.S)
#: expected-output lines compared: the identified dead times and the parameter file
CHECKED = ("  input ", "yaml:", "    delays:")
#: expected-output lines of the training step whose beginning (up to the figures) must appear
STARTS = (
    "wrote data/p1.npz",
    "wrote data/p2.npz",
    "wrote fno_p1.pt",
    "wrote fno_p2.pt",
    "episode summary",
    "  steps ",
)


def blocks() -> list[tuple[str, list[tuple[str, list[str]]]]]:
    """(kind, [(command, expected lines)]) of each marked block, in the doc's order."""
    out = []
    for match in MARK.finditer(DOC.read_text()):
        steps: list[tuple[str, list[str]]] = []
        for line in match.group(3).splitlines():
            if line.startswith("$ "):
                steps.append((line[2:], []))
            elif steps:
                steps[-1][1].append(line)
        out.append((match.group(2) or "", steps))
    return out


def _figures(line: str) -> str:
    """The line up to its fit: the dead time and its steps (the fit depends on lockstep misses)."""
    return line.split(", fit R^2")[0]


def _argv(command: str) -> list[str]:
    words = shlex.split(command)
    if words[0] == "delay-comp":
        return [sys.executable, "-m", "delay_comp_ros.cli", *words[1:]]
    return words


def test_the_doc_has_every_step() -> None:
    kinds = [kind for kind, _ in blocks()]
    commands = [c for _, steps in blocks() for c, _ in steps]
    assert kinds.count("train") == 1 and len(kinds) >= 4
    assert any(c.startswith("delay-comp identify") and "--yaml" in c for c in commands)
    assert any(c.startswith("delay-comp run --config") for c in commands)


def _start(line: str) -> str:
    """The line up to its first figure (sizes, times and errors vary from run to run)."""
    return re.split(r"\s[(\d]", line.strip(), maxsplit=1)[0].rstrip()


def test_walkthrough(tmp_path: Path, ros_env: dict[str, str]) -> None:
    """Every marked block in the doc's order, the training step included."""
    trained = False
    for kind, steps in blocks():
        for command, expected in steps:
            done = subprocess.run(
                _argv(command),
                cwd=tmp_path,
                env=ros_env,
                capture_output=True,
                text=True,
                timeout=300,
                check=False,
            )
            assert done.returncode == 0, f"{command}\n{done.stdout}\n{done.stderr}"
            lines = [_figures(line) for line in done.stdout.splitlines()]
            for line in expected:
                if line.startswith(CHECKED):
                    want = _figures(line)
                    assert want in lines, f"{command}: {want!r} not in\n{done.stdout}"
                elif kind == "train" and line.startswith(STARTS):
                    want = _start(line)
                    assert any(_start(got) == want for got in lines), (
                        f"{command}: no line starting {want!r} in\n{done.stdout}"
                    )
        trained |= kind == "train"
    assert trained
    for name in ("fno_p1.pt", "fno_p2.pt"):
        assert (tmp_path / name).stat().st_size > 10_000
