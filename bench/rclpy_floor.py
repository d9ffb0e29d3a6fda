"""The CPU floor of a Python rclpy node in the predictor's place: odometry in, one command out.

Starts simulator_node (realtime, stamped commands, dt 10 ms) and, in this process, a relay that
answers every odometry message with a fixed TwistStamped and computes nothing. Two relays, one
after the other: one served by a SingleThreadedExecutor (a callback per message), one by the
bare wait set predictor_node uses (``nodes.spin.SubscriptionWaiter``). Prints the CPU each used
(% of one core, every thread of this process, from the 100th message on): what no Python node
at this rate can go below on this machine, beside the predictor's own figure
(bench/executors.py).

    python bench/rclpy_floor.py [--T 12]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

SIM = """simulator_node:
  ros__parameters:
    mode: realtime
    dt: 0.01
    T: {T}
    use_stamped_cmd: true
    wait_for_subscribers: 1
"""


def relay(kind: str, seconds: float) -> tuple[int, float]:
    """Answer odometry for ``seconds``; (messages answered, CPU % of a core) from the 100th."""
    import rclpy
    from geometry_msgs.msg import TwistStamped
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.serialization import serialize_message

    from delay_comp_ros.nodes.spin import SubscriptionWaiter

    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("predictor_node", context=context)
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    pub = node.create_publisher(TwistStamped, "cmd_vel", qos)
    raw = serialize_message(TwistStamped())
    count = [0]

    def answer(_msg: Any) -> None:
        pub.publish(raw)
        count[0] += 1

    sub = node.create_subscription(Odometry, "odom", answer, qos, raw=True)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    waiter = SubscriptionWaiter(node, sub, executor)
    step: Callable[[], None]
    if kind == "executor":

        def step() -> None:
            executor.spin_once(timeout_sec=0.05)
    else:

        def step() -> None:
            if waiter.take(0.01) is not None:
                answer(None)
            waiter.service()

    first: tuple[int, float, float] | None = None
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        step()
        if first is None and count[0] >= 100:
            first = (count[0], time.process_time(), time.monotonic())
    waiter.destroy()
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown(context=context)
    if first is None:
        return count[0], float("nan")
    wall = time.monotonic() - first[2]
    return count[0] - first[0], 100.0 * (time.process_time() - first[1]) / max(wall, 1e-9)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--T", type=float, default=12.0, help="episode length (s)")
    args = parser.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="rclpy_floor_"))
    config = folder / "sim.yaml"
    config.write_text(SIM.format(T=args.T))
    load = os.getloadavg()
    print(
        f"# rclpy floor at 100 Hz; load average at the start {load[0]:.2f}, {os.cpu_count()} cores"
    )
    print("\n| relay | messages answered | CPU (% of a core) |\n|---|---|---|")
    for kind in ("executor", "wait set"):
        cmd = [sys.executable, "-m", "delay_comp_ros.nodes.simulator_node", "--ros-args"]
        sim = subprocess.Popen(
            [*cmd, "--params-file", str(config)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        try:
            n, cpu = relay(kind, args.T + 2.0)
        finally:
            sim.wait(30)
        print(f"| {kind} | {n} | {cpu:.1f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
