"""Sensor and command integrity of one car: range plausibility, the lidar-camera cross-check
with a fallback to camera ranging, and authenticated commands. Pure Python, no ROS.

Range integrity (thesis chapter 3: the camera is the redundant range sensor that keeps the car
following when the lidar is jammed or spoofed). Once per high-level step, ``RangeIntegrity``
takes the lidar range, the camera's distance estimate (plate height, thesis eqs. 3.3/3.5), its
confidence and bearing, and decides which range the headway law gets:

* plausibility of every source: finite, inside the sensor's range (lidar 0-40 m, camera
  ``camera_max_range_m``), and a rate of change no car can produce (``max_range_rate_mps``):
  one implausible sample is never used and raises ``ALARM_LIDAR_IMPLAUSIBLE``;
* jamming: the lidar has no return (0 or NaN, "no returns / zeros") while the camera sees the
  plate inside the lidar's beam, for ``detect_steps`` steps in a row;
* spoofing: both sources plausible but further apart than the tolerance
  ``max(tolerance_m, tolerance_frac * camera)`` for ``detect_steps`` steps in a row
  (``ALARM_LIDAR_CAMERA_MISMATCH``);
* either makes the lidar untrusted: the camera's distance (averaged over the high-level period)
  is used instead (``RANGE_CAMERA``) until the two agree again for ``recover_steps`` steps;
  while the evidence is still building up, the camera is used already (a spoofed jump never
  reaches the headway law), but no alarm is raised before ``detect_steps``;
* camera lost (dazzled): the lidar sees the car ahead inside the camera's range but the camera
  has reported no plate for ``camera_lost_steps`` steps (``ALARM_CAMERA_LOST``);
* bearing hold: while the camera gives no bearing (dazzled), the controller keeps the last
  curvature it steered on the camera for up to ``bearing_hold_s`` (the car ahead drives the
  same curve) instead of the filter's decaying bearing, which steers straight off a curve;
* a mismatch that starts with a jump of the camera's value (a false target appearing) blames
  the camera, not the lidar: the lidar stays in use.

Two sensors cannot tell which one lies when both drift slowly apart; the lidar is then the
one blamed (the thesis' threat model: the lidar is the jammed or spoofed sensor, a fake plate
the camera would believe needs a physical object). Alarms stay raised ``alarm_hold_s`` after
their cause ends, so a 10 Hz status and a bag show them.

Command authentication against a rogue publisher on the network: the station signs each
``car_command`` with HMAC-SHA256 over the car's name, a station session id, a per-car sequence
number and every field; the controller accepts only a valid MAC with a sequence number above
the last one it accepted (replays and forgeries are rejected and counted,
``ALARM_COMMAND_REJECTED``). The signature travels in the existing ``header.frame_id`` string
(``bb2;s=<session>;n=<seq>;mac=<hex>``); no message definition changes. The key comes from a
file or an environment variable; without one, nothing is signed or checked (see the package
README for what this protects and what it does not).
"""

from __future__ import annotations

import enum
import hashlib
import hmac
import json
import math
import os
import secrets
import struct
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

# Bits of CarStatus.alarms (the message's ALARM_* constants).
ALARM_LIDAR_IMPLAUSIBLE = 1
ALARM_LIDAR_CAMERA_MISMATCH = 2
ALARM_CAMERA_LOST = 4
ALARM_GPS_IMPLAUSIBLE = 8
ALARM_COMMAND_REJECTED = 16

ALARM_NAMES = {
    ALARM_LIDAR_IMPLAUSIBLE: "lidar_implausible",
    ALARM_LIDAR_CAMERA_MISMATCH: "lidar_camera_mismatch",
    ALARM_CAMERA_LOST: "camera_lost",
    ALARM_GPS_IMPLAUSIBLE: "gps_implausible",
    ALARM_COMMAND_REJECTED: "command_rejected",
}


def alarm_names(bits: int) -> list[str]:
    """The names of the set bits, in bit order."""
    return [name for bit, name in ALARM_NAMES.items() if bits & bit]


class Source(enum.IntEnum):
    """Which range the headway law gets (values as ``CarStatus.RANGE_*``)."""

    NONE = 0
    LIDAR = 1
    CAMERA = 2


@dataclass(frozen=True)
class IntegrityParams:
    """Parameters of the range checks (``params.py``: ``range_crosscheck`` and friends)."""

    enabled: bool = True  # range_crosscheck: every check below, and the alarms
    camera_fallback: bool = True  # camera_fallback: range from the camera when lidar untrusted
    tolerance_m: float = 0.35  # crosscheck_tolerance_m
    tolerance_frac: float = 0.25  # crosscheck_tolerance_frac (camera error grows with range)
    detect_steps: int = 3  # crosscheck_detect_steps: high-level steps of evidence to distrust
    recover_steps: int = 10  # crosscheck_recover_steps: steps of agreement to trust again
    max_range_rate_mps: float = 6.0  # range_rate_limit: |d range / dt| no platoon produces
    lidar_max_range_m: float = 40.0  # LIDAR-Lite v3
    camera_max_range_m: float = 3.0  # camera_max_range: the thesis' accurate band is 0.5-3 m
    min_range_m: float = 0.05
    min_camera_confidence: float = 0.5  # camera_min_confidence
    lidar_beam_half_width_m: float = 0.08  # the single beam hits a plate this far off axis
    camera_lost_steps: int = 5  # camera_lost_steps
    alarm_hold_s: float = 2.0  # alarm_hold
    bearing_hold_s: float = 5.0  # bearing_hold: keep the last camera-steered curvature, s
    range_hold_s: float = 1.0  # range_hold: no range (lidar nor camera) this long: blind, s
    blind_stop_decel_mps2: float = 1.5  # blind_stop_decel: brake of a blind follower (0 = off)
    target_gate_deg: float = 2.0  # target_gate: camera untrusted: bearings this near the track
    no_reverse: bool = True  # headway_no_reverse: a follower's headway speed is never negative


@dataclass(frozen=True)
class RangeDecision:
    """What one step decided."""

    range_m: float  # NaN: no range this step (the filter predicts)
    source: Source
    alarms: int
    lidar_trusted: bool
    camera_trusted: bool


