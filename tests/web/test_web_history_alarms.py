"""Alarms with the time they were raised, also on a page opened after they were.

A master node and the page in this process (as ``sats-sim run`` hosts them) and a node named
``controller`` in ``/bb5`` standing in for a car: it raises ``camera lost`` at a known wall
time and holds it. The page shows the alarm with that time; reloaded, it still does (from the
station's history, not from what it saw itself); and once the alarm clears, its last episode.

The car's one status before the alarm is a single message (latched, as a car's status is),
the sharpest form of "the history holds every status the page was shown": a history fed by a
reader of its own, created after the master's and volatile, never got that one (nor, in the
clean-clone suite, the first second of a car's statuses under load), and the reloaded page
said "on since before" of an alarm the station had seen raised.
"""

from __future__ import annotations

import math
import re
import threading
import time
from typing import Any

import pytest

pytestmark = pytest.mark.dds


class AlarmingCar:
    """A node named ``controller`` in ``/bb5``: one status without alarms when it starts, then
    (``streaming``) its status at 10 Hz with the camera-lost alarm set at will."""

    def __init__(self, context: Any) -> None:
        import rclpy

        from sats_car_msgs.msg import CarStatus
        from sats_car_ros.qos import STATUS_QOS

        self.node = rclpy.create_node("controller", namespace="/bb5", context=context)
        self._pub = self.node.create_publisher(CarStatus, "status", STATUS_QOS)
        self._bit = CarStatus.ALARM_CAMERA_LOST
        self._msg = CarStatus
        self.alarm = False
        self.streaming = False
        self._publish()
        self.node.create_timer(0.1, self._tick)

    def _tick(self) -> None:
        if self.streaming:
            self._publish()

    def _publish(self) -> None:
        s = self._msg(armed=True, latched=False, stopped=False, speed=1.0, distance=1.2)
        s.alarms = self._bit if self.alarm else 0
        s.header.frame_id = "bb5"
        s.header.stamp = self.node.get_clock().now().to_msg()
        self._pub.publish(s)


def test_alarm_raised_at_survives_a_reload(ros_context: Any) -> None:
    from playwright.sync_api import expect, sync_playwright
    from rclpy.executors import MultiThreadedExecutor
    from station_fleet import CHROMIUM, CHROMIUM_ARGS

    from sats_car_ros.master_node import MasterNode
    from sats_web.server import BackgroundStation

    master = MasterNode(context=ros_context)
    car = AlarmingCar(ros_context)
    alarm = {"since": math.nan}
    executor = MultiThreadedExecutor(num_threads=2, context=ros_context)
    for node in (master, car.node):
        executor.add_node(node)
    threading.Thread(target=executor.spin, daemon=True).start()
    web = BackgroundStation(master)
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            page = browser.new_page()
            errors: list[str] = []
            page.on("pageerror", lambda err: errors.append(str(err)))
            page.goto(f"{web.url}#token={web.token}")
            cell = page.locator("#cars tbody tr[data-car='bb5'] td.c-alarms")
            expect(cell).to_have_text("none", timeout=30_000)  # the one status, seen
            page.wait_for_timeout(1000)  # the alarm's time apart from the status before it
            alarm["since"] = time.time()
            car.alarm = True
            car.streaming = True
            chip = cell.locator(".alarm[data-bit='2']")
            expect(chip).to_contain_text("camera lost", timeout=10_000)
            raised = chip.get_attribute("title")
            assert raised and raised.startswith("raised at ")
            # Raised within a status period of when the car set it (as the page's clock
            # shows seconds, the second before or after too).
            allowed = {
                page.evaluate("(t) => new Date(t * 1000).toLocaleTimeString()", alarm["since"] + d)
                for d in (-1, 0, 1, 2)
            }
            assert raised.removeprefix("raised at ") in allowed, (raised, allowed)

            page.reload()
            chip = page.locator("#cars tbody tr[data-car='bb5'] td.c-alarms .alarm[data-bit='2']")
            page.wait_for_function("() => window.satsStation.state.historyLoaded !== null")
            expect(chip).to_have_attribute("title", re.compile("^raised at "), timeout=10_000)
            reloaded = chip.get_attribute("title") or ""
            # From the station's history: raised at the same time, seen (not "on since before").
            assert reloaded.startswith("raised at "), reloaded
            when = reloaded.removeprefix("raised at ")
            assert when in allowed, (reloaded, allowed)
            expect(chip).to_contain_text("since " + when)

            car.alarm = False
            past = page.locator("#cars tbody tr[data-car='bb5'] td.c-alarms .alarm-past")
            expect(past).to_contain_text(f"last: camera lost {when}–", timeout=10_000)
            browser.close()
        assert errors == [], errors
    finally:
        web.stop()
        executor.shutdown()
        car.node.destroy_node()
        master.destroy_node()


def test_a_status_the_station_refuses_is_in_neither_the_history_nor_the_map(
    ros_context: Any, tmp_path: Any
) -> None:
    """With the fleet's key, an unsigned ``/bb5/status`` (anyone on the domain can send one)
    is refused by the master, and so it is not in what the page's history and map are fed:
    they take each status from the master's reader, after its check."""
    from rclpy.executors import MultiThreadedExecutor

    from helpers.ros import wait_for
    from sats_car_ros.master_node import MasterNode

    key_file = tmp_path / "key"
    key_file.write_bytes(b"0123456789abcdef-station-key")
    master = MasterNode(command_key_file=str(key_file), context=ros_context)
    fed: list[str] = []
    master.add_status_listener(lambda car, wall, fields: fed.append(car))
    car = AlarmingCar(ros_context)
    car.streaming = True
    executor = MultiThreadedExecutor(num_threads=2, context=ros_context)
    for node in (master, car.node):
        executor.add_node(node)
    threading.Thread(target=executor.spin, daemon=True).start()
    try:

        def refused() -> int:
            with master._lock:
                rec = master.fleet.cars.get("bb5")
                return sum(rec.refused.values()) if rec is not None else 0

        assert wait_for(lambda: refused() >= 20, 30.0), "the master never refused bb5's status"
        assert fed == []
        placed = {c["name"]: c for c in master.map_view()["cars"]}
        assert "bb5" not in placed or placed["bb5"]["why"] == "no status yet", placed
    finally:
        executor.shutdown()
        car.node.destroy_node()
        master.destroy_node()
