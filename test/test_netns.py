"""The simulator and the predictor in two network namespaces joined by a veth pair."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import uuid
from collections.abc import Callable
from pathlib import Path

import pytest
from conftest import Child

pytestmark = pytest.mark.ros
DOMAIN = "40"
SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "netns_pair.sh"


def netns_unavailable() -> str | None:
    """Why two network namespaces cannot be made here, or None."""
    if shutil.which("ip") is None:
        return "the ip command (iproute2) is not installed"
    if os.geteuid() != 0:
        return "network namespaces need root"
    name = f"dcprobe{uuid.uuid4().hex[:6]}"
    made = subprocess.run(["ip", "netns", "add", name], capture_output=True, text=True)
    if made.returncode != 0:
        return f"ip netns add failed: {made.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", name], capture_output=True)
    return None


def test_simulator_and_predictor_in_two_namespaces(
    spawn: Callable[..., Child], tmp_path: Path, repo_root: Path, ros_env: dict[str, str]
) -> None:
    if reason := netns_unavailable():
        pytest.skip(reason)
    text = (repo_root / "config" / "paper_scenario.yaml").read_text()
    text = text.replace("dt: 0.001 ", "dt: 0.01  ").replace("dt: 0.001\n", "dt: 0.01\n")
    config = tmp_path / "scenario.yaml"
    config.write_text(text.replace("dx: 0.001", "dx: 0.01"))
    node = f"{sys.executable} -m delay_comp_ros.nodes"
    args = f"--ros-args --params-file {config}"
    sim_json, pred_json = tmp_path / "sim.json", tmp_path / "pred.json"
    sim = f"{node}.simulator_node {args} -p T:=0.5 -p summary_file:={sim_json}"
    sim += " -p startup_timeout:=90.0"  # a loaded machine: both imports take a while
    pred = f"{node}.predictor_node {args} -p summary_file:={pred_json} -p odom_timeout:=5.0"
    tag = f"dt{os.getpid() % 100000}"
    env = {**ros_env, "ROS_DOMAIN_ID": DOMAIN, "NETNS_TAG": tag}
    child = spawn([str(SCRIPT), sim, pred], name="netns", env=env)
    rc = child.wait(120)
    out = child.output()
    assert rc == 0, child.tail(60)
    done = json.loads(sim_json.read_text())
    assert done["state"] == "done" and done["steps"] == 50, done
    assert done["counters"]["commands"] == 50 and done["counters"]["misses"] == 0, done
    # the data crossed the link: UDP packets on the simulator's veth, both ways
    rx, tx = (int(n) for n in re.findall(r"(?:RX|TX):.*\n\s+\d+\s+(\d+)", out))
    assert rx >= 50 and tx >= 100, out[-2000:]
    listed = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    assert tag not in listed, listed  # cleaned up