@dataclass(frozen=True)
class CameraRange:
    """The camera's distance estimate over one high-level period."""

    distance_m: float  # NaN when no plate
    confidence: float  # 0..1
    bearing_deg: float  # NaN when no plate
    plates: int = 1  # most plate candidates (blocks) in one frame, not resolved to one
    rejected: int = 0  # most blocks in one frame rejected as not the car ahead (false targets)

    @staticmethod
    def none(rejected: int = 0) -> CameraRange:
        return CameraRange(math.nan, 0.0, math.nan, 0, rejected)


class CameraAverager:
    """Mean of the camera distances received since the last high-level step.

    The camera reports at its frame rate (50 Hz), the high level runs at 10 Hz: averaging the
    frames of one period cuts the camera's range noise by about the square root of their count
    before the estimate reaches the filter tuned for a lidar.
    """

    def __init__(self) -> None:
        self._sum = self._conf = self._bearing = 0.0
        self._n = self._plates = self._rejected = 0

    def add(
        self,
        distance_m: float,
        confidence: float,
        bearing_deg: float,
        plates: int = 1,
        rejected: int = 0,
    ) -> None:
        """One frame: the chosen plate's estimate, how many plate candidates it still held
        (``plates``) and how many blocks were rejected as false targets (``rejected``)."""
        # max(self._plates, plates), written out: the builtin costs more than the rest here.
        if plates > self._plates:  # noqa: PLR1730
            self._plates = plates
        if rejected > self._rejected:  # noqa: PLR1730
            self._rejected = rejected
        if math.isfinite(distance_m) and math.isfinite(confidence) and math.isfinite(bearing_deg):
            self._sum += distance_m
            self._conf += confidence
            self._bearing += bearing_deg
            self._n += 1

    def take(self) -> CameraRange:
        """The period's mean (``CameraRange.none()`` when no plate came), and start over."""
        plates, rejected = self._plates, self._rejected
        self._plates = self._rejected = 0
        if not self._n:
            return CameraRange.none(rejected)
        n = self._n
        out = CameraRange(
            self._sum / n, self._conf / n, self._bearing / n, max(1, plates), rejected
        )
        self._sum = self._conf = self._bearing = 0.0
        self._n = 0
        return out


def consistent_block(
    bearings_deg: Sequence[float],
    distances_m: Sequence[float],
    lidar_m: float,
    params: IntegrityParams,
) -> int:
    """The index of the camera block that is the car the lidar ranges, or -1.

    A false target (a second plate, a decoy nearer than the car ahead) has its own height,
    hence its own distance: the block whose distance agrees with the trusted lidar range
    (the cross-check's tolerance) and whose bearing lies in the lidar's beam at that range is
    the car ahead; of several, the nearest in distance. No lidar range: no block can be told
    from a decoy (-1).
    """
    if not (math.isfinite(lidar_m) and lidar_m > 0.0):
        return -1
    tolerance = max(params.tolerance_m, params.tolerance_frac * lidar_m)
    best, choice = math.inf, -1
    for i, (b, d) in enumerate(zip(bearings_deg, distances_m, strict=False)):
        if not (math.isfinite(b) and math.isfinite(d)):
            continue
        off_axis_m = abs(lidar_m * math.sin(math.radians(b)))
        error = abs(d - lidar_m)
        in_beam = off_axis_m <= 2.0 * params.lidar_beam_half_width_m
        if error <= tolerance and in_beam and error < best:
            best, choice = error, i
    return choice


def block_distances(
    target_distance_m: float, target_height_px: float, heights_px: Sequence[float]
) -> list[float]:
    """Every block's distance from the chosen block's (BlockInfo carries only that one).

    The plate-height models are close to ``distance ∝ 1 / height`` over the camera's band
    (eq. 3.3 with its small angles), so a block ``k`` times taller is ``k`` times nearer. Good
    enough to tell a decoy at 0.8 m from the car at 1.6 m; NaN where a height is unusable.
    """
    if not (math.isfinite(target_distance_m) and target_height_px > 0.0):
        return [math.nan] * len(heights_px)
    return [target_distance_m * target_height_px / h if h > 0.0 else math.nan for h in heights_px]


