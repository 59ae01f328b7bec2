"""History after a reload: the station's last minutes in the plots at once, paused, exported.

Four real controllers and a real ``sats-station`` (the shared ``Fleet``, whose sensor feed
makes every car's speed and distance wave). The station keeps every car's status
(``sats_web/history.py``); a page reloaded mid-run must show the whole of it at once, the
same numbers the station holds, without waiting for the live stream; pausing freezes the
plots while the status keeps coming; the CSV and PNG exports hold what the page shows.
Screenshot: test-artifacts/web-history.png.
"""

from __future__ import annotations

import csv
import io
import urllib.request
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from station_fleet import ARTIFACTS, CARS, TOKEN, Fleet, open_station

from helpers.ros import wait_for
from sats_web.history import FIELDS, decode

pytestmark = pytest.mark.dds

SPAN_S = 25.0  # what the station must hold before the reload


def station_history(fleet: Fleet) -> dict[str, Any]:
    with urllib.request.urlopen(fleet.url + "api/history", timeout=10) as reply:
        assert reply.headers["Content-Type"].startswith("application/octet-stream")
        return {c["name"]: c for c in decode(reply.read())["cars"]}


def test_a_reloaded_page_shows_the_history_at_once(fleet: Fleet, page: Any, tmp_path: Path) -> None:
    def spans() -> bool:
        got = station_history(fleet)
        return all(c in got and got[c]["count"] and got[c]["t"][-1] - got[c]["t"][0] >= SPAN_S
                   for c in CARS)  # fmt: skip

    assert wait_for(spans, 90.0, period_s=1.0), {
        c: v["count"] for c, v in station_history(fleet).items()
    }
    open_station(page, fleet, TOKEN)
    page.reload()
    loaded_at = page.evaluate("performance.now()")
    page.wait_for_function("() => window.satsStation.state.historyLoaded !== null")
    page.wait_for_selector(f"#plots canvas[data-car='{CARS[-1]}'][data-points]")
    took_ms = page.evaluate("performance.now()") - loaded_at
    station = station_history(fleet)
    for car in CARS:
        rows = page.evaluate(
            "(car) => window.satsStation.state.history.get(car).map((r) => [r[0], r[1], r[2]])",
            car,
        )
        rows = np.array(rows)
        # The whole span at once: far more than the live stream could bring in that time.
        assert rows[-1, 0] - rows[0, 0] >= SPAN_S, car
        ref = station[car]
        assert rows[0, 0] == pytest.approx(ref["t"][0], abs=1e-3)
        # The same numbers: every station sample is on the page (float32 on the wire).
        n = page.evaluate("(car) => window.satsStation.state.historyLoaded.counts[car]", car)
        assert n >= 200 and n <= ref["count"]
        speed = ref["values"][:n, FIELDS.index("speed")]
        assert rows[:n, 1] == pytest.approx(speed, abs=1e-4)
    # The 30 s plot is full (10 Hz for 30 s would be 300 points; at least most of them).
    points = int(page.get_attribute(f"#plots canvas[data-car='{CARS[0]}']", "data-points"))
    assert points >= 200, points
    assert took_ms < 10_000

    # The window: 10 minutes shows everything from the first sample.
    page.select_option("#plot-window", "600")
    start = float(page.get_attribute(f"#plots canvas[data-car='{CARS[0]}']", "data-from"))
    assert start == pytest.approx(station[CARS[0]]["t"][0], abs=0.2)

    # Pause: the plot stands still while the status keeps coming; resume moves it on.
    page.select_option("#plot-window", "30")
    page.click("#plot-pause")
    picture = page.locator(f"#plots canvas[data-car='{CARS[0]}']").screenshot()
    count = page.evaluate("window.satsStation.state.statusCount")
    page.wait_for_timeout(1500)
    assert page.evaluate("window.satsStation.state.statusCount") - count >= 5
    assert page.locator(f"#plots canvas[data-car='{CARS[0]}']").screenshot() == picture
    page.click("#plot-pause")
    page.wait_for_timeout(500)
    assert page.locator(f"#plots canvas[data-car='{CARS[0]}']").screenshot() != picture

    # Exports: the CSV holds the car's history as the page has it, the PNG is the plot.
    with page.expect_download() as got:
        page.click(f"#plots .plot[data-car='{CARS[0]}'] button[data-export='csv']")
    text = Path(got.value.path()).read_text()
    table = list(csv.DictReader(io.StringIO(text)))
    assert {r["car"] for r in table} == {CARS[0]}
    # Every sample the station gave it, and what came live since.
    loaded = page.evaluate("(car) => window.satsStation.state.historyLoaded.counts[car]", CARS[0])
    assert len(table) >= loaded >= 200
    assert float(table[0]["time_s"]) == pytest.approx(station[CARS[0]]["t"][0], abs=1e-3)
    assert float(table[0]["speed_mps"]) == pytest.approx(
        station[CARS[0]]["values"][0, FIELDS.index("speed")], abs=1e-3
    )
    with page.expect_download() as got:
        page.click(f"#plots .plot[data-car='{CARS[0]}'] button[data-export='png']")
    png = Path(got.value.path()).read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 2000
    with page.expect_download() as got:
        page.click("#plot-csv-all")
    rows = list(csv.DictReader(io.StringIO(Path(got.value.path()).read_text())))
    assert {r["car"] for r in rows} == set(CARS)

    ARTIFACTS.mkdir(exist_ok=True)
    page.locator("#plots-section").screenshot(path=str(ARTIFACTS / "web-history.png"))
