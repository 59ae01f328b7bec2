"""Range integrity (sats_car_ros.range_checks): plausibility, the lidar-camera cross-check and the
fallback to camera ranging, against hand-made sequences at the 10 Hz high-level rate."""

from __future__ import annotations

import math

import pytest

from sats_car_ros.alarms import (
    ALARM_CAMERA_LOST,
    ALARM_LIDAR_CAMERA_MISMATCH,
    ALARM_LIDAR_IMPLAUSIBLE,
)
from sats_car_ros.control import Mode
from sats_car_ros.controller import CarController, RangeSource
from sats_car_ros.params import ControllerConfig
from sats_car_ros.range_checks import (
    CameraAverager,
    CameraRange,
    IntegrityParams,
    RangeIntegrity,
    Source,
)

DT = 0.1


def cam(d: float, conf: float = 1.0, bearing: float = 0.0) -> CameraRange:
    return CameraRange(d, conf, bearing)


def run(ri: RangeIntegrity, steps: list[tuple[float, CameraRange]], t0: float = 0.0) -> list:
    return [ri.step(t0 + i * DT, lidar, c) for i, (lidar, c) in enumerate(steps)]


def test_agreeing_sensors_use_the_lidar_and_raise_nothing() -> None:
    ri = RangeIntegrity(IntegrityParams())
    out = run(ri, [(1.5 + 0.01 * (i % 3), cam(1.45 + 0.02 * (i % 2))) for i in range(50)])
    assert all(d.source == Source.LIDAR and d.alarms == 0 for d in out)
    assert out[-1].range_m == pytest.approx(1.5, abs=0.03)


def test_jamming_is_detected_in_detect_steps_and_the_camera_takes_over() -> None:
    ri = RangeIntegrity(IntegrityParams(detect_steps=3))
    good = [(1.5, cam(1.5)) for _ in range(10)]
    jammed = [(math.nan, cam(1.4)) for _ in range(10)] + [(0.0, cam(1.3)) for _ in range(5)]
    out = run(ri, good + jammed)
    during = out[10:]
    # The camera's range is used from the first jammed step; the alarm after 3 steps.
    assert all(d.source == Source.CAMERA for d in during)
    assert [bool(d.alarms & ALARM_LIDAR_IMPLAUSIBLE) for d in during[:4]] == [
        False,
        False,
        True,
        True,
    ]
    assert during[-1].range_m == pytest.approx(1.3)
    assert not during[-1].lidar_trusted


def test_without_the_fallback_a_jammed_lidar_gives_no_range() -> None:
    ri = RangeIntegrity(IntegrityParams(camera_fallback=False))
    out = run(ri, [(1.5, cam(1.5))] * 5 + [(math.nan, cam(1.5))] * 5)
    assert all(math.isnan(d.range_m) and d.source == Source.NONE for d in out[5:])
    assert out[-1].alarms & ALARM_LIDAR_IMPLAUSIBLE  # detected all the same


def test_disabled_checks_pass_the_lidar_through_and_never_alarm() -> None:
    ri = RangeIntegrity(IntegrityParams(enabled=False))
    out = run(ri, [(1.5, cam(1.5))] * 3 + [(2.7, cam(1.5))] * 5 + [(math.nan, cam(1.5))])
    assert [d.range_m for d in out[:8]] == [1.5] * 3 + [2.7] * 5
    assert math.isnan(out[-1].range_m)
    assert all(d.alarms == 0 for d in out)


def test_offset_spoofing_never_reaches_the_headway_law_and_is_flagged() -> None:
    ri = RangeIntegrity(IntegrityParams())
    out = run(ri, [(1.5, cam(1.5))] * 10 + [(2.7, cam(1.5))] * 20)
    spoofed = out[10:]
    assert all(d.range_m == pytest.approx(1.5) for d in spoofed)  # the camera's value
    assert spoofed[0].alarms & ALARM_LIDAR_IMPLAUSIBLE  # the 1.2 m jump in 0.1 s
    assert spoofed[2].alarms & ALARM_LIDAR_CAMERA_MISMATCH
    assert not spoofed[-1].lidar_trusted


def test_slow_ramp_passes_the_rate_check_but_not_the_cross_check() -> None:
    p = IntegrityParams()
    ri = RangeIntegrity(p)
    ramp = [(1.5 + 0.1 * i * DT, cam(1.5)) for i in range(80)]  # 0.1 m/s
    out = run(ri, ramp)
    first = next(i for i, d in enumerate(out) if d.alarms)
    tolerance = max(p.tolerance_m, p.tolerance_frac * 1.5)
    # Flagged once the offset passes the tolerance and the evidence has built up.
    expected = math.ceil(tolerance / (0.1 * DT)) + p.detect_steps - 1
    assert abs(first - expected) <= 1
    assert out[first].alarms == ALARM_LIDAR_CAMERA_MISMATCH


def test_trust_returns_after_recover_steps_of_agreement() -> None:
    p = IntegrityParams(recover_steps=10, alarm_hold_s=0.5)
    ri = RangeIntegrity(p)
    out = run(ri, [(1.5, cam(1.5))] * 5 + [(math.nan, cam(1.5))] * 10 + [(1.5, cam(1.5))] * 30)
    back = out[15:]
    trusted = [d.lidar_trusted for d in back]
    assert trusted.index(True) == 9  # the 10th agreeing step
    assert back[-1].source == Source.LIDAR and back[-1].alarms == 0