class RangeIntegrity:
    """The range checks of one car; ``step()`` once per high-level step. See the module doc."""

    def __init__(self, params: IntegrityParams) -> None:
        self.params = params
        self.lidar_trusted = True
        self.camera_trusted = True
        self._evidence = 0  # steps suggesting the lidar lies, since they last agreed
        self._camera_evidence = 0  # mismatch steps that a jump of the camera started
        self._agree = 0
        self._camera_missing = 0
        self._prev_lidar: tuple[float, float] | None = None  # (t, range)
        self._prev_camera: tuple[float, float] | None = None
        self._camera_jump_s = self._lidar_jump_s = -math.inf
        self._last_agree_s = -math.inf
        self._cause = ALARM_LIDAR_IMPLAUSIBLE
        self._raised_s: dict[int, float] = {}
        self.counts: dict[str, int] = {name: 0 for name in ALARM_NAMES.values()}
        self.first_alarm_s = math.nan
        self.multiple_plates = False  # the last step's camera saw unresolved several plates
        self.false_target = False  # ... or plates the controller rejected (CameraRange.rejected)

    def reset(self) -> None:
        self.__init__(self.params)  # type: ignore[misc]

    def _plausible(
        self, value: float, now_s: float, prev: tuple[float, float] | None, max_m: float
    ) -> bool:
        p = self.params
        if not p.min_range_m <= value <= max_m:
            return False
        if prev is not None:
            dt = now_s - prev[0]
            if 0.0 < dt < 1.0 and abs(value - prev[1]) / dt > p.max_range_rate_mps:
                return False
        return True

    def raise_alarm(self, bit: int, now_s: float) -> None:
        """Raise ``bit`` now (for causes found outside the range checks: the blind stop)."""
        self._raise(bit, now_s)

    def _raise(self, bit: int, now_s: float) -> None:
        if now_s - self._raised_s.get(bit, -math.inf) > self.params.alarm_hold_s:
            self.counts[ALARM_NAMES[bit]] += 1  # a new episode
        self._raised_s[bit] = now_s
        if math.isnan(self.first_alarm_s):
            self.first_alarm_s = now_s

    def alarms(self, now_s: float) -> int:
        hold = self.params.alarm_hold_s
        return sum(bit for bit, t in self._raised_s.items() if now_s - t <= hold)

    def step(self, now_s: float, lidar_m: float, camera: CameraRange) -> RangeDecision:
        p = self.params
        lidar_valid = math.isfinite(lidar_m) and lidar_m > 0.0
        if not p.enabled:
            return RangeDecision(
                lidar_m if lidar_valid else math.nan,
                Source.LIDAR if lidar_valid else Source.NONE,
                0,
                True,
                True,
            )
        lidar_ok = lidar_valid and self._plausible(
            lidar_m, now_s, self._prev_lidar, p.lidar_max_range_m
        )
        if lidar_valid:
            if not lidar_ok:
                self._lidar_jump_s = now_s
            self._prev_lidar = (now_s, lidar_m)
        cam = camera.distance_m
        camera_seen = math.isfinite(cam) and camera.confidence >= p.min_camera_confidence
        # Two plates where one car drives ahead: a false target (or a stray one). Which block
        # the camera chose cannot be told, so its distance is used for nothing this step.
        multi = camera.plates > 1
        self.multiple_plates = multi
        camera_ok = (
            camera_seen
            and not multi
            and self._plausible(cam, now_s, self._prev_camera, p.camera_max_range_m)
        )
        if camera_seen and not multi:
            if not camera_ok:
                self._camera_jump_s = now_s
            self._prev_camera = (now_s, cam)
        if lidar_valid and not lidar_ok:
            self._raise(ALARM_LIDAR_IMPLAUSIBLE, now_s)  # that one sample is never used

        # What this step says about the lidar.
        off_axis_m = abs(cam * math.sin(math.radians(camera.bearing_deg))) if camera_ok else 0.0
        jammed = (
            not lidar_valid
            and camera_ok
            and self.camera_trusted
            and off_axis_m <= p.lidar_beam_half_width_m
            and cam < p.lidar_max_range_m
        )
        implausible = lidar_valid and not lidar_ok
        mismatch = False
        if lidar_ok and camera_ok:
            mismatch = abs(lidar_m - cam) > max(p.tolerance_m, p.tolerance_frac * cam)
        agree = lidar_ok and camera_ok and not mismatch
        # A mismatch that began with a jump of the camera's value (and none of the lidar's)
        # since the two last agreed: a false target appeared; the lidar is not to blame.
        camera_blamed = (
            mismatch
            and self._camera_jump_s > self._last_agree_s
            and not self._lidar_jump_s > self._last_agree_s
        )
        false_target = multi or camera.rejected > 0
        self.false_target = false_target
        if agree and false_target:
            # The block that agrees with the lidar was picked out of several: the lidar is
            # fine, the camera is still being fooled.
            self._last_agree_s = now_s
            self._evidence = 0
            self._camera_evidence += 1
            self._agree = 0
        elif agree:
            self._last_agree_s = now_s
            self._agree += 1
            self._evidence = self._camera_evidence = 0
        elif jammed or implausible or (mismatch and not camera_blamed):
            self._evidence += 1
            self._agree = 0
            self._cause = ALARM_LIDAR_CAMERA_MISMATCH if mismatch else ALARM_LIDAR_IMPLAUSIBLE
        elif camera_blamed or false_target:
            self._camera_evidence += 1
            self._agree = 0

        if self._evidence >= p.detect_steps:
            self.lidar_trusted = False
        elif not self.lidar_trusted and self._agree >= p.recover_steps:
            self.lidar_trusted = True
        if self._camera_evidence >= p.detect_steps:
            self.camera_trusted = False
        elif not self.camera_trusted and self._agree >= p.recover_steps:
            self.camera_trusted = True
        if not self.lidar_trusted:
            self._raise(self._cause, now_s)
        if not self.camera_trusted:
            self._raise(ALARM_LIDAR_CAMERA_MISMATCH, now_s)

        # Camera lost (dazzled): the lidar sees the car ahead where the camera sees its plate.
        if lidar_ok and self.lidar_trusted and lidar_m <= p.camera_max_range_m and not camera_seen:
            self._camera_missing += 1
        elif camera_seen:
            self._camera_missing = 0
        if self._camera_missing >= p.camera_lost_steps:
            self._raise(ALARM_CAMERA_LOST, now_s)

        suspect = self._evidence > 0 and p.camera_fallback and self.camera_trusted and camera_ok
        if self.lidar_trusted and lidar_ok and not suspect:
            decision = (lidar_m, Source.LIDAR)
        elif p.camera_fallback and self.camera_trusted and camera_ok:
            decision = (cam, Source.CAMERA)
        elif not p.camera_fallback and lidar_ok:
            decision = (lidar_m, Source.LIDAR)  # alarm only: the lidar is still used
        else:
            decision = (math.nan, Source.NONE)
        return RangeDecision(
            decision[0], decision[1], self.alarms(now_s), self.lidar_trusted, self.camera_trusted
        )


