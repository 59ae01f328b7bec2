"""The platoon report of a bag: path error, following distance, speed, the track plot. No ROS.

From any bag, simulated or real: positions come from ``/<car>/sim/truth`` (the simulator's
ground truth) when the bag has it, else from ``/<car>/gps``; path error is the distance from the
track polyline (``GeoPath.path_error_m``, the default track is ``sats_car_ros.track.load_track()``);
following distance is the controller's range estimate (``/<car>/status`` ``distance``) and the
raw lidar (``/<car>/sensor_data`` ``front.distance``, where 0 means no return); speed is the
controller's (``status.speed``); every stop (``status.stop_reason``, with its name: e-stop,
station watchdog, blind stop, GPS dead reckoning, ...) and every alarm bit with the time it was
first raised. Times are seconds from the bag's start, each message at its header stamp (the
time its publisher measured or computed it), so a report of a simulated run (the recorder's
clock is then simulated time) does not depend on when the recorder happened to receive each
message; at its log time when unstamped or stamped more than ``STAMP_TRUST_S`` away from it
(a car whose clock is not set: a BeagleBone without NTP starts in 2000). Messages are decoded
with the definitions stored in the bag (``mcap_ros2``), so no message package is needed and
old bags stay readable.

Figures (thesis Figs 6.1-6.5): ``track.png`` (every car's path on the track), ``path_error.png``,
``distance.png``, ``speed.png``; ``summary.md`` holds the table. ``make_report`` returns the
numbers as a JSON-ready dict (missing values are None).
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import numpy as np
import numpy.typing as npt
from matplotlib.figure import Figure
from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory

from sats_bag.bagio import BagError, iter_raw, read_info
from sats_bag.topics import car_topic
from sats_car_ros import interfaces
from sats_car_ros.alarms import ALARM_NAMES
from sats_car_ros.controller import RangeSource
from sats_car_ros.path import GeoPath
from sats_car_ros.safety import StopReason
from sats_car_ros.station import REASON_NAMES
from sats_car_ros.track import load_track

FloatArray = npt.NDArray[np.float64]

REASON_MASTER_TIMEOUT = int(StopReason.MASTER_TIMEOUT)  # CarStatus.REASON_MASTER_TIMEOUT
RANGE_GPS = int(RangeSource.GPS)  # CarStatus.RANGE_GPS
STAMP_TRUST_S = 1.0
REPORT_TOPICS = tuple(
    t.name
    for t in (interfaces.SIM_TRUTH, interfaces.GPS, interfaces.STATUS, interfaces.SENSOR_DATA)
)


@dataclass
class CarSeries:
    """One car's time series, seconds from the start of the bag."""

    name: str
    truth: list[tuple[float, float, float]] = field(default_factory=list)  # t, lat, lon
    gps: list[tuple[float, float, float]] = field(default_factory=list)
    status: list[tuple[float, float, float, int, int, int]] = field(default_factory=list)
    # t, distance, speed, stop_reason, range_source, alarms
    lidar: list[tuple[float, float]] = field(default_factory=list)  # t, front.distance

    @property
    def position_source(self) -> str | None:
        if self.truth:
            return "sim/truth"
        return "gps" if self.gps else None

    def positions(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        rows = self.truth or self.gps
        a = np.asarray(rows, dtype=np.float64).reshape(-1, 3)
        keep = np.all(np.isfinite(a), axis=1) & (np.abs(a[:, 1]) <= 90) & (np.abs(a[:, 2]) <= 180)
        a = a[keep]
        return a[:, 0], a[:, 1], a[:, 2]

    def status_arrays(self) -> dict[str, FloatArray]:
        a = np.asarray(self.status, dtype=np.float64).reshape(-1, 6)
        return {
            "t": a[:, 0],
            "distance": a[:, 1],
            "speed": a[:, 2],
            "reason": a[:, 3],
            "range_source": a[:, 4],
            "alarms": a[:, 5],
        }

    def lidar_arrays(self) -> tuple[FloatArray, FloatArray]:
        a = np.asarray(self.lidar, dtype=np.float64).reshape(-1, 2)
        d = a[:, 1].copy()
        d[~(np.isfinite(d) & (d > 0.0))] = np.nan  # 0 = no lidar return
        return a[:, 0], d

    @property
    def is_follower(self) -> bool:
        """Follows the car ahead (status range source lidar/camera/fused), not the GPS path."""
        if self.status:
            sources = np.asarray([s[4] for s in self.status])
            return bool(np.any((sources > 0) & (sources != RANGE_GPS)))
        _, d = self.lidar_arrays()
        return bool(np.any(np.isfinite(d)))


def _natural(name: str) -> tuple[Any, ...]:
    return tuple(int(p) if p.isdigit() else p for p in re.split(r"(\d+)", name))


class _Decoders:
    """One mcap_ros2 decoder per distinct schema (schema ids repeat across split files)."""

    def __init__(self) -> None:
        self._cache: dict[tuple[str, bytes], Callable[[bytes], Any] | None] = {}

    def decode(self, schema: Schema | None, encoding: str, data: bytes) -> Any:
        if schema is None:
            return None
        key = (schema.name, schema.data)
        if key not in self._cache:
            try:
                self._cache[key] = DecoderFactory().decoder_for(encoding, schema)
            except Exception:  # a schema mcap_ros2 cannot parse (IDL, damaged)
                self._cache[key] = None
        decoder = self._cache[key]
        return decoder(data) if decoder is not None else None


def extract(bag: str | Path) -> tuple[dict[str, CarSeries], int, int, int]:
    """Every car's series. Returns (cars, bag start ns, bag end ns, messages not decodable)."""
    info = read_info(bag)
    t0 = info.start_ns
    wanted = [t for t in info.topics if (ct := car_topic(t)) is not None and ct[1] in REPORT_TOPICS]
    cars: dict[str, CarSeries] = {}
    for name in info.topics:
        ct = car_topic(name)
        if ct is not None:
            cars.setdefault(ct[0], CarSeries(ct[0]))
    decoders = _Decoders()
    bad = 0
    for raw in iter_raw(bag, wanted):
        ct = car_topic(raw.topic)
        if ct is None:
            continue
        car, kind = ct
        try:
            msg = decoders.decode(raw.schema, raw.channel.message_encoding, raw.data)
            if msg is None:
                bad += 1
                continue
            stamp = msg.header.stamp
            stamp_ns = int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
            trusted = abs(stamp_ns - raw.log_time_ns) <= STAMP_TRUST_S * 1e9
            t = ((stamp_ns if trusted else raw.log_time_ns) - t0) / 1e9
            series = cars[car]
            if kind == "sim/truth":
                series.truth.append((t, float(msg.gps.x), float(msg.gps.y)))
            elif kind == "gps":
                series.gps.append((t, float(msg.gps.x), float(msg.gps.y)))
            elif kind == "status":
                series.status.append(
                    (
                        t,
                        float(msg.distance),
                        float(msg.speed),
                        int(msg.stop_reason),
                        int(msg.range_source),
                        int(msg.alarms),
                    )
                )
            elif kind == "sensor_data":
                series.lidar.append((t, float(msg.front.distance)))
        except Exception:  # a damaged message is counted, never fatal
            bad += 1
    return dict(sorted(cars.items(), key=lambda kv: _natural(kv[0]))), t0, info.end_ns, bad


def _stat(values: FloatArray, fn: Callable[[FloatArray], Any]) -> float | None:
    v = values[np.isfinite(values)]
    return float(fn(v)) if v.size else None


def watchdog_stops(reasons: Iterable[float]) -> int:
    """Transitions into ``REASON_MASTER_TIMEOUT`` (the first sample is a state, not a change)."""
    count = 0
    previous: float | None = None
    for r in reasons:
        if previous is not None and r == REASON_MASTER_TIMEOUT and previous != r:
            count += 1
        previous = r
    return count


def stops(times: Iterable[float], reasons: Iterable[float]) -> list[dict[str, Any]]:
    """Every change into a stop reason other than none and not-armed (the start's state)."""
    out: list[dict[str, Any]] = []
    previous: int | None = None
    for t, r in zip(times, reasons, strict=True):
        reason = int(r)
        if previous is not None and reason != previous and reason not in (0, 1):
            out.append({"t_s": round(float(t), 2), "reason": REASON_NAMES.get(reason, str(reason))})
        previous = reason
    return out


def alarms_raised(times: Iterable[float], bits: Iterable[float]) -> dict[str, float]:
    """Each alarm raised, with the time it was first seen."""
    first: dict[str, float] = {}
    for t, b in zip(times, bits, strict=True):
        for bit, name in ALARM_NAMES.items():
            if int(b) & bit and name not in first:
                first[name] = round(float(t), 2)
    return first


def path_errors(track: GeoPath, lat: FloatArray, lon: FloatArray) -> FloatArray:
    return np.asarray(
        [track.path_error_m(float(a), float(b)) for a, b in zip(lat, lon, strict=True)],
        dtype=np.float64,
    )


def figures(cars: Mapping[str, CarSeries], track: GeoPath, settle_s: float) -> dict[str, Any]:
    """The numbers of the report (no files)."""
    out: dict[str, Any] = {
        "cars": list(cars),
        "followers": [c for c, s in cars.items() if s.is_follower],
        "position_source": {},
        "samples": {},
        "path_error_max_m": {},
        "path_error_mean_m": {},
        "path_error_rms_m": {},
        "distance_min_m": {},
        "distance_max_m": {},
        "distance_mean_m": {},
        "lidar_distance_min_m": {},
        "lidar_distance_max_m": {},
        "speed_mean_mps": {},
        "speed_max_mps": {},
        "watchdog_stops_by_car": {},
        "stops_by_car": {},
        "alarms_by_car": {},
    }
    for name, s in cars.items():
        t, lat, lon = s.positions()
        keep = t >= settle_s
        err = path_errors(track, lat[keep], lon[keep])
        out["position_source"][name] = s.position_source
        out["samples"][name] = int(err.size)
        out["path_error_max_m"][name] = _stat(err, np.max)
        out["path_error_mean_m"][name] = _stat(err, np.mean)
        out["path_error_rms_m"][name] = _stat(err, lambda v: np.sqrt(np.mean(v**2)))
        st = s.status_arrays()
        later = st["t"] >= settle_s
        out["speed_mean_mps"][name] = _stat(st["speed"][later], np.mean)
        out["speed_max_mps"][name] = _stat(st["speed"][later], np.max)
        out["watchdog_stops_by_car"][name] = watchdog_stops(st["reason"].tolist())
        out["stops_by_car"][name] = stops(st["t"].tolist(), st["reason"].tolist())
        out["alarms_by_car"][name] = alarms_raised(st["t"].tolist(), st["alarms"].tolist())
        if s.is_follower:
            following = later & (st["range_source"] != RANGE_GPS) & (st["distance"] > 0.0)
            d = st["distance"][following]
            lt, ld = s.lidar_arrays()
            ld = ld[lt >= settle_s]
            if not np.isfinite(d).any():
                d = ld  # no controller estimate recorded: the lidar is the measurement
            out["distance_min_m"][name] = _stat(d, np.min)
            out["distance_max_m"][name] = _stat(d, np.max)
            out["distance_mean_m"][name] = _stat(d, np.mean)
            out["lidar_distance_min_m"][name] = _stat(ld, np.min)
            out["lidar_distance_max_m"][name] = _stat(ld, np.max)
    out["watchdog_stops"] = int(sum(out["watchdog_stops_by_car"].values()))
    return out


# Plots -------------------------------------------------------------------------------------


def _local(track: GeoPath, lat: FloatArray, lon: FloatArray) -> tuple[FloatArray, FloatArray]:
    north = (lat - float(track.lat.mean())) * track.m_lat
    east = (lon - float(track.lon.mean())) * track.m_lon
    return east, north


def _shade(ax: Any, settle_s: float) -> None:
    if settle_s > 0:
        ax.axvspan(0.0, settle_s, color="0.9", label="settling (not counted)")


def plot_all(
    cars: Mapping[str, CarSeries], track: GeoPath, out_dir: Path, settle_s: float
) -> list[Path]:
    """Write the four PNG figures; return their paths."""
    paths: list[Path] = []

    fig = Figure(figsize=(6.5, 8.0), layout="constrained")
    ax = fig.subplots()
    te, tn = _local(track, track.lat, track.lon)
    if track.closed:
        te, tn = np.append(te, te[0]), np.append(tn, tn[0])
    ax.plot(te, tn, color="0.6", lw=4, alpha=0.5, label="track")
    for name, s in cars.items():
        _, lat, lon = s.positions()
        if lat.size:
            e, n = _local(track, lat, lon)
            ax.plot(e, n, lw=1.2, label=f"{name} ({s.position_source})")
            ax.plot(e[:1], n[:1], "o", color=ax.lines[-1].get_color())
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title("Paths on the track (o = start)")
    _legend(ax)
    paths.append(_save(fig, out_dir / "track.png"))

    fig = Figure(figsize=(8.0, 4.0), layout="constrained")
    ax = fig.subplots()
    _shade(ax, settle_s)
    for name, s in cars.items():
        t, lat, lon = s.positions()
        if t.size:
            ax.plot(t, path_errors(track, lat, lon), lw=1.0, label=name)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("path error (m)")
    ax.set_title("Path error: distance from the track polyline")
    ax.grid(alpha=0.3)
    _legend(ax)
    paths.append(_save(fig, out_dir / "path_error.png"))

    leaders = [n for n, c in cars.items() if not c.is_follower and c.status]
    fig = Figure(figsize=(8.0, 6.5 if leaders else 4.0), layout="constrained")
    axes = fig.subplots(2 if leaders else 1, 1, squeeze=False)[:, 0]
    ax = axes[0]
    _shade(ax, settle_s)
    for k, (name, s) in enumerate(c for c in cars.items() if c[1].is_follower):
        color = f"C{k}"
        st = s.status_arrays()
        if st["t"].size:
            d = np.where(st["distance"] > 0, st["distance"], np.nan)
            ax.plot(st["t"], d, lw=1.2, color=color, label=f"{name}, controller estimate")
        lt, ld = s.lidar_arrays()
        if np.isfinite(ld).any():
            ax.plot(lt, ld, ".", ms=1.5, alpha=0.4, color=color, label=f"{name}, lidar")
    ax.set_ylabel("distance to the car ahead (m)")
    ax.set_title("Longitudinal distance to the target")
    ax.grid(alpha=0.3)
    _legend(ax)
    if leaders:
        ax = axes[1]
        _shade(ax, settle_s)
        for name in leaders:
            st = cars[name].status_arrays()
            d = np.where(st["distance"] > 0, st["distance"], np.nan)
            ax.plot(st["t"], d, lw=1.0, label=f"{name}, to its GPS goal point")
        ax.set_ylabel("distance to the goal (m)")
        ax.grid(alpha=0.3)
        _legend(ax)
    axes[-1].set_xlabel("time (s)")
    paths.append(_save(fig, out_dir / "distance.png"))

    fig = Figure(figsize=(8.0, 4.0), layout="constrained")
    ax = fig.subplots()
    _shade(ax, settle_s)
    for name, s in cars.items():
        st = s.status_arrays()
        if st["t"].size:
            ax.plot(st["t"], st["speed"], lw=1.0, label=name)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("speed (m/s)")
    ax.set_title("Speed (controller, from the wheel encoders)")
    ax.grid(alpha=0.3)
    _legend(ax)
    paths.append(_save(fig, out_dir / "speed.png"))
    return paths


def _legend(ax: Any) -> None:
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="best", fontsize="small")


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=110)
    return path


