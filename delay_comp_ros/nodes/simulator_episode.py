"""One simulator episode over ROS: start-up, the lockstep or realtime loop, the end."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np

from delay_comp_ros.nodes.spin import EXIT_RUNTIME, SubscriptionWaiter, node_executor, wait_acked

if TYPE_CHECKING:
    from delay_comp_ros.nodes.simulator_node import SimulatorNode

LINGER_S = 0.3
#: at the end, the longest wait for the readers' acknowledgements, all publishers together (s)
ACKED_TIMEOUT_S = 3.0


class Episode:
    """Runs a SimulatorNode's episode on its own executor: peers, loop, summary, linger."""

    def __init__(self, node: SimulatorNode) -> None:
        self.node = node
        self.executor = node_executor(node)

    def run(self) -> None:
        """Run the episode in the node's mode, then return (the node exits)."""
        node = self.node
        try:
            if not self.wait_for_peers():
                return
            schedule = f" (schedule {node.schedule_file})" if node.schedule_file else ""
            node.get_logger().info(
                f"simulator_node ready: {node.mode}, dt={node.delays.dt:g} s, "
                f"delays={list(node.delays.seconds)} s{schedule}, T={node.T:g} s, "
                f"x0={node.x0.tolist()}"
            )
            node.write_summary("ready")
            if node.mode == "lockstep" and node.link.enabled:
                node.get_logger().warn("link_delay / link_jitter act in realtime only; ignored")
            start = time.monotonic()
            node.publish_state()
            if node.mode == "lockstep":
                self.lockstep()
            else:
                self.realtime()
                node.counters["missed_ticks"] = node.missed_ticks
            self.report(time.monotonic() - start)
            node.publish_diagnostics()
            self.linger(LINGER_S)
            self.wait_acked(ACKED_TIMEOUT_S)
        finally:
            self.executor.remove_node(node)
            self.executor.shutdown()

    def report(self, wall: float) -> None:
        """Log the episode's end and write the summary file's ``done`` state."""
        node = self.node
        rtt = node.round_trip_ms()
        final_norm = float(np.linalg.norm(node.plant.x))
        node.get_logger().info(
            f"episode done: {node.plant.k} steps in {wall:.3f} s wall "
            f"({node.plant.k / max(wall, 1e-9):.0f} steps/s, cpu {time.process_time():.3f} s), "
            f"counters {node.counters}, round trip mean {rtt[0]:.3f} ms max {rtt[1]:.1f} ms, "
            f"final |X| = {final_norm:.6g}"
        )
        node.write_summary(
            "done",
            steps=node.plant.k,
            wall_s=wall,
            steps_per_s=node.plant.k / max(wall, 1e-9),
            counters=dict(node.counters),
            round_trip_ms_mean=rtt[0],
            round_trip_ms_max=rtt[1],
            final_norm=final_norm,
        )

    # -- start-up and end --------------------------------------------------------------------
    def wait_for_peers(self) -> bool:
        """Wait for the odom subscribers and a cmd_vel publisher; False (exit 1) on a timeout."""
        node = self.node
        deadline = time.monotonic() + node.startup_timeout
        while not node.peers_ready():
            if time.monotonic() > deadline:
                node.get_logger().error(
                    f"startup: {node.odom_pub.get_subscription_count()} odom subscribers and "
                    f"{node.cmd_sub.get_publisher_count()} cmd_vel publishers after "
                    f"{node.startup_timeout:g} s (waiting for {node.wait_for_subscribers}); "
                    "giving up"
                )
                node.exit_code = EXIT_RUNTIME
                return False
            self.executor.spin_once(timeout_sec=0.02)
        self.linger(0.2 if node.wait_for_subscribers else 0.0)
        return True

    def linger(self, seconds: float) -> None:
        """Spin the executor for ``seconds`` of wall time."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.02)

    def wait_acked(self, seconds: float) -> None:
        """Wait, at most ``seconds`` in all, until every reliable reader has acknowledged every
        odometry, applied-command and /clock sample (``spin.wait_acked``)."""
        node = self.node
        wait_acked(node, (node.odom_pub, node.applied_pub, node.clock_pub), seconds)

    # -- loops -------------------------------------------------------------------------------
    def realtime(self) -> None:
        """Tick every dt of wall time (monotonic clock); commands are taken between ticks. A
        tick that falls due while the loop is busy runs at once (counted as missed when more
        than dt late); after a stall of over a second the schedule restarts from now."""
        node = self.node
        waiter = SubscriptionWaiter(node, node.cmd_sub, self.executor)
        period = node.delays.dt
        due = node.start_ticks()
        due += period
        try:
            release: float | None = None
            while not node.done and node.context.ok():
                now = time.monotonic()
                if release is not None and now >= release:
                    release = node.release_link(now)
                if now < due:
                    wake = due if release is None else min(due, release)
                    msg = waiter.take(min(wake - now, 0.01))
                    if msg is not None:
                        node.on_cmd(msg)
                        if node.link_active:
                            release = node.link.next_release
                    waiter.service()
                    continue
                # Running behind, the loop ticks without waiting: take what has arrived first,
                # so that no command waits in (or overflows) the subscription's queue.
                while (msg := waiter.take(0.0)) is not None:
                    node.on_cmd(msg)
                if node.link:
                    release = node.release_link(now)
                node.realtime_tick(now - due)
                due += period
                if now - due > 1.0:
                    node.count_missed(int((now - due) / period))
                    due = now + period
        finally:
            waiter.destroy()

    def lockstep(self) -> None:
        """Step once per command: wait for the command of step k, or apply the hold policy."""
        node = self.node
        waiter = SubscriptionWaiter(node, node.cmd_sub, self.executor)
        try:
            while not node.done and node.context.ok():
                self._await_command(waiter)
                # Whatever else is queued now answered an earlier step (e.g. a command that came
                # after a miss): drop it, so that it is not taken as the command of the next step.
                while waiter.take(0.0) is not None:
                    node.counters["stale"] += 1
                node.advance(node.cmd_ready)
        finally:
            waiter.destroy()

    def _await_command(self, waiter: SubscriptionWaiter) -> None:
        """Take commands until the one of this step, or count a miss after lockstep_timeout."""
        node = self.node
        deadline = time.monotonic() + node.lockstep_timeout
        while not node.cmd_ready:
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                node.counters["misses"] += 1
                node.get_logger().warn(
                    f"lockstep: no command for step {node.plant.k} within "
                    f"{node.lockstep_timeout:g} s; {node.hold_policy}",
                    throttle_duration_sec=1.0,
                )
                break
            msg = waiter.take(min(remaining, 0.01))
            if msg is not None:
                node.on_cmd(msg)
            waiter.service()