class BlindStop:
    """The controlled stop of a follower that no longer sees what it follows.

    A follower steers on the camera's bearing and spaces on a range (lidar, or the camera's
    fallback). Without a range for ``range_hold_s`` (the filter's prediction has nothing left
    to hold on to) or without a bearing for ``bearing_hold_s`` (the held curvature is a guess
    by then), it cannot follow: it brakes at ``blind_stop_decel_mps2`` to a standstill rather
    than drive blind. A lidar return that the held curvature keeps hitting counts as steering
    (the narrow beam confirms the held curve). The stop is latched: it ends on ``reset()``
    (a new command, a re-arm), not when a target reappears, which could be the false one.
    Nothing engages before the car has had both once (a car waiting for its target).
    """

    def __init__(self, params: IntegrityParams) -> None:
        self.params = params
        self.engaged = False
        self.reason = ""
        self.engaged_s = math.nan
        self.count = 0
        self.reset()

    def reset(self) -> None:
        self.engaged = False
        self.reason = ""
        self._braking_mps = math.inf  # the last braking speed: it never rises while latched
        self._last_range_s = self._last_steer_s = -math.inf
        self._seen_range = self._seen_steer = False

    @property
    def enabled(self) -> bool:
        p = self.params
        return p.enabled and p.blind_stop_decel_mps2 > 0.0

    def update(self, now_s: float, range_used: bool, steer_confirmed: bool) -> bool:
        """One high-level step; True while the stop is engaged."""
        if range_used:
            self._last_range_s, self._seen_range = now_s, True
        if steer_confirmed:
            self._last_steer_s, self._seen_steer = now_s, True
        if self.engaged or not self.enabled or not (self._seen_range and self._seen_steer):
            return self.engaged
        p = self.params
        reason = ""
        if now_s - self._last_range_s > p.range_hold_s:
            reason = "range lost"
        elif p.bearing_hold_s > 0.0 and now_s - self._last_steer_s > p.bearing_hold_s:
            reason = "bearing lost"
        if reason:
            self.engaged, self.reason, self.engaged_s = True, reason, now_s
            self.count += 1
        return self.engaged

    def speed(self, current_mps: float, dt_s: float) -> float:
        """The braking speed command one step on from ``current_mps`` (never above the last
        one: a headway law that wants to speed up, a target reappearing, cannot undo a stop)."""
        start = min(current_mps, self._braking_mps)
        self._braking_mps = max(0.0, start - self.params.blind_stop_decel_mps2 * dt_s)
        return self._braking_mps


# GPS plausibility (the leader) --------------------------------------------------------------


@dataclass(frozen=True)
class GpsCheckParams:
    """Parameters of ``GpsCheck`` (``params.py``: ``gps_check`` and friends)."""

    enabled: bool = True  # gps_check
    noise_m: float = 1.0  # the receiver's 1-sigma position noise per fix
    jump_sigma: float = 6.0  # one fix further than this many sigmas from the estimate: a jump
    drift_tolerance_m: float = 1.5  # gps_drift_tolerance: mean innovation over 1 s allowed
    filter_tau_s: float = 10.0  # how slowly the odometry estimate follows the GPS
    mean_window: int = 10  # fixes in the innovation's mean (1 s at 10 Hz)
    recover_s: float = 3.0  # agreement this long to trust the GPS again
    dead_reckon_s: float = 15.0  # gps_dead_reckon: untrusted this long: the leader stops


@dataclass(frozen=True)
class GpsEstimate:
    lat_deg: float
    lon_deg: float
    trusted: bool  # False: lat/lon are odometry dead reckoning from the last trusted fix
    alarm: bool  # this fix was implausible (a jump, or drift against the odometry)
    innovation_m: float  # the mean GPS - estimate distance over the last second


class GpsCheck:
    """GPS against wheel odometry: position jumps and slow drift (spoofing) on the leader.

    Between fixes the position is dead-reckoned from the wheel speed and the INS yaw (north-
    east metres, yaw clockwise from north); each trusted fix pulls the estimate towards the GPS
    with a time constant ``filter_tau_s`` (a complementary filter: odometry is smooth but
    drifts, GPS is noisy but does not). A spoofer that drags the fix away, however slowly it
    ramps, makes the innovation (GPS minus estimate) grow nearly at its own rate while the
    filter's slow pull cannot follow: a mean innovation over ``mean_window`` fixes above
    ``drift_tolerance_m`` (about 5 sigma of that mean) is drift; a single fix beyond
    ``jump_sigma`` sigmas is a jump. Either makes the GPS untrusted: the estimate is pure dead
    reckoning, which the leader follows for up to ``dead_reckon_s`` before it brakes to a stop;
    ``recover_s`` of innovations back inside the tolerance trust the GPS again.
    """

    EARTH_M_PER_DEG = 111_320.0

    def __init__(self, params: GpsCheckParams) -> None:
        self.params = params
        self.trusted = True
        self.episodes = 0
        self._origin: tuple[float, float] | None = None
        self._m_lon = self.EARTH_M_PER_DEG
        self._est: tuple[float, float] = (0.0, 0.0)  # north, east metres from the origin
        self._last_s = math.nan
        self._innovations: list[tuple[float, float]] = []
        self._untrusted_since = math.nan
        self._agree_since = math.nan
        self._fixes = 0

    @property
    def exhausted(self) -> bool:
        """Dead reckoning has lasted ``dead_reckon_s``: the leader must stop."""
        return not self.trusted and self._now - self._untrusted_since > self.params.dead_reckon_s

    _now = -math.inf

    def _to_ne(self, lat: float, lon: float) -> tuple[float, float]:
        assert self._origin is not None
        return (
            (lat - self._origin[0]) * self.EARTH_M_PER_DEG,
            (lon - self._origin[1]) * self._m_lon,
        )

    def _to_ll(self, north: float, east: float) -> tuple[float, float]:
        assert self._origin is not None
        return (
            self._origin[0] + north / self.EARTH_M_PER_DEG,
            self._origin[1] + east / self._m_lon,
        )

    def update(
        self, now_s: float, lat_deg: float, lon_deg: float, yaw_deg: float, speed_mps: float
    ) -> GpsEstimate:
        """One fix with the odometry of the moment (wheel speed, INS yaw)."""
        p = self.params
        self._now = now_s
        if self._origin is None or not p.enabled:
            self._origin = (lat_deg, lon_deg)
            self._m_lon = self.EARTH_M_PER_DEG * max(0.01, math.cos(math.radians(lat_deg)))
            self._est, self._last_s = (0.0, 0.0), now_s
            self._innovations.clear()
            self._fixes = 1
            return GpsEstimate(lat_deg, lon_deg, True, False, 0.0)
        dt = now_s - self._last_s if math.isfinite(self._last_s) else 0.0
        self._last_s = now_s
        if 0.0 < dt < 1.0 and math.isfinite(speed_mps):
            yaw = math.radians(yaw_deg)
            n, e = self._est
            self._est = (n + speed_mps * dt * math.cos(yaw), e + speed_mps * dt * math.sin(yaw))
        gn, ge = self._to_ne(lat_deg, lon_deg)
        dn, de = gn - self._est[0], ge - self._est[1]
        jump = math.hypot(dn, de) > p.jump_sigma * p.noise_m
        if not jump:
            self._innovations.append((dn, de))
            del self._innovations[: -p.mean_window]
        mn = sum(i[0] for i in self._innovations) / max(1, len(self._innovations))
        me = sum(i[1] for i in self._innovations) / max(1, len(self._innovations))
        mean = math.hypot(mn, me)
        self._fixes += 1
        settled = self._fixes >= 3 * p.mean_window  # the estimate has averaged its start
        drift = settled and len(self._innovations) >= p.mean_window and mean > p.drift_tolerance_m
        alarm = jump or drift
        if alarm:
            if self.trusted:
                self.episodes += 1
                self._untrusted_since = now_s
            self.trusted = False
            self._agree_since = math.nan
        elif not self.trusted:
            if math.isnan(self._agree_since):
                self._agree_since = now_s
            if now_s - self._agree_since >= p.recover_s:
                self.trusted = True
        if self.trusted and not jump:
            # A running mean of the first fixes (the first one is as noisy as any), then the
            # slow pull that a spoofer cannot hide behind.
            gain = max(1.0 / self._fixes, min(1.0, dt / p.filter_tau_s) if dt > 0.0 else 0.0)
            self._est = (self._est[0] + gain * dn, self._est[1] + gain * de)
        lat, lon = self._to_ll(*self._est) if not self.trusted else (lat_deg, lon_deg)
        return GpsEstimate(lat, lon, self.trusted, alarm, mean)


