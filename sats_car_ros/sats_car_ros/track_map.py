"""The station's track map: where each car is, in metres on the track, from what the cars say.

Pure Python and numpy (the master node's ``FleetWatch`` feeds it; tests drive it with their
own stamps). Every position is in one local frame, metres east (x) and north (y) of the
track's mean point (the leader's ``path_file``), or of the first fix heard when there is no
track; headings are degrees clockwise from north, as the GPS/INS reports its yaw.

Two ways to place a car, and the page draws them differently:

* ``gps``: a car that steers on GPS (``gps_mode``) is where its fixes say. A single fix is
  noisy (the thesis measured the VN-200 at about 1 m), and a car sends ten a second (the
  sensor hub's ``gps_period_s``), so the map shows the mean of the last ``TRACK_WINDOW_S``
  of fixes, each carried forward to the car's latest status by dead reckoning in the
  track's frame: the distance its wheels covered since (the status' speed, integrated),
  split along and across the path by the fixes' yaw against the path's direction. A
  fixed-lag smoother with the wheels and the yaw as the motion model: over a SIL lap (10 Hz
  fixes, 1 m of noise) the leader within 0.33 m, 0.12 m on average, where the mean of 3 s
  of fixes carried along chords in the plane (what this map did first, and still does for
  a car without a track: ``SMOOTH_WINDOW_S``) was 0.69 m and 0.23 m.
* ``range``: a car without GPS (a follower on a real track) is placed behind the car ahead
  (the one before it in platoon order, bb2 before bb10) by its measured range plus one car
  length (the range is bumper to bumper). The chain is measured from the nearest car ahead
  placed by GPS (its ``anchor``), by the sum of the ranges and car lengths in between
  (``back_m``): where the anchor was when its wheels were that far short of where they are
  at the follower's status stamp (the anchor's trail: where the map placed it over the last
  seconds), since a follower drives where the car ahead drove, not on the path's centre line
  (the leader wanders off it by its GPS noise); on the path when the anchor has not driven
  that far yet (standing still, just started). Each follower's place along the anchor's
  trail is the mean of its last ``RANGE_SMOOTH_S`` of range placements, each carried forward
  by the follower's own wheels since (the ranges come from a camera's plate height and
  jitter by centimetres). Hanging each car on the placement of the car ahead instead, as
  this map first did, built every follower on the one before it: its errors (the car ahead's
  trail, its odometry, its range's jitter) added up down the platoon, 0.53 m for the third
  car under load.

A car with no status, no fix and no car ahead to hang on is not placed, and says why. The
simulator's truth (``/<car>/sim/truth`` in the SIL) is kept beside, never mixed in.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from sats_car_ros.path import GeoPath, metres_per_degree

FloatArray = npt.NDArray[np.float64]

SMOOTH_WINDOW_S = 3.0  # GPS fixes averaged (carried forward by the odometry), without a track
TRACK_WINDOW_S = 10.0  # with a track: fixes averaged in its frame (carried by dead reckoning)
TANGENT_HALF_CHORD_M = 1.0  # the path's direction over 2 m of it
FIX_FRESH_S = 1.0  # a car whose newest fix is older than this (car clock) is not placed by GPS
STATUS_FRESH_S = 2.0  # wall seconds: a car silent this long is drawn as stale (still placed)
TRUTH_FRESH_S = 2.0  # wall seconds
MAX_FIXES = 256  # 10 s at 10 Hz (or 5 s at 50 Hz) and room; bounded whatever a car sends
MAX_ODOMETRY = 128  # status samples (10 Hz): 12 s of wheel distance
MAX_SHIFT_S = 1.0  # the car ahead's position is carried at most this far to a follower's stamp
MAX_TRAIL = 256  # placements kept per car (10 Hz while a page watches: 25 s)
TRAIL_STEP_M = 0.05  # a placement this close to the last one adds nothing to the trail
TRAIL_JUMP_M = 5.0  # a placement this far from the last one starts a new trail
CAR_LENGTH_M = 0.55  # bumper to bumper (sats_car_ros.station.CAR_LENGTH_M, the sims' cars)
RANGE_SMOOTH_S = 1.0  # a follower's range placements averaged (carried by its own odometry)
MAX_RANGE_SAMPLES = 64  # 10 Hz statuses: 6 s, and room to spare; bounded


def _circular_mean_deg(angles_deg: FloatArray) -> float:
    a = np.radians(angles_deg)
    return float(np.degrees(np.arctan2(np.mean(np.sin(a)), np.mean(np.cos(a)))) % 360.0)


@dataclass(frozen=True)
class LocalFrame:
    """Flat metres around a reference point (the track is 150 m across: the flat-earth error
    is far below GPS noise)."""

    lat0_deg: float
    lon0_deg: float

    @property
    def scale(self) -> tuple[float, float]:
        return metres_per_degree(self.lat0_deg)

    def to_local(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """(east, north) metres of a latitude/longitude."""
        m_lat, m_lon = self.scale
        return (lon_deg - self.lon0_deg) * m_lon, (lat_deg - self.lat0_deg) * m_lat

    def as_dict(self) -> dict[str, float]:
        m_lat, m_lon = self.scale
        return {"lat0": self.lat0_deg, "lon0": self.lon0_deg, "m_lat": m_lat, "m_lon": m_lon}


class TrackGeometry:
    """A path as a polyline in the local frame, with arc length: project a point on it, find
    the point at an arc length."""

    def __init__(self, path: GeoPath) -> None:
        self.frame = LocalFrame(float(path.lat.mean()), float(path.lon.mean()))
        east, north = self.frame.to_local(path.lat, path.lon)  # type: ignore[arg-type]
        self.east = np.asarray(east, dtype=np.float64)
        self.north = np.asarray(north, dtype=np.float64)
        self.closed = path.closed
        e1, n1 = np.roll(self.east, -1), np.roll(self.north, -1)
        if not self.closed:
            e1, n1 = e1[:-1], n1[:-1]
        self._e0, self._n0 = self.east[: e1.size], self.north[: n1.size]
        self._de, self._dn = e1 - self._e0, n1 - self._n0
        self._len = np.hypot(self._de, self._dn)
        self._arc0 = np.concatenate([[0.0], np.cumsum(self._len)[:-1]])
        self.length_m = float(np.sum(self._len))

    def project(self, east: float, north: float) -> tuple[float, float]:
        """(arc length of the closest point, distance from the path), metres."""
        inv = np.where(self._len > 0, 1.0 / np.where(self._len > 0, self._len, 1.0) ** 2, 0.0)
        u = np.clip(((east - self._e0) * self._de + (north - self._n0) * self._dn) * inv, 0, 1)
        d2 = (self._e0 + u * self._de - east) ** 2 + (self._n0 + u * self._dn - north) ** 2
        i = int(np.argmin(d2))
        return float(self._arc0[i] + u[i] * self._len[i]), float(math.sqrt(d2[i]))

    def locate(self, east: float, north: float) -> tuple[float, float]:
        """(arc length of the closest point, signed distance from the path: positive to the
        right of its direction of increasing arc length), metres."""
        inv = np.where(self._len > 0, 1.0 / np.where(self._len > 0, self._len, 1.0) ** 2, 0.0)
        u = np.clip(((east - self._e0) * self._de + (north - self._n0) * self._dn) * inv, 0, 1)
        d2 = (self._e0 + u * self._de - east) ** 2 + (self._n0 + u * self._dn - north) ** 2
        i = int(np.argmin(d2))
        side = (east - self._e0[i]) * self._dn[i] - (north - self._n0[i]) * self._de[i]
        return float(self._arc0[i] + u[i] * self._len[i]), math.copysign(math.sqrt(d2[i]), side)

    def tangent_deg(
        self, s_m: FloatArray, half_chord_m: float = TANGENT_HALF_CHORD_M
    ) -> FloatArray:
        """The path's heading (degrees clockwise from north) at each arc length of ``s_m``,
        along a chord of ``2 * half_chord_m``: a recorded path's points are centimetres
        noisy, and the heading of one short segment with them."""
        arc = np.append(self._arc0, self.length_m)
        east = np.append(self._e0, self._e0[0] + self._de[-1] + (self._e0[-1] - self._e0[0]))
        north = np.append(self._n0, self._n0[0] + self._dn[-1] + (self._n0[-1] - self._n0[0]))

        def at(x: FloatArray) -> tuple[FloatArray, FloatArray]:
            x = x % self.length_m if self.closed else np.clip(x, 0.0, self.length_m)
            return np.interp(x, arc, east), np.interp(x, arc, north)

        e0, n0 = at(s_m - half_chord_m)
        e1, n1 = at(s_m + half_chord_m)
        out: FloatArray = np.degrees(np.arctan2(e1 - e0, n1 - n0)) % 360.0
        return out

    def offset_point(self, s_m: float, right_m: float) -> tuple[float, float, float]:
        """``point_at(s_m)`` moved ``right_m`` to the right of the path (left when negative)."""
        east, north, heading = self.point_at(s_m)
        h = math.radians(heading)
        return east + right_m * math.cos(h), north - right_m * math.sin(h), heading

    def point_at(self, s_m: float) -> tuple[float, float, float]:
        """(east, north, heading deg clockwise from north) at arc length ``s_m`` (wrapped on a
        closed path, clamped to the ends of an open one)."""
        s = s_m % self.length_m if self.closed else min(max(s_m, 0.0), self.length_m)
        i = min(max(int(np.searchsorted(self._arc0, s, side="right")) - 1, 0), self._len.size - 1)
        u = (s - self._arc0[i]) / self._len[i] if self._len[i] > 0 else 0.0
        heading = math.degrees(math.atan2(self._de[i], self._dn[i])) % 360.0
        return (
            float(self._e0[i] + u * self._de[i]),
            float(self._n0[i] + u * self._dn[i]),
            heading,
        )

    def outline(self, max_points: int = 2000) -> list[list[float]]:
        """The path's points (every k-th, at most ``max_points``), rounded to centimetres."""
        step = max(1, math.ceil(self.east.size / max_points))
        return [
            [round(float(e), 2), round(float(n), 2)]
            for e, n in zip(self.east[::step], self.north[::step], strict=True)
        ]


