"""The path's closest point and path error answer what the whole-track numpy form answers.

``GeoPath`` answers both queries from the few points and segments near the position (its cell
index, ``path._Near``) and asks the whole track only when those cannot decide. The reference
here is the whole-track form, computed over every point and segment as before the index: the
same index (the first on a tie) and the same error to the last bit, on both shipped tracks,
for positions on, near and far from the track, on cell corners and on the points themselves.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sats_car_ros.path import NEAR_CELL_M, GeoPath
from sats_car_ros.track import load_track


def reference_closest(path: GeoPath, lat: float, lon: float) -> int:
    d = np.abs(path.lat - lat) * path.m_lat + np.abs(path.lon - lon) * path.m_lon
    return int(np.argmin(d))


def reference_error(path: GeoPath, lat: float, lon: float) -> float:
    return float(np.sqrt(np.min(path._segment_distances2(lat, lon))))


def positions(path: GeoPath, seed: int) -> list[tuple[float, float]]:
    rng = np.random.default_rng(seed)
    out = []
    for spread in (0.3, 1.5, 4.0, 40.0):  # on the track, GPS noise, off it, far away
        i = rng.integers(0, path.lat.size, 600)
        north = rng.normal(0.0, spread, i.size)
        east = rng.normal(0.0, spread, i.size)
        out += [
            (float(path.lat[k] + n / path.m_lat), float(path.lon[k] + e / path.m_lon))
            for k, n, e in zip(i, north, east, strict=True)
        ]
    out += [(float(a), float(b)) for a, b in zip(path.lat[::7], path.lon[::7], strict=True)]
    # Cell corners near the track: a position on a cell's edge.
    for k in rng.integers(0, path.lat.size, 100):
        n = math.floor(float(path.north[k]) / NEAR_CELL_M) * NEAR_CELL_M
        e = math.floor(float(path.east[k]) / NEAR_CELL_M) * NEAR_CELL_M
        out.append((path._lat0 + n / path.m_lat, path._lon0 + e / path.m_lon))
    return out


@pytest.mark.parametrize("track", ["recorded", "stadium"])
def test_closest_point_and_path_error_are_the_whole_tracks(track: str) -> None:
    path = load_track(track)
    points = positions(path, seed=len(track))
    decided = 0
    for lat, lon in points:
        assert path.closest_index(lat, lon) == reference_closest(path, lat, lon), (lat, lon)
        assert path.path_error_m(lat, lon) == reference_error(path, lat, lon), (lat, lon)
        decided += path._near_index().closest_index(path, lat, lon) >= 0
    # Most positions near the track are decided by the index (it is not always the fallback),
    # and those far away are not (the fallback is exercised too).
    assert 0.6 * len(points) > decided > 0.4 * len(points)
    lat = np.array([p[0] for p in points])
    lon = np.array([p[1] for p in points])
    want = [reference_error(path, a, b) for a, b in points]
    assert path.path_errors_m(lat, lon).tolist() == want


def test_an_open_path_and_a_point_beside_its_ends() -> None:
    lat = 41.75 + np.arange(30) * 4e-6  # 0.44 m apart, due north, open
    lon = np.full(30, -111.8)
    path = GeoPath(lat, lon, closed=False)
    for dlat, dlon in [(-2e-5, 0.0), (2e-4, 0.0), (6e-5, 1e-5), (6e-5, -3e-6), (0.0, 0.0)]:
        a, b = float(lat[0] + dlat), float(lon[0] + dlon)
        assert path.closest_index(a, b) == reference_closest(path, a, b)
        assert path.path_error_m(a, b) == reference_error(path, a, b)
    assert path.path_error_m(math.nan, -111.8) != path.path_error_m(math.nan, -111.8)  # NaN


def test_a_path_of_long_segments_is_asked_whole() -> None:
    """A 100 m square of four points: no index (each segment would fill hundreds of cells),
    the same answers from the whole path."""
    lat = 41.75 + np.array([0.0, 9e-4, 9e-4, 0.0])
    lon = -111.8 + np.array([0.0, 0.0, 1.2e-3, 1.2e-3])
    path = GeoPath(lat, lon, closed=True)
    for dlat, dlon in [(1e-4, 1e-5), (4e-4, 6e-4), (9.1e-4, 3e-4), (-5e-5, -5e-5)]:
        a, b = float(lat[0] + dlat), float(lon[0] + dlon)
        assert path.closest_index(a, b) == reference_closest(path, a, b)
        assert path.path_error_m(a, b) == reference_error(path, a, b)
    assert not path._near_index().segments and not path._near_index().points
