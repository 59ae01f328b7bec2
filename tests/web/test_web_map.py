"""The track map against the simulator's truth, in headless Chromium, during a real SIL run.

``sats-sim run --cars 3`` (the software in the loop: per car a real sensor hub, camera node
and controller on virtual hardware, the world on simulated time, the station page served from
the same process), at most real time so the page sees the run as an operator would. This
process reads the simulator's truth itself (``/<car>/sim/truth``, over DDS) and compares
every marker the page draws with where the car really was at the marker's own stamp:

* bb1, the leader, steers on GPS: its marker is its fixes (1 m of noise each), smoothed;
* bb2 and bb3 do not use GPS: each is placed on the path behind the car ahead by its range,
  and drawn differently (``src-range``);

each within 0.5 m of the truth, sample after sample while the platoon drives through the
oval's curves. Then the page's truth toggle shows the truth beside (the same numbers as this
process read), and the path error cell names both sources. Screenshots go to
test-artifacts/ (``web-sil-3-cars.png``: the README's picture; ``web-map-sil*.png``).
"""

from __future__ import annotations

import bisect
import json
import math
import os
import re
import signal
import subprocess
import threading
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from station_fleet import ARTIFACTS, CHROMIUM, CHROMIUM_ARGS

from helpers.ros import wait_for

pytestmark = pytest.mark.dds

CARS = ("bb1", "bb2", "bb3")
BOUND_M = 0.5
START_TIMEOUT_S = 600.0  # nine node processes on a shared 2-core machine
OBSERVE_S = 25.0


class Sil:
    """``sats-sim run`` in a process of its own, its output in a log file."""

    def __init__(self, out: Path) -> None:
        self.log = out / "sats-sim.log"
        self._out = self.log.open("w")
        self.proc = subprocess.Popen(
            ["sats-sim", "run", "--cars", str(len(CARS)), "--duration", "150", "--realtime",
             "--port", "0", "--out", str(out)],
            stdout=self._out,
            stderr=subprocess.STDOUT,
            env=dict(os.environ),
        )  # fmt: skip

    @property
    def lines(self) -> list[str]:
        return self.log.read_text(errors="replace").splitlines()

    def page_url(self) -> str | None:
        for line in self.lines:
            m = re.match(r"sats-sim: station page (http://\S+)$", line)
            if m:
                return m.group(1)
        return None

    def armed(self) -> bool:
        return any(line.startswith("sats-sim: armed") for line in self.lines)

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)  # the cars stop, the report is written
            try:
                self.proc.wait(timeout=240)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._out.close()


class Truth:
    """Every car's ``sim/truth`` (10 Hz, simulated time), read by this process."""

    def __init__(self, context: Any) -> None:
        from rclpy.qos import qos_profile_sensor_data

        from helpers.ros import SpinningNode
        from sats_car_msgs.msg import GpsData

        self.samples: dict[str, list[tuple[float, float, float, float]]] = {c: [] for c in CARS}
        self._lock = threading.Lock()
        self.side = SpinningNode(context, "sats_test_map_truth")
        for car in CARS:
            self.side.node.create_subscription(
                GpsData, f"/{car}/sim/truth", self._on(car), qos_profile_sensor_data
            )

    def _on(self, car: str) -> Any:
        def on_truth(msg: Any) -> None:
            t = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
            with self._lock:
                self.samples[car].append((t, msg.gps.x, msg.gps.y, msg.ypr.x))

        return on_truth

    def at(self, car: str, stamp: float) -> tuple[float, float] | None:
        """(lat, lon) of ``car`` at ``stamp``, interpolated between the two samples around it;
        None when it is not inside what was received."""
        with self._lock:
            rows = list(self.samples[car])
        times = [r[0] for r in rows]
        i = bisect.bisect_left(times, stamp)
        if i == 0 or i >= len(rows):
            return None
        (t0, la0, lo0, _), (t1, la1, lo1, _) = rows[i - 1], rows[i]
        if t1 - t0 > 0.25:  # a gap in what arrived: no honest interpolation
            return None
        u = (stamp - t0) / (t1 - t0) if t1 > t0 else 0.0
        return la0 + u * (la1 - la0), lo0 + u * (lo1 - lo0)

    def close(self) -> None:
        self.side.close()


