"""Every module of the package under MAX_LINES lines, but for the few named here with a reason."""

from __future__ import annotations

from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "delay_comp_ros"
MAX_LINES = 400
#: module (relative to the package) -> why it may be longer
EXCEPTIONS: dict[str, str] = {}


def line_count(path: Path) -> int:
    return len(path.read_text().splitlines())


def test_no_module_over_the_limit() -> None:
    over = {
        str(p.relative_to(PACKAGE)): n
        for p in sorted(PACKAGE.rglob("*.py"))
        if (n := line_count(p)) > MAX_LINES and str(p.relative_to(PACKAGE)) not in EXCEPTIONS
    }
    assert not over, f"modules over {MAX_LINES} lines (split them along their concerns): {over}"


def test_exceptions_are_still_needed() -> None:
    for name, reason in EXCEPTIONS.items():
        path = PACKAGE / name
        assert path.is_file(), f"{name}: listed in EXCEPTIONS but gone; remove it there"
        assert line_count(path) > MAX_LINES, f"{name}: under {MAX_LINES} lines now; unlist it"
        assert reason.strip(), f"{name}: give the reason"