# Command authentication ------------------------------------------------------------------------

KEY_ENV = "SATS_COMMAND_KEY"
KEY_FILE_ENV = "SATS_COMMAND_KEY_FILE"
MIN_KEY_BYTES = 16
# How far a signed message's stamp may be from the receiver's clock (ROS time: the system
# clock on a car, simulated time in the SIL). Station and cars keep their clocks within this
# (NTP/chrony); 0 turns the window off (a car without a synchronised clock: only the session
# order and the sequence protect it then).
DEFAULT_WINDOW_S = 30.0
PUSH_SIGNATURE = "push_signature"  # the parameter that carries a signed push's tag

# CarCommand fields in message order, with their wire types: the MAC covers their float32 /
# bool values exactly as the message carries them.
COMMAND_FIELDS: tuple[tuple[str, str], ...] = (
    ("hl_active", "?"),
    ("hl_atk_mode", "?"),
    ("ll_active", "?"),
    ("vel_mode", "?"),
    ("command_velocity", "f"),
    ("d_amplitude", "f"),
    ("d_period", "f"),
    ("curv_auto", "?"),
    ("curv", "f"),
    ("pwm_mode", "?"),
    ("pwm_l", "f"),
    ("pwm_r", "f"),
)
_PACK = struct.Struct("<" + "".join(kind for _, kind in COMMAND_FIELDS))

# CarStatus fields in message order with their wire types (stop_detail, the one string, is
# appended as UTF-8 after them).
STATUS_FIELDS: tuple[tuple[str, str], ...] = (
    ("armed", "?"),
    ("stopped", "?"),
    ("latched", "?"),
    ("stop_reason", "B"),
    ("alarms", "I"),
    ("range_source", "B"),
    ("speed", "f"),
    ("distance", "f"),
    ("path_error", "f"),
    ("command_velocity", "f"),
    ("tick_duration_ms", "f"),
    ("tick_duration_max_ms", "f"),
    ("missed_ticks", "I"),
    ("master_age", "f"),
    ("sensor_age", "f"),
    ("camera_age", "f"),
    ("command_age", "f"),
)
_STATUS_PACK = struct.Struct("<" + "".join(kind for _, kind in STATUS_FIELDS))


def load_key(key_file: str = "", environ: Mapping[str, str] | None = None) -> bytes | None:
    """The shared command key: ``key_file`` (or ``$SATS_COMMAND_KEY_FILE``), else the text of
    ``$SATS_COMMAND_KEY``; ``None`` when none is configured (authentication off).

    Raises ValueError (one line) for a key that is configured but unusable: an unreadable file
    or fewer than 16 bytes. A key is never silently ignored, and its bytes never appear in an
    error.
    """
    env = os.environ if environ is None else environ
    path = key_file or env.get(KEY_FILE_ENV, "")
    if path:
        try:
            key = Path(path).read_bytes().strip()
        except OSError as err:
            raise ValueError(f"command key file {path}: {err.strerror or err}") from None
        source = f"command key file {path}"
    elif env.get(KEY_ENV):
        key = env[KEY_ENV].strip().encode("utf-8")
        source = f"${KEY_ENV}"
    else:
        return None
    if len(key) < MIN_KEY_BYTES:
        raise ValueError(f"{source}: at least {MIN_KEY_BYTES} bytes, got {len(key)}")
    return key


def default_key_file(environ: Mapping[str, str] | None = None) -> Path:
    """Where the set-up tools keep the fleet's key when none is configured:
    ``$XDG_CONFIG_HOME/sats/command.key`` (``~/.config/sats/command.key``)."""
    env = os.environ if environ is None else environ
    base = env.get("XDG_CONFIG_HOME") or str(Path(env.get("HOME") or Path.home()) / ".config")
    return Path(base) / "sats" / "command.key"


def write_key_file(path: Path, key: bytes) -> None:
    """Write ``key`` to ``path`` readable by its owner only (folder 0700, file 0600), replacing
    a previous one in one step (a reader sees the old key or the new one)."""
    path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        os.write(fd, key.strip() + b"\n")
    finally:
        os.close(fd)
    os.replace(tmp, path)


