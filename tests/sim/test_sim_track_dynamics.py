"""The oval track as data, the vehicle model against its analytic solution, the sensors."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from sats_car_ros.path import GeoPath
from sats_car_ros.track import default_track_file, load_track, oval_latlon, write_csv
from sats_sim.dynamics import CarParams, CarState, Dynamics
from sats_sim.sensors import NoiseParams, SensorModel


@pytest.mark.parametrize(
    ("name", "length_m", "spacing_m"),
    [("recorded", 404.8, (0.399, 0.418)), ("stadium", 405.7, (0.39, 0.41))],
)
def test_shipped_tracks_match_the_facts(
    name: str, length_m: float, spacing_m: tuple[float, float]
) -> None:
    path = load_track(name)
    assert path.closed
    assert path.length_m == pytest.approx(length_m, abs=0.5)
    ns = (path.lat.max() - path.lat.min()) * path.m_lat
    ew = (path.lon.max() - path.lon.min()) * path.m_lon
    assert ns == pytest.approx(151, abs=2) and ew == pytest.approx(93, abs=2)
    assert path.lat.mean() == pytest.approx(41.7594, abs=1e-4)
    assert path.lon.mean() == pytest.approx(-111.8172, abs=1e-4)
    spacing = np.hypot(np.diff(path.north), np.diff(path.east))
    assert spacing_m[0] < spacing.min() and spacing.max() < spacing_m[1]
    # clockwise (negative signed area with x = east, y = north), first segment ~70 deg (ENE)
    area = 0.5 * np.sum(path.east * np.roll(path.north, -1) - np.roll(path.east, -1) * path.north)
    assert area < 0
    first = math.degrees(math.atan2(path.east[1] - path.east[0], path.north[1] - path.north[0]))
    assert first == pytest.approx(70, abs=2)


def test_default_track_is_the_original_recording() -> None:
    """The shipped recording is the original's path.csv byte for byte (its SHA-256 is in
    sats_car_ros/sats_car_ros/data/README.md): 1006 points, and the default of fast mode and
    the SIL."""
    import hashlib

    from sats_car_ros.track import recorded_track_file

    data = recorded_track_file().read_bytes()
    digest = "f3eab1a8bf94f03e0e21e59cf536694b46b9485340dffa2c947b03a945323e26"
    assert hashlib.sha256(data).hexdigest() == digest
    assert default_track_file() == recorded_track_file()
    assert load_track().lat.size == 1006
    shared = Path("/work/shared/data/path.csv")
    if shared.is_file():  # the project's data folder, where it exists
        assert shared.read_bytes() == data


def test_shipped_stadium_csv_is_the_generator_output(tmp_path: Path) -> None:
    from sats_car_ros.track import stadium_track_file

    out = tmp_path / "track.csv"
    write_csv(out, *oval_latlon())
    assert out.read_text() == stadium_track_file().read_text()


def test_track_names_and_files(tmp_path: Path) -> None:
    from sats_car_ros.track import set_default_track, stadium_track_file, track_file

    assert track_file("stadium") == stadium_track_file()
    with pytest.raises(ValueError, match="neither recorded nor stadium nor a file"):
        track_file(tmp_path / "missing.csv")
    try:
        assert set_default_track("stadium") == stadium_track_file() == default_track_file()
    finally:
        set_default_track("recorded")


def test_any_csv_loads(tmp_path: Path) -> None:
    lat, lon = oval_latlon()
    f = tmp_path / "cols.csv"
    f.write_text("lat,lon\n" + "".join(f"{a:.9f},{b:.9f}\n" for a, b in zip(lat, lon, strict=True)))
    assert np.allclose(load_track(f).lat, GeoPath(lat, lon).lat)


def test_wheel_step_response_is_the_first_order_solution() -> None:
    params = CarParams.default()
    dyn = Dynamics(41.7594)
    state = CarState(41.7594, -111.8172, 0.0)
    pwm = 0.5
    for _ in range(100):  # 2 s
        dyn.step(state, params, pwm, pwm, 0.02)
    travelled = 0.0
    for m, v in ((params.left, state.v_left_mps), (params.right, state.v_right_mps)):
        v_inf = -m.b * m.max_voltage * (pwm - m.deadband) / m.a
        assert v == pytest.approx(v_inf * (1 - math.exp(m.a * 2.0)), rel=1e-6)
        # distance = integral of v over 2 s, averaged over the two wheels
        travelled += 0.5 * v_inf * (2.0 + (math.exp(m.a * 2.0) - 1) / -m.a)
    # the wheels differ (bL != bR), so it curves a little; north distance within 0.1 %
    assert (state.lat_deg - 41.7594) * dyn.m_lat == pytest.approx(travelled, rel=1e-3)


def test_turning_radius_follows_the_effective_track() -> None:
    """Constant wheel speeds: a circle of radius L_eff*(vL+vR)/(2*(vL-vR)), clockwise."""
    params = CarParams.default()
    dyn = Dynamics(41.7594)
    state = CarState(41.7594, -111.8172, 0.0, v_left_mps=1.2, v_right_mps=0.8)
    a_fast = CarParams(
        left=params.left.__class__(a=-10.0, b=params.left.b, deadband=0.0),
        right=params.right.__class__(a=-10.0, b=params.right.b, deadband=0.0),
    )
    # hold the wheel speeds with a stiff motor at the PWM that keeps them
    pl = 1.2 * 10.0 / (a_fast.left.b * 36.0)
    pr = 0.8 * 10.0 / (a_fast.right.b * 36.0)
    headings = []
    for _ in range(1000):
        dyn.step(state, a_fast, pl, pr, 0.005)
        headings.append(state.heading_rad)
    rate = (1.2 - 0.8) / a_fast.effective_track_m
    assert headings[-1] == pytest.approx((rate * 5.0) % (2 * math.pi), rel=1e-3)


def test_sensors_see_the_car_ahead() -> None:
    dyn = Dynamics(41.7594)
    params = CarParams.default()
    quiet = NoiseParams(gps_m=0, yaw_deg=0, encoder_mps=0, lidar_m=0, camera_deg=0)
    model = SensorModel(dyn, quiet)
    me = CarState(41.7594, -111.8172, 0.0)
    ahead = CarState(41.7594 + 2.55 / dyn.m_lat, -111.8172, 0.0)
    r = model.read(me, params, ahead)
    assert r.front_range_m == pytest.approx(2.0, abs=1e-6)  # 2.55 m centres - 0.55 m length
    assert r.bearings_deg == (pytest.approx(0.0, abs=1e-9),)
    # a car ahead and 0.5 m to the right: the lidar beam misses, the camera sees it at ~14 deg
    right = CarState(41.7594 + 2.55 / dyn.m_lat, -111.8172 + 0.5 / dyn.m_lon, 0.0)
    r = model.read(me, params, right)
    assert r.front_range_m == 0.0
    assert r.bearings_deg[0] == pytest.approx(math.degrees(math.atan2(0.5, 2.0)), abs=1e-6)
    # behind the camera: nothing
    assert model.read(ahead, params, me).bearings_deg == ()
