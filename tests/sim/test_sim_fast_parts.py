"""The pieces fast mode was sped up with give what the slower ones gave."""

from __future__ import annotations

import numpy as np

from sats_car_ros.track import load_track
from sats_sim.dynamics import CarParams, CarState, Dynamics
from sats_sim.sensors import NoiseParams, Reading, SensorModel


def test_path_errors_of_many_points_are_each_points_path_error() -> None:
    path = load_track()
    rng = np.random.default_rng(4)
    i = rng.integers(0, path.lat.size, 300)
    # On the line, a car's width off it, and far away (off the track, inside the oval).
    spread = np.concatenate([np.zeros(100), np.full(100, 0.3), np.full(100, 40.0)])
    lat = path.lat[i] + rng.normal(0.0, 1.0, 300) * spread / path.m_lat
    lon = path.lon[i] + rng.normal(0.0, 1.0, 300) * spread / path.m_lon
    one_by_one = [path.path_error_m(float(a), float(b)) for a, b in zip(lat, lon, strict=True)]
    assert path.path_errors_m(lat, lon).tolist() == one_by_one
    assert max(one_by_one[200:]) > 10.0 > max(one_by_one[:200])  # the three groups differ


def test_sensor_values_are_the_reading_with_the_same_noise() -> None:
    dyn = Dynamics(41.7594)
    params = CarParams.default()
    me = CarState(41.7594, -111.8172, 0.0, 1.0, 1.1)
    ahead = CarState(41.7594 + 2.0 / dyn.m_lat, -111.8172 + 0.05 / dyn.m_lon, 0.1, 1.2, 1.0)
    a, b = SensorModel(dyn, NoiseParams(), seed=5), SensorModel(dyn, NoiseParams(), seed=5)
    for other in (ahead, None, ahead):
        values = a.values(me, params, other)
        reading = b.read(me, params, other)
        assert Reading(*values) == reading
        # Plain floats: numpy scalars would flow on into the controller core.
        assert all(type(v) is float for v in values if not isinstance(v, tuple))
    assert reading.bearings_deg and reading.front_range_m > 0.0  # the car ahead was seen
