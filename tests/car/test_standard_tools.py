"""Standard tools talk to the cars: a plain publisher in its own process (default QoS, as rqt
and ``ros2 topic pub``) e-stops, arms and commands a controller process, and a controller that
starts after the station still gets its current command from the station within 1 s (signed
with a fresh sequence number when there is a key)."""

from __future__ import annotations

import math
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from helpers.ros import (
    SensorFeed,
    SpinningNode,
    SpunExecutor,
    driving_args,
    start_process,
    stop_process,
    wait_for,
)

pytestmark = pytest.mark.dds

NS = "/bbt"
NEUTRAL = 1_500_000
KEY = b"0123456789abcdef-late-joiner-key"


class Bench:
    """The test's side of one car: its sensor data, its status, its virtual PWM folder."""

    def __init__(self, context: Any, tmp: Path) -> None:

        from sats_car_msgs.msg import CarStatus
        from sats_car_ros.pwm import VirtualPwm
        from sats_car_ros.qos import STATUS_QOS

        self.pwm = VirtualPwm(tmp / "pwm")
        self.side = SpinningNode(context, "sats_test_bench")
        self.statuses: list[tuple[float, Any]] = []
        self.side.node.create_subscription(
            CarStatus, f"{NS}/status", lambda m: self.statuses.append((time.monotonic(), m)),
            STATUS_QOS,
        )  # fmt: skip
        self.feed = SensorFeed(self.side.node, [f"{NS}/sensor_data"])

    def controller(self, *extra: str) -> subprocess.Popen[str]:
        return start_process(
            ["sats-controller", "--ros-args", "-r", f"__ns:={NS}", "-p",
             f"pwm_root:={self.pwm.root}", *driving_args(), *extra]
        )  # fmt: skip

    def status(self) -> Any:
        return self.statuses[-1][1] if self.statuses else None

    def moving(self) -> bool:
        left, right = self.pwm.read_duty_ns()
        return left > NEUTRAL + 10_000 and right < NEUTRAL - 10_000

    def neutral(self) -> bool:
        return self.pwm.read_duty_ns() == (NEUTRAL, NEUTRAL)

    def close(self) -> None:
        self.feed.close()
        self.side.close()


class PlainClient:
    """``helpers.plain_publisher`` in its own process, driven line by line."""

    def __init__(self) -> None:
        self.proc = start_process(
            [sys.executable, "-m", "helpers.plain_publisher", NS], stdin=subprocess.PIPE
        )
        assert self.proc.stdout is not None
        assert self.proc.stdout.readline().strip() == "ready"

    def send(self, line: str) -> None:
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        assert self.proc.stdout.readline().strip() == "ok"

    def close(self) -> str:
        """End of input: the client ends by itself (so the test sees that it can)."""
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.proc.stdin.close()
        try:
            self.proc.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        return self.proc.stdout.read()