def ensure_key_file(path: Path) -> tuple[bytes, bool]:
    """The key in ``path``, made first when the file does not exist (256 random bits, hex);
    ``(key, created)``. Raises ValueError for a file that exists but is no usable key."""
    if not path.exists():
        try:
            path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        except FileExistsError:  # another set-up tool made it first: use that one
            pass
        except OSError as err:
            raise ValueError(f"command key file {path}: {err.strerror or err}") from None
        else:
            try:
                os.write(fd, secrets.token_hex(32).encode() + b"\n")
            finally:
                os.close(fd)
            key = load_key(str(path), {})
            assert key is not None
            return key, True
    key = load_key(str(path), {})
    assert key is not None
    return key, False


def key_fingerprint(key: bytes) -> str:
    """A short name of a key (never the key): the first 8 hex digits of its SHA-256."""
    return hashlib.sha256(key).hexdigest()[:8]


@dataclass(frozen=True)
class Tag:
    """A signed ``frame_id``: ``car;s=<session>;e=<epoch ns>;n=<seq>;t=<stamp ns>;mac=<hex>``.

    ``session`` names one start of the signer, ``epoch`` is when it started (wall clock, ns:
    a later start has a later epoch), ``seq`` counts its messages to this receiver and
    ``stamp`` is the signer's clock when it signed (ROS time, ns).
    """

    car: str
    session: str
    seq: int
    mac: str
    epoch_ns: int = 0
    stamp_ns: int = 0

    def text(self) -> str:
        return (
            f"{self.car};s={self.session};e={self.epoch_ns};n={self.seq};t={self.stamp_ns};"
            f"mac={self.mac}"
        )


def read_tag(frame_id: str) -> Tag | None:
    """The tag of a signed ``frame_id``; None when unsigned or malformed."""
    car, *parts = frame_id.split(";")
    items = dict(p.split("=", 1) for p in parts if "=" in p)
    try:
        return Tag(
            car,
            items["s"],
            int(items["n"]),
            items["mac"],
            int(items.get("e", "0")),
            int(items.get("t", "0")),
        )
    except (KeyError, ValueError):
        return None


def parse_tag(frame_id: str) -> tuple[str, str, int, str] | None:
    """``(car, session, seq, mac)`` of a signed ``frame_id``; None when unsigned or malformed."""
    tag = read_tag(frame_id)
    return None if tag is None else (tag.car, tag.session, tag.seq, tag.mac)


def format_tag(car: str, session: str, seq: int, mac: str, epoch_ns: int = 0,
               stamp_ns: int = 0) -> str:  # fmt: skip
    """The ``header.frame_id`` of a signed message: the car's name first, as before."""
    return Tag(car, session, seq, mac, epoch_ns, stamp_ns).text()


def _mac(key: bytes, domain: bytes, tag: Tag, body: bytes) -> str:
    head = b"|".join(
        (
            tag.car.encode(),
            tag.session.encode(),
            str(tag.epoch_ns).encode(),
            str(tag.seq).encode(),
            str(tag.stamp_ns).encode(),
        )
    )
    return hmac.new(key, domain + b"|" + head + b"|" + body, hashlib.sha256).hexdigest()


def _command_body(fields: Mapping[str, Any]) -> bytes:
    values = [bool(fields.get(n, False)) if k == "?" else float(fields.get(n, 0.0))
              for n, k in COMMAND_FIELDS]  # fmt: skip
    return _PACK.pack(*values)


def command_mac(key: bytes, car: str, session: str, seq: int, fields: Mapping[str, Any],
                epoch_ns: int = 0, stamp_ns: int = 0) -> str:  # fmt: skip
    """HMAC-SHA256 (hex) of one command to ``car``; missing fields count as their default."""
    tag = Tag(car, session, seq, "", epoch_ns, stamp_ns)
    return _mac(key, b"sats-car-command", tag, _command_body(fields))


def _canonical(value: Any) -> Any:
    """A parameter value as JSON that tells its ROS type (1 and 1.0 and True differ)."""
    if isinstance(value, bool):
        return ["b", value]
    if isinstance(value, int):
        return ["i", value]
    if isinstance(value, float):
        return ["d", repr(value)]
    if isinstance(value, str):
        return ["s", value]
    if isinstance(value, bytes):
        return ["y", value.hex()]
    try:
        return ["l", [_canonical(v) for v in value]]
    except TypeError:
        return ["?", repr(value)]


def _params_body(values: Mapping[str, Any]) -> bytes:
    items = sorted((str(k), _canonical(v)) for k, v in values.items())
    return json.dumps(items, separators=(",", ":")).encode()


def _status_body(fields: Mapping[str, Any]) -> bytes:
    values = []
    for name, kind in STATUS_FIELDS:
        raw = fields.get(name, 0)
        values.append(bool(raw) if kind == "?" else int(raw) if kind in "BI" else float(raw))
    return _STATUS_PACK.pack(*values) + str(fields.get("stop_detail", "")).encode("utf-8")


class Freshness:
    """The replay rules of one receiver for one signer's messages (pure).

    * the stamp must lie within ``window_s`` of the receiver's clock (``now_ns``; None: the
      caller has no clock and the window is not applied);
    * sessions are ordered by their epoch (the signer's start time): a message of a session
      that started before the newest one seen is refused, so a recording of an earlier
      station is refused after any later one has been heard; two sessions with the same
      epoch (signers that give none) are ordered by their stamps;
    * within a session the sequence must grow.
    """

    def __init__(self, window_s: float = DEFAULT_WINDOW_S) -> None:
        self.window_s = window_s
        self.epoch_ns = -1
        self.session = ""
        self.last_seq = 0
        self.last_stamp_ns = -1

    def judge(self, tag: Tag, now_ns: int | None) -> str:
        """'' when fresh (and then remembered), else ``stale``, ``old_session`` or ``replay``."""
        window_ns = self.window_s * 1e9
        if now_ns is not None and window_ns > 0.0 and abs(tag.stamp_ns - now_ns) > window_ns:
            return "stale"
        if tag.epoch_ns < self.epoch_ns:
            return "old_session"
        if tag.epoch_ns == self.epoch_ns:
            if tag.session == self.session:
                if tag.seq <= self.last_seq:
                    return "replay"
            elif tag.stamp_ns <= self.last_stamp_ns:
                return "old_session"
        self.epoch_ns, self.session = tag.epoch_ns, tag.session
        self.last_seq, self.last_stamp_ns = tag.seq, tag.stamp_ns
        return ""