@pytest.fixture(scope="module")
def sil_page(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Sil, Truth, Any, str]]:
    import rclpy
    from playwright.sync_api import sync_playwright
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context)
    truth = Truth(context)
    sil = Sil(tmp_path_factory.mktemp("sil-map"))
    try:
        assert wait_for(lambda: sil.page_url() or sil.proc.poll() is not None, START_TIMEOUT_S), (
            "no station page: " + "\n".join(sil.lines[-30:])
        )
        url = sil.page_url()
        assert url, "sats-sim stopped: " + "\n".join(sil.lines[-30:])
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 1280, "height": 1000})
            errors: list[str] = []
            page.on("pageerror", lambda err: errors.append(str(err)))
            page.set_default_timeout(60_000)
            page.goto(url)
            yield sil, truth, page, url.split("#")[0]
            browser.close()
        assert errors == [], f"the page threw: {errors}"
    finally:
        sil.close()
        truth.close()
        context.try_shutdown()


def markers(page: Any, selector: str = "#map g[data-car]") -> list[dict[str, Any]]:
    return page.evaluate(
        """(sel) => [...document.querySelectorAll(sel)].map((g) => ({
          name: g.dataset.car || g.dataset.truthCar, source: g.dataset.source || 'truth',
          x: g.dataset.x === '' ? null : Number(g.dataset.x),
          y: g.dataset.y === '' ? null : Number(g.dataset.y),
          stamp: g.dataset.stamp === '' ? null : Number(g.dataset.stamp),
          why: g.dataset.why || '',
          shown: g.getAttribute('display') !== 'none' }))""",
        selector,
    )


def test_map_positions_against_the_simulators_truth(sil_page: tuple[Sil, Truth, Any, str]) -> None:
    sil, truth, page, base = sil_page
    with urllib.request.urlopen(base + "api/track", timeout=10) as reply:
        track = json.load(reply)
    assert track is not None and track["closed"], track
    assert track["file"].endswith(".csv") and len(track["points"]) > 500
    frame = track["frame"]

    def local(lat: float, lon: float) -> tuple[float, float]:
        return (lon - frame["lon0"]) * frame["m_lon"], (lat - frame["lat0"]) * frame["m_lat"]

    # Driving: the run armed, every car placed, the leader faster than 1 m/s.
    assert wait_for(sil.armed, START_TIMEOUT_S), "\n".join(sil.lines[-30:])

    def driving() -> bool:
        got = {m["name"]: m for m in markers(page)}
        speed = page.evaluate(
            "() => { const h = window.satsStation.state.history.get('bb1') || [];"
            " return h.length ? h[h.length - 1][1] : 0; }"
        )
        return [got.get(c, {}).get("source") for c in CARS] == [
            "gps",
            "range",
            "range",
        ] and speed > 1.0

    assert wait_for(driving, 120.0, period_s=0.5), markers(page)
    page.wait_for_timeout(3000)  # a full smoothing window at speed

    outline = np.array(track["points"], dtype=float)
    tangents = np.roll(outline, -1, axis=0) - np.roll(outline, 1, axis=0)
    tangents /= np.maximum(np.hypot(tangents[:, 0], tangents[:, 1]), 1e-9)[:, None]

    def along(e: float, n: float, de: float, dn: float) -> float:
        """The error's part along the track (the rest is across it), at the true point."""
        i = int(np.argmin((outline[:, 0] - e) ** 2 + (outline[:, 1] - n) ** 2))
        return float(de * tangents[i, 0] + dn * tangents[i, 1])

    errors: dict[str, list[float]] = {c: [] for c in CARS}
    alongs: dict[str, list[float]] = {c: [] for c in CARS}
    worst: dict[str, tuple[Any, ...]] = {}  # (error, marker, truth, outline index)
    skipped = 0
    deadline = time.monotonic() + OBSERVE_S
    while time.monotonic() < deadline:
        for m in markers(page):
            assert m["shown"] and m["x"] is not None, m
            where = truth.at(m["name"], m["stamp"])
            if where is None:
                skipped += 1
                continue
            e, n = local(*where)
            err = math.hypot(m["x"] - e, m["y"] - n)
            errors[m["name"]].append(err)
            if err > worst.get(m["name"], (0.0,))[0]:
                near = int(np.argmin((outline[:, 0] - e) ** 2 + (outline[:, 1] - n) ** 2))
                worst[m["name"]] = (round(err, 3), m, (round(e, 2), round(n, 2)), near)
            alongs[m["name"]].append(along(e, n, m["x"] - e, m["y"] - n))
        page.wait_for_timeout(400)
    summary = {
        c: (round(max(v), 3), round(float(np.mean(v)), 3), round(float(np.percentile(v, 95)), 3))
        for c, v in errors.items()
        if v
    }
    print("map error vs truth (m), max/mean/p95:", summary)
    print("worst (error, marker, truth, track point):", worst)
    print(
        "of which along the track (m), min/mean/max:",
        {c: (round(min(v), 3), round(float(np.mean(v)), 3), round(max(v), 3))
         for c, v in alongs.items() if v},
    )  # fmt: skip
    for car, errs in errors.items():
        assert len(errs) >= 20, (car, len(errs), skipped)
        assert max(errs) <= BOUND_M, (car, sorted(errs)[-5:], worst[car])
    # Drawn differently: a fix is filled, a range placement is dashed and says so.
    assert page.locator("#map g[data-car='bb2'].src-range").count() == 1
    assert page.locator("#map-cars li[data-car='bb2']").inner_text().startswith("bb2: by range")
    assert "behind bb1" in page.locator("#map-cars li[data-car='bb2']").inner_text()


