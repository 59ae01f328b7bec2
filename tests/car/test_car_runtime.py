"""The car's executor (``sats_car_ros.runtime``): what rclpy's EventsExecutor takes and what not.

Why a plain swap to the EventsExecutor made the SIL's nodes fail to come up, as measured on the
pinned rclpy: its ``spin()`` never dispatches a timer and starves the process's other threads
(the controller's PWM watchdog, the hub's and the camera's readers); with a deadline it works,
so ``runtime.spin`` spins it in deadline slices. And it refuses guard conditions, which the
camera node used for every frame. Timers on simulated time and parameter services were
suspects too; they work, and these tests pin both: a 50 Hz timer on ``/clock`` fires once per
step and never while the clock stands still, and a parameter set through the service reaches
the node's callback.
"""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from typing import Any

import pytest

from sats_car_ros.runtime import EXECUTOR_ENV, executor_kind, make_executor, spin

pytestmark = pytest.mark.dds


def test_executor_kind_default_environment_and_refusal(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(EXECUTOR_ENV, raising=False)
    assert executor_kind() == "events"
    monkeypatch.setenv(EXECUTOR_ENV, "single")
    assert executor_kind() == "single"
    assert executor_kind("events") == "events"  # an explicit choice wins
    monkeypatch.setenv(EXECUTOR_ENV, "multi")
    with pytest.raises(ValueError, match="SATS_EXECUTOR='multi'"):
        executor_kind()


def test_make_executor_gives_the_events_executor(ros_context: Any) -> None:
    from rclpy.executors import SingleThreadedExecutor

    events = make_executor("events", context=ros_context)
    single = make_executor("single", context=ros_context)
    try:
        assert type(events).__name__ == "EventsExecutor"
        assert isinstance(single, SingleThreadedExecutor)
    finally:
        events.shutdown()
        single.shutdown()


TIMER_CHILD = """
import os, sys, threading, time
import rclpy
from rclpy.clock import Clock, ClockType
from sats_car_ros.runtime import make_executor, spin
rclpy.init()
node = rclpy.create_node("sats_test_spin_" + sys.argv[1])
ticks = []
def tick():
    ticks.append(time.monotonic())
    if len(ticks) == 50:
        print(f"50 ticks, the other thread woke {len(woke)} times", flush=True)
        os._exit(0)
node.create_timer(0.02, tick, clock=Clock(clock_type=ClockType.STEADY_TIME))
woke = []
def other():  # another thread of the process, as the hub's reader is
    while True:
        time.sleep(0.05)
        woke.append(1)
threading.Thread(target=other, daemon=True).start()
executor = make_executor("events")
executor.add_node(node)
executor.spin() if sys.argv[1] == "plain" else spin(executor)
"""


def run_timer_child(mode: str, timeout_s: float) -> str | None:
    try:
        proc = subprocess.run(
            [sys.executable, "-c", TIMER_CHILD, mode],
            capture_output=True,
            text=True,
            timeout=timeout_s,
        )
    except subprocess.TimeoutExpired:
        return None
    return proc.stdout


def test_events_executor_spin_without_a_deadline_runs_no_timer() -> None:
    """The pinned rclpy's EventsExecutor.spin(): a 50 Hz timer not called 50 times in 15 s
    (it is not called at all); runtime.spin, the same executor in deadline slices: 50 calls
    in a second, and the process's other thread runs meanwhile."""
    assert run_timer_child("plain", 15.0) is None
    out = run_timer_child("sliced", 60.0)
    assert out is not None and out.startswith("50 ticks"), out
    woke = int(out.split("woke ")[1].split()[0])
    assert woke >= 5, out


def test_events_executor_refuses_a_node_with_a_guard_condition(ros_context: Any) -> None:
    """The cause of the failed swap: the camera node's hand-over, a guard condition."""
    import rclpy

    node = rclpy.create_node("sats_test_guard", context=ros_context)
    node.create_guard_condition(lambda: None)
    executor = make_executor("events", context=ros_context)
    executor.add_node(node)
    try:
        with pytest.raises(RuntimeError, match="Guard conditions not supported"):
            executor.spin_once(timeout_sec=1.0)
    finally:
        executor.shutdown()
        node.destroy_node()


def test_no_car_node_has_a_guard_condition(ros_context: Any, tmp_path: Any) -> None:
    from sats_pixy.node import CameraNode

    class Idle:
        description = "idle test source"

        def open(self) -> None:
            pass

        def read_frame(self, timeout: float) -> None:
            time.sleep(timeout)

        def counters(self) -> dict[str, int]:
            return {}

        def close(self) -> None:
            pass

    camera = CameraNode(source=Idle(), context=ros_context, namespace="/bbg")
    try:
        assert list(camera.guards) == []
    finally:
        camera.close()
        camera.destroy_node()


def test_events_executor_timer_follows_simulated_time(ros_context: Any) -> None:
    """A 50 Hz timer on a node with use_sim_time, under the EventsExecutor: one tick per
    20 ms step of /clock, none while /clock repeats the same instant (the SIL's hold)."""
    import rclpy
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock

    node = rclpy.create_node(
        "sats_test_simtimer",
        context=ros_context,
        parameter_overrides=[Parameter("use_sim_time", value=True)],
    )
    ticks: list[int] = []
    node.create_timer(0.02, lambda: ticks.append(node.get_clock().now().nanoseconds))
    world = rclpy.create_node("sats_test_world", context=ros_context)
    pub = world.create_publisher(
        Clock, "/clock", QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
    )
    executor = make_executor("events", context=ros_context)
    executor.add_node(node)
    stop = threading.Event()
    thread = threading.Thread(
        target=spin, args=(executor, ros_context), kwargs={"until": stop.is_set}, daemon=True
    )
    thread.start()

    def publish(t_ns: int) -> None:
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(t_ns, 1_000_000_000)
        pub.publish(msg)

    def wait_for(count: int, timeout_s: float = 10.0) -> bool:
        deadline = time.monotonic() + timeout_s
        while len(ticks) < count and time.monotonic() < deadline:
            time.sleep(0.005)
        return len(ticks) >= count

    try:
        t0 = 1_000_000_000
        deadline = time.monotonic() + 20.0
        while not ticks and time.monotonic() < deadline:  # until the subscription matched
            publish(t0)
            time.sleep(0.05)
        assert ticks == [t0]
        for _ in range(10):  # the same instant again: no tick
            publish(t0)
            time.sleep(0.02)
        assert ticks == [t0]
        for k in range(1, 51):
            publish(t0 + k * 20_000_000)
            assert wait_for(k + 1), (k, ticks[-3:])
        assert ticks == [t0 + k * 20_000_000 for k in range(51)]
    finally:
        stop.set()
        executor.shutdown()
        node.destroy_node()
        world.destroy_node()


def test_events_executor_serves_parameter_services(ros_context: Any) -> None:
    """The station pushes gains through a car's parameter service: under the EventsExecutor
    the set request reaches the node's callback and the answer comes back."""
    import rclpy
    from rcl_interfaces.msg import Parameter as ParameterMsg
    from rcl_interfaces.msg import ParameterType, ParameterValue, SetParametersResult
    from rcl_interfaces.srv import SetParameters

    node = rclpy.create_node("sats_test_params", context=ros_context)
    node.declare_parameter("gain", 1.0)
    seen: list[float] = []

    def on_set(params: list[Any]) -> SetParametersResult:
        seen.extend(p.value for p in params)
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(on_set)
    executor = make_executor("events", context=ros_context)
    executor.add_node(node)
    stop = threading.Event()
    thread = threading.Thread(
        target=spin, args=(executor, ros_context), kwargs={"until": stop.is_set}, daemon=True
    )
    thread.start()
    client_node = rclpy.create_node("sats_test_param_client", context=ros_context)
    client = client_node.create_client(SetParameters, "/sats_test_params/set_parameters")
    try:
        assert client.wait_for_service(timeout_sec=20.0)
        request = SetParameters.Request()
        request.parameters = [
            ParameterMsg(
                name="gain",
                value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=2.5),
            )
        ]
        future = client.call_async(request)
        waiter = make_executor("single", context=ros_context)
        waiter.add_node(client_node)
        waiter.spin_until_future_complete(future, timeout_sec=20.0)
        waiter.shutdown()
        assert future.done() and future.result().results[0].successful
        assert seen == [2.5] and node.get_parameter("gain").value == 2.5
    finally:
        stop.set()
        executor.shutdown()
        node.destroy_node()
        client_node.destroy_node()


@pytest.mark.parametrize("prog", ["sats-sensor-hub", "sats-camera", "sats-controller"])
def test_a_node_refuses_an_unknown_executor_with_exit_2(prog: str) -> None:
    import os
    import subprocess

    env = {**os.environ, EXECUTOR_ENV: "multi"}
    proc = subprocess.run([prog], env=env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-2000:])
    assert f"{prog}: error: SATS_EXECUTOR='multi'" in proc.stderr, proc.stderr[-2000:]
