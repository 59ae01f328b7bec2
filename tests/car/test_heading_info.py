"""``heading_info`` on the GPS leader, as the original published it (geometry_msgs/Point32:
distance to the goal, the goal's bearing and theta in degrees by ``*180/3.14``)."""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from helpers.ros import SpinningNode, start_process, stop_process, wait_for


def test_values_are_the_originals() -> None:
    from sats_car_ros.controller_node import heading_info

    x, y, z = heading_info(8.0, 10.0, 80.0)
    assert x == 8.0
    assert y == pytest.approx(90.0 * math.pi / 3.14)  # 90 deg true, 90.05 in the original's
    assert z == pytest.approx(10.0 * math.pi / 3.14)
    _, y, z = heading_info(5.0, -20.0, 350.0)  # bearing 330 deg: -30 after wrapTo180
    assert y == pytest.approx(-30.0 * math.pi / 3.14) and z < 0


@pytest.mark.dds
def test_the_gps_leader_publishes_heading_info(ros_context: Any, tmp_path: Path) -> None:
    from geometry_msgs.msg import Point32
    from rclpy.qos import qos_profile_sensor_data

    from sats_car_msgs.msg import CarCommand, GpsData, SensorData
    from sats_car_ros.pwm import VirtualPwm
    from sats_car_ros.track import load_track, recorded_track_file

    path = load_track("recorded")
    i = 300
    heading = math.degrees(
        math.atan2(
            (path.lon[i + 1] - path.lon[i]) * path.m_lon,
            (path.lat[i + 1] - path.lat[i]) * path.m_lat,
        )
    )
    goal = path.goal(float(path.lat[i]), float(path.lon[i]), heading, lookahead_m=8.0)
    VirtualPwm(tmp_path / "pwm")
    proc = start_process(
        ["sats-controller", "--ros-args", "-r", "__ns:=/bbg", "-p", f"pwm_root:={tmp_path / 'pwm'}",
         "-p", "gps_mode:=true", "-p", f"path_file:={recorded_track_file()}",
         "-p", "lookahead:=8.0"]
    )  # fmt: skip
    side = SpinningNode(ros_context, "sats_test_heading")
    got: list[Any] = []
    side.node.create_subscription(Point32, "/bbg/heading_info", got.append, 10)
    gps = side.node.create_publisher(GpsData, "/bbg/gps", qos_profile_sensor_data)
    sensor = side.node.create_publisher(SensorData, "/bbg/sensor_data", qos_profile_sensor_data)
    command = side.node.create_publisher(CarCommand, "/bbg/car_command", 10)
    stop = threading.Event()

    def feed() -> None:
        while not stop.wait(0.02):
            sensor.publish(SensorData())
            g = GpsData()
            g.gps.x, g.gps.y, g.ypr.x = float(path.lat[i]), float(path.lon[i]), heading
            gps.publish(g)

    feeder = threading.Thread(target=feed, daemon=True)
    feeder.start()
    try:
        assert wait_for(lambda: command.get_subscription_count() > 0, 30.0)
        cmd = CarCommand()
        cmd.hl_active = cmd.ll_active = cmd.vel_mode = True
        cmd.command_velocity = 1.0
        command.publish(cmd)
        assert wait_for(lambda: len(got) >= 5, 10.0), "no heading_info"
        t0, n0 = time.monotonic(), len(got)
        time.sleep(1.0)
        rate = (len(got) - n0) / (time.monotonic() - t0)
        msg = got[-1]
        assert msg.x == pytest.approx(goal.distance_m, abs=0.01)
        assert msg.z == pytest.approx(math.degrees(goal.theta_rad) * math.pi / 3.14, abs=0.01)
        assert 5.0 < rate < 15.0  # every high-level step: 10 Hz
    finally:
        stop.set()
        feeder.join(timeout=1.0)
        side.close()
        stop_process(proc)
