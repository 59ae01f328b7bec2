"""The last 10 minutes of every car's status, kept by the station for a page that opens late.

Pure numpy (no rclpy, no aiohttp). The master node hands every ``status`` to ``add`` (from its
executor thread); a page fetches ``encode()`` over ``GET /api/history`` when it connects, so
its plots are full at once after a reload. Bounded whatever the cars send:

* per car, one preallocated ring of ``CAPACITY`` samples: a float64 time and ``FIELDS`` as
  float32 (40 bytes a sample); a status is kept when the car's state changed (armed, stopped,
  reason, alarms), or while the car keeps to ``1 / MIN_INTERVAL_S`` statuses a second on
  average (a token bucket of ``BURST`` statuses), so the 10 Hz stream and its on-change
  extras fit 10 minutes, and a faster stream is thinned to that rate. On average, not
  status by status: a 10 Hz stream arrives with jitter (0.06 s apart, then 0.14) and after a
  stall of the station's executor in a burst, and a spacing rule ("0.09 s after the last
  one kept") dropped one status of every such pair: 238 instead of 250 in 25 s at load 10;
* at most ``MAX_CARS`` cars (the one heard least recently goes first).

10 minutes of 10 cars is 10 x 8192 x 40 bytes = 3.1 MiB, whatever the rate; the most it can
hold is ``MAX_CARS`` x 320 KiB = 10 MiB. ``add`` is O(1) (one row written under one lock);
``encode`` copies each ring once and builds no JSON per sample (``bench/bench_history.py``
measures both); the server runs it in a worker thread, off the event loop that takes the
e-stop.

The binary answer (little-endian): a uint32 ``n``, ``n`` bytes of JSON header, zero bytes up
to a multiple of 8, then per car at the header's offsets (from that point) ``count`` float64
times (wall clock, s) and ``count`` x ``len(fields)`` float32 values, row by row. The header:
``{"version": 1, "fields": [...], "window_s": 600, "now_s": ..., "cars": [{"name", "count",
"t_offset", "v_offset"}]}``.
"""

from __future__ import annotations

import json
import math
import struct
import threading
from collections.abc import Mapping
from typing import Any

import numpy as np
import numpy.typing as npt

FIELDS = (
    "speed",
    "distance",
    "path_error",
    "command_velocity",
    "armed",
    "stopped",
    "stop_reason",
    "alarms",
)
STATE_FIELDS = ("armed", "stopped", "stop_reason", "alarms")  # a change is always kept
WINDOW_S = 600.0
MIN_INTERVAL_S = 0.09  # the cars publish at 10 Hz: on average no more is kept (plus changes)
BURST = 20  # statuses kept at once after a stall (2 s of a 10 Hz stream)
CAPACITY = 8192  # > 600 s x 11.1 Hz + BURST: the time window cuts first (state changes aside)
MAX_CARS = 32
BYTES_PER_SAMPLE = 8 + 4 * len(FIELDS)


class CarHistory:
    """One car's ring of samples."""

    def __init__(self, capacity: int = CAPACITY) -> None:
        self.t: npt.NDArray[np.float64] = np.zeros(capacity, dtype="<f8")
        self.v: npt.NDArray[np.float32] = np.zeros((capacity, len(FIELDS)), dtype="<f4")
        self.capacity = capacity
        self.start = 0
        self.count = 0
        self.last_kept_s = -math.inf
        self.last_state: tuple[float, ...] = ()
        self.tokens = float(BURST)
        self.tokens_s = -math.inf  # when the bucket was last filled

    def add(self, t_s: float, row: list[float], state: tuple[float, ...]) -> bool:
        if self.count and t_s < self.t[(self.start + self.count - 1) % self.capacity]:
            return False  # the wall clock went back: keep the series monotonic
        if math.isfinite(self.tokens_s):
            self.tokens = min(float(BURST), self.tokens + (t_s - self.tokens_s) / MIN_INTERVAL_S)
        self.tokens_s = t_s
        if state == self.last_state:
            if self.tokens < 1.0:
                return False
            self.tokens -= 1.0
        else:  # a change of state is always kept, and counts against the rate when it can
            self.tokens = max(0.0, self.tokens - 1.0)
        i = (self.start + self.count) % self.capacity
        if self.count == self.capacity:
            self.start = (self.start + 1) % self.capacity
        else:
            self.count += 1
        self.t[i] = t_s
        self.v[i] = row
        self.last_kept_s = t_s
        self.last_state = state
        return True

    def trim(self, cutoff_s: float) -> None:
        """Drop samples older than ``cutoff_s``."""
        while self.count and self.t[self.start] < cutoff_s:
            self.start = (self.start + 1) % self.capacity
            self.count -= 1

    def arrays(self) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float32]]:
        """Copies of the samples, oldest first."""
        end = self.start + self.count
        if end <= self.capacity:
            return self.t[self.start : end].copy(), self.v[self.start : end].copy()
        wrap = end - self.capacity
        t = np.concatenate([self.t[self.start :], self.t[:wrap]])
        v = np.concatenate([self.v[self.start :], self.v[:wrap]])
        return t, v

    @property
    def nbytes(self) -> int:
        return int(self.t.nbytes + self.v.nbytes)


