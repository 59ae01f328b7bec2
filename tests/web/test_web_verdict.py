"""The run's verdict and the controlled-stop reasons on the station page, in headless Chromium.

A master node and the page in this process (as ``sats-sim run`` hosts them), a node named
``controller`` standing in for a car whose follower braked to a blind stop. The verdict is
what a judged run puts in the master's snapshot (``MasterNode.run_verdict``); the page shows
it in one badge (``static/verdict.js``), hidden when nobody judges a run.
"""

from __future__ import annotations

import math
import threading
import urllib.request
from pathlib import Path
from typing import Any

import pytest

pytestmark = pytest.mark.dds


def test_page_shows_the_verdict_and_the_blind_stop(ros_context: Any, tmp_path: Path) -> None:
    import json

    import rclpy
    from playwright.sync_api import expect, sync_playwright
    from rclpy.executors import MultiThreadedExecutor
    from station_fleet import CHROMIUM, CHROMIUM_ARGS

    from sats_car_msgs.msg import CarStatus
    from sats_car_ros.master_node import MasterNode
    from sats_car_ros.qos import STATUS_QOS
    from sats_web.server import BackgroundStation

    master = MasterNode(context=ros_context)
    car = rclpy.create_node("controller", namespace="/bb2", context=ros_context)
    pub = car.create_publisher(CarStatus, "status", STATUS_QOS)

    def publish() -> None:
        s = CarStatus(armed=False, latched=True, stopped=False, speed=0.8, distance=math.nan)
        s.stop_reason = CarStatus.REASON_BLIND_STOP
        s.stop_detail = "blind stop: range lost"
        s.header.frame_id = "bb2"
        pub.publish(s)

    car.create_timer(0.1, publish)
    executor = MultiThreadedExecutor(num_threads=2, context=ros_context)
    executor.add_node(master)
    executor.add_node(car)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    web = BackgroundStation(master)
    try:
        with urllib.request.urlopen(f"{web.url}api/status") as reply:
            assert json.load(reply)["verdict"] is None
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            page = browser.new_page()
            errors: list[str] = []
            page.on("pageerror", lambda err: errors.append(str(err)))
            page.goto(f"{web.url}#token={web.token}")
            why = page.locator("#cars tbody tr[data-car='bb2'] td.c-why")
            expect(why).to_have_text("blind stop: range lost", timeout=30_000)
            expect(page.locator("#cars tbody tr[data-car='bb2'] td.c-state")).to_have_text(
                "STOPPED"
            )
            badge = page.locator("#verdict")
            expect(badge).to_be_hidden()

            master.run_verdict = {"ok": True, "problems": [], "real_time_factor": 0.62}
            expect(badge).to_have_text("run: ok · 0.62× real time", timeout=10_000)
            expect(badge).to_have_class("badge ok")

            problems = ["bb2 stopped at 51.0 s (blind stop: range lost)", "1 collision(s)"]
            master.run_verdict = {"ok": False, "problems": problems, "real_time_factor": 0.5}
            expect(badge).to_have_text("run: NOT OK (2) · 0.50× real time", timeout=10_000)
            expect(badge).to_have_class("badge bad")
            assert badge.get_attribute("title") == "\n".join(problems)
            page.screenshot(path=str(tmp_path / "verdict.png"))
            browser.close()
        assert errors == [], errors
    finally:
        web.stop()
        executor.shutdown()
        car.destroy_node()
        master.destroy_node()
