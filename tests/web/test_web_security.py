"""The station's security state on the page (issue #18): secure by default, a permanent red
banner with ``--insecure``, and what the station refused to show as a car, in real Chromium
against a real ``sats-station``.

Probes covered: 5's last finding (without a key any process on the domain commands the cars,
and the page did not say so) and 3's fake car (a node named ``controller`` in ``/evil_car``
listed as a car): the banner names it instead.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import pytest
from security.sec_testkit import Station

from helpers.ros import wait_for


def _banner(page: Any) -> Any:
    return page.locator("#security-banner")


@pytest.mark.dds
def test_insecure_station_shows_a_permanent_red_banner(page: Any, tmp_path: Path) -> None:
    station = Station(["--insecure"], tmp_path)
    try:
        page.goto(station.url)
        banner = _banner(page)
        banner.wait_for(state="visible", timeout=20_000)
        assert "INSECURE" in banner.inner_text()
        assert banner.get_attribute("data-insecure") == "true"
        color = banner.evaluate("el => getComputedStyle(el).backgroundColor")
        assert color == "rgb(176, 0, 32)", color
        time.sleep(2.5)  # permanent: still there after the next polls
        assert banner.is_visible() and "INSECURE" in banner.inner_text()
        assert wait_for(lambda: "INSECURE (--insecure)" in station.text(), 10.0), station.text()
    finally:
        station.stop()


@pytest.mark.dds
def test_a_station_is_keyed_by_default_and_names_what_is_no_car(
    page: Any, tmp_path: Path, ros_context: Any
) -> None:
    """No key configured: the station makes one (in $XDG_CONFIG_HOME/sats, mode 0600) and says
    where; no insecure banner. A node named ``controller`` in ``/evil_car`` without a signed
    status is not listed among the cars; the banner names it."""
    import rclpy

    from sats_car_msgs.msg import CarStatus
    from sats_car_ros.qos import STATUS_QOS

    station = Station([], tmp_path)
    evil = rclpy.create_node("controller", namespace="/evil_car", context=ros_context)
    pub = evil.create_publisher(CarStatus, "/evil_car/status", STATUS_QOS)
    try:
        key = Path(os.environ["XDG_CONFIG_HOME"]) / "sats" / "command.key"
        assert wait_for(lambda: "command key: " in station.text(), 10.0), station.text()
        assert f"command key: {key} (made now" in station.text()
        assert key.stat().st_mode & 0o777 == 0o600 and len(key.read_bytes().strip()) == 64
        assert key.read_text().strip() not in station.text()  # the key itself is never printed
        page.goto(station.url)
        banner = _banner(page)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and "evil_car" not in (banner.inner_text() or ""):
            pub.publish(CarStatus(armed=True, speed=3.0))
            time.sleep(0.2)
        text = banner.inner_text()
        assert "not a car of this fleet: evil_car" in text, text
        assert "INSECURE" not in text and banner.get_attribute("data-insecure") == "false"
        assert page.locator("#cars").inner_text().count("evil_car") == 0
    finally:
        evil.destroy_node()
        station.stop()
