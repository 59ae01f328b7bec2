"""``sats-launch car bb1`` on virtual hardware: the real nodes, real DDS, a real station.

One process (the default) hosts all three nodes and publishes every topic of the car; armed by
the station's master node it drives the virtual PWM; SIGTERM leaves neutral PWM. The same with
``--processes`` (three node processes), stopped by the end of its standard input as
``fleet`` stops a car over SSH.
"""

from __future__ import annotations

import subprocess
from pathlib import Path
from typing import Any

import pytest
from launch_car_helpers import NEUTRAL, LaunchedCar, children_of
from launch_station import TestStation

from helpers.ros import SpinningNode, wait_for

pytestmark = pytest.mark.dds

# Relaxed from the car's 0.1 s and 10 ticks: three nodes and the test's own on two loaded
# cores must not be what stops the car. master_timeout keeps the car's 0.5 s.
RELAXED = ("--ros-args", "-p", "sensor_timeout:=1.0", "-p", "max_missed_ticks:=50")


def get_params(node: Any, fqn: str, names: list[str]) -> list[Any]:
    from rclpy.parameter import parameter_value_to_python
    from rclpy.parameter_client import AsyncParameterClient

    client = AsyncParameterClient(node, fqn)
    assert client.wait_for_services(timeout_sec=20.0), f"{fqn}: no parameter service"
    future = client.get_parameters(names)
    assert wait_for(future.done, 20.0), f"{fqn}: get_parameters timed out"
    return [parameter_value_to_python(v) for v in future.result().values]


def count_topics(side: SpinningNode, car: str) -> dict[str, list[Any]]:
    from rclpy.qos import qos_profile_sensor_data

    from sats_car_msgs.msg import BlockInfo, CarStatus, ControllerCommand, SensorData
    from sats_car_ros.qos import OUTPUT_QOS, STATUS_QOS

    got: dict[str, list[Any]] = {}
    for topic, kind, qos in (
        ("sensor_data", SensorData, qos_profile_sensor_data),
        ("camera/blocks", BlockInfo, qos_profile_sensor_data),
        ("controller_command", ControllerCommand, OUTPUT_QOS),
        ("status", CarStatus, STATUS_QOS),
    ):
        got[topic] = []
        side.node.create_subscription(
            kind, f"/{car}/{topic}", lambda m, t=topic: got[t].append(m), qos
        )
    return got


def test_car_in_one_process_publishes_drives_and_stops_neutral(
    ros_context: Any, tmp_path: Path
) -> None:
    car = LaunchedCar(
        tmp_path / "bb1", "bb1", ["--role", "follower", "--gps-mode", "off", *RELAXED]
    )
    side = SpinningNode(ros_context, "sats_test_launch_side")
    station: TestStation | None = None
    try:
        car.wait_running()
        assert car.saw("bb1: running sensor_hub, camera, controller in one process")
        assert children_of(car.proc.pid) == []  # one process: no node process was started
        got = count_topics(side, "bb1")
        assert wait_for(lambda: all(len(v) >= 5 for v in got.values()), 30.0), {
            k: len(v) for k, v in got.items()
        }
        names = {n for n, ns in side.node.get_node_names_and_namespaces() if ns == "/bb1"}
        assert names == {"sensor_hub", "camera", "controller"}
        # The virtual Tiva C's scripted follower: a 0.5 +- 0.2 m gap ahead, over the real pty.
        gaps = [m.front.distance for m in got["sensor_data"][-5:]]
        assert all(0.29 < g < 0.71 for g in gaps), gaps
        # The virtual Pixy shows a plate: the camera node finds it and ranges it.
        assert any(m.target_found for m in got["camera/blocks"][-5:])
        # The fleet's choices reached the nodes (over the file and the defaults).
        assert get_params(side.node, "/bb1/sensor_hub", ["gps_mode"]) == ["off"]
        assert get_params(side.node, "/bb1/controller", ["gps_mode", "pwm_root"]) == [
            False,
            str(car.pwm_root),
        ]
        assert car.neutral()

        station = TestStation(ros_context)
        assert station.wait_for_cars(["bb1"], 30.0), station.statuses()
        armed = station.arm(["bb1"])
        assert armed["ok"], armed
        assert wait_for(car.driving, 10.0), car.duty()

        code = car.stop()
        assert code == 0, car.output
        assert car.duty() == NEUTRAL  # SIGTERM leaves the ESCs at neutral
        assert car.saw("bb1: stopped, PWM neutral")
    finally:
        car.stop()
        if station is not None:
            station.close()
        side.close()


def test_car_as_three_processes_stops_on_end_of_input(ros_context: Any, tmp_path: Path) -> None:
    car = LaunchedCar(
        tmp_path / "bb2",
        "bb2",
        ["--processes", "--stop-on-eof", "--role", "leader", "--gps-mode", "on", *RELAXED],
        stdin=subprocess.PIPE,
    )
    side = SpinningNode(ros_context, "sats_test_launch_side2")
    station: TestStation | None = None
    try:
        assert wait_for(lambda: car.saw("started bb2/controller"), 60.0), car.output
        kids = wait_for(lambda: len(children_of(car.proc.pid)) == 3, 30.0)
        assert kids, children_of(car.proc.pid)
        got = count_topics(side, "bb2")
        assert wait_for(lambda: all(len(v) >= 5 for v in got.values()), 60.0), {
            k: len(v) for k, v in got.items()
        }
        # A leader: GPS frames accepted by the hub, the controller on the GPS path.
        assert get_params(side.node, "/bb2/sensor_hub", ["gps_mode"]) == ["on"]
        assert get_params(side.node, "/bb2/controller", ["gps_mode"]) == [True]

        station = TestStation(ros_context)
        assert station.wait_for_cars(["bb2"], 30.0), station.statuses()
        armed = station.arm(["bb2"])
        assert armed["ok"], armed
        assert wait_for(car.driving, 10.0), car.duty()

        assert car.proc.stdin is not None
        car.proc.stdin.close()  # what a closed SSH session does
        assert car.proc.wait(timeout=30) == 0, car.output
        assert car.duty() == NEUTRAL
        # The controller stopped first, then the readers.
        order = [line for line in car.lines if line.startswith("sats-launch: stopping ")]
        assert order[0] == "sats-launch: stopping bb2/controller", order
        assert wait_for(lambda: children_of(car.proc.pid) == [], 5.0)
    finally:
        car.stop()
        if station is not None:
            station.close()
        side.close()
