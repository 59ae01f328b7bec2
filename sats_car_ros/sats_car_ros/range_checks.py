"""Range integrity of one car (thesis chapter 3: the camera is the redundant range sensor that
keeps the car following when the lidar is jammed or spoofed). Once per high-level step,
``RangeIntegrity`` takes the lidar range, the camera's distance estimate (plate height, thesis
eqs. 3.3/3.5), its confidence and bearing, and decides which range the headway law gets:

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

Pure Python, no ROS. The blind stop (``blind_stop.py``) and the leader's GPS check
(``gps_check.py``) are the other countermeasures; command authentication is ``auth.py``.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass

from sats_car_ros.alarms import (
    ALARM_CAMERA_LOST,
    ALARM_LIDAR_CAMERA_MISMATCH,
    ALARM_LIDAR_IMPLAUSIBLE,
    ALARM_NAMES,
)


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
