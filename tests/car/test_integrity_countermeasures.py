"""The blind stop, the false-target rejection, the no-reverse rule and the GPS check
(range_checks, blind_stop, gps_check, in the controller core), driven with exact inputs
and times."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sats_car_ros.alarms import ALARM_CAMERA_LOST, ALARM_LIDAR_CAMERA_MISMATCH
from sats_car_ros.blind_stop import BlindStop
from sats_car_ros.control import Mode
from sats_car_ros.controller import CarController
from sats_car_ros.gps_check import GpsCheck, GpsCheckParams
from sats_car_ros.params import ControllerConfig
from sats_car_ros.range_checks import IntegrityParams, block_distances, consistent_block

DT = 0.02


def _follower(values: dict | None = None) -> CarController:
    core = CarController(ControllerConfig.from_values({"hl_speed_limit": 4.0, **(values or {})}))
    core.set_mode(Mode(hl_active=True, ll_active=True), 0.0)
    return core


def _drive(core: CarController, t: float, steps: int, lidar: float, camera: bool,
           speed: float = 1.5) -> tuple[float, list[float]]:  # fmt: skip
    vels = []
    for _ in range(steps):
        core.on_sensor(speed, speed, lidar)
        if camera:
            core.on_camera([0.5], t, lidar if math.isfinite(lidar) else 1.5, 1.0, 0.5)
        out = core.tick(t, True)
        if out.high_level_ran:
            vels.append(out.vel)
        t += DT
    return t, vels


def test_blind_stop_rules() -> None:
    p = IntegrityParams(range_hold_s=1.0, bearing_hold_s=5.0)
    b = BlindStop(p)
    assert not b.update(0.0, False, False) and not b.update(10.0, False, False)  # never had both
    b.update(10.0, True, True)
    assert not b.update(10.9, False, True)
    assert b.update(11.1, False, True) and b.reason == "range lost"
    assert b.update(12.0, True, True)  # latched: a target that reappears may be the decoy
    b.reset()
    b.update(20.0, True, True)
    assert b.update(25.2, True, False) and b.reason == "bearing lost"
    assert not BlindStop(IntegrityParams(blind_stop_decel_mps2=0.0)).enabled


def test_follower_that_loses_camera_and_lidar_brakes_to_a_stop_and_stays_stopped() -> None:
    core = _follower()
    t, _ = _drive(core, 0.0, 150, 1.5, camera=True)
    assert core.integrator.speed_mps > 0.5
    t, vels = _drive(core, t, 200, math.nan, camera=False)  # dazzled and out of the beam
    assert core.blind.engaged and core.blind.reason == "range lost"
    assert vels[-1] == 0.0
    steps = np.diff([v for v in vels if v > 0.0])
    assert steps.size and np.all(steps >= -1.5 * 0.1 - 1e-9)  # at most the 1.5 m/s^2 brake
    assert core.alarms(t) & ALARM_CAMERA_LOST
    t, vels = _drive(core, t, 100, 1.5, camera=True)  # a target again: still stopped
    assert max(vels) == 0.0
    core.set_mode(Mode(hl_active=True, ll_active=True, curv_auto=True), t)  # a new command
    assert not core.blind.engaged
    # Without the countermeasure it drives on blind.
    off = _follower({"blind_stop_decel": 0.0})
    t, _ = _drive(off, 0.0, 150, 1.5, camera=True)
    _, vels = _drive(off, t, 200, math.nan, camera=False)
    assert min(vels) > 0.5


def test_the_block_that_agrees_with_the_lidar_is_the_car() -> None:
    p = IntegrityParams()
    assert block_distances(1.6, 20.0, [20.0, 40.0, 0.0]) == pytest.approx([1.6, 0.8, math.nan],
                                                                         nan_ok=True)  # fmt: skip
    assert consistent_block([4.0, 0.3], [0.8, 1.62], 1.6, p) == 1
    assert consistent_block([4.0, 0.3], [0.8, 2.6], 1.6, p) == -1  # neither agrees
    assert consistent_block([4.0, 0.3], [0.8, 1.62], math.nan, p) == -1  # no lidar: no choice


def test_false_target_raises_the_alarm_and_is_not_followed() -> None:
    core = _follower()
    t = 0.0
    for _ in range(150):
        core.on_sensor(1.5, 1.5, 1.5)
        core.on_camera([0.5], t, 1.5, 1.0, 0.5, [1.5])
        core.tick(t, True)
        t += DT
    alarm_at = None
    for i in range(100):  # a decoy at 0.8 m, 6 deg right; the camera chose the decoy
        core.on_sensor(1.5, 1.5, 1.5)
        core.on_camera([0.5, 6.0], t, 0.8, 0.7, 6.0, [1.5, 0.8])
        core.tick(t, True)
        if alarm_at is None and core.alarms(t) & ALARM_LIDAR_CAMERA_MISMATCH:
            alarm_at = i * DT
        t += DT
    assert alarm_at is not None and alarm_at <= 0.5
    assert core.high_level.distance_m == pytest.approx(1.5, abs=0.1)  # not the decoy's 0.8
    assert abs(core.high_level.theta_deg - 0.5) < 1.0  # steering on the car, not at 6 deg
    assert not core.high_level.camera_trusted and not core.blind.engaged


def test_follower_never_reverses_and_holds_still_when_too_close() -> None:
    core = _follower()
    _, vels = _drive(core, 0.0, 300, 0.3, camera=True, speed=0.0)  # 0.3 m < nom_dist 0.5
    assert min(vels) == 0.0 and max(vels) == 0.0
    off = _follower({"headway_no_reverse": False})
    _, vels = _drive(off, 0.0, 300, 0.3, camera=True, speed=0.0)
    assert min(vels) < -0.1  # the original law backs up


def _gps_run(drift_mps: float, jump_at_s: float = math.inf, seed: int = 3) -> list:
    rng = np.random.default_rng(seed)
    check = GpsCheck(GpsCheckParams())
    lat0, m = 40.0, GpsCheck.EARTH_M_PER_DEG
    m_lon = m * math.cos(math.radians(lat0))
    out = []
    for k in range(900):  # 90 s at 10 Hz, 2 m/s north-east
        t = k * 0.1
        north = east = 2.0 * t / math.sqrt(2)
        spoof = drift_mps * max(0.0, t - 40.0) + (20.0 if t >= jump_at_s else 0.0)
        lat = lat0 + (north + rng.normal(0, 1.0)) / m
        lon = (east + spoof + rng.normal(0, 1.0)) / m_lon
        yaw = 45.0 + rng.normal(0, 1.0)
        est = check.update(t, lat, lon, yaw, 2.0 + rng.normal(0, 0.02))
        true_east = east / m_lon
        out.append((t, est.alarm or not est.trusted, abs(est.lon_deg - true_east) * m_lon))
    return out


def test_gps_check_quiet_on_noise_detects_drift_and_jumps_and_dead_reckons() -> None:
    quiet = _gps_run(0.0)
    assert not any(a for _, a, _ in quiet)
    drift = _gps_run(0.5)
    first = next(t for t, a, _ in drift if a)
    assert 40.0 < first <= 45.0
    assert max(err for t, _, err in drift if first <= t <= first + 15.0) < 2.5  # dead reckoning
    jump = _gps_run(0.0, jump_at_s=30.0)
    assert next(t for t, a, _ in jump if a) == pytest.approx(30.0)
