"""The station's status history (``sats_web.history``), no ROS: bounded, complete, read back."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sats_web.history import (
    BURST,
    BYTES_PER_SAMPLE,
    CAPACITY,
    FIELDS,
    MIN_INTERVAL_S,
    StatusHistory,
    decode,
)


def status(speed: float, alarms: int = 0, armed: bool = True) -> dict[str, float | bool | int]:
    return {"speed": speed, "distance": 1.5, "path_error": math.nan, "command_velocity": 2.0,
            "armed": armed, "stopped": not armed, "stop_reason": 0 if armed else 2,
            "alarms": alarms}  # fmt: skip


def test_ten_minutes_of_ten_cars_read_back_in_order() -> None:
    h = StatusHistory()
    t0 = 1_800_000_000.0
    for k in range(6000):  # 10 minutes at 10 Hz
        for car in range(10):
            h.add(f"bb{car + 1}", t0 + k * 0.1, status(speed=k * 0.001 + car))
    out = decode(h.encode(t0 + 599.95))
    assert out["fields"] == list(FIELDS)
    assert [c["name"] for c in out["cars"]] == sorted(f"bb{i + 1}" for i in range(10))
    bb3 = next(c for c in out["cars"] if c["name"] == "bb3")
    assert bb3["count"] == 6000
    assert np.all(np.diff(bb3["t"]) > 0)
    assert bb3["values"][:, FIELDS.index("speed")] == pytest.approx(
        np.arange(6000) * 0.001 + 2, abs=1e-5
    )
    assert np.isnan(bb3["values"][:, FIELDS.index("path_error")]).all()
    # The memory is the preallocated rings, whatever came: 10 x 8192 x 40 bytes.
    assert h.nbytes == 10 * CAPACITY * BYTES_PER_SAMPLE


def test_older_than_ten_minutes_is_dropped_and_the_ring_is_bounded() -> None:
    h = StatusHistory(window_s=600.0, capacity=100)
    for k in range(250):
        h.add("bb1", 1000.0 + k, status(1.0))
    (car,) = decode(h.encode(1249.0))["cars"]
    assert car["count"] == 100 and car["t"][0] == 1150.0 and car["t"][-1] == 1249.0
    (car,) = decode(h.encode(1800.0))["cars"]
    assert car["t"][0] >= 1200.0 and car["count"] == 50


def test_fast_statuses_are_thinned_but_every_change_of_state_is_kept() -> None:
    h = StatusHistory()
    t = 100.0
    for k in range(1000):  # 100 Hz for 10 s, an alarm raised and cleared in between
        h.add("bb1", t + k * 0.01, status(1.0, alarms=4 if 400 <= k < 403 else 0))
    (car,) = decode(h.encode(t + 10.0))["cars"]
    alarms = car["values"][:, FIELDS.index("alarms")]
    # About 1 / MIN_INTERVAL_S a second (the burst first), plus the alarm's start and end.
    most = BURST + 10.0 / MIN_INTERVAL_S + 2
    assert most - 5 <= car["count"] <= most, car["count"]
    assert 4.0 in alarms  # a 30 ms alarm is not thinned away
    # Past the first burst, the steady rate is the bucket's.
    late = car["t"][car["t"] > t + 5.0]
    assert len(late) == pytest.approx(5.0 / MIN_INTERVAL_S, abs=2)


def test_a_jittery_ten_hertz_stream_is_kept_whole() -> None:
    """A car's 10 Hz as it arrives on a loaded machine: each status up to 40 ms early or late,
    and twice a stall of the station's executor (1.5 s) that delivers the held statuses at
    once. Every one is kept (a spacing rule dropped about one in twenty)."""
    h = StatusHistory()
    rng = np.random.default_rng(2)
    t0 = 1000.0
    arrivals = t0 + np.arange(600) * 0.1 + rng.uniform(-0.04, 0.04, 600)
    for stall in (200, 400):  # the statuses of 1.5 s arrive together at its end
        arrivals[stall : stall + 15] = arrivals[stall + 15] - 0.001 * np.arange(15, 0, -1)
    arrivals = np.maximum.accumulate(arrivals)
    for k, when in enumerate(arrivals):
        h.add("bb1", float(when), status(float(k)))
    (car,) = decode(h.encode(float(arrivals[-1])))["cars"]
    assert car["count"] == 600
    assert car["values"][:, FIELDS.index("speed")] == pytest.approx(np.arange(600.0))


def test_a_flood_of_car_names_keeps_the_memory_bounded() -> None:
    h = StatusHistory(max_cars=4, capacity=10)
    for k in range(20):
        h.add(f"fake{k}", float(k), status(0.0))
    names = [c["name"] for c in decode(h.encode(20.0))["cars"]]
    assert names == ["fake16", "fake17", "fake18", "fake19"]  # the most recently heard
    assert h.dropped_cars == 16
    assert h.nbytes == 4 * 10 * BYTES_PER_SAMPLE


def test_odd_values_do_not_break_the_record() -> None:
    h = StatusHistory()
    h.add("bb1", 1.0, {"speed": "fast", "distance": None, "alarms": 3})
    h.add("bb1", 0.5, status(1.0))  # the wall clock went back: not kept
    (car,) = decode(h.encode(2.0))["cars"]
    assert car["count"] == 1
    row = car["values"][0]
    assert math.isnan(row[FIELDS.index("speed")]) and math.isnan(row[FIELDS.index("distance")])
    assert row[FIELDS.index("alarms")] == 3
    assert decode(StatusHistory().encode(0.0))["cars"] == []
