"""Draw docs/layers.png: the layers of the package and what each may import (test_layering)."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import FancyArrowPatch, FancyBboxPatch  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "delay_comp_ros"
RULE = ROOT / "test" / "test_layering.py"
OUT = Path(__file__).resolve().parent / "layers.png"

#: box centre (x, y) of each layer, importers above what they import
POSITION: dict[str, tuple[float, float]] = {
    "cli": (5.0, 8.6),
    "studies": (2.6, 6.1),
    "nodes": (7.4, 6.1),
    "recording": (2.6, 3.6),
    "physics": (7.4, 3.6),
    "core": (2.6, 1.1),
    "conventions": (7.4, 1.1),
}
WIDTH, HEIGHT = 4.3, 2.0
#: what each layer is, one line
ROLE: dict[str, str] = {
    "core": "the model: no rclpy, imports nothing else of ours",
    "conventions": "ROS-interface names and conversions, no rclpy",
    "recording": "bags: write, recover, read, report (no rclpy)",
    "physics": "a physics-engine robot behind the delays (no rclpy)",
    "studies": "paper tables, mismatch, benchmarks (no rclpy)",
    "nodes": "rclpy nodes around the core",
    "cli": "delay-comp front ends; nothing imports cli",
}
COLOUR: dict[str, str] = {
    "core": "#d8e8f8",
    "conventions": "#d8e8f8",
    "recording": "#e2f2dc",
    "physics": "#e2f2dc",
    "studies": "#fbeed4",
    "nodes": "#f8dcdc",
    "cli": "#e8e0f4",
}


def allowed_imports() -> dict[str, set[str]]:
    """The ``ALLOWED`` table of test/test_layering.py, read without running the test module."""
    for node in ast.parse(RULE.read_text()).body:
        if isinstance(node, ast.AnnAssign | ast.Assign):
            targets = [node.target] if isinstance(node, ast.AnnAssign) else node.targets
            if any(isinstance(t, ast.Name) and t.id == "ALLOWED" for t in targets):
                assert node.value is not None
                table = ast.literal_eval(node.value)
                return {k: set(v) for k, v in table.items()}
    sys.exit(f"make_layers: no ALLOWED table in {RULE}; give the layering test back its table")


def reduced(allowed: dict[str, set[str]]) -> set[tuple[str, str]]:
    """Edges of the import rule minus those implied by a path through another layer."""
    edges = {(a, b) for a, targets in allowed.items() for b in targets}
    return {
        (a, b) for a, b in edges if not any((a, c) in edges and b in allowed[c] for c in allowed)
    }


def modules_of(layer: str) -> str:
    """Module names of a layer, wrapped into short lines."""
    if layer == "conventions":
        return (
            "topics, frames, status labels, fault flags,\n"
            "stamps <-> ns, yaw <-> quaternion, Twist fields"
        )
    folder = PACKAGE / layer
    names = sorted(
        p.stem if p.is_file() else f"{p.name}/"
        for p in folder.iterdir()
        if (p.suffix == ".py" and not p.stem.startswith("_"))
        or (p.is_dir() and (p / "__init__.py").exists())
    )
    lines, line = [], ""
    for name in names:
        if line and len(line) + len(name) + 2 > 68:
            lines.append(line + ",")
            line = name
        else:
            line = f"{line}, {name}" if line else name
    return "\n".join([*lines, line])


def draw() -> None:
    """Boxes per layer (role and modules), arrows 'may import', written to OUT."""
    allowed = allowed_imports()
    missing = set(allowed) - set(POSITION)
    if missing:
        sys.exit(f"make_layers: layers {sorted(missing)} have no place; give them a POSITION")
    fig, ax = plt.subplots(figsize=(10.0, 10.2))
    ax.set_xlim(0.0, 10.0)
    ax.set_ylim(-0.35, 9.95)
    ax.axis("off")
    for layer, (x, y) in POSITION.items():
        box = FancyBboxPatch(
            (x - WIDTH / 2, y - HEIGHT / 2),
            WIDTH,
            HEIGHT,
            boxstyle="round,pad=0.02,rounding_size=0.12",
            facecolor=COLOUR[layer],
            edgecolor="#444444",
            linewidth=1.2,
        )
        ax.add_patch(box)
        title = f"{layer}/" if layer != "conventions" else "conventions.py"
        ax.text(x, y + 0.75, title, ha="center", va="center", fontsize=12, weight="bold")
        ax.text(x, y + 0.45, ROLE[layer], ha="center", va="center", fontsize=8.5, style="italic")
        ax.text(x, y + 0.25, modules_of(layer), ha="center", va="top", fontsize=6.5)
    for a, b in sorted(reduced(allowed)):
        (xa, ya), (xb, yb) = POSITION[a], POSITION[b]
        start = (xa + 0.25 * (xb - xa) / 2.4, ya - HEIGHT / 2)
        end = (xb - 0.25 * (xb - xa) / 2.4, yb + HEIGHT / 2)
        ax.add_patch(
            FancyArrowPatch(
                start, end, arrowstyle="-|>", mutation_scale=16, linewidth=1.4, color="#333333"
            )
        )
    ax.text(
        5.0,
        9.8,
        "delay_comp_ros layers: an arrow means 'may import', and so does a chain of arrows",
        ha="center",
        fontsize=11,
    )
    ax.text(
        5.0,
        -0.2,
        "Enforced by test/test_layering.py; studies and nodes do not import each other.",
        ha="center",
        fontsize=9,
    )
    fig.savefig(OUT, dpi=110, bbox_inches="tight")
    plt.close(fig)
    print(f"make_layers: wrote {OUT.relative_to(ROOT)}")


if __name__ == "__main__":
    draw()