# Table -------------------------------------------------------------------------------------


def _fmt(value: Any, digits: int = 2) -> str:
    if value is None:
        return "–"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def markdown_table(summary: Mapping[str, Any]) -> str:
    """One row per car."""
    head = (
        "| car | role | position from | path error max (m) | path error mean (m) "
        "| distance min (m) | distance max (m) | lidar min (m) | speed mean (m/s) "
        "| watchdog stops | stops | alarms |"
    )
    rows = [head, "|" + "---|" * 12]
    for car in summary["cars"]:
        role = "follower" if car in summary["followers"] else "leader"
        rows.append(
            "| "
            + " | ".join(
                [
                    car,
                    role,
                    _fmt(summary["position_source"].get(car)),
                    _fmt(summary["path_error_max_m"].get(car)),
                    _fmt(summary["path_error_mean_m"].get(car)),
                    _fmt(summary["distance_min_m"].get(car)),
                    _fmt(summary["distance_max_m"].get(car)),
                    _fmt(summary["lidar_distance_min_m"].get(car)),
                    _fmt(summary["speed_mean_mps"].get(car)),
                    _fmt(summary["watchdog_stops_by_car"].get(car)),
                    ", ".join(
                        f"{s['reason']} at {s['t_s']:.1f} s"
                        for s in summary.get("stops_by_car", {}).get(car, [])
                    )
                    or "–",
                    ", ".join(
                        f"{n} at {t:.1f} s"
                        for n, t in summary.get("alarms_by_car", {}).get(car, {}).items()
                    )
                    or "–",
                ]
            )
            + " |"
        )
    return "\n".join(rows) + "\n"


