"""``CarClient`` over real DDS against a real ``sats-controller`` process on virtual PWM: a
keyed car driven by the client's signed commands (and deaf to unsigned ones), parameters read
and set through the car's services, statuses waited for, and a parameter call that times out
cleanly when the car is not there or does not answer."""

from __future__ import annotations

import subprocess
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from helpers import ros

pytestmark = pytest.mark.dds

KEY = b"0123456789abcdef-car-client-test"
NEUTRAL = 1_500_000
READY_S = 30.0


class Car:
    """One controller process with its virtual PWM, fed sensor data by the test."""

    def __init__(self, context: Any, tmp: Path, name: str, *extra: str) -> None:
        from sats_car_ros.pwm import VirtualPwm

        self.name = name
        self.pwm = VirtualPwm(tmp / "pwm")
        self.side = ros.SpinningNode(context, "sats_test_client")
        self.feed = ros.SensorFeed(self.side.node, [f"/{name}/sensor_data"])
        self.proc: subprocess.Popen[str] = ros.start_process(
            ["sats-controller", "--ros-args", "-r", f"__ns:=/{name}", "-p",
             f"pwm_root:={self.pwm.root}", *ros.driving_args(), *extra]
        )  # fmt: skip

    def moving(self) -> bool:
        left, right = self.pwm.read_duty_ns()
        return left > NEUTRAL + 10_000 and right < NEUTRAL - 10_000

    def close(self) -> str:
        self.feed.close()
        out = ros.stop_process(self.proc)
        self.side.close()
        return out


def ready(status: Any) -> bool:
    """Receiving sensor data and hearing /master: arming it now does not latch it at once."""
    return bool(status.sensor_age < 0.2 and status.master_age < 0.3)


@pytest.fixture
def keyed(ros_context: Any, tmp_path: Path) -> Iterator[tuple[Car, Any]]:
    """A keyed car and a keyed station (the one that may arm it), spun in a thread."""
    from rclpy.executors import MultiThreadedExecutor

    from sats_car_ros.master_node import MasterNode

    (tmp_path / "key").write_bytes(KEY)
    key_file = str(tmp_path / "key")
    car = Car(ros_context, tmp_path, "bbk", "-p", f"command_key_file:={key_file}")
    master = MasterNode(command_key_file=key_file, context=ros_context)
    executor = MultiThreadedExecutor(num_threads=2, context=ros_context)
    executor.add_node(master)
    spun = ros.SpunExecutor(executor)
    try:
        yield car, master
    finally:
        spun.close()
        master.destroy_node()
        out = car.close()
        assert "Traceback" not in out, out[-3000:]


def test_a_keyed_car_is_driven_by_signed_commands_only(keyed: tuple[Car, Any]) -> None:
    from sats_car_msgs.msg import CarStatus
    from sats_car_ros.car_client import CarClient, Signers

    car, master = keyed
    signers = Signers.session(KEY)
    client = CarClient(
        car.side.node, car.name, command_signer=signers.command, push_signer=signers.push,
        status_key=KEY,
    )  # fmt: skip
    unsigned = CarClient(car.side.node, car.name, watch=False)
    assert client.wait_for_status(ready, READY_S) is not None, (
        f"no ready status (refused {client.refused_statuses}: {client.last_refusal})"
    )
    assert client.refused_statuses == 0  # the car signs with the same key
    assert client.wait_for_car_reader(10.0)
    client.send({"hl_active": True, "ll_active": True, "vel_mode": True, "command_velocity": 1.0})
    taken = client.wait_for_status(lambda s: s.command_age < 1.0, 10.0)  # inf: none taken
    assert taken is not None and not taken.alarms & CarStatus.ALARM_COMMAND_REJECTED
    assert master.confirm_arm(master.request_arm("test"), "test")
    driving = client.wait_for_status(
        lambda s: s.armed and s.command_velocity == pytest.approx(1.0), 10.0
    )
    assert driving is not None, client.latest_status
    assert ros.wait_for(car.moving, 10.0), car.pwm.read_duty_ns()

    # An unsigned command (what the old sats-characterize sent) is refused and counted.
    assert unsigned.wait_for_car_reader(10.0)
    unsigned.send({"hl_active": True, "ll_active": True, "vel_mode": True, "command_velocity": 0.3})
    refused = client.wait_for_status(lambda s: s.alarms & CarStatus.ALARM_COMMAND_REJECTED, 10.0)
    assert refused is not None, "the unsigned command was not refused"
    assert refused.command_velocity == pytest.approx(1.0)

    # Parameters: a keyed car takes a signed push only.
    bare = CarClient(car.side.node, car.name, watch=False)
    result = bare.set_parameters({"kp": 1.4}, 10.0)
    assert result.result == "rejected" and result.reason, result
    before = client.get_parameters(["kp"], 10.0).values["kp"]
    assert before != pytest.approx(1.4)  # the unsigned push changed nothing
    assert client.set_parameters({"kp": 1.4}, 10.0).result == "applied"
    assert client.get_parameters(["kp"], 10.0).values == {"kp": pytest.approx(1.4)}
    for c in (client, unsigned, bare):
        c.close()


