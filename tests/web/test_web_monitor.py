"""The station's string-stability monitor (sats_car_ros.station.StringMonitor): its verdicts
on synthetic platoons, and live on the station page in a real headless Chromium.

The page test runs a real ``sats-station`` (master node and web server); the three "cars" are
nodes named ``controller`` in this test process (so the station discovers them as cars) that
publish ``CarStatus`` at 10 Hz: a leader oscillating, bb2 amplifying it twice, bb3 attenuating,
and bb2 raising two alarm bits. The station's monitor window is 4 s (``-p monitor_window``)."""

from __future__ import annotations

import math
import re
import time
from pathlib import Path

import numpy as np
import pytest

from sats_car_ros.metrics import velocity_spread
from sats_car_ros.station import MonitorParams, StringMonitor

CARS = ("bb1", "bb2", "bb3")


def _feed(monitor: StringMonitor, amplitudes: tuple[float, ...], t_end: float,
          gaps: tuple[float, ...] | None = None, mean: float = 2.0) -> None:  # fmt: skip
    for k in range(round(t_end * 10) + 1):
        t = k * 0.1
        for i, (car, a) in enumerate(zip(CARS, amplitudes, strict=True)):
            v = mean + a * math.sin(2 * math.pi * t / 8.0 - 0.5 * i)
            d = math.nan if i == 0 else (gaps[i - 1] if gaps else 1.5)
            monitor.add(car, t, v, d)


def test_attenuating_platoon_is_stable_and_utilisation_is_one_at_the_designed_gap() -> None:
    m = StringMonitor()
    designed = 0.5 + 0.5 * 2.0  # d0 + h v at the mean speed
    _feed(m, (0.3, 0.25, 0.2), 30.0, gaps=(designed, designed))
    v = m.evaluate(30.0, CARS)
    assert v.state == "stable" and not v.alarm and v.judged_from == "bb1"
    assert v.gains == pytest.approx((0.83, 0.8), abs=0.05)
    assert v.utilisation == pytest.approx(1.0, abs=0.02)
    assert v.spacing_error_peak_m[0] == pytest.approx(0.5 * 0.25, abs=0.02)  # h * speed swing


def test_amplifying_car_raises_the_alarm_after_the_hold_and_is_named() -> None:
    m = StringMonitor(MonitorParams(hold_s=3.0))
    _feed(m, (0.3, 0.6, 0.5), 42.0)
    first = m.evaluate(38.0, CARS)
    assert first.state == "unstable" and not first.alarm and first.suspect == "bb2"
    later = m.evaluate(41.5, CARS)
    assert later.alarm and later.suspect == "bb2" and later.gains[0] == pytest.approx(2.0, 0.1)
    assert later.amplification == pytest.approx(5 / 3, rel=0.1)
    assert m.alarm_count == 1
    grid = np.linspace(25.5, 41.5, 160)
    speeds = [2.0 + a * np.sin(2 * np.pi * grid / 8.0 - 0.5 * i)
              for i, a in enumerate((0.3, 0.6, 0.5))]  # fmt: skip
    assert later.velocity_spread_mps == pytest.approx(velocity_spread(speeds), rel=0.05)


def test_idle_and_quiet() -> None:
    m = StringMonitor()
    assert m.evaluate(0.0, CARS).state == "idle"
    _feed(m, (0.0, 0.0, 0.0), 30.0, mean=0.0)
    assert m.evaluate(30.0, CARS).detail == "the platoon is not driving"
    q = StringMonitor()
    _feed(q, (0.02, 0.03, 0.04), 30.0)  # growth, but below the disturbance floor
    assert q.evaluate(30.0, CARS).state == "quiet"
    silent = StringMonitor()
    _feed(silent, (0.3, 0.2, 0.1), 30.0)
    assert silent.evaluate(35.0, CARS).state == "idle"  # nobody heard for 5 s


# The page ------------------------------------------------------------------------------------

TOKEN = "test-token-monitor-8d2-Hq4Zt7Wk1Vb"


@pytest.mark.dds
def test_page_shows_the_alarm_bits_and_the_monitors_verdict(
    ros_context: object, tmp_path: Path
) -> None:
    import rclpy
    from playwright.sync_api import expect, sync_playwright
    from rclpy.executors import SingleThreadedExecutor
    from station_fleet import CHROMIUM, CHROMIUM_ARGS

    from helpers.ros import start_process, stop_process, wait_for
    from sats_car_msgs.msg import CarStatus
    from sats_car_ros.qos import STATUS_QOS

    station = start_process(
        # --insecure: the "cars" here are this process's status publishers, without a key.
        ["sats-station", "--port", "0", "--token", TOKEN, "--insecure", "--ros-args",
         "-p", "monitor_window:=4.0", "-p", "monitor_hold:=1.0"]
    )  # fmt: skip
    nodes = [rclpy.create_node("controller", namespace=f"/{c}", context=ros_context) for c in CARS]
    executor = SingleThreadedExecutor(context=ros_context)
    pubs = []
    for node in nodes:
        executor.add_node(node)
        pubs.append(node.create_publisher(CarStatus, "status", STATUS_QOS))
    t0 = time.monotonic()

    def publish() -> None:
        t = time.monotonic() - t0
        for i, pub in enumerate(pubs):
            speed = 2.0 + (0.3, 0.6, 0.5)[i] * math.sin(2 * math.pi * t / 2.0)
            s = CarStatus(armed=True, speed=speed, distance=math.nan if i == 0 else 1.5)
            s.header.frame_id = CARS[i]
            if i == 1:
                s.alarms = CarStatus.ALARM_LIDAR_CAMERA_MISMATCH | CarStatus.ALARM_CAMERA_LOST
            pub.publish(s)

    nodes[0].create_timer(0.1, publish)
    url = ""
    try:

        def first_url() -> str:
            line = station.stdout.readline() if station.stdout else ""
            m = re.match(r"^sats-station: (http://\S+)$", line.strip())
            return m.group(1) if m else ""

        url = wait_for(first_url, 60.0, period_s=0.0) or ""
        assert url, "sats-station printed no URL"
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            page = browser.new_page()
            errors: list[str] = []
            page.on("pageerror", lambda err: errors.append(str(err)))
            page.goto(url)
            deadline = time.monotonic() + 60.0
            while time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.05)
                if page.locator("#monitor-state").inner_text() == "ALARM: string unstable":
                    break
                page.wait_for_timeout(50)
            expect(page.locator("#monitor-state")).to_have_text("ALARM: string unstable")
            expect(page.locator("#monitor tbody tr.suspect td").first).to_have_text("bb2")
            expect(page.locator("#monitor-detail")).to_contain_text("bb2 amplifies")
            alarms = page.locator("#cars tbody tr[data-car='bb2'] td.c-alarms").inner_text()
            assert "lidar camera mismatch" in alarms and "camera lost" in alarms
            assert page.locator("#cars tbody tr[data-car='bb1'] td.c-alarms").inner_text() == "none"
            page.screenshot(path=str(tmp_path / "monitor.png"))
            browser.close()
            assert errors == [], errors
    finally:
        executor.shutdown()
        for node in nodes:
            node.destroy_node()
        stop_process(station)
