"""How the nodes spin: ``sats_car_ros.stop_request`` (a SIGINT during a callback ends the spin
after the callback, with ``KeyboardInterrupt``, never inside it, where rclpy's own handler let
Python raise it, also mid-conversion in pybind11: "Unable to convert call argument '0'", exit
code 1), and the station's executor thread, which a failing callback must not end.
"""

from __future__ import annotations

import os
import signal
from typing import Any

import pytest

pytestmark = pytest.mark.dds


def test_a_signal_in_a_callback_ends_the_spin_after_it(ros_context: Any) -> None:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from sats_car_ros.stop_request import StopRequest, spin

    node = rclpy.create_node("stop_request_probe", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    steps: list[str] = []

    def callback() -> None:
        steps.append("before")
        os.kill(os.getpid(), signal.SIGINT)  # delivered now, in this (the main) thread
        steps.extend(str(i) for i in range(1000))  # bytecodes where Python would raise it
        steps.append("after")

    previous = (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM))
    stop = StopRequest().install()
    node.create_timer(0.01, callback)
    try:
        with pytest.raises(KeyboardInterrupt):
            spin(executor, stop)
    finally:
        signal.signal(signal.SIGINT, previous[0])
        signal.signal(signal.SIGTERM, previous[1])
        executor.shutdown()
        node.destroy_node()
    assert stop.requested
    assert steps[0] == "before" and steps[-1] == "after" and len(steps) == 1002
    assert steps.count("before") == 1  # the spin stopped at the first safe point


def test_spin_returns_when_the_context_shuts_down(ros_context: Any) -> None:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from sats_car_ros.stop_request import StopRequest, spin

    node = rclpy.create_node("stop_request_probe2", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    node.create_timer(0.05, ros_context.shutdown)
    spin(executor, StopRequest())  # no signal: returns once the context is down
    assert not ros_context.ok()
    node.destroy_node()


def test_the_station_spin_survives_a_failing_callback(ros_context: Any) -> None:
    """``master_node.start_in_thread``: a callback that raises is counted and logged, and the
    spin goes on (it ended the station's executor thread, and with it the heartbeat)."""
    import threading
    import time

    import rclpy

    from sats_car_ros.master_node import start_in_thread

    node = rclpy.create_node("spin_survivor", context=ros_context)
    ticks: list[float] = []
    failed = threading.Event()

    def fail_once() -> None:
        if not failed.is_set():
            failed.set()
            raise RuntimeError("a callback's bug")

    node.create_timer(0.01, fail_once)
    node.create_timer(0.01, lambda: ticks.append(time.monotonic()))
    executor, thread = start_in_thread(node, context=ros_context)
    try:
        assert failed.wait(10.0)
        n = len(ticks)
        deadline = time.monotonic() + 10.0
        while len(ticks) < n + 20 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert len(ticks) >= n + 20, "the spin stopped after the failing callback"
        assert thread.is_alive()
        assert executor.callback_errors == 1  # type: ignore[attr-defined]
    finally:
        executor.shutdown()
        thread.join(timeout=5.0)
        node.destroy_node()
    assert not thread.is_alive()


@pytest.mark.parametrize("kind", ["events", "single"])
def test_the_car_runtime_ends_after_the_callback_a_signal_came_in(
    ros_context: Any, kind: str
) -> None:
    """``runtime.spin`` with a stop request, on either executor: as the wait-set spin above."""
    import rclpy

    from sats_car_ros.runtime import make_executor, spin
    from sats_car_ros.stop_request import StopRequest

    node = rclpy.create_node(f"stop_request_probe_{kind}", context=ros_context)
    executor = make_executor(kind, context=ros_context)
    executor.add_node(node)
    steps: list[str] = []

    def callback() -> None:
        steps.append("before")
        os.kill(os.getpid(), signal.SIGINT)
        steps.extend(str(i) for i in range(1000))
        steps.append("after")

    previous = (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM))
    stop = StopRequest().install()
    node.create_timer(0.005, callback)  # twenty calls in one of the spin's 0.1 s slices
    try:
        with pytest.raises(KeyboardInterrupt):
            spin(executor, ros_context, stop=stop)
    finally:
        signal.signal(signal.SIGINT, previous[0])
        signal.signal(signal.SIGTERM, previous[1])
        executor.shutdown()
        node.destroy_node()
    assert steps[0] == "before" and steps[-1] == "after" and len(steps) == 1002
    assert stop.on_request is None  # the spin took its hook back


@pytest.mark.parametrize("kind", ["events", "single"])
def test_the_car_runtime_ends_on_a_signal_with_no_callback_to_run(
    ros_context: Any, kind: str
) -> None:
    """An idle node: Python's handler runs only when the main thread is back in Python, so the
    spin's slices are what bound the wait."""
    import threading
    import time

    import rclpy

    from sats_car_ros.runtime import make_executor, spin
    from sats_car_ros.stop_request import StopRequest

    node = rclpy.create_node(f"stop_request_idle_{kind}", context=ros_context)
    executor = make_executor(kind, context=ros_context)
    executor.add_node(node)
    previous = (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM))
    stop = StopRequest().install()
    sent: list[float] = []

    def send() -> None:
        time.sleep(0.5)
        sent.append(time.monotonic())
        os.kill(os.getpid(), signal.SIGTERM)

    threading.Thread(target=send, daemon=True).start()
    try:
        with pytest.raises(KeyboardInterrupt):
            spin(executor, ros_context, stop=stop)
        ended = time.monotonic()
    finally:
        signal.signal(signal.SIGINT, previous[0])
        signal.signal(signal.SIGTERM, previous[1])
        executor.shutdown()
        node.destroy_node()
    assert sent and stop.requested
    assert ended - sent[0] < 5.0  # a slice is 0.1 s; generous for a loaded machine
