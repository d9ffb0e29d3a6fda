"""The bare wait set beside the hot subscription serves the node's other entities itself.

A real node in-process with a hot subscription, a second subscription, a timer and its parameter
services, behind ``SubscriptionWaiter`` and a SingleThreadedExecutor that counts its runs: the
second subscription's messages reach its callback and the timer fires while the executor does
not run at all (its fallback period set beyond the test); a parameter set from another node is
answered, the executor run for it.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import pytest
from conftest import rclpy_in_process

pytestmark = pytest.mark.ros

WAIT_S = 30.0  # the most a match or a delivery may take on a loaded machine


@pytest.fixture(scope="module")
def rclpy_ready(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    with rclpy_in_process(tmp_path_factory.mktemp("ros_log"), ["waiter_test"]):
        yield


def counting_executor() -> Any:
    """A SingleThreadedExecutor that counts its spin_once calls."""
    from rclpy.executors import SingleThreadedExecutor

    class Counting(SingleThreadedExecutor):
        runs = 0

        def spin_once(self, timeout_sec: float | None = None) -> None:
            type(self).runs += 1
            super().spin_once(timeout_sec=timeout_sec)

    return Counting()


def until(condition: Any, step: Any) -> bool:
    """Call step() until condition() holds or WAIT_S passes; whether it held."""
    end = time.monotonic() + WAIT_S
    while time.monotonic() < end:
        if condition():
            return True
        step()
    return bool(condition())


def test_other_subscriptions_timers_and_services_served_beside_the_hot_one(
    rclpy_ready: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    import rclpy
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    from std_msgs.msg import Int32

    from delay_comp_ros.nodes import spin
    from delay_comp_ros.nodes.spin import SubscriptionWaiter

    monkeypatch.setattr(spin, "BESIDE_FALLBACK_S", 1e6)  # the executor's fallback: once, first

    node = rclpy.create_node("waited")
    node.declare_parameter("gain", 1.0)
    other = rclpy.create_node("other")
    hot_got: list[int] = []
    beside_got: list[int] = []
    ticks: list[float] = []
    hot = node.create_subscription(Int32, "hot", lambda m: None, 10)
    node.create_subscription(Int32, "beside", lambda m: beside_got.append(m.data), 10)
    node.create_timer(0.02, lambda: ticks.append(time.monotonic()))
    executor = counting_executor()
    executor.add_node(node)
    waiter = SubscriptionWaiter(node, hot, executor)
    hot_pub = other.create_publisher(Int32, "hot", 10)
    beside_pub = other.create_publisher(Int32, "beside", 10)
    client = other.create_client(SetParameters, "/waited/set_parameters")
    try:

        def step() -> None:
            msg = waiter.take(0.01)
            if msg is not None:
                hot_got.append(msg.data)
            waiter.service()

        matched = lambda: hot_pub.get_subscription_count() and beside_pub.get_subscription_count()  # noqa: E731
        assert until(matched, step)
        assert client.wait_for_service(timeout_sec=WAIT_S)
        step()  # the first service runs the executor's fallback, once
        runs_before = type(executor).runs
        for k in range(10):
            hot_pub.publish(Int32(data=k))
            beside_pub.publish(Int32(data=100 + k))
            step()
        assert until(lambda: len(beside_got) >= 10 and len(hot_got) >= 10, step)
        assert hot_got[:10] == list(range(10))
        assert beside_got[:10] == [100 + k for k in range(10)]
        assert until(lambda: len(ticks) >= 10, step)
        assert type(executor).runs == runs_before  # every message and tick without it

        value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=2.5)
        future = client.call_async(
            SetParameters.Request(parameters=[Parameter(name="gain", value=value)])
        )

        def both() -> None:
            step()
            rclpy.spin_once(other, timeout_sec=0.0)

        assert until(future.done, both)
        assert future.result().results[0].successful
        assert type(executor).runs > runs_before  # run for the request
        assert node.get_parameter("gain").value == 2.5
    finally:
        waiter.destroy()
        executor.remove_node(node)
        executor.shutdown()
        other.destroy_node()
        node.destroy_node()


def test_an_executor_cut_short_in_its_init_leaves_no_traceback(rclpy_ready: None) -> None:
    """A SIGINT between a node's "ready" and its spin can land inside the executor's __init__;
    rclpy's own __del__ then raises (printed as a traceback), the package's executor does not."""
    import gc
    import sys

    from rclpy.executors import SingleThreadedExecutor

    from delay_comp_ros.nodes.spin import SingleExecutor, make_executor

    assert isinstance(make_executor("single"), SingleExecutor)
    for base, traced in ((SingleThreadedExecutor, True), (SingleExecutor, False)):

        class CutShort(base):  # type: ignore[misc, valid-type]
            def __init__(self) -> None:
                raise KeyboardInterrupt  # where the signal lands

        seen: list[Any] = []
        hook, sys.unraisablehook = sys.unraisablehook, seen.append
        try:
            with pytest.raises(KeyboardInterrupt):
                CutShort()
            gc.collect()
        finally:
            sys.unraisablehook = hook
        raised = [u.exc_value for u in seen if isinstance(u.exc_value, AttributeError)]
        assert bool(raised) is traced, raised