@dataclass
class _Car:
    fixes: deque[tuple[float, float, float, float, float, float]] = field(
        default_factory=lambda: deque(maxlen=MAX_FIXES)
    )  # (stamp s, east, north, yaw deg, arc m, right of the path m: NaN without a track)
    odometry: deque[tuple[float, float]] = field(
        default_factory=lambda: deque(maxlen=MAX_ODOMETRY)
    )  # (stamp s, wheel distance s)
    status: tuple[float, float, float] | None = None  # (stamp s, speed m/s, range m)
    status_wall_s: float = -math.inf
    gps_mode: bool | None = None  # from the car's parameters; None: not read yet
    truth: tuple[float, float, float, float] | None = None  # (stamp s, east, north, yaw deg)
    truth_wall_s: float = -math.inf
    fix_latlon: tuple[float, float] | None = None  # the newest fix, for a frame without track
    trail: deque[tuple[float, float, float, float]] = field(
        default_factory=lambda: deque(maxlen=MAX_TRAIL)
    )  # (stamp s, east, north, heading deg): where the map placed it
    odometry_epoch: int = 0  # counts the odometry's restarts (its distances start again)
    range_samples: deque[tuple[float, float, float]] = field(
        default_factory=lambda: deque(maxlen=MAX_RANGE_SAMPLES)
    )  # (stamp s, anchor's wheel distance at its place, own wheel distance), by range
    range_anchor: tuple[str, int] = ("", 0)  # the anchor and its odometry epoch of the samples


