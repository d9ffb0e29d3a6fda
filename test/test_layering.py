"""The package's layers, read from the imports of every module (docs/architecture.md)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "delay_comp_ros"
#: layer -> the layers of ours it may import (itself always allowed)
ALLOWED: dict[str, set[str]] = {
    "core": set(),
    "conventions": set(),
    "physics": {"core", "conventions"},
    "recording": {"core", "conventions"},
    "studies": {"core", "conventions", "recording", "physics"},
    "nodes": {"core", "conventions", "recording", "physics"},
    "cli": {"core", "conventions", "recording", "studies", "nodes", "physics"},
}
#: layers that must run without ROS installed
NO_RCLPY = ("core", "conventions", "recording", "studies", "physics")


def layer_of(module: str) -> str:
    """``delay_comp_ros.core.loop`` -> ``core``; the package root itself is ``""``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = list(rel.parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports_of(source: str, module: str, is_package: bool) -> list[str]:
    """Absolute names of every module imported anywhere in the source (lazy imports included)."""
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".")
                base = base if is_package else base[:-1]
                base = base[: len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            out.append(target)
            out += [f"{target}.{a.name}" for a in node.names]
    return out


def violations(source: str, module: str, is_package: bool = False) -> list[str]:
    """What a module imports that its layer may not."""
    layer = layer_of(module)
    bad = []
    for name in imports_of(source, module, is_package):
        if name.split(".")[0] == "rclpy" and layer in NO_RCLPY:
            bad.append(f"{module} imports {name} (layer {layer!r} runs without ROS)")
        if not name.startswith("delay_comp_ros.") or layer == "":
            continue
        target = layer_of(name)
        if target != layer and target in ALLOWED and target not in ALLOWED.get(layer, set()):
            bad.append(f"{module} imports {name} ({layer!r} may not import {target!r})")
    return bad


def package_modules() -> list[Path]:
    return sorted(PACKAGE.rglob("*.py"))


def test_every_module_belongs_to_a_layer() -> None:
    layers = {layer_of(module_name(p)) for p in package_modules()} - {""}
    assert layers <= set(ALLOWED), f"modules outside the known layers: {layers - set(ALLOWED)}"
    assert {"core", "recording", "studies", "nodes", "cli", "conventions"} <= layers


@pytest.mark.parametrize("path", package_modules(), ids=lambda p: str(p.relative_to(PACKAGE)))
def test_imports_follow_the_layers(path: Path) -> None:
    found = violations(path.read_text(), module_name(path), path.name == "__init__.py")
    assert not found, "\n".join(found)


def test_the_check_sees_violations() -> None:
    """The rule itself: each kind of violation is caught, relative imports included."""
    assert violations("from ..nodes.spin import run_node", "delay_comp_ros.core.loop")
    assert violations("import delay_comp_ros.cli", "delay_comp_ros.studies.mismatch")
    assert violations("from delay_comp_ros.cli import main", "delay_comp_ros.nodes.spin")
    assert violations("def f():\n    import rclpy\n", "delay_comp_ros.recording.run")
    assert violations("from delay_comp_ros.studies import plots", "delay_comp_ros.recording.x")
    assert not violations("from .delays import Delays", "delay_comp_ros.core.loop")
    assert not violations("from ..core.loop import X", "delay_comp_ros.nodes.predictor_node")
