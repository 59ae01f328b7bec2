"""The controller node's independent paths to neutral, driven in-process.

These construct the node in the test process without spinning it, so the test decides when
ticks happen: a loop that stops ticking (a blocked executor) and a tick that raises.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from helpers.ros import wait_for

NEUTRAL = (1_500_000, 1_500_000)


@pytest.fixture
def node(ros_context: Any, tmp_path: Path) -> Iterator[Any]:
    from rclpy.parameter import Parameter

    from sats_car_ros.control import Mode
    from sats_car_ros.controller_node import ControllerNode
    from sats_car_ros.pwm import VirtualPwm

    VirtualPwm(tmp_path / "pwm")
    n = ControllerNode(
        context=ros_context,
        namespace="/bbi",
        parameter_overrides=[Parameter("pwm_root", value=str(tmp_path / "pwm"))],
    )
    n.pwm_folder = VirtualPwm(tmp_path / "pwm")
    # Arm it by hand: the station's off -> on, fresh sensor data, a drive command.
    now = time.monotonic()
    n.safety.on_master(False, now)
    n.safety.on_master(True, now)
    n.core.set_mode(Mode(pwm_mode=True, pwm_l=0.4, pwm_r=0.4), now)
    try:
        yield n
    finally:
        n.close()
        n.destroy_node()


def drive_one_tick(node: Any) -> None:
    node.safety.on_sensor(time.monotonic())
    node._tick()
    assert node.pwm_folder.read_duty_ns() != NEUTRAL


def test_a_loop_that_stops_ticking_is_neutralised_by_the_watchdog_thread(node: Any) -> None:
    drive_one_tick(node)
    # No more ticks: after max_missed_ticks periods (0.2 s) the watchdog thread writes neutral.
    t0 = time.monotonic()
    assert wait_for(lambda: node.pwm_folder.read_duty_ns() == NEUTRAL, 2.0)
    assert time.monotonic() - t0 >= 0.15
    # ... and the stop is latched: the next tick does not resume.
    node.safety.on_sensor(time.monotonic())
    node._tick()
    assert node.pwm_folder.read_duty_ns() == NEUTRAL
    assert node.safety.reason.name == "LOOP_OVERRUN"


def test_an_exception_in_a_tick_stops_and_latches(node: Any, monkeypatch: Any) -> None:
    drive_one_tick(node)

    def broken(now_s: float, allowed: bool) -> None:
        raise ZeroDivisionError("injected")

    monkeypatch.setattr(node.core, "tick", broken)
    node._tick()
    assert node.pwm_folder.read_duty_ns() == NEUTRAL
    assert node.safety.reason.name == "FAULT"
    monkeypatch.undo()
    node.safety.on_sensor(time.monotonic())
    node._tick()
    assert node.pwm_folder.read_duty_ns() == NEUTRAL  # latched until re-armed


def test_non_finite_car_command_is_rejected_and_counted(node: Any) -> None:
    from sats_car_msgs.msg import CarCommand

    before = node.core.mode
    msg = CarCommand()
    msg.vel_mode = True
    msg.command_velocity = float("nan")
    node._on_car_command(msg)
    assert node.core.mode == before
    assert node.runtime.non_finite_commands == 1  # diagnostics' rejected_commands


def test_on_simulated_time_the_watchdog_measures_simulated_time(
    ros_context: Any, tmp_path: Path
) -> None:
    """Simulated time that stands still is no stuck loop (the simulator waits for this car);
    simulated time that runs on without a tick is one (the world moves the car on its PWM)."""
    from rclpy.parameter import Parameter
    from rclpy.time import Time

    from sats_car_ros.control import Mode
    from sats_car_ros.controller_node import ControllerNode
    from sats_car_ros.pwm import VirtualPwm

    folder = VirtualPwm(tmp_path / "pwm")
    n = ControllerNode(
        context=ros_context,
        namespace="/bbs",
        parameter_overrides=[
            Parameter("pwm_root", value=str(tmp_path / "pwm")),
            Parameter("use_sim_time", value=True),
        ],
    )
    clock = n.get_clock()
    try:
        clock.set_ros_time_override(Time(seconds=5.0, clock_type=clock.clock_type))
        now = n.now_s()
        assert now == pytest.approx(5.0)
        n.safety.on_master(False, now)
        n.safety.on_master(True, now)
        n.core.set_mode(Mode(pwm_mode=True, pwm_l=0.4, pwm_r=0.4), now)
        n.safety.on_sensor(now)
        n._tick()
        assert folder.read_duty_ns() != NEUTRAL
        time.sleep(0.6)  # three times the real-car limit (10 ticks = 0.2 s) of real time
        assert folder.read_duty_ns() != NEUTRAL
        clock.set_ros_time_override(Time(seconds=5.3, clock_type=clock.clock_type))
        assert wait_for(lambda: folder.read_duty_ns() == NEUTRAL, 2.0)
        assert n.safety.reason.name == "LOOP_OVERRUN"
    finally:
        n.close()
        n.destroy_node()


def test_on_a_car_stamps_are_ros_time_and_the_logic_runs_on_the_steady_clock(node: Any) -> None:
    """The car's logic on the steady clock must not replace the node's own (ROS) clock: the
    messages' stamps stay ROS time (what bags and other nodes compare), and a message stamped
    100 ms ago is judged 100 ms old."""
    from builtin_interfaces.msg import Time as TimeMsg
    from rclpy.clock import ClockType

    assert node.get_clock().clock_type == ClockType.ROS_TIME
    assert abs(node.get_clock().now().nanoseconds * 1e-9 - time.time()) < 1.0
    assert abs(node.now_s() - time.monotonic()) < 1.0
    ns = node.get_clock().now().nanoseconds - 100_000_000
    stamp = TimeMsg(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
    age = node.now_s() - node._measured_s(stamp)
    assert 0.09 < age < 0.5, age
