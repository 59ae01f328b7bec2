"""The car's runtime (``sats_car_ros.car_runtime.CarRuntime``), pure: no ROS, no clock.

What the controller node, the bag replay and the fast simulator rely on it for: a non-finite
or forged command never reaches the core and is counted; inputs wait for the tick and are
applied in one order (sensor, GPS, camera) whatever order they came in; a camera frame's
per-block distances come from its block heights; missed ticks are counted from the gap
between ticks and latch the overrun stop; a status is due on the cadence and on a change.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import pytest

from sats_car_ros.alarms import ALARM_COMMAND_REJECTED
from sats_car_ros.auth import CommandSigner, MasterSigner
from sats_car_ros.car_runtime import NON_FINITE, CameraFrame, CarRuntime, RuntimeSettings
from sats_car_ros.control import Mode
from sats_car_ros.controller import STATUS_EVERY_TICKS
from sats_car_ros.params import ControllerConfig
from sats_car_ros.safety import StopReason

KEY = b"0123456789abcdef-runtime-test-key"
GO = Mode(hl_active=True, ll_active=True, vel_mode=True, command_velocity=1.0)
DT = 0.02


def runtime(key: bytes | None = None, **values: Any) -> CarRuntime:
    return CarRuntime(ControllerConfig.from_values(values), None, RuntimeSettings("bb2", key))


def armed(rt: CarRuntime, now_s: float = 0.0) -> CarRuntime:
    """Through the supervisor's one way to arm: /master off, then on, and a sensor frame."""
    rt.on_master("", False, False, 1, now_s)
    rt.on_master("", True, False, 2, now_s)
    rt.on_sensor(0.0, 0.0, 2.0, now_s)
    return rt


@pytest.mark.parametrize("field", ["command_velocity", "d_amplitude", "curv", "pwm_l"])
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_a_non_finite_command_is_refused_before_the_verifier_and_counted(
    field: str, value: float
) -> None:
    rt = runtime(KEY)
    bad = dataclasses.replace(GO, **{field: value})
    frame_id = CommandSigner(KEY, "s").sign("bb2", dataclasses.asdict(bad))  # a valid signature
    result = rt.on_command(bad, frame_id, 1.0)
    assert (result.accepted, result.reason) == (False, NON_FINITE)
    assert rt.non_finite_commands == 1
    assert rt.core.mode == Mode()
    # The verifier never saw it: neither accepted nor counted as a forgery.
    assert rt.core.commands.accepted == 0 and rt.core.commands.rejected_total == 0
    assert rt.status(1.0).command_age == 0.0  # it still arrived: the link is alive


def test_a_forged_replayed_or_misdirected_command_is_refused_counted_and_alarmed() -> None:
    rt = runtime(KEY)
    signer = CommandSigner(KEY, "station")
    good = signer.sign("bb2", dataclasses.asdict(GO))
    assert rt.on_command(GO, good, 1.0).accepted
    assert rt.core.mode == GO
    ram = dataclasses.replace(GO, command_velocity=3.5)
    refused = {
        "replay": rt.on_command(GO, good, 2.0),
        "bad_mac": rt.on_command(ram, good, 2.1),  # a valid tag on other values
        "unsigned": rt.on_command(ram, "bb2", 2.2),
        "wrong_car": rt.on_command(ram, signer.sign("bb3", dataclasses.asdict(ram)), 2.3),
    }
    assert {k: (r.accepted, r.reason) for k, r in refused.items()} == {
        k: (False, k) for k in refused
    }
    assert rt.core.mode == GO
    assert rt.core.commands.rejected_total == 4 and rt.non_finite_commands == 0
    assert rt.status(2.5).alarms & ALARM_COMMAND_REJECTED


def test_the_replay_window_is_judged_on_the_ros_time_given_with_the_command() -> None:
    rt = CarRuntime(ControllerConfig.from_values({}), None, RuntimeSettings("bb2", KEY, 5.0))
    signer = CommandSigner(KEY, "station")
    stamp = 100 * 10**9
    old = signer.sign("bb2", dataclasses.asdict(GO), stamp)
    assert rt.on_command(GO, old, 1.0, ros_ns=stamp + 6 * 10**9).reason == "stale"
    fresh = signer.sign("bb2", dataclasses.asdict(GO), stamp)
    assert rt.on_command(GO, fresh, 1.0, ros_ns=stamp + 4 * 10**9).accepted


def test_master_a_forged_stop_is_obeyed_a_forged_arm_is_not() -> None:
    rt = runtime(KEY)
    station = MasterSigner(KEY, "station")
    for on, stamp in ((False, 1), (True, 2)):
        d = rt.on_master(station.sign(on, False, stamp), on, False, stamp, 0.0)
        assert d.heartbeat and not d.reason
    rt.on_sensor(0.0, 0.0, 2.0, 0.0)
    assert rt.tick(0.0).allowed
    forged = rt.on_master("", False, False, 3, 0.01)
    assert forged.heartbeat and not forged.master_on and forged.reason == "unsigned"
    assert rt.tick(DT).state.reason == StopReason.ESTOP
    # A rogue's arm pulse is no heartbeat: it neither re-arms nor keeps the car alive.
    for on, stamp in ((False, 4), (True, 5)):
        d = rt.on_master("", on, False, stamp, 0.03)
        assert d.heartbeat == (not on)
    rt.on_sensor(0.0, 0.0, 2.0, 0.04)
    assert not rt.tick(2 * DT).allowed