@dataclass(frozen=True)
class Placement:
    """Where the map puts one car (JSON-ready through ``as_dict``)."""

    name: str
    source: str  # "gps", "range" or "none"
    why: str = ""
    east_m: float = math.nan
    north_m: float = math.nan
    heading_deg: float = math.nan
    stamp_s: float = math.nan  # the car's time the position is for (its latest status)
    arc_m: float = math.nan  # arc length on the track, when there is one
    fixes: int = 0  # fixes averaged (gps)
    window_s: float = math.nan  # over how long (gps): TRACK_WINDOW_S, or SMOOTH_WINDOW_S
    behind: str = ""  # the car ahead it hangs on (range)
    along: str = ""  # "trail" (the anchor's) or "path" (range)
    range_m: float = math.nan
    anchor: str = ""  # the car placed by GPS the range chain is measured from (range)
    back_m: float = math.nan  # how far behind the anchor, along its trail: ranges + lengths
    samples: int = 0  # range placements averaged (range)
    truth: dict[str, float] | None = None
    silent_s: float = 0.0  # wall seconds since its last status (drawn stale beyond 2 s)

    def as_dict(self) -> dict[str, Any]:
        def num(x: float, digits: int = 3) -> float | None:
            return round(x, digits) if math.isfinite(x) else None

        return {
            "name": self.name,
            "source": self.source,
            "why": self.why,
            "x": num(self.east_m),
            "y": num(self.north_m),
            "heading": num(self.heading_deg, 1),
            "stamp_s": num(self.stamp_s, 3),
            "fixes": self.fixes,
            "window_s": num(self.window_s, 1),
            "behind": self.behind,
            "along": self.along,
            "range_m": num(self.range_m),
            "anchor": self.anchor,
            "back_m": num(self.back_m),
            "samples": self.samples,
            "truth": self.truth,
            "silent_s": round(self.silent_s, 1),
            "stale": self.silent_s > STATUS_FRESH_S,
        }