def make_report(
    bag: str | Path,
    out_dir: str | Path,
    track_file: str | Path | None = None,
    settle_s: float = 0.0,
) -> dict[str, Any]:
    """Compute the figures of ``bag``, write the PNGs and ``summary.md`` into ``out_dir``.

    Returns ``cars``, ``followers``, ``path_error_max_m`` / ``_mean_m`` / ``_rms_m``,
    ``distance_min_m`` / ``_max_m`` / ``_mean_m`` and ``lidar_distance_min_m`` / ``_max_m``
    (followers only), ``speed_mean_mps``, ``speed_max_mps``, ``watchdog_stops`` (transitions
    into REASON_MASTER_TIMEOUT, all cars, whole bag) and ``watchdog_stops_by_car``,
    ``stops_by_car`` (``[{"t_s", "reason"}]``: every stop, whole bag) and ``alarms_by_car``
    (``{name: first time}``, whole bag), ``png``,
    ``table`` and the bag's times; per-car dicts are keyed by car name, None where missing.
    Figures skip the first ``settle_s`` seconds (the start transient).
    """
    if not math.isfinite(settle_s) or settle_s < 0:
        raise ValueError("settle_s must be a number >= 0")
    try:
        track = load_track(track_file)
    except (OSError, ValueError) as err:
        raise BagError(f"track {track_file}: {err}") from err
    cars, t0, t1, bad = extract(bag)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    summary = figures(cars, track, settle_s)
    summary["png"] = [str(p) for p in plot_all(cars, track, out, settle_s)]
    table = out / "summary.md"
    text = (
        f"# Platoon report: {Path(bag).name}\n\n"
        f"Bag: `{bag}`, {(t1 - t0) / 1e9:.1f} s; figures after the first {settle_s:g} s. "
        f"Path error from the track polyline; distance: the controller's estimate "
        f"(status.distance), lidar: sensor_data.front.distance (0 = no return).\n\n"
        + markdown_table(summary)
    )
    table.write_text(text, encoding="utf-8")
    summary.update(
        {
            "bag": str(bag),
            "start_ns": t0,
            "end_ns": t1,
            "duration_s": (t1 - t0) / 1e9,
            "settle_s": settle_s,
            "track_file": str(track_file) if track_file is not None else None,
            "undecodable_messages": bad,
            "table": str(table),
        }
    )
    (out / "summary.json").write_text(json.dumps(summary, indent=2), encoding="utf-8")
    return summary