def test_a_status_signed_under_another_key_is_refused_and_counted(
    keyed: tuple[Car, Any],
) -> None:
    from sats_car_ros.car_client import CarClient

    car, _ = keyed
    right = CarClient(car.side.node, car.name, status_key=KEY)
    wrong = CarClient(car.side.node, car.name, status_key=b"not-the-fleet-key-at-all")
    assert right.wait_for_status(lambda s: True, READY_S) is not None
    assert wrong.wait_for_status(lambda s: True, 1.0) is None
    assert wrong.latest_status is None
    assert wrong.refused_statuses > 0 and wrong.last_refusal == "bad_mac"
    right.close()
    wrong.close()


def test_parameters_are_read_and_set_with_the_cars_answer(ros_context: Any, tmp_path: Path) -> None:
    from sats_car_ros.car_client import CarClient

    car = Car(ros_context, tmp_path, "bbp")
    try:
        client = CarClient(car.side.node, car.name)
        assert client.wait_for_status(lambda s: True, READY_S) is not None, "no status"
        read = client.get_parameters(["kd", "no_such_parameter"], 10.0)
        assert read.result == "rejected" and "does not declare" in read.reason, read
        read = client.get_parameters(["kd", "simulated"], 10.0)
        assert read.result == "read" and isinstance(read.values["kd"], float), read
        assert read.values["simulated"] is False
        assert client.set_parameters({"kd": 1.5, "h": 0.8}, 10.0).result == "applied"
        assert client.get_parameters(["kd", "h"], 10.0).values == {"kd": 1.5, "h": 0.8}
        # Out of its range: the car's own reason, and nothing of the set applied.
        bad = client.set_parameters({"kd": 1.0, "kp": 50.0}, 10.0)
        assert bad.result == "rejected" and bad.reason, bad
        assert client.get_parameters(["kd"], 10.0).values == {"kd": 1.5}
        client.close()
    finally:
        out = car.close()
    assert "Traceback" not in out, out[-3000:]


def test_a_parameter_call_to_a_car_that_is_not_there_times_out_cleanly(
    ros_context: Any,
) -> None:
    """With its own executor (as sats-characterize): nothing answers, each call ends by its
    timeout with a reason, and a status wait ends with None."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from sats_car_ros.car_client import CarClient

    node = rclpy.create_node("sats_test_nobody", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    try:
        client = CarClient(node, "bbnobody", executor=executor)
        t0 = time.monotonic()
        result = client.set_parameters({"kp": 1.0}, 1.0)
        took = time.monotonic() - t0
        assert result.as_dict() == {"result": "unreachable", "reason": "no parameter service"}
        assert 0.9 <= took < 5.0, took
        assert client.get_parameters(["kp"], 0.5).result == "unreachable"
        assert client.wait_for_status(lambda s: True, 0.5) is None
        assert not client.wait_for_car_reader(0.3)
        client.close()
    finally:
        executor.shutdown()
        node.destroy_node()


def test_a_car_whose_services_never_answer_times_out(ros_context: Any) -> None:
    """A controller whose node is never spun: its parameter services are found, and never
    answer; the call ends at its timeout and the future is given up."""
    import rclpy

    from sats_car_ros.car_client import CarClient

    mute = rclpy.create_node("controller", namespace="/bbmute", context=ros_context)
    side = ros.SpinningNode(ros_context, "sats_test_asker")
    try:
        client = CarClient(side.node, "bbmute", watch=False)
        assert client.wait_for_parameter_services(30.0), "the mute node's services not found"
        t0 = time.monotonic()
        result = client.set_parameters({"kp": 1.0}, 1.0)
        took = time.monotonic() - t0
        assert result.as_dict() == {
            "result": "unreachable",
            "reason": "parameter service timed out",
        }
        assert 0.9 <= took < 5.0, took
        client.close()
    finally:
        side.close()
        mute.destroy_node()