class FleetMap:
    """Every car's latest fixes, odometry, range and truth; ``view`` places them.

    Not thread-safe by itself: ``FleetWatch`` calls it under its own lock.
    """

    def __init__(self, car_length_m: float = CAR_LENGTH_M) -> None:
        self.car_length_m = car_length_m
        self.track: TrackGeometry | None = None
        self.track_file = ""
        self.track_error = ""
        self._frame: LocalFrame | None = None
        self._cars: dict[str, _Car] = {}
        # Arrays built from a car's deques, once per ``place`` (they do not change within
        # one): every follower hung on one anchor reads the same ones.
        self._arrays: dict[tuple[str, int], FloatArray] = {}
        self._trail_arrays: dict[str, tuple[FloatArray, FloatArray]] = {}  # within one too

    # Inputs ---------------------------------------------------------------------------------

    def set_track(self, path: GeoPath | None, file: str = "", error: str = "") -> None:
        self.track = TrackGeometry(path) if path is not None else None
        self.track_file = file
        self.track_error = error
        self._frame = self.track.frame if self.track is not None else None
        # Fixes were kept in the old frame: start again in the new one.
        for car in self._cars.values():
            car.fixes.clear()
            car.trail.clear()
            car.truth = None

    @property
    def frame(self) -> LocalFrame | None:
        return self._frame

    def _car(self, name: str) -> _Car:
        if name not in self._cars:
            self._cars[name] = _Car()
        return self._cars[name]

    def forget(self, name: str) -> None:
        self._cars.pop(name, None)

    def _local(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        if self._frame is None:  # no track: the first fix heard is the origin
            self._frame = LocalFrame(lat_deg, lon_deg)
        return self._frame.to_local(lat_deg, lon_deg)

    def add_fix(self, name: str, stamp_s: float, lat: float, lon: float, yaw_deg: float) -> bool:
        """One GPS/INS fix; False (and nothing kept) for one that cannot be a position."""
        if not all(math.isfinite(x) for x in (stamp_s, lat, lon, yaw_deg)):
            return False
        if abs(lat) > 90.0 or abs(lon) > 180.0 or (lat == 0.0 and lon == 0.0):
            return False  # no solution yet (a receiver without a fix sends zeros)
        car = self._car(name)
        east, north = self._local(lat, lon)
        if car.fixes and stamp_s < car.fixes[-1][0]:
            car.fixes.clear()  # the car's clock went back (a restart): older fixes are stale
        # Where on the track, once per fix (the track-frame smoothing of ``_by_gps``).
        arc, right = self.track.locate(east, north) if self.track is not None else (math.nan,) * 2
        car.fixes.append((stamp_s, east, north, yaw_deg % 360.0, arc, right))
        car.fix_latlon = (lat, lon)
        return True

    def add_status(
        self, name: str, stamp_s: float, speed_mps: float, range_m: float, wall_s: float
    ) -> None:
        """One ``status``: its stamp, the wheel speed (odometry) and the measured range."""
        car = self._car(name)
        car.status_wall_s = wall_s
        if not math.isfinite(stamp_s):
            return
        speed = speed_mps if math.isfinite(speed_mps) else 0.0
        if car.odometry and stamp_s >= car.odometry[-1][0]:
            t_prev, s_prev = car.odometry[-1]
            prev_speed = car.status[1] if car.status is not None else speed
            dt = min(stamp_s - t_prev, 0.5)  # a gap is not integrated at full length
            car.odometry.append((stamp_s, s_prev + 0.5 * (speed + prev_speed) * dt))
        else:
            if car.odometry:  # the car's clock went back: its wheel distances start again
                car.odometry_epoch += 1
            car.odometry.clear()
            car.odometry.append((stamp_s, 0.0))
        car.status = (stamp_s, speed, range_m)

    def set_gps_mode(self, name: str, gps_mode: bool | None) -> None:
        self._car(name).gps_mode = gps_mode

    def add_truth(
        self, name: str, stamp_s: float, lat: float, lon: float, yaw_deg: float, wall_s: float
    ) -> None:
        if not all(math.isfinite(x) for x in (stamp_s, lat, lon, yaw_deg)):
            return
        car = self._car(name)
        east, north = self._local(lat, lon)
        car.truth = (stamp_s, east, north, yaw_deg % 360.0)
        car.truth_wall_s = wall_s

    # Placing --------------------------------------------------------------------------------

    def _odometry(self, car: _Car) -> FloatArray | None:
        """The car's odometry as an array (stamp s, wheel distance m), None before any."""
        if len(car.odometry) < 1:
            return None
        odo = self._arrays.get(("odometry", id(car)))
        if odo is None:
            odo = self._arrays["odometry", id(car)] = np.asarray(car.odometry, dtype=np.float64)
        return odo

    def _fixes(self, car: _Car) -> FloatArray:
        """The car's fixes as an array (the columns of ``_Car.fixes``)."""
        fixes = self._arrays.get(("fixes", id(car)))
        if fixes is None:
            fixes = self._arrays["fixes", id(car)] = np.asarray(car.fixes, dtype=np.float64)
        return fixes

    def _wheel_at(self, car: _Car, when: float) -> float:
        """``_wheels_at`` for one instant (most calls: numpy's per-call cost dominates)."""
        odo = self._odometry(car)
        if odo is None:
            return 0.0
        t0, t1 = odo[0, 0], odo[-1, 0]
        speed = car.status[1] if car.status is not None else 0.0
        if when < t0:
            return float(odo[0, 1] - speed * (t0 - when))
        if when > t1:
            return float(odo[-1, 1] + speed * (when - t1))
        return float(np.interp(when, odo[:, 0], odo[:, 1]))

    def _wheels_at(self, car: _Car, when: FloatArray) -> FloatArray:
        """The car's wheel distance (metres since its odometry began) at each of ``when``."""
        odo = self._odometry(car)
        if odo is None:
            return np.zeros_like(when)
        t, s = odo[:, 0], odo[:, 1]
        speed = car.status[1] if car.status is not None else 0.0
        inside = np.interp(when, t, s)
        # Before the first sample or after the last: at the nearest end's speed.
        out: FloatArray = np.where(
            when < t[0],
            s[0] - speed * (t[0] - when),
            np.where(when > t[-1], s[-1] + speed * (when - t[-1]), inside),
        )
        return out

    def _distance_since(self, car: _Car, t_from: FloatArray, t_to: float) -> FloatArray:
        """Wheel distance covered between each of ``t_from`` and ``t_to``, metres."""
        result: FloatArray = self._wheel_at(car, t_to) - self._wheels_at(car, t_from)
        return result

    def _by_gps(self, name: str, car: _Car) -> Placement | None:
        if not car.fixes:
            return None
        fixes = self._fixes(car)
        newest = float(fixes[-1, 0])
        at = car.status[0] if car.status is not None else newest
        if at - newest > FIX_FRESH_S:
            return None
        on_track = self.track is not None and bool(np.all(np.isfinite(fixes[:, 4])))
        window_s = TRACK_WINDOW_S if on_track else SMOOTH_WINDOW_S
        keep = (fixes[:, 0] >= at - window_s) & (fixes[:, 0] <= at + FIX_FRESH_S)
        window = fixes[keep]
        if not window.size:
            return None
        heading_now = _circular_mean_deg(window[-5:, 3])
        if on_track:
            return self._on_track(name, car, window, heading_now, at)
        travelled = self._distance_since(car, window[:, 0], at)
        # The chord of an arc from each fix to now points along the mean of both headings.
        mid = np.radians(window[:, 3]) + 0.5 * _wrap_rad(
            math.radians(heading_now) - np.radians(window[:, 3])
        )
        east = float(np.mean(window[:, 1] + travelled * np.sin(mid)))
        north = float(np.mean(window[:, 2] + travelled * np.cos(mid)))
        return _by_fixes(name, east, north, heading_now, at, math.nan, window, SMOOTH_WINDOW_S)

    def _on_track(
        self, name: str, car: _Car, window: FloatArray, heading_now: float, at: float
    ) -> Placement:
        """The fixes smoothed in the track's frame (``_reckon``) at the car's latest status."""
        track = self.track
        assert track is not None
        east, north, arc_m = self._reckon(car, window, at, heading_now)
        return _by_fixes(name, east, north, heading_now, at, arc_m, window, TRACK_WINDOW_S)

    def _reckon(
        self, car: _Car, window: FloatArray, when: float, heading_deg: float
    ) -> tuple[float, float, float]:
        """(east, north, arc) of a GPS car at ``when``: the mean of ``window``'s fixes, each
        carried to ``when`` in the track's frame (arc along the path, offset to its right).

        Carried by dead reckoning: the wheels' distance from one fix to the next, split along
        and across the path by the car's heading against the path's there (the mean of the
        two fixes' yaws); before the first fix and after the last, by that fix's yaw. A fix's
        own noise is a metre; the reckoning's, over a few seconds, centimetres (the yaw's
        degree of noise on each 0.2 m step), so the window holds ``TRACK_WINDOW_S`` of fixes
        where the plane's smoothing (``SMOOTH_WINDOW_S``, each fix carried along a chord)
        could not: the car's offset from the path changes within seconds, and a chord's
        heading error grows with its length. For an instant in the past (the range chain's
        trail) the window holds fixes from both sides of it."""
        track = self.track
        assert track is not None
        t, yaw, arc, right = window[:, 0], window[:, 3], window[:, 4], window[:, 5]
        j = min(max(int(np.searchsorted(t, when, side="right")) - 1, 0), t.size - 1)
        tangent = float(track.tangent_deg(np.array([arc[j]]))[0])
        sign = 1.0 if math.cos(math.radians(heading_deg - tangent)) >= 0.0 else -1.0
        if track.closed:  # unwrapped around the fix nearest ``when``, across the start line
            half = 0.5 * track.length_m
            arc = arc[j] + (arc - arc[j] + half) % track.length_m - half
        wheels = self._wheels_at(car, np.append(t, when))
        # Step k: fix k to fix k+1 (the last: on to its own yaw); heading against the path.
        heading = np.radians(np.append(yaw[:-1] + 0.5 * _wrap_deg(yaw[1:] - yaw[:-1]), yaw[-1]))
        path_heading = np.radians(track.tangent_deg(np.append(0.5 * (arc[:-1] + arc[1:]), arc[-1])))
        if sign < 0.0:  # driven against the arc: the path's direction of travel
            path_heading = path_heading + math.pi
        along_per_m = sign * np.cos(heading - path_heading)
        right_per_m = np.sin(heading - path_heading)
        step = np.diff(wheels[:-1])
        along = np.concatenate([[0.0], np.cumsum(step * along_per_m[:-1])])  # at each fix
        across = np.concatenate([[0.0], np.cumsum(step * right_per_m[:-1])])
        rest = wheels[-1] - wheels[j]  # fix j on to ``when`` (negative: back from it)
        along_when = along[j] + rest * along_per_m[j]
        across_when = across[j] + rest * right_per_m[j]
        s = float(np.mean(arc + along_when - along))
        offset = float(np.mean(right + across_when - across))
        east, north, _ = track.offset_point(s, offset)
        return east, north, s % track.length_m if track.closed else s

    def _on_trail(
        self, ahead_name: str, ahead: Placement, stamp_s: float, back_m: float
    ) -> tuple[float, float, float] | None:
        """Where the car ahead (the range chain's anchor) was when its wheels were ``back_m``
        short of where they are at ``stamp_s`` (its odometry says when, its trail where), with
        its heading then; None when it has not driven that far since its trail began.

        By the wheel distance rather than by walking the trail's polyline: the trail is made
        of smoothed fixes, still a few centimetres noisy, and a car standing still leaves a
        tangle of them that a walk would count as distance. An anchor on GPS with a track is
        not looked up on its trail but reckoned from its fixes on both sides of that instant
        (``_reckoned_back``): the trail holds what the map knew then, the fixes since know
        more."""
        car = self._cars.get(ahead_name)
        if car is not None and ahead.source == "gps" and self.track is not None and car.fixes:
            fixes = self._fixes(car)
            if np.all(np.isfinite(fixes[:, 4])):
                return self._reckoned_back(car, fixes, stamp_s, back_m)
        if car is None or not car.trail:
            return None
        cached = self._trail_arrays.get(ahead_name)
        if cached is None:  # once per anchor and ``place``, whatever hangs on it
            points = np.asarray(
                [*car.trail, (ahead.stamp_s, ahead.east_m, ahead.north_m, ahead.heading_deg)],
                dtype=np.float64,
            )
            points = points[np.argsort(points[:, 0], kind="stable")]
            cached = self._trail_arrays[ahead_name] = (points, self._wheels_at(car, points[:, 0]))
        points, wheels = cached
        # Falls as t grows.
        ahead_by = self._wheel_at(car, stamp_s) - wheels
        behind = np.flatnonzero(ahead_by >= back_m)
        if not behind.size or behind[-1] == points.shape[0] - 1:
            return None
        j = int(behind[-1])
        d0, d1 = float(ahead_by[j]), float(ahead_by[j + 1])
        u = (d0 - back_m) / (d0 - d1) if d0 > d1 else 0.0
        p0, p1 = points[j], points[j + 1]
        turn = (p1[3] - p0[3] + 180.0) % 360.0 - 180.0
        return (
            float(p0[1] + u * (p1[1] - p0[1])),
            float(p0[2] + u * (p1[2] - p0[2])),
            float((p0[3] + u * turn) % 360.0),
        )

    def _reckoned_back(
        self, car: _Car, fixes: FloatArray, stamp_s: float, back_m: float
    ) -> tuple[float, float, float] | None:
        """The GPS anchor (east, north, heading) at the instant its wheels were ``back_m``
        short of where they are at ``stamp_s``, from its fixes within ``TRACK_WINDOW_S`` on
        both sides of it (``_reckon``); None when it has not driven that far since its
        odometry and fixes began."""
        odo = self._odometry(car)
        if odo is None:
            return None
        target = self._wheel_at(car, stamp_s) - back_m
        wheels = self._arrays.get(("passage", id(car)))
        if wheels is None:  # a car backing up: its first passage
            wheels = self._arrays["passage", id(car)] = np.maximum.accumulate(odo[:, 1])
        if target < wheels[0]:
            return None
        when = float(np.interp(target, wheels, odo[:, 0]))
        if when < fixes[0, 0]:
            return None
        window = fixes[np.abs(fixes[:, 0] - when) <= TRACK_WINDOW_S]
        if not window.size:
            return None
        nearest = window[np.argsort(np.abs(window[:, 0] - when))[:5]]
        heading = _circular_mean_deg(nearest[:, 3])
        east, north, _ = self._reckon(car, window, when, heading)
        return east, north, heading

    def _smoothed_back(
        self, car: _Car, anchor_name: str, anchor: _Car, stamp: float, back_m: float
    ) -> tuple[float, int]:
        """``back_m`` (this status' ranges) averaged with the follower's range placements of
        the last ``RANGE_SMOOTH_S``, each carried forward by its own wheels since: (the
        distance behind the anchor at ``stamp``, samples averaged). A placement is kept as
        the anchor's wheel distance at the follower's place, so the anchor moving on does
        not age it."""
        key = (anchor_name, anchor.odometry_epoch)
        samples = car.range_samples
        if car.range_anchor != key:
            samples.clear()  # another anchor, or its distances started again
            car.range_anchor = key
        anchor_now = self._wheel_at(anchor, stamp)
        own_now = self._wheel_at(car, stamp)
        if samples and stamp < samples[-1][0]:
            samples.clear()  # the follower's clock went back
        if not samples or stamp > samples[-1][0]:
            samples.append((stamp, anchor_now - back_m, own_now))
        rows = np.asarray(samples, dtype=np.float64)
        rows = rows[rows[:, 0] >= stamp - RANGE_SMOOTH_S]
        place = float(np.mean(rows[:, 1] + (own_now - rows[:, 2])))
        return anchor_now - place, int(rows.shape[0])

    def _by_range(
        self, name: str, car: _Car, ahead_name: str, ahead: Placement, placed: list[Placement]
    ) -> Placement:
        def none(why: str) -> Placement:
            return Placement(name, "none", why)

        if car.status is None:
            return none("no status yet")
        stamp, _, range_m = car.status
        if not math.isfinite(range_m) or range_m <= 0.0:
            return none("no range to the car ahead")
        if ahead.source == "none":
            return none(f"the car ahead ({ahead_name}) is not placed")
        # From the nearest fix ahead, by the sum of the ranges in between: each follower
        # carries the anchor's error and the ranges', never the placements of the cars
        # between.
        link = range_m + self.car_length_m
        if ahead.source == "range" and ahead.anchor:
            anchor_name, back = ahead.anchor, ahead.back_m + link
        else:
            anchor_name, back = ahead_name, link
        anchor = next((p for p in placed if p.name == anchor_name), ahead)
        anchor_car = self._cars.get(anchor_name)
        if anchor_car is None:
            return none(f"the car ahead ({ahead_name}) is not placed")
        smoothed, samples = self._smoothed_back(car, anchor_name, anchor_car, stamp, back)

        def by_range(
            east: float, north: float, heading: float, arc: float, along: str
        ) -> Placement:
            return Placement(name, "range", "", east, north, heading, stamp, arc,
                             behind=ahead_name, along=along, range_m=float(range_m),
                             anchor=anchor_name, back_m=back, samples=samples)  # fmt: skip

        on_trail = self._on_trail(anchor_name, anchor, stamp, smoothed)
        if on_trail is not None:
            east, north, heading = on_trail
            arc = self.track.project(east, north)[0] if self.track is not None else math.nan
            return by_range(east, north, heading, arc, "trail")
        if self.track is None:
            return none("no track to place it on (no path_file, or not on this machine)")
        if not math.isfinite(anchor.arc_m):
            return none(f"the car ahead ({anchor_name}) is not on the track")
        anchor_speed = anchor_car.status[1] if anchor_car.status else 0.0
        shift = min(max(stamp - anchor.stamp_s, -MAX_SHIFT_S), MAX_SHIFT_S)
        # Which way along the path the platoon drives: the anchor's heading against the
        # path's at its point (a path driven backwards has a negative lookahead).
        tangent = self.track.point_at(anchor.arc_m)[2]
        forward = math.cos(math.radians(anchor.heading_deg - tangent)) >= 0.0
        sign = 1.0 if forward else -1.0
        s = anchor.arc_m + sign * (anchor_speed * shift - smoothed)
        east, north, heading = self.track.point_at(s)
        if not forward:
            heading = (heading + 180.0) % 360.0
        arc = s % self.track.length_m if self.track.closed else s
        return by_range(east, north, heading, arc, "path")

    def _remember_trail(self, name: str, placed: Placement) -> None:
        car = self._cars.get(name)
        if car is None or placed.source == "none":
            return
        point = (placed.stamp_s, placed.east_m, placed.north_m, placed.heading_deg)
        if car.trail:
            t, e, n, _ = car.trail[-1]
            moved = math.hypot(point[1] - e, point[2] - n)
            if point[0] < t or moved > TRAIL_JUMP_M:
                car.trail.clear()  # a restart, or a jump: that trail leads nowhere
            elif moved < TRAIL_STEP_M:
                return
        car.trail.append(point)

    def _truth(self, car: _Car, wall_s: float) -> dict[str, float] | None:
        if car.truth is None or wall_s - car.truth_wall_s > TRUTH_FRESH_S:
            return None
        stamp, east, north, yaw = car.truth
        out = {"x": round(east, 3), "y": round(north, 3), "heading": round(yaw, 1),
               "stamp_s": round(stamp, 3)}  # fmt: skip
        if self.track is not None:
            out["path_error_m"] = round(self.track.project(east, north)[1], 3)
        return out

    def place(self, order: list[str], wall_s: float) -> list[Placement]:
        """Every car of ``order`` (platoon order, leader first), placed."""
        self._arrays, self._trail_arrays = {}, {}
        out: list[Placement] = []
        for k, name in enumerate(order):
            car = self._cars.get(name)
            # A silent car stays where it was last placed, drawn stale: the page says how long
            # (the simulator's whole world stalls with a loaded machine, and so does its car).
            if car is None or car.status is None:
                placed = Placement(name, "none", "no status yet")
            elif car.gps_mode is not False and (gps := self._by_gps(name, car)) is not None:
                placed = gps
            elif k == 0:
                # A leader that does not steer on GPS: a fix is still a fix.
                placed = self._by_gps(name, car) or Placement(name, "none", "no recent GPS fix")
            else:
                placed = self._by_range(name, car, order[k - 1], out[k - 1], out)
                if placed.source == "none":  # cannot hang it on the car ahead: its own fix
                    placed = self._by_gps(name, car) or placed
            truth = self._truth(car, wall_s) if car is not None else None
            silent = wall_s - car.status_wall_s if car is not None and car.status else 0.0
            out.append(dataclasses.replace(placed, truth=truth, silent_s=silent))
        # After placing every car: a follower walks the trail its car ahead had before now.
        for placed in out:
            self._remember_trail(placed.name, placed)
        self._arrays, self._trail_arrays = {}, {}
        return out

    def view(self, order: list[str], wall_s: float) -> dict[str, Any]:
        """JSON-ready: the frame, the track's identity, every car's placement."""
        return {
            "frame": self._frame.as_dict() if self._frame is not None else None,
            "track": (
                {
                    "file": self.track_file,
                    "closed": self.track.closed,
                    "length_m": round(self.track.length_m, 2),
                    "id": self.track_id,
                }
                if self.track is not None
                else None
            ),
            "track_error": self.track_error,
            "car_length_m": self.car_length_m,
            "cars": [p.as_dict() for p in self.place(order, wall_s)],
        }

    @property
    def track_id(self) -> str:
        """Changes when the track does (the page fetches the outline again)."""
        if self.track is None:
            return ""
        return f"{self.track_file}:{self.track.east.size}:{self.track.length_m:.3f}"


def _by_fixes(
    name: str,
    east: float,
    north: float,
    heading: float,
    at: float,
    arc: float,
    window: FloatArray,
    window_s: float,
) -> Placement:
    """A ``gps`` placement from ``window``'s fixes, smoothed over ``window_s``."""
    fixes = int(window.shape[0])
    return Placement(name, "gps", "", east, north, heading, at, arc, fixes=fixes, window_s=window_s)


def _wrap_deg(angle: Any) -> Any:
    return (angle + 180.0) % 360.0 - 180.0


def _wrap_rad(angle: Any) -> Any:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi
