"""The station's status history and track map: memory and time of what the page asks for. Prints.

    source env.sh && python bench/bench_history.py [--cars 10] [--minutes 10]

1. ``StatusHistory`` (sats_web/history.py) filled with ``--cars`` cars at 10 Hz for
   ``--minutes``: its memory (the preallocated rings, and what tracemalloc saw allocated),
   the time of one ``add`` (what the master's executor pays per status), and of one
   ``encode`` (what ``GET /api/history`` costs the event loop) with the answer's size;
   beside it, the same data as JSON (what a text answer would have cost).
2. ``FleetMap.view`` (sats_car_ros/track_map.py) for the same number of cars on the recorded
   oval, a GPS leader with 50 Hz fixes and followers placed by range: the time of one view
   (made once per 10 Hz status period for every page).
Nothing is asserted; the figures go in the sats_web README.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
import tracemalloc

import numpy as np

from sats_car_ros.path import GeoPath
from sats_car_ros.track import default_track_file
from sats_car_ros.track_map import FleetMap, TrackGeometry
from sats_web.history import FIELDS, StatusHistory


def timed(fn, repeat: int) -> float:  # type: ignore[no-untyped-def]
    """Median seconds of ``fn()`` over ``repeat`` runs."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cars", type=int, default=10)
    parser.add_argument("--minutes", type=float, default=10.0)
    args = parser.parse_args()
    print(f"load average: {os.getloadavg()[0]:.2f}")

    samples = round(args.minutes * 600)
    tracemalloc.start()
    history = StatusHistory()
    t0 = 1_800_000_000.0
    fields = {"speed": 1.5, "distance": 1.2, "path_error": 0.2, "command_velocity": 2.0,
              "armed": True, "stopped": False, "stop_reason": 0, "alarms": 0}  # fmt: skip
    start = time.perf_counter()
    for k in range(samples):
        for car in range(args.cars):
            fields["speed"] = 1.5 + 0.3 * math.sin(k * 0.01 + car)
            history.add(f"bb{car + 1}", t0 + k * 0.1, fields)
    add_us = (time.perf_counter() - start) / (samples * args.cars) * 1e6
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    now = t0 + samples * 0.1
    body = history.encode(now)
    encode_ms = timed(lambda: history.encode(now), 20) * 1e3
    as_json = json.dumps(
        {
            f"bb{c + 1}": [[t0 + k * 0.1, *([1.5] * len(FIELDS))] for k in range(samples)]
            for c in range(args.cars)
        }
    )
    print(
        f"history: {args.cars} cars x {args.minutes:g} min at 10 Hz = {samples * args.cars} samples"
    )
    print(
        f"  memory: rings {history.nbytes / 2**20:.2f} MiB"
        f" (tracemalloc peak {peak / 2**20:.2f} MiB)"
    )
    print(f"  add: {add_us:.1f} us per status")
    print(f"  encode: {encode_ms:.2f} ms, answer {len(body) / 2**20:.2f} MiB"
          f" (the same as JSON: {len(as_json) / 2**20:.2f} MiB)")  # fmt: skip

    path = GeoPath.from_csv(default_track_file())
    geometry = TrackGeometry(path)
    fmap = FleetMap()
    fmap.set_track(path)
    rng = np.random.default_rng(1)
    m_lat, m_lon = geometry.frame.scale
    names = [f"bb{c + 1}" for c in range(args.cars)]
    for k in range(150):  # 3 s at 50 Hz
        t = k * 0.02
        e, n, heading = geometry.point_at(100.0 + 2.0 * t)
        lat = geometry.frame.lat0_deg + (n + rng.standard_normal()) / m_lat
        lon = geometry.frame.lon0_deg + (e + rng.standard_normal()) / m_lon
        fmap.add_fix("bb1", t, lat, lon, heading)
        if k % 5 == 0:
            for name in names:
                fmap.add_status(name, t, 2.0, 1.5, wall_s=t)
    fmap.set_gps_mode("bb1", True)
    for name in names[1:]:
        fmap.set_gps_mode(name, False)
    view_ms = timed(lambda: fmap.view(names, 3.0), 50) * 1e3
    sources = [c["source"] for c in fmap.view(names, 3.0)["cars"]]
    print(f"map view: {args.cars} cars ({sources.count('gps')} gps, {sources.count('range')} "
          f"by range): {view_ms:.2f} ms")  # fmt: skip
    print(f"load average: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
