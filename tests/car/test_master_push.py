"""The station's push path and the readers of car_command: a reader that joins later (a
recorder) gets no second copy of a command the car already had, and a push is "applied" only
when the car's own controller reads car_command, not when only some other reader does."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from helpers.ros import SpinningNode, driving_args, start_process, stop_process, wait_for

pytestmark = pytest.mark.dds


class Station:
    """A MasterNode spun by two threads, as the web server runs it."""

    def __init__(self, context: Any) -> None:
        from rclpy.executors import MultiThreadedExecutor

        from sats_car_ros.master_node import MasterNode

        self.master = MasterNode(context=context)
        self.executor = MultiThreadedExecutor(num_threads=2, context=context)
        self.executor.add_node(self.master)
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._done.is_set():
            self.executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        self._done.set()
        self._thread.join(timeout=2.0)
        self.executor.shutdown()
        self.master.destroy_node()


@pytest.fixture
def station(ros_context: Any) -> Iterator[Station]:
    s = Station(ros_context)
    try:
        yield s
    finally:
        s.close()


def recorder(context: Any, name: str, topic: str) -> tuple[SpinningNode, list[Any], Any]:
    """A reader of ``topic`` as a bag recorder has it (volatile: no history)."""
    from sats_car_msgs.msg import CarCommand
    from sats_car_ros.qos import COMMAND_READER_QOS

    node = SpinningNode(context, name)
    heard: list[Any] = []
    sub = node.node.create_subscription(CarCommand, topic, heard.append, COMMAND_READER_QOS)
    return node, heard, sub


def drive(speed: float) -> dict[str, Any]:
    return {"hl_active": True, "ll_active": True, "vel_mode": True, "command_velocity": speed}


def test_a_reader_that_joins_later_gets_no_second_copy(
    station: Station, ros_context: Any, tmp_path: Path
) -> None:
    from sats_car_ros.pwm import VirtualPwm

    pwm = VirtualPwm(tmp_path / "pwm")
    car = start_process(
        ["sats-controller", "--ros-args", "-r", "__ns:=/bbr", "-p", f"pwm_root:={pwm.root}",
         *driving_args()]
    )  # fmt: skip
    first, heard, _ = recorder(ros_context, "sats_test_first", "/bbr/car_command")
    late: SpinningNode | None = None
    try:
        m = station.master
        assert wait_for(lambda: "bbr" in m.discover(), 30.0), "the car was not discovered"
        assert m.push(drive(1.0), ["bbr"], "test").result(timeout=30)["bbr"]["result"] == "applied"
        assert wait_for(lambda: len(heard) == 1, 10.0), len(heard)
        # A recorder starts: the station's writer matches it, and it alone is new.
        late, late_heard, sub = recorder(ros_context, "sats_test_late", "/bbr/car_command")
        assert wait_for(lambda: sub.get_publisher_count() == 1, 10.0)  # the station's writer
        assert m.push(drive(0.7), ["bbr"], "test").result(timeout=30)["bbr"]["result"] == "applied"
        # Everything the station sent is in order on one reliable writer: once the second
        # push is in, a re-send of the first (the old behaviour) would have come before it.
        assert wait_for(lambda: any(c.command_velocity == pytest.approx(0.7) for c in heard), 10.0)
        assert [round(c.command_velocity, 3) for c in heard] == [1.0, 0.7]
        assert [round(c.command_velocity, 3) for c in late_heard] == [0.7]
    finally:
        first.close()
        if late is not None:
            late.close()
        out = stop_process(car)
    assert "Traceback" not in out, out[-3000:]


def test_a_push_is_not_applied_when_only_a_recorder_reads_car_command(
    station: Station, ros_context: Any
) -> None:
    """A node named ``controller`` that reads no car_command (a half-started car) beside a
    recorder that does: the push found no car to take it."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    ghost = rclpy.create_node("controller", namespace="/bbghost", context=ros_context)
    spin = SingleThreadedExecutor(context=ros_context)
    spin.add_node(ghost)
    done = threading.Event()
    thread = threading.Thread(
        target=lambda: [spin.spin_once(timeout_sec=0.05) for _ in iter(done.is_set, True)],
        daemon=True,
    )
    thread.start()
    rec, heard, _ = recorder(ros_context, "sats_test_recorder", "/bbghost/car_command")
    try:
        m = station.master
        assert wait_for(lambda: "bbghost" in m.discover(), 30.0), "the node was not discovered"
        result = m.push(drive(1.0), ["bbghost"], "test").result(timeout=30)["bbghost"]
        assert result == {"result": "unreachable", "reason": "no controller on car_command"}
        assert heard == []  # nothing went out: there was no car to send it to
    finally:
        rec.close()
        done.set()
        thread.join(timeout=2.0)
        spin.shutdown()
        ghost.destroy_node()
