"""colcon build of the package into a temporary workspace gives the `ros2 run` layout."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
from conftest import Child

EXES = (
    "simulator_node",
    "predictor_node",
    "logger_node",
    "bag_player_node",
    "command_buffer_node",
    "fleet_predictor_node",
    "fleet_simulator_node",
)


@pytest.fixture(scope="module")
def colcon_install(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Build the repository with the venv's colcon; returns the install base."""
    repo = Path(__file__).resolve().parents[1]
    ws = tmp_path_factory.mktemp("colcon_ws")
    colcon = Path(sys.executable).with_name("colcon")
    if not colcon.exists():
        colcon = Path(shutil.which("colcon") or "colcon")
    # The base path is the package itself, so no package selection is needed (and the
    # colcon-package-selection plugin is not part of the pinned tools).
    cmd = [
        str(colcon),
        "--log-base",
        str(ws / "log"),
        "build",
        "--base-paths",
        str(repo),
        "--build-base",
        str(ws / "build"),
        "--install-base",
        str(ws / "install"),
    ]
    proc = subprocess.run(cmd, cwd=ws, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return ws / "install"


def test_ros2_run_layout(colcon_install: Path) -> None:
    prefix = colcon_install / "delay_comp_ros"
    for exe in EXES:
        path = prefix / "lib" / "delay_comp_ros" / exe
        assert path.is_file() and os.access(path, os.X_OK), f"missing executable {path}"
    marker = prefix / "share" / "ament_index" / "resource_index" / "packages" / "delay_comp_ros"
    assert marker.is_file()
    share = prefix / "share" / "delay_comp_ros"
    assert (share / "package.xml").is_file()
    repo_configs = sorted(p.name for p in (Path(__file__).parents[1] / "config").glob("*.yaml"))
    assert repo_configs, "the repository ships no config/*.yaml"
    assert sorted(p.name for p in (share / "config").glob("*.yaml")) == repo_configs


def test_ament_index_finds_package(colcon_install: Path) -> None:
    prefix = colcon_install / "delay_comp_ros"
    code = (
        "from ament_index_python.packages import get_package_prefix, get_package_share_directory;"
        "print(get_package_prefix('delay_comp_ros'));"
        "print(get_package_share_directory('delay_comp_ros'))"
    )
    env = dict(os.environ, AMENT_PREFIX_PATH=str(prefix))
    proc = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=30
    )
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.split()
    assert lines == [str(prefix), str(prefix / "share" / "delay_comp_ros")]


@pytest.mark.ros
def test_installed_predictor_node_starts(
    colcon_install: Path, ros_env: dict[str, str], spawn: Callable[..., Child]
) -> None:
    prefix = colcon_install / "delay_comp_ros"
    site = prefix / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}"
    env = dict(ros_env)
    # What install/setup.sh would do, plus the venv prefix for the message packages.
    env["AMENT_PREFIX_PATH"] = f"{prefix}{os.pathsep}{sys.prefix}"
    env["PYTHONPATH"] = os.pathsep.join(
        [str(site / "site-packages"), *filter(None, [os.environ.get("PYTHONPATH")])]
    )
    config = prefix / "share" / "delay_comp_ros" / "config" / "paper_scenario.yaml"
    exe = prefix / "lib" / "delay_comp_ros" / "predictor_node"
    child = spawn([str(exe), "--ros-args", "--params-file", str(config)], name="predictor", env=env)
    child.wait_for(r"predictor_node ready", timeout=30)
    assert child.stop(timeout=10) == 0, child.tail()
    assert "Traceback" not in child.output()
