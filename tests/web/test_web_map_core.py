"""The track map's core (``sats_car_ros.track_map``), no ROS: placing cars from what they say.

A car driven along the recorded oval (the original's path.csv) at known positions; the map
gets what the real cars send (GPS fixes with the thesis' 1 m of noise at 50 Hz, statuses at
10 Hz with the wheel speed and the range) and must put each car where it is.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from sats_car_ros.path import GeoPath
from sats_car_ros.track import default_track_file
from sats_car_ros.track_map import CAR_LENGTH_M, FleetMap, TrackGeometry


@pytest.fixture(scope="module")
def path() -> GeoPath:
    return GeoPath.from_csv(default_track_file())


def drive(
    geometry: TrackGeometry, s0: float, speed: Callable[[float], float], t: np.ndarray
) -> np.ndarray:
    """(east, north, heading) along the path from arc ``s0``; ``speed(t)`` integrated."""
    dt = np.diff(t, prepend=t[0])
    s = s0 + np.cumsum([speed(x) * d for x, d in zip(t, dt, strict=True)])
    return np.array([geometry.point_at(float(x)) for x in s])


def to_latlon(geometry: TrackGeometry, east: float, north: float) -> tuple[float, float]:
    m_lat, m_lon = geometry.frame.scale
    return geometry.frame.lat0_deg + north / m_lat, geometry.frame.lon0_deg + east / m_lon


def feed(
    fmap: FleetMap,
    name: str,
    geometry: TrackGeometry,
    poses: np.ndarray,
    t: np.ndarray,
    speeds: np.ndarray,
    rng: np.random.Generator,
    noise_m: float = 1.0,
    ranges: np.ndarray | None = None,
    gps: bool = True,
) -> list[tuple[float, float, float]]:
    """Fixes every step (50 Hz), a status every 5th; returns (stamp, east, north) truths at
    the statuses."""
    truths = []
    for k, (stamp, (e, n, heading)) in enumerate(zip(t, poses, strict=True)):
        if gps:
            lat, lon = to_latlon(geometry, e + noise_m * rng.standard_normal(),
                                 n + noise_m * rng.standard_normal())  # fmt: skip
            fmap.add_fix(name, float(stamp), lat, lon, heading + rng.standard_normal())
        if k % 5 == 0:
            r = float(ranges[k]) if ranges is not None else math.nan
            fmap.add_status(name, float(stamp), float(speeds[k]), r, wall_s=float(stamp))
            truths.append((float(stamp), float(e), float(n)))
    return truths


def test_projection_and_point_at_agree_on_the_oval(path: GeoPath) -> None:
    g = TrackGeometry(path)
    assert g.closed and g.length_m == pytest.approx(404.8, abs=1.0)
    for s in np.linspace(0.0, g.length_m, 37, endpoint=False):
        e, n, _ = g.point_at(float(s))
        arc, off = g.project(e, n)
        assert off < 1e-6
        assert min(abs(arc - s), g.length_m - abs(arc - s)) < 1e-6
    # Wraps on a closed path: one lap further is the same point.
    assert g.point_at(10.0)[:2] == pytest.approx(g.point_at(10.0 + g.length_m)[:2])


def test_gps_smoothing_takes_a_metre_of_noise_below_half_a_metre(path: GeoPath) -> None:
    g = TrackGeometry(path)
    fmap = FleetMap()
    fmap.set_track(path)
    fmap.set_gps_mode("bb1", True)
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 30.0, 0.02)
    speed = lambda x: min(2.0, 0.5 * x)  # noqa: E731 - accelerates from rest at 0.5 m/s^2
    poses = drive(g, 50.0, speed, t)
    speeds = np.array([speed(x) for x in t])
    errors, raw = [], []
    for k, stamp in enumerate(t):
        e, n, heading = poses[k]
        ne, nn = rng.standard_normal(2)
        lat, lon = to_latlon(g, e + ne, n + nn)
        fmap.add_fix("bb1", float(stamp), lat, lon, heading + rng.standard_normal())
        if k % 5 == 0:
            fmap.add_status("bb1", float(stamp), float(speeds[k]), 8.0, wall_s=float(stamp))
            if stamp >= 2.0:  # a full window of fixes
                (placed,) = fmap.place(["bb1"], wall_s=float(stamp))
                assert placed.source == "gps" and placed.stamp_s == pytest.approx(stamp)
                errors.append(math.hypot(placed.east_m - e, placed.north_m - n))
                raw.append(math.hypot(ne, nn))
    # Each fix alone is 1.25 m off on average; the smoothed position, while the car
    # accelerates from rest and then cruises through both curves of the oval, within 0.5 m.
    assert np.mean(raw) > 1.0
    assert max(errors) < 0.5, max(errors)
    assert np.mean(errors) < 0.15


def test_followers_hang_on_the_car_ahead_by_their_range(path: GeoPath) -> None:
    g = TrackGeometry(path)
    fmap = FleetMap()
    fmap.set_track(path)
    rng = np.random.default_rng(5)
    t = np.arange(0.0, 12.0, 0.02)
    gap = 1.0  # bumper to bumper
    speeds = np.full(t.size, 2.0)
    lead = drive(g, 120.0, lambda x: 2.0, t)
    # bb2's statuses and fixes come 0.04 s after bb1's: where it is then.
    second = drive(g, 120.0 - gap - CAR_LENGTH_M + 2.0 * 0.04, lambda x: 2.0, t)
    third = drive(g, 120.0 - 2 * (gap + CAR_LENGTH_M), lambda x: 2.0, t)
    fmap.set_gps_mode("bb1", True)
    fmap.set_gps_mode("bb2", False)  # fixes come (the SIL's boards all have GPS): not used
    fmap.set_gps_mode("bb3", False)
    feed(fmap, "bb1", g, lead, t, speeds, rng)
    truth2 = feed(fmap, "bb2", g, second, t + 0.04, speeds, rng, ranges=np.full(t.size, gap))
    truth3 = feed(fmap, "bb3", g, third, t, speeds, rng, ranges=np.full(t.size, gap), gps=False)
    lead_p, p2, p3 = fmap.place(["bb1", "bb2", "bb3"], wall_s=float(t[-1]))
    assert (lead_p.source, p2.source, p3.source) == ("gps", "range", "range")
    assert (p2.behind, p3.behind) == ("bb1", "bb2")
    # Placed for its own stamp, the car ahead carried forward to it.
    _, e2, n2 = truth2[-1]
    assert p2.stamp_s == pytest.approx(truth2[-1][0])
    assert math.hypot(p2.east_m - e2, p2.north_m - n2) < 0.3
    _, e3, n3 = truth3[-1]
    assert math.hypot(p3.east_m - e3, p3.north_m - n3) < 0.35


def test_a_platoon_driving_the_path_backwards_is_placed_behind_the_other_way(
    path: GeoPath,
) -> None:
    g = TrackGeometry(path)
    fmap = FleetMap()
    fmap.set_track(path)
    e1, n1, heading = g.point_at(200.0)
    lat, lon = to_latlon(g, e1, n1)
    for k in range(60):
        fmap.add_fix("bb1", k * 0.02, lat, lon, (heading + 180.0) % 360.0)
    fmap.add_status("bb1", 1.18, 0.0, 8.0, wall_s=1.0)
    fmap.add_status("bb2", 1.18, 0.0, 1.0, wall_s=1.0)
    _, p2 = fmap.place(["bb1", "bb2"], wall_s=1.0)
    assert p2.source == "range"
    assert p2.arc_m == pytest.approx(200.0 + 1.0 + CAR_LENGTH_M, abs=0.05)


def test_what_cannot_be_placed_says_why(path: GeoPath) -> None:
    fmap = FleetMap()
    assert fmap.place(["bb1"], 0.0)[0].why == "no status yet"
    fmap.add_status("bb1", 1.0, 1.0, 5.0, wall_s=0.0)
    fmap.add_status("bb2", 1.0, 1.0, 1.0, wall_s=0.0)
    lead, follower = fmap.place(["bb1", "bb2"], 0.5)
    assert lead.source == "none" and "GPS" in lead.why
    assert follower.source == "none" and "(bb1) is not placed" in follower.why
    # The leader has a fix, but there is no track and no trail yet to hang bb2 on.
    fmap.add_fix("bb1", 1.0, 41.76, -111.82, 0.0)
    lead, follower = fmap.place(["bb1", "bb2"], 0.5)
    assert lead.source == "gps" and "no track" in follower.why
    silent = fmap.place(["bb1", "bb2"], 10.0)[0]
    assert silent.source == "gps" and silent.as_dict()["stale"] and silent.silent_s == 10.0
    fmap.set_track(path)
    fmap.add_status("bb3", 1.0, 1.0, math.nan, wall_s=0.0)
    assert "no range" in fmap.place(["bb2", "bb3"], 0.5)[1].why


def offset(geometry: TrackGeometry, pose: np.ndarray, right_m: float) -> np.ndarray:
    """Poses moved ``right_m`` to the right of the path, square to its direction over 2 m of
    arc (the recorded path has a kink near 174 m, a glitch of the recording: one segment's
    own heading would make the offset line jump there)."""
    out = []
    for e, n, _ in pose:
        s, _ = geometry.project(float(e), float(n))
        e0, n0, _ = geometry.point_at(s - 1.0)
        e1, n1, _ = geometry.point_at(s + 1.0)
        h = math.atan2(e1 - e0, n1 - n0)
        out.append((e + right_m * math.cos(h), n - right_m * math.sin(h), math.degrees(h) % 360))
    return np.array(out)


def wandering(geometry: TrackGeometry, s0: float, t: np.ndarray) -> np.ndarray:
    """(east, north, heading of travel) at 2 m/s along the path from ``s0``, swinging up to
    0.4 m either side of it every 12 s (a path-following car's error on its GPS)."""
    centre = drive(geometry, s0, lambda x: 2.0, t)
    right = 0.4 * np.sin(2.0 * math.pi * t / 12.0)
    moved = np.array(
        [offset(geometry, centre[k : k + 1], float(r))[0] for k, r in enumerate(right)]
    )
    de, dn = np.gradient(moved[:, 0]), np.gradient(moved[:, 1])
    moved[:, 2] = np.degrees(np.arctan2(de, dn)) % 360.0
    return moved


def test_gps_at_10_hz_smoothed_in_the_tracks_frame(path: GeoPath) -> None:
    """The car's real rate (the hub's ``gps_period_s``: a fix every 0.1 s, 1 m of noise, the
    yaw a degree): on the track, the fixes carried by dead reckoning in its frame put a car
    that wanders 0.4 m either side of the path within 0.45 m, 0.2 m on average, once round
    the oval's curves; the same fixes smoothed in the plane (a map without the track), worse."""
    g = TrackGeometry(path)
    t = np.arange(0.0, 80.0, 0.02)
    truth = wandering(g, 20.0, t)
    errors: dict[str, list[float]] = {"track": [], "plane": []}
    for kind, found in errors.items():
        fmap = FleetMap()
        if kind == "track":
            fmap.set_track(path)
        fmap.set_gps_mode("bb1", True)
        rng = np.random.default_rng(5)
        for k, stamp in enumerate(t):
            e, n, heading = truth[k]
            if k % 5:
                continue  # a fix and a status every 0.1 s
            lat, lon = to_latlon(g, e + rng.standard_normal(), n + rng.standard_normal())
            fmap.add_fix("bb1", float(stamp), lat, lon, heading + rng.standard_normal())
            fmap.add_status("bb1", float(stamp), 2.0, 8.0, wall_s=float(stamp))
            if stamp >= 12.0:  # a full window
                (placed,) = fmap.place(["bb1"], wall_s=float(stamp))
                frame = fmap.frame
                assert placed.source == "gps" and frame is not None
                east, north = frame.to_local(*to_latlon(g, e, n))
                found.append(math.hypot(placed.east_m - east, placed.north_m - north))
    track, plane = np.array(errors["track"]), np.array(errors["plane"])
    print(f"10 Hz fixes: track frame max {track.max():.3f} mean {track.mean():.3f}; "
          f"plane max {plane.max():.3f} mean {plane.mean():.3f} (m)")  # fmt: skip
    assert track.max() < 0.45, track.max()
    assert track.mean() < 0.2, track.mean()
    assert track.mean() < 0.75 * plane.mean(), (track.mean(), plane.mean())


def test_a_follower_drives_where_the_car_ahead_drove_not_on_the_centre_line(
    path: GeoPath,
) -> None:
    """The leader 0.4 m off the path (its GPS noise makes it wander so): the follower behind it
    is 0.4 m off too, and the map, walking the leader's trail, puts it there."""
    g = TrackGeometry(path)
    fmap = FleetMap()
    fmap.set_track(path)
    fmap.set_gps_mode("bb1", True)
    fmap.set_gps_mode("bb2", False)
    rng = np.random.default_rng(11)
    gap = 1.0
    t = np.arange(0.0, 20.0, 0.02)
    lead = offset(g, drive(g, 150.0, lambda x: 2.0, t), 0.4)
    second = offset(g, drive(g, 150.0 - gap - CAR_LENGTH_M, lambda x: 2.0, t), 0.4)
    errors, along = [], set()
    for k, stamp in enumerate(t):
        e, n, heading = lead[k]
        lat, lon = to_latlon(g, e + rng.standard_normal(), n + rng.standard_normal())
        fmap.add_fix("bb1", float(stamp), lat, lon, heading + rng.standard_normal())
        if k % 5 == 0:
            fmap.add_status("bb1", float(stamp), 2.0, 8.0, wall_s=float(stamp))
            fmap.add_status("bb2", float(stamp), 2.0, gap, wall_s=float(stamp))
            _, p2 = fmap.place(["bb1", "bb2"], wall_s=float(stamp))  # the page's 10 Hz
            if stamp >= 4.0:
                along.add(p2.along)
                errors.append(math.hypot(p2.east_m - second[k, 0], p2.north_m - second[k, 1]))
    assert along == {"trail"}
    assert max(errors) < 0.35, max(errors)
    assert np.mean(errors) < 0.15
    # On the centre line instead it would be the whole 0.4 m off, all the time.
    assert g.project(float(second[-1, 0]), float(second[-1, 1]))[1] == pytest.approx(0.4, abs=0.05)


def test_fixes_that_cannot_be_positions_are_refused() -> None:
    fmap = FleetMap()
    assert not fmap.add_fix("bb1", 1.0, math.nan, 10.0, 0.0)
    assert not fmap.add_fix("bb1", 1.0, 0.0, 0.0, 0.0)  # a receiver without a solution
    assert not fmap.add_fix("bb1", 1.0, 91.0, 10.0, 0.0)
    assert fmap.frame is None  # nothing became the origin
    assert fmap.add_fix("bb1", 1.0, 41.76, -111.82, 370.0)
    fmap.add_status("bb1", 1.0, 0.0, 1.0, wall_s=0.0)
    (p,) = fmap.place(["bb1"], 0.0)
    # Without a track the first fix is the origin.
    assert (p.source, p.east_m, p.north_m) == ("gps", pytest.approx(0.0), pytest.approx(0.0))
    assert p.heading_deg == pytest.approx(10.0)


def test_the_truth_is_kept_beside_never_mixed_in(path: GeoPath) -> None:
    g = TrackGeometry(path)
    fmap = FleetMap()
    fmap.set_track(path)
    e, n, heading = g.point_at(30.0)
    h = math.radians(heading)
    e, n = e + 3.0 * math.cos(h), n - 3.0 * math.sin(h)  # 3 m to the right of the path
    lat, lon = to_latlon(g, e, n)
    fmap.add_truth("bb1", 2.0, lat, lon, heading, wall_s=0.0)
    fmap.add_status("bb1", 2.0, 1.0, 5.0, wall_s=0.0)
    (p,) = fmap.place(["bb1"], 0.5)
    assert p.source == "none"  # the truth places nothing
    assert p.truth is not None and p.truth["x"] == pytest.approx(e, abs=1e-3)
    assert p.truth["path_error_m"] == pytest.approx(3.0, abs=0.05)
    assert fmap.place(["bb1"], 5.0)[0].truth is None  # stale after 2 s


@pytest.mark.parametrize("page_hz", [10.0, 2.5])
def test_a_platoon_of_four_by_range_carries_the_leaders_error_not_a_sum(
    path: GeoPath, page_hz: float
) -> None:
    """bb1 on GPS, bb2-bb4 by range (5 cm of jitter each, the camera's plate height), their
    statuses at their own instants, the page asking at 10 Hz or, loaded, 2.5 Hz, while the
    platoon speeds up and slows down through a curve. Each follower is placed from bb1's fix
    by the sum of the ranges ahead of it, each range smoothed by the follower's own wheels:
    the last car is no further off than the first follower (hung each on the car ahead, the
    errors of the cars between added up: 0.53 m for the third car of the SIL under load)."""
    g = TrackGeometry(path)
    fmap = FleetMap()
    fmap.set_track(path)
    cars = ("bb1", "bb2", "bb3", "bb4")
    for c in cars:
        fmap.set_gps_mode(c, c == "bb1")
    rng = np.random.default_rng(7)
    gap = 1.0
    t = np.arange(0.0, 40.0, 0.02)
    speed = lambda x: min(2.0, 0.5 * x) * (1.0 + 0.15 * math.sin(0.4 * x))  # noqa: E731
    poses = {c: drive(g, 320.0 - k * (gap + CAR_LENGTH_M), speed, t) for k, c in enumerate(cars)}
    speeds = np.array([speed(x) for x in t])
    late = {c: 2 * k for k, c in enumerate(cars)}  # steps (20 ms) after bb1's status
    every = round(50 / page_hz)
    errors: dict[str, list[float]] = {c: [] for c in cars}
    placed: list[Any] = []
    for k, stamp in enumerate(t):
        e, n, heading = poses["bb1"][k]
        lat, lon = to_latlon(g, e + rng.standard_normal(), n + rng.standard_normal())
        fmap.add_fix("bb1", float(stamp), lat, lon, heading + rng.standard_normal())
        for c in cars:
            if (k - late[c]) % 5 == 0 and k >= late[c]:
                wheels = float(speeds[k]) + 0.02 * rng.standard_normal()
                r = gap + 0.05 * rng.standard_normal() if c != "bb1" else 8.0
                fmap.add_status(c, float(stamp), wheels, r, wall_s=float(stamp))
        if k % every == 0 and stamp >= 8.0:
            placed = fmap.place(list(cars), wall_s=float(stamp))
            for p in placed:
                j = round(p.stamp_s / 0.02)
                te, tn, _ = poses[p.name][j]
                errors[p.name].append(math.hypot(p.east_m - te, p.north_m - tn))
    assert [p.source for p in placed] == ["gps", "range", "range", "range"]
    assert [p.anchor for p in placed[1:]] == ["bb1"] * 3
    assert [p.along for p in placed[1:]] == ["trail"] * 3
    assert placed[3].back_m == pytest.approx(3 * (gap + CAR_LENGTH_M), abs=0.3)
    assert min(p.samples for p in placed[1:]) >= (3 if page_hz < 5 else 8)
    worst = {c: max(v) for c, v in errors.items()}
    mean = {c: float(np.mean(v)) for c, v in errors.items()}
    assert max(worst.values()) < 0.4, worst
    assert mean["bb4"] < mean["bb2"] + 0.03 and mean["bb4"] < 0.15, mean