def _number(value: Any) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        return math.nan
    return number


class StatusHistory:
    """Every car's :class:`CarHistory`, thread-safe (the executor adds, the loop encodes)."""

    def __init__(
        self, window_s: float = WINDOW_S, capacity: int = CAPACITY, max_cars: int = MAX_CARS
    ) -> None:
        self.window_s = window_s
        self.capacity = capacity
        self.max_cars = max_cars
        self._cars: dict[str, CarHistory] = {}
        self._heard: dict[str, float] = {}
        self._lock = threading.Lock()
        self.dropped_cars = 0

    def add(self, car: str, t_s: float, fields: Mapping[str, Any]) -> None:
        """One status of ``car`` received at wall time ``t_s`` (fields by ``FIELDS`` name)."""
        row = [_number(fields.get(name)) for name in FIELDS]
        state = tuple(row[FIELDS.index(name)] for name in STATE_FIELDS)
        with self._lock:
            ring = self._cars.get(car)
            if ring is None:
                if len(self._cars) >= self.max_cars:
                    oldest = min(self._heard, key=self._heard.__getitem__)
                    del self._cars[oldest], self._heard[oldest]
                    self.dropped_cars += 1
                ring = self._cars[car] = CarHistory(self.capacity)
            self._heard[car] = t_s
            ring.add(t_s, row, state)

    @property
    def nbytes(self) -> int:
        with self._lock:
            return sum(ring.nbytes for ring in self._cars.values())

    def encode(self, now_s: float) -> bytes:
        """The binary answer of ``GET /api/history`` (module docstring), the last ``window_s``."""
        with self._lock:
            parts = []
            for name in sorted(self._cars):
                ring = self._cars[name]
                ring.trim(now_s - self.window_s)
                parts.append((name, *ring.arrays()))
        cars = []
        blobs: list[bytes] = []
        offset = 0
        for name, t, v in parts:
            t_bytes, v_bytes = t.astype("<f8").tobytes(), v.astype("<f4").tobytes()
            v_pad = b"\0" * (-len(v_bytes) % 8)
            cars.append({"name": name, "count": int(t.size), "t_offset": offset,
                         "v_offset": offset + len(t_bytes)})  # fmt: skip
            blobs += [t_bytes, v_bytes, v_pad]
            offset += len(t_bytes) + len(v_bytes) + len(v_pad)
        header = json.dumps(
            {"version": 1, "fields": list(FIELDS), "window_s": self.window_s, "now_s": now_s,
             "cars": cars},
            separators=(",", ":"),
        ).encode()  # fmt: skip
        head = struct.pack("<I", len(header)) + header
        head += b"\0" * (-len(head) % 8)
        return head + b"".join(blobs)


def decode(body: bytes) -> dict[str, Any]:
    """``encode``'s answer read back: the header with, per car, ``t`` and ``values`` arrays
    (for the tests and for scripts; the page does the same in JavaScript)."""
    (size,) = struct.unpack_from("<I", body)
    header: dict[str, Any] = json.loads(body[4 : 4 + size])
    base = 4 + size + (-(4 + size) % 8)
    width = len(header["fields"])
    for car in header["cars"]:
        n = car["count"]
        car["t"] = np.frombuffer(body, "<f8", n, base + car["t_offset"])
        car["values"] = np.frombuffer(body, "<f4", n * width, base + car["v_offset"]).reshape(
            n, width
        )
    return header