ClockNs = Callable[[], int]


class _Signer:
    def __init__(self, key: bytes, session: str, epoch_ns: int, domain: bytes) -> None:
        self._key = key
        self.session = session
        self.epoch_ns = epoch_ns
        self._domain = domain
        self._seq: dict[str, int] = {}

    def _sign(self, car: str, body: bytes, stamp_ns: int) -> str:
        seq = self._seq.get(car, 0) + 1
        self._seq[car] = seq
        tag = Tag(car, self.session, seq, "", self.epoch_ns, stamp_ns)
        return format_tag(car, self.session, seq, _mac(self._key, self._domain, tag, body),
                          self.epoch_ns, stamp_ns)  # fmt: skip


class CommandSigner(_Signer):
    """The station's side: one session (id and start time), a sequence number per car."""

    def __init__(self, key: bytes, session: str, epoch_ns: int = 0) -> None:
        super().__init__(key, session, epoch_ns, b"sats-car-command")

    def sign(self, car: str, fields: Mapping[str, Any], stamp_ns: int = 0) -> str:
        """The ``frame_id`` for the next command to ``car`` with these field values, stamped
        ``stamp_ns`` (the station's clock, the message's header stamp)."""
        return self._sign(car, _command_body(fields), stamp_ns)


class PushSigner(_Signer):
    """The station's side of a parameter push: the tag travels as the ``push_signature``
    parameter in the same atomic set as the values it covers."""

    def __init__(self, key: bytes, session: str, epoch_ns: int = 0) -> None:
        super().__init__(key, session, epoch_ns, b"sats-params")

    def sign(self, car: str, values: Mapping[str, Any], stamp_ns: int = 0) -> str:
        return self._sign(car, _params_body(values), stamp_ns)


class StatusSigner(_Signer):
    """A car's side of its ``status``: its own session (one start of the controller)."""

    def __init__(self, key: bytes, car: str, session: str, epoch_ns: int = 0) -> None:
        super().__init__(key, session, epoch_ns, b"sats-status")
        self.car = car

    def sign(self, fields: Mapping[str, Any], stamp_ns: int = 0) -> str:
        return self._sign(self.car, _status_body(fields), stamp_ns)


class _Verifier:
    """A receiver of one kind of signed message (see ``Freshness`` for the replay rules)."""

    REASONS: tuple[str, ...] = ("unsigned", "bad_mac", "wrong_car", "replay", "old_session",
                                "stale")  # fmt: skip

    def __init__(self, key: bytes | None, car: str, domain: bytes) -> None:
        self._key = key
        self.car = car
        self._domain = domain
        self.clock_ns: ClockNs | None = None  # the receiver's ROS clock; None: no window
        self.freshness = Freshness()
        self.accepted = 0
        self.rejected: dict[str, int] = dict.fromkeys(self.REASONS, 0)
        self.last_rejected_s = -math.inf
        self.last_reason = ""

    @property
    def enabled(self) -> bool:
        return self._key is not None

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())

    def set_window(self, window_s: float) -> None:
        self.freshness.window_s = window_s

    def _check(self, frame_id: str, body: bytes, now_s: float) -> bool:
        if self._key is None:
            self.accepted += 1
            return True
        tag = read_tag(frame_id)
        reason = ""
        if tag is None:
            reason = "unsigned"
        elif not hmac.compare_digest(_mac(self._key, self._domain, tag, body), tag.mac):
            reason = "bad_mac"
        elif tag.car != self.car:
            reason = "wrong_car"
        else:
            now_ns = self.clock_ns() if self.clock_ns is not None else None
            reason = self.freshness.judge(tag, now_ns)
        if reason:
            self.rejected[reason] += 1
            self.last_rejected_s = now_s
            self.last_reason = reason
            return False
        self.accepted += 1
        return True


class CommandVerifier(_Verifier):
    """The car's side: accept a command only with a valid MAC, for this car, fresh.

    Fresh (``Freshness``): stamped within the window of the car's clock, of the newest
    station session the car has seen (or a newer one), and, within a session, with a sequence
    number above the last one accepted. Counts of what was rejected and why are kept for
    status and diagnostics.
    """

    def __init__(self, key: bytes | None, car: str) -> None:
        super().__init__(key, car, b"sats-car-command")

    def check(self, frame_id: str, fields: Mapping[str, Any], now_s: float) -> bool:
        """True when the command may be applied; otherwise counts the reason and says False."""
        return self._check(frame_id, _command_body(fields), now_s)


class PushVerifier(_Verifier):
    """The car's side of parameter changes with a key: only the station's signed push."""

    def __init__(self, key: bytes | None, car: str) -> None:
        super().__init__(key, car, b"sats-params")

    def check(self, signature: str, values: Mapping[str, Any], now_s: float) -> bool:
        """``values``: every parameter of the change except ``push_signature`` itself."""
        return self._check(signature, _params_body(values), now_s)


class StatusVerifier(_Verifier):
    """The station's side of one car's ``status``."""

    def __init__(self, key: bytes | None, car: str) -> None:
        super().__init__(key, car, b"sats-status")

    def check(self, frame_id: str, fields: Mapping[str, Any], now_s: float) -> bool:
        return self._check(frame_id, _status_body(fields), now_s)


class AuditSigner(_Signer):
    """The station's side of ``/station/audit``: each entry's JSON carries a ``sig``."""

    def __init__(self, key: bytes, session: str, epoch_ns: int = 0) -> None:
        super().__init__(key, session, epoch_ns, b"sats-audit")

    def sign(self, entry: Mapping[str, Any], stamp_ns: int = 0) -> str:
        """``entry`` (without ``sig``) as the JSON text to publish, with its ``sig``."""
        tag = self._sign("station", audit_body(entry), stamp_ns)
        return json.dumps({**entry, "sig": tag})