def test_a_false_target_on_the_camera_blames_the_camera_not_the_lidar() -> None:
    ri = RangeIntegrity(IntegrityParams())
    out = run(ri, [(1.5, cam(1.5))] * 10 + [(1.5, cam(0.6))] * 10)
    attacked = out[10:]
    assert all(d.source == Source.LIDAR and d.range_m == 1.5 for d in attacked)
    assert all(d.lidar_trusted for d in attacked)
    assert not attacked[-1].camera_trusted
    assert attacked[-1].alarms & ALARM_LIDAR_CAMERA_MISMATCH


def test_dazzled_camera_raises_camera_lost_while_the_lidar_keeps_ranging() -> None:
    ri = RangeIntegrity(IntegrityParams(camera_lost_steps=5))
    out = run(ri, [(1.5, cam(1.5))] * 5 + [(1.5, CameraRange.none())] * 8)
    dazzled = out[5:]
    assert [bool(d.alarms & ALARM_CAMERA_LOST) for d in dazzled] == [False] * 4 + [True] * 4
    assert all(d.source == Source.LIDAR for d in dazzled)


def test_implausible_values_are_never_used() -> None:
    ri = RangeIntegrity(IntegrityParams(lidar_max_range_m=40.0))
    out = run(ri, [(1.5, CameraRange.none())] * 3 + [(55.0, CameraRange.none())])
    assert out[-1].source == Source.NONE and math.isnan(out[-1].range_m)
    assert out[-1].alarms & ALARM_LIDAR_IMPLAUSIBLE
    low_confidence = RangeIntegrity(IntegrityParams())
    res = run(low_confidence, [(math.nan, cam(1.5, conf=0.2))] * 5)
    assert all(d.alarms == 0 and d.source == Source.NONE for d in res)  # not a sighting


def test_off_axis_plate_is_no_evidence_of_jamming() -> None:
    """On a curve the single beam misses a car the camera sees well off axis."""
    ri = RangeIntegrity(IntegrityParams())
    out = run(ri, [(math.nan, cam(1.5, bearing=12.0))] * 10)
    assert all(d.alarms == 0 for d in out)


def test_camera_averager_means_one_period() -> None:
    a = CameraAverager()
    for d in (1.0, 1.2, 1.4):
        a.add(d, 0.9, 2.0)
    a.add(math.nan, 1.0, 0.0)  # no plate in that frame
    got = a.take()
    assert (got.distance_m, got.confidence, got.bearing_deg) == pytest.approx((1.2, 0.9, 2.0))
    assert math.isnan(a.take().distance_m)


def _follower(values: dict) -> CarController:
    core = CarController(ControllerConfig.from_values(values))
    core.set_mode(Mode(hl_active=True, ll_active=True), 0.0)
    return core


@pytest.mark.parametrize("fallback", [True, False])
def test_controller_follows_the_camera_range_when_the_lidar_is_jammed(fallback: bool) -> None:
    """The car ahead is 2.5 m away (1 m further than wanted): the follower should speed up.
    With the lidar jammed, only the camera's distance says so."""
    core = _follower({"camera_fallback": fallback})
    t = 0.0
    for _ in range(200):
        core.on_sensor(1.0, 1.0, math.nan)  # jammed
        core.on_camera([0.0], t, 2.5, 1.0, 0.0)
        out = core.tick(t, True)
        t += 0.02
    if fallback:
        assert core.high_level.range_source == RangeSource.CAMERA
        assert core.high_level.distance_m == pytest.approx(2.5, abs=0.05)
        assert out.accel > 0.3
    else:
        assert core.high_level.distance_m != pytest.approx(2.5, abs=0.2)
        assert abs(out.accel) < 0.05  # blind: holds its speed
    assert core.alarms(t) & ALARM_LIDAR_IMPLAUSIBLE


def test_bearing_hold_keeps_the_mean_curve_when_the_camera_goes() -> None:
    core = _follower({})
    t = 0.0
    for i in range(150):
        core.on_sensor(1.5, 1.5, 1.5)
        core.on_camera([5.0 + (1.0 if i % 2 else -1.0)], t, 1.5, 1.0, 5.0)
        out = core.tick(t, True)
        t += 0.02
    curved = out.curvature
    assert curved > 0.02
    for _ in range(100):  # 2 s dazzled, the lidar still on the car ahead
        core.on_sensor(1.5, 1.5, 1.5)
        out = core.tick(t, True)
        t += 0.02
    assert out.curvature == pytest.approx(curved, rel=0.15)
    off = _follower({"bearing_hold": 0.0})
    for i in range(150):
        off.on_sensor(1.5, 1.5, 1.5)
        off.on_camera([5.0], i * 0.02, 1.5, 1.0, 5.0)
        off.tick(i * 0.02, True)
    for i in range(150, 250):
        off.on_sensor(1.5, 1.5, 1.5)
        o = off.tick(i * 0.02, True)
    assert abs(o.curvature) < 0.5 * curved  # the filter's bearing decays: straight on
