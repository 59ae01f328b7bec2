"""The station's push path and the readers of car_command: a reader that joins later (a
recorder) gets no second copy of a command the car already had, and a push is "applied" only
when the car's own controller reads car_command, not when only some other reader does."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from helpers import ros

pytestmark = pytest.mark.dds


@pytest.fixture
def station(ros_context: Any) -> Iterator[Any]:
    """A MasterNode spun by two threads, as the web server runs it."""
    from rclpy.executors import MultiThreadedExecutor

    from sats_car_ros.master_node import MasterNode

    master = MasterNode(context=ros_context)
    executor = MultiThreadedExecutor(num_threads=2, context=ros_context)
    executor.add_node(master)
    spun = ros.SpunExecutor(executor)
    try:
        yield master
    finally:
        spun.close()
        master.destroy_node()


def recorder(context: Any, name: str, topic: str) -> tuple[ros.SpinningNode, list[Any], Any]:
    """A reader of ``topic`` as a bag recorder has it (volatile: no history)."""
    from sats_car_msgs.msg import CarCommand
    from sats_car_ros.qos import COMMAND_READER_QOS

    node = ros.SpinningNode(context, name)
    heard: list[Any] = []
    sub = node.node.create_subscription(CarCommand, topic, heard.append, COMMAND_READER_QOS)
    return node, heard, sub


def drive(speed: float) -> dict[str, Any]:
    return {"hl_active": True, "ll_active": True, "vel_mode": True, "command_velocity": speed}


def test_a_reader_that_joins_later_gets_no_second_copy(
    station: Any, ros_context: Any, tmp_path: Path
) -> None:
    from sats_car_ros.pwm import VirtualPwm

    pwm = VirtualPwm(tmp_path / "pwm")
    car = ros.start_process(
        ["sats-controller", "--ros-args", "-r", "__ns:=/bbr", "-p", f"pwm_root:={pwm.root}",
         *ros.driving_args()]
    )  # fmt: skip
    first, heard, _ = recorder(ros_context, "sats_test_first", "/bbr/car_command")
    late: ros.SpinningNode | None = None
    try:
        m = station
        assert ros.wait_for(lambda: "bbr" in m.discover(), 30.0), "the car was not discovered"
        assert m.push(drive(1.0), ["bbr"], "test").result(timeout=30)["bbr"]["result"] == "applied"
        assert ros.wait_for(lambda: len(heard) == 1, 10.0), len(heard)
        # A recorder starts: the station's writer matches it, and it alone is new.
        late, late_heard, sub = recorder(ros_context, "sats_test_late", "/bbr/car_command")
        # Matched on both sides (each side sees the match on its own): the recorder reads the
        # station's writer, and that writer serves the car, the first reader and the recorder.
        writer = m._car_clients["bbr"].publisher
        assert ros.wait_for(lambda: sub.get_publisher_count() == 1, 10.0)
        assert ros.wait_for(lambda: writer.get_subscription_count() == 3, 10.0)
        assert m.push(drive(0.7), ["bbr"], "test").result(timeout=30)["bbr"]["result"] == "applied"
        # Everything the station sent is in order on one reliable writer: once the second
        # push is in, a re-send of the first (the old behaviour) would have come before it.
        assert ros.wait_for(
            lambda: any(c.command_velocity == pytest.approx(0.7) for c in heard), 10.0
        )
        assert [round(c.command_velocity, 3) for c in heard] == [1.0, 0.7]
        assert ros.wait_for(lambda: late_heard, 10.0)
        assert [round(c.command_velocity, 3) for c in late_heard] == [0.7]
    finally:
        first.close()
        if late is not None:
            late.close()
        out = ros.stop_process(car)
    assert "Traceback" not in out, out[-3000:]


def test_a_push_is_not_applied_when_only_a_recorder_reads_car_command(
    station: Any, ros_context: Any
) -> None:
    """A node named ``controller`` that reads no car_command (a half-started car) beside a
    recorder that does: the push found no car to take it."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    ghost = rclpy.create_node("controller", namespace="/bbghost", context=ros_context)
    spin = SingleThreadedExecutor(context=ros_context)
    spin.add_node(ghost)
    spun = ros.SpunExecutor(spin)
    rec, heard, _ = recorder(ros_context, "sats_test_recorder", "/bbghost/car_command")
    try:
        m = station
        assert ros.wait_for(lambda: "bbghost" in m.discover(), 30.0), "the node was not discovered"
        result = m.push(drive(1.0), ["bbghost"], "test").result(timeout=30)["bbghost"]
        assert result == {"result": "unreachable", "reason": "no controller on car_command"}
        assert heard == []  # nothing went out: there was no car to send it to
    finally:
        rec.close()
        spun.close()
        ghost.destroy_node()