def test_a_transient_local_reader_refuses_a_volatile_writer(ros_context: Any) -> None:
    """Why the cars read volatile (DESIGN.md): the old reader never matched a plain writer."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    from sats_car_msgs.msg import MasterCommand
    from sats_car_ros.qos import COMMAND_READER_QOS

    node = SpinningNode(ros_context, "sats_test_qos")
    try:
        latched = QoSProfile(
            depth=10,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        node.node.create_subscription(MasterCommand, "/qos_old", lambda _: None, latched)
        node.node.create_subscription(MasterCommand, "/qos_new", lambda _: None, COMMAND_READER_QOS)
        old = node.node.create_publisher(MasterCommand, "/qos_old", 10)
        new = node.node.create_publisher(MasterCommand, "/qos_new", 10)
        assert wait_for(lambda: new.get_subscription_count() == 1, 10.0)
        time.sleep(0.5)
        assert old.get_subscription_count() == 0
    finally:
        node.close()


def test_plain_publisher_estops_arms_and_commands_the_car(ros_context: Any, tmp_path: Path) -> None:
    bench = Bench(ros_context, tmp_path)
    car = bench.controller()
    client = None
    try:
        assert wait_for(lambda: bench.status() is not None, 30.0), "no status"
        client = PlainClient()
        client.send("drive 1.0")
        client.send("beat off")
        time.sleep(0.3)
        client.send("beat on")  # off -> on: armed
        assert wait_for(bench.moving, 5.0), f"not driving: {bench.pwm.read_duty_ns()}"
        # The tick writes the PWM file before it publishes its status, and the file is read
        # at once while the status still crosses DDS: the armed status follows within a tick.
        assert wait_for(lambda: bench.status().armed, 1.0), bench.status()
        t0 = time.monotonic()
        client.send("beat off")  # the e-stop
        assert wait_for(bench.neutral, 1.0) and time.monotonic() - t0 < 0.25
        time.sleep(0.3)
        client.send("beat on")  # re-armed by the same tool
        assert wait_for(bench.moving, 5.0)
        client.send("drive 0.0")
        assert wait_for(lambda: bench.status().command_velocity == 0.0, 5.0)
        client.send("beat none")  # the tool goes quiet: the watchdog stops the car
        assert wait_for(bench.neutral, 2.0)
    finally:
        try:
            if client is not None:
                client.close()
        finally:  # the car's process never outlives the test
            out = stop_process(car)
            bench.close()
    assert "incompatible" not in out.lower(), out[-2000:]


@pytest.mark.parametrize("keyed", [False, True], ids=["unsigned", "signed"])
def test_a_car_that_starts_after_the_station_gets_the_current_command(
    ros_context: Any, tmp_path: Path, keyed: bool
) -> None:
    from rclpy.executors import MultiThreadedExecutor

    from sats_car_msgs.msg import CarStatus
    from sats_car_ros.master_node import MasterNode

    key_args: list[str] = []
    key_file = ""
    if keyed:
        (tmp_path / "key").write_bytes(KEY)
        key_file = str(tmp_path / "key")
        key_args = ["-p", f"command_key_file:={key_file}"]
    bench = Bench(ros_context, tmp_path)
    master = MasterNode(command_key_file=key_file, context=ros_context)
    executor = MultiThreadedExecutor(num_threads=2, context=ros_context)
    executor.add_node(master)
    spun = SpunExecutor(executor)
    first = bench.controller(*key_args)
    late = None
    try:
        assert wait_for(lambda: "bbt" in master.discover(), 30.0)
        command = {"hl_active": True, "ll_active": True, "vel_mode": True, "command_velocity": 1.0}
        result = master.push(command, ["bbt"], "test").result(timeout=30)
        assert result["bbt"]["result"] == "applied", result
        stop_process(first)
        bench.statuses.clear()
        late = bench.controller(*key_args)  # a car that starts after the station's push
        assert wait_for(lambda: bench.status() is not None, 30.0), "the late car never started"
        started = bench.statuses[0][0]
        heard = wait_for(
            lambda: next((t for t, s in bench.statuses if math.isfinite(s.command_age)), None),
            10.0,
        )
        assert heard is not None, "the late car never got a car_command"
        assert heard - started <= 1.0, heard - started
        # It applied it (a rejected one raises the alarm and changes nothing): armed, it
        # drives at the command's speed.
        assert not bench.status().alarms & CarStatus.ALARM_COMMAND_REJECTED
        assert master.confirm_arm(master.request_arm("test"), "test")
        assert wait_for(bench.moving, 10.0), bench.pwm.read_duty_ns()
        assert wait_for(lambda: bench.status().command_velocity == pytest.approx(1.0), 5.0)
    finally:
        if first.returncode is None:  # the test failed before it stopped the first car
            stop_process(first)
        if late is not None:
            stop_process(late)
        spun.close()
        master.destroy_node()
        bench.close()