def test_the_truth_toggle_and_the_path_error_sources(sil_page: tuple[Sil, Truth, Any, str]) -> None:
    sil, truth, page, _ = sil_page
    assert wait_for(sil.armed, START_TIMEOUT_S)
    page.wait_for_selector("#map-truth-label:not([hidden])")
    assert markers(page, "#map g[data-truth-car]") == [] or not any(
        g["shown"] for g in markers(page, "#map g[data-truth-car]")
    )
    page.check("#map-truth")
    page.wait_for_function("() => document.querySelectorAll('#map g[data-truth-car]').length === 3")
    frame = page.evaluate("fetch('/api/track').then((r) => r.json()).then((t) => t.frame)")
    ghosts = markers(page, "#map g[data-truth-car]")
    checked = 0
    for g in ghosts:
        assert g["shown"]
        where = truth.at(g["name"], g["stamp"])
        if where is None:
            continue
        e = (where[1] - frame["lon0"]) * frame["m_lon"]
        n = (where[0] - frame["lat0"]) * frame["m_lat"]
        assert math.hypot(g["x"] - e, g["y"] - n) < 0.05, (g, e, n)
        checked += 1
    assert checked >= 1
    # The leader's path error: the car's own estimate, and the truth beside it.
    cell = page.locator("#cars tr[data-car='bb1'] td.c-path_error")
    assert re.fullmatch(r"\d+\.\d\d", cell.locator(".pe-car").inner_text())
    assert re.fullmatch(r"truth \d+\.\d\d", cell.locator(".pe-truth").inner_text())
    assert cell.locator(".pe-car").get_attribute("data-source") == "car"
    assert cell.locator(".pe-car").inner_text() != "—"
    # The followers follow the car ahead: no path error of their own, and the page says so.
    assert page.locator("#cars tr[data-car='bb2'] td.c-path_error .pe-car").inner_text() == "—"
    assert "truth" in page.locator("#map-cars li[data-car='bb2']").inner_text()
    # The run's verdict badge (sats-sim judges the run).
    page.wait_for_selector("#verdict:not([hidden])")
    ARTIFACTS.mkdir(exist_ok=True)
    page.evaluate("window.scrollTo(0, 0)")
    page.screenshot(path=str(ARTIFACTS / "web-sil-3-cars.png"))  # the README's picture
    page.screenshot(path=str(ARTIFACTS / "web-map-sil.png"), full_page=True)
    page.locator("#map-section").screenshot(path=str(ARTIFACTS / "web-map-sil-map.png"))
    page.click("#map-whole")
    page.locator("#map-section").screenshot(path=str(ARTIFACTS / "web-map-sil-track.png"))
    page.click("#map-follow")