def test_inputs_wait_for_the_tick_and_are_applied_sensor_then_gps_then_camera() -> None:
    rt = runtime()
    calls: list[tuple[str, Any]] = []

    def sensor(left: float, right: float, front: float) -> None:
        calls.append(("sensor", front))

    def gps(lat: float, lon: float, yaw: float, now_s: float) -> None:
        calls.append(("gps", lat))

    def camera(thetas: Any, now_s: float, *rest: Any) -> None:
        calls.append(("camera", now_s))

    rt.core.on_sensor, rt.core.on_gps, rt.core.on_camera = sensor, gps, camera  # type: ignore[method-assign]
    rt.on_camera(CameraFrame([1.0]), 0.001)
    rt.on_gps(48.1, 11.5, 0.0, 0.002)
    rt.on_camera(CameraFrame([2.0]), 0.003)
    rt.on_sensor(0.0, 0.0, 1.5, 0.004)
    rt.on_gps(48.2, 11.5, 0.0, 0.005)
    rt.on_sensor(0.0, 0.0, 1.4, 0.006)
    assert calls == []  # nothing before the tick
    rt.tick(0.01)
    assert calls == [
        ("sensor", 1.5), ("sensor", 1.4), ("gps", 48.1), ("gps", 48.2),
        ("camera", 0.001), ("camera", 0.003),
    ]  # fmt: skip
    assert rt.last_sensor_s == 0.006 and rt.last_camera_s == 0.003
    calls.clear()
    rt.tick(0.03)
    assert calls == []  # applied once


def test_a_camera_frame_gives_every_blocks_distance_from_its_height() -> None:
    rt = runtime()
    seen: list[tuple[Any, ...]] = []
    rt.core.on_camera = lambda *args: seen.append(args)  # type: ignore[method-assign]
    # The target 20 px tall at 1.6 m; a block twice as tall is half as far; a block of no
    # height has no distance.
    frame = CameraFrame([0.5, -3.0, 9.0], True, 1.6, 0.9, 0.5, 20.0, [20.0, 40.0, 0.0])
    rt.on_camera(frame, 0.0)
    rt.on_camera(CameraFrame([4.0]), 0.01)  # no target: no distance, no confidence
    rt.tick(0.02)
    (thetas, now, distance, confidence, theta, distances), lost = seen
    assert (thetas, now, distance, confidence, theta) == ([0.5, -3.0, 9.0], 0.0, 1.6, 0.9, 0.5)
    assert distances[:2] == pytest.approx([1.6, 0.8]) and math.isnan(distances[2])
    assert lost == ([4.0], 0.01)


def test_missed_ticks_are_counted_from_the_gap_and_too_many_latch_the_overrun_stop() -> None:
    rt = armed(runtime(max_missed_ticks=10))
    assert rt.tick(0.0).missed_ticks == 0
    assert rt.tick(DT).missed_ticks == 0
    rt.on_sensor(0.0, 0.0, 2.0, 0.1)
    rt.on_master("", True, False, 3, 0.1)
    result = rt.tick(0.1)  # 0.08 s after the last tick: 3 ticks missed in between
    assert result.missed_ticks == 3 and result.allowed
    assert rt.missed_total == 3 and rt.status(0.1).missed_ticks == 3
    rt.on_sensor(0.0, 0.0, 2.0, 0.32)
    rt.on_master("", True, False, 4, 0.32)
    result = rt.tick(0.32)  # 10 missed in a row
    assert result.missed_ticks == 10 and not result.allowed
    assert result.state.reason == StopReason.LOOP_OVERRUN
    assert rt.missed_total == 13


def test_a_status_is_due_on_the_cadence_and_when_the_reported_state_changes() -> None:
    rt = runtime()
    due = [rt.tick(k * DT).status_due for k in range(2 * STATUS_EVERY_TICKS)]
    # The first tick (nothing reported yet), then after every STATUS_EVERY_TICKS-th tick.
    every = STATUS_EVERY_TICKS
    assert due == [k == 0 or (k + 1) % every == 0 for k in range(2 * every)]
    armed(rt, 10 * DT)
    arming = rt.tick(10 * DT)
    assert arming.status_due and arming.allowed  # the change, off the cadence
    assert not rt.tick(11 * DT).status_due
    rt.on_master("", False, False, 3, 11.5 * DT)  # e-stop
    stop = rt.tick(12 * DT)
    assert stop.status_due and stop.state.reason == StopReason.ESTOP
    values = rt.status(12 * DT)
    assert (values.armed, values.latched, values.stop_reason) == (False, True, StopReason.ESTOP)
    assert values.master_age == pytest.approx(0.5 * DT)


def test_allowed_from_the_caller_drives_the_core_but_the_supervisor_still_runs() -> None:
    rt = runtime()
    assert rt.on_command(
        dataclasses.replace(GO, pwm_mode=True, pwm_l=0.3, pwm_r=0.3), "", 0.0
    ).accepted
    result = rt.tick(0.0, allowed=True)  # never armed, yet driven: a recorded decision
    assert result.allowed and result.output.pwm_out_l > 0.0
    assert result.state.reason == StopReason.NOT_ARMED  # what the car itself would say


def test_the_watchdog_test_and_a_fault() -> None:
    rt = armed(runtime(max_missed_ticks=10))
    rt.tick(0.0)
    assert not rt.stalled(0.2) and rt.stalled(0.21)
    rt.on_stall()
    rt.on_sensor(0.0, 0.0, 2.0, DT)
    result = rt.tick(DT)  # no gap of its own: the watchdog's latch
    assert result.missed_ticks == 0 and result.state.reason == StopReason.LOOP_OVERRUN
    rt2 = armed(runtime())
    rt2.fault("controller error: injected")
    assert rt2.tick(0.0).state.reason == StopReason.FAULT