def audit_body(entry: Mapping[str, Any]) -> bytes:
    """What an audit entry's signature covers: its JSON, keys sorted, without ``sig``."""
    rest = {k: v for k, v in entry.items() if k != "sig"}
    return json.dumps(rest, sort_keys=True, separators=(",", ":")).encode()


class AuditVerifier(_Verifier):
    """The station's check of what arrives on ``/station/audit``: its own entries only (this
    session, in order); any other is forged."""

    def __init__(self, key: bytes | None, session: str) -> None:
        super().__init__(key, "station", b"sats-audit")
        self.session = session

    def check_entry(self, entry: Mapping[str, Any], now_s: float) -> bool:
        sig = entry.get("sig")
        tag = read_tag(sig) if isinstance(sig, str) else None
        if self._key is not None and tag is not None and tag.session != self.session:
            self.rejected["old_session"] += 1
            self.last_rejected_s, self.last_reason = now_s, "old_session"
            return False
        return self._check(sig if isinstance(sig, str) else "", audit_body(entry), now_s)


def command_fields(values: Sequence[tuple[str, Any]]) -> dict[str, Any]:
    """``{field: value}`` restricted to the signed CarCommand fields."""
    names = {n for n, _ in COMMAND_FIELDS}
    return {k: v for k, v in values if k in names}


# /master authentication --------------------------------------------------------------------

MASTER_TAG = "master"  # the first field of a signed /master frame_id


def master_mac(key: bytes, session: str, seq: int, stamp_ns: int, master_on: bool,
               update_param: bool, epoch_ns: int = 0) -> str:  # fmt: skip
    """HMAC-SHA256 (hex) of one ``/master`` message (its own domain: never a car_command's)."""
    tag = Tag(MASTER_TAG, session, seq, "", epoch_ns, stamp_ns)
    return _mac(key, b"sats-master", tag, struct.pack("<??", master_on, update_param))


class MasterSigner:
    """The station's side of ``/master``: a session (id, start time) and one sequence.

    The signature covers the header stamp (the station's clock, in ns) and the session's
    start time: a car refuses a message of an older session than the newest it has seen, and
    one stamped outside its window (``Freshness``).
    """

    def __init__(self, key: bytes, session: str, epoch_ns: int = 0) -> None:
        self._key = key
        self.session = session
        self.epoch_ns = epoch_ns
        self._seq = 0

    def sign(self, master_on: bool, update_param: bool, stamp_ns: int) -> str:
        self._seq += 1
        mac = master_mac(self._key, self.session, self._seq, stamp_ns, master_on, update_param,
                         self.epoch_ns)  # fmt: skip
        return format_tag(MASTER_TAG, self.session, self._seq, mac, self.epoch_ns, stamp_ns)


@dataclass(frozen=True)
class MasterDecision:
    """What the controller does with one ``/master`` message."""

    heartbeat: bool  # pass it to the safety supervisor at all
    master_on: bool  # the value to pass (a forged "on" after a forged "off" is passed as off)
    update_param: bool
    reason: str  # "" for an authentic message, else why it was refused or downgraded


class MasterVerifier:
    """The car's side of ``/master`` with a key: arming needs the station's signature.

    * authentic (valid MAC, fresh: ``Freshness``, the header stamp in the window of the car's
      clock, of the newest session seen, the sequence growing): obeyed as it is;
    * not authentic and ``master_on = false`` (update_param dropped): **obeyed**, a stop is
      always allowed (a lab's e-stop must work even from a tool without the key), but it is
      counted, raises ``ALARM_COMMAND_REJECTED``, and it latches: until the station's signed
      ``off`` arrives (the first half of its arm pulse), its signed ``on`` heartbeats are
      passed as ``off``, so a forged stop cannot be turned into a re-arm by the next beat;
    * not authentic and ``master_on = true`` or ``update_param = true``: ignored entirely (not
      even as a heartbeat: a rogue cannot keep a car alive after the station died).

    Without a key every message is obeyed as it is (the original's behaviour).
    """

    def __init__(self, key: bytes | None) -> None:
        self._key = key
        self.clock_ns: ClockNs | None = None
        self.freshness = Freshness()
        self._forged_stop = False
        self.accepted = 0
        self.rejected: dict[str, int] = dict.fromkeys(
            ("unsigned", "bad_mac", "replay", "old_session", "stale"), 0
        )
        self.forged_stops = 0  # unauthenticated e-stops, obeyed
        self.last_rejected_s = -math.inf
        self.last_reason = ""

    @property
    def enabled(self) -> bool:
        return self._key is not None

    def _authentic(self, frame_id: str, master_on: bool, update_param: bool, stamp_ns: int) -> str:
        """'' when authentic and fresh (and then remembered), else the reason."""
        assert self._key is not None
        tag = read_tag(frame_id)
        if tag is None or tag.car != MASTER_TAG:
            return "unsigned"
        if tag.stamp_ns != stamp_ns:
            return "bad_mac"  # the tag was made for another header stamp
        expected = master_mac(self._key, tag.session, tag.seq, stamp_ns, master_on,
                              update_param, tag.epoch_ns)  # fmt: skip
        if not hmac.compare_digest(expected, tag.mac):
            return "bad_mac"
        now_ns = self.clock_ns() if self.clock_ns is not None else None
        return self.freshness.judge(tag, now_ns)

    def decide(
        self, frame_id: str, master_on: bool, update_param: bool, stamp_ns: int, now_s: float
    ) -> MasterDecision:
        if self._key is None:
            self.accepted += 1
            return MasterDecision(True, master_on, update_param, "")
        reason = self._authentic(frame_id, master_on, update_param, stamp_ns)
        if not reason:
            self.accepted += 1
            if not master_on:
                self._forged_stop = False  # the station's own off: the arm pulse may follow
            elif self._forged_stop:
                return MasterDecision(True, False, update_param, "stopped by a forged e-stop")
            return MasterDecision(True, master_on, update_param, "")
        self.rejected[reason] += 1
        self.last_rejected_s = now_s
        self.last_reason = reason
        if not master_on:
            self.forged_stops += 1
            self._forged_stop = True
            return MasterDecision(True, False, False, reason)
        return MasterDecision(False, False, False, reason)
