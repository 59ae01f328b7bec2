"""The combined controller of one car: 50 Hz low level, high level every N-th tick. No ROS.

``CarController`` is what ``controller.py`` of the original did in its main loop, as a plain
class: the node feeds it sensor, GPS, camera and command inputs and calls ``tick()`` from its
timer; the fast simulator calls the same methods. Safety (whether the motors may be driven)
is decided by ``safety.SafetySupervisor`` and passed in as ``allowed``.

Fixed bugs of the original, each pinned by a test:

* attack mode uses the attack gains from the very command that asks for it (no one-command lag:
  the original, leaving attack mode, kept the destabilising gains until the next command);
* ``d_period = 0`` in velocity mode means a constant ``command_velocity``;
* a missing camera or lidar message does not crash the high level (the EKF skips the channel);
* PWM mode writes the commanded PWM as it is (clamped to ``pwm_sat``), without deadband
  compensation, so motor characterisation sees the ESC's real deadband;
* when the car is stopped, the PID states *and* the high-level speed integrator are reset, and
  the published PWM is the neutral that is written.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass

from sats_car_ros.alarms import ALARM_CAMERA_LOST, ALARM_COMMAND_REJECTED, ALARM_GPS_IMPLAUSIBLE
from sats_car_ros.auth import CommandVerifier, MasterVerifier
from sats_car_ros.blind_stop import BlindStop
from sats_car_ros.control import (
    Mode,
    SpeedIntegrator,
    TickOutput,
    WheelPid,
    clamp_pwm,
    constant_time_headway_accel,
    deadband_compensate,
    pure_pursuit_curvature,
    steering_split,
    velocity_profile,
)
from sats_car_ros.ekf import EkfUpdate, RangeBearingEkf
from sats_car_ros.gps_check import GpsCheck
from sats_car_ros.params import ControllerConfig
from sats_car_ros.path import GeoPath
from sats_car_ros.range_checks import (
    CameraAverager,
    CameraRange,
    RangeIntegrity,
    Source,
    consistent_block,
)
from sats_car_ros.safety import StopReason

CURVATURE_HOLD_TAU_S = 1.0  # time constant of the curvature the bearing hold keeps
STANDSTILL_MPS = 0.2  # below this a follower closer than its standstill spacing holds still
# The node publishes status every this many ticks (10 Hz at 50 Hz); here, not in the node,
# because a bag replay reads the high level's phase from the recorded status cadence.
STATUS_EVERY_TICKS = 5


class RangeSource(enum.IntEnum):
    """Which measurement fed the high level; values are ``CarStatus.RANGE_*``."""

    NONE = 0
    LIDAR = 1
    CAMERA = 2
    FUSED = 3
    GPS = 4


@dataclass(frozen=True)
class HighLevelState:
    """The last high-level result, for status, ``kalman_data`` and the station."""

    distance_m: float = math.nan
    theta_deg: float = math.nan
    path_error_m: float = math.nan
    range_source: RangeSource = RangeSource.NONE
    ekf_update: EkfUpdate | None = None
    alarms: int = 0  # CarStatus.ALARM_* bits (alarms.py)
    lidar_trusted: bool = True
    camera_trusted: bool = True
    blind_stop: str = ""  # why the follower is braking to a stop ("" = it is not)


class CarController:
    """One car's controller state. Inputs by ``on_*`` methods, output by ``tick()``."""

    def __init__(self, config: ControllerConfig, path: GeoPath | None = None) -> None:
        self._config = config
        self._path = path
        self.mode = Mode()
        self._vel_mode_since_s: float | None = None
        self._tick_count = 0
        self.speed_l_mps = self.speed_r_mps = 0.0
        self.front_range_m = math.nan
        self._gps: tuple[float, float, float] | None = None  # lat, lon, yaw_deg
        self._bearings_deg: list[float] = []
        self._bearings_time_s = -math.inf
        self._camera = CameraAverager()
        self.commands = CommandVerifier(None, "")
        self.master = MasterVerifier(None)
        self.high_level = HighLevelState()
        self._setpoint_l = self._setpoint_r = 0.0
        self._last = TickOutput()
        self._build()

    def _build(self) -> None:
        c = self._config
        self.ekf = RangeBearingEkf(c.ekf)
        self.integrator = SpeedIntegrator(c.speed_limit_mps)
        self.pid_l = WheelPid(c.wheel_left, c.dt_s)
        self.pid_r = WheelPid(c.wheel_right, c.dt_s)
        self.integrity = RangeIntegrity(c.integrity)
        self.blind = BlindStop(c.integrity)
        self.gps_check = GpsCheck(c.gps_check)
        self._gps_stop = False  # the leader's GPS untrusted too long: it brakes to a stop
        self._held_curvature = (0.0, -math.inf)  # (curvature 1/m, when) last steered on camera

    @property
    def config(self) -> ControllerConfig:
        return self._config

    @property
    def path(self) -> GeoPath | None:
        return self._path

    def reconfigure(self, config: ControllerConfig, path: GeoPath | None = None) -> None:
        """Swap in a new configuration at once, between ticks (the original's setGlobals).

        Controller states restart from rest, as in the original: old integrator and filter
        states belong to the old gains.
        """
        self._config = config
        if path is not None or not config.path_file:
            self._path = path
        self._build()
        self._setpoint_l = self._setpoint_r = 0.0

    # Inputs -----------------------------------------------------------------------------

    def set_mode(self, mode: Mode, now_s: float) -> None:
        if mode.vel_mode and not self.mode.vel_mode:
            self._vel_mode_since_s = now_s
        if not mode.vel_mode:
            self._vel_mode_since_s = None
        if mode != self.mode:
            self.blind.reset()  # the operator decided anew
            self._gps_stop = False
        if mode.hl_atk_mode != self.mode.hl_atk_mode and self._config.atk_mode_reset:
            self._attack_mode_reset()
        self.mode = mode

    def _attack_mode_reset(self) -> None:
        """The original re-ran setGlobals() when hl_atk_mode changed: the speed integrator,
        the EKF and the wheel PIDs restart from rest. That transient (the follower briefly
        commanded from a 0.5 m range and zero speed) is in the thesis' attack recordings."""
        self.ekf.reset()
        self.integrator.reset()
        self.pid_l.reset()
        self.pid_r.reset()
        self._setpoint_l = self._setpoint_r = 0.0

    def set_command_key(self, key: bytes | None, car: str) -> None:
        """Authenticate ``car_command`` and ``/master`` with ``key`` from now on (None: accept
        every message)."""
        self.commands = CommandVerifier(key, car)
        self.master = MasterVerifier(key)

    def command(self, mode: Mode, frame_id: str, now_s: float) -> bool:
        """A ``car_command``: applied when its signature checks out (or none is required).

        A rejected command (forged, replayed, for another car) changes nothing and raises
        ``ALARM_COMMAND_REJECTED`` for ``alarm_hold`` seconds.
        """
        if not self.commands.check(frame_id, dataclasses.asdict(mode), now_s):
            return False
        self.set_mode(mode, now_s)
        return True

    def alarms(self, now_s: float) -> int:
        """Every active ``CarStatus.ALARM_*`` bit: the range checks' and rejected commands."""
        bits = self.high_level.alarms
        last_rejected = max(self.commands.last_rejected_s, self.master.last_rejected_s)
        if now_s - last_rejected <= self._config.integrity.alarm_hold_s:
            bits |= ALARM_COMMAND_REJECTED
        return bits

    def on_sensor(
        self, left_speed_mps: float, right_speed_mps: float, front_range_m: float
    ) -> None:
        self.speed_l_mps = left_speed_mps if math.isfinite(left_speed_mps) else 0.0
        self.speed_r_mps = right_speed_mps if math.isfinite(right_speed_mps) else 0.0
        # A lidar reading of zero or less is "no return", not a car touching ours.
        valid = math.isfinite(front_range_m) and front_range_m > 0.0
        self.front_range_m = front_range_m if valid else math.nan

    def on_gps(
        self, lat_deg: float, lon_deg: float, yaw_deg: float, now_s: float = math.nan
    ) -> None:
        """A GPS/INS fix. With its time ``now_s``, on a car that steers on GPS (``gps_mode``,
        the leader), the fix is checked against the wheel odometry (``gps_check.GpsCheck``):
        an implausible one raises ``ALARM_GPS_IMPLAUSIBLE`` and the path is followed on dead
        reckoning instead. Followers do not steer on GPS: theirs is not checked."""
        if not all(math.isfinite(v) for v in (lat_deg, lon_deg, yaw_deg)):
            return
        c = self._config
        if math.isfinite(now_s) and c.gps_check.enabled and c.gps_mode:  # only a GPS follower
            est = self.gps_check.update(now_s, lat_deg, lon_deg, yaw_deg, self.speed_mps)
            if est.alarm or not est.trusted:
                self.integrity.raise_alarm(ALARM_GPS_IMPLAUSIBLE, now_s)
            lat_deg, lon_deg = est.lat_deg, est.lon_deg
        self._gps = (lat_deg, lon_deg, yaw_deg)

    def on_camera(
        self,
        thetas_deg: Sequence[float],
        now_s: float,
        distance_m: float = math.nan,
        confidence: float = 0.0,
        theta_deg: float = math.nan,
        distances_m: Sequence[float] = (),
    ) -> None:
        """Camera bearings in degrees, already calibrated: the camera node owns the camera's
        calibration (``pixy_ofs``/``pixy_gain``), which the original applied here instead.

        ``distance_m``, ``confidence`` and ``theta_deg`` are the chosen plate's distance
        estimate (BlockInfo ``distance``, from its height), confidence and bearing: the range
        checks compare them with the lidar and fall back on them (``range_checks.py``).
        ``distances_m`` (optional, one per bearing) are every block's distance: with more
        than one plate in view, or a camera under suspicion, only the block consistent with
        the lidar (``range_checks.consistent_block``) is used; the others are false targets.
        """
        thetas = list(thetas_deg)
        plates = 0
        for t in thetas:  # a loop: a generator costs more than the one bearing it counts
            if math.isfinite(t):
                plates += 1
        rejected = 0
        p = self._config.integrity
        suspicious = plates > 1 or not self.integrity.camera_trusted
        if p.enabled and suspicious and plates and len(distances_m) == len(thetas):
            lidar = self.front_range_m if self.integrity.lidar_trusted else math.nan
            i = consistent_block(thetas, distances_m, lidar, p)
            if i >= 0:
                rejected = plates - 1
                thetas, distance_m, theta_deg = [thetas[i]], float(distances_m[i]), thetas[i]
                plates = 1
            else:
                rejected, plates = plates, 0
                thetas, distance_m = [], math.nan
        self._bearings_deg = thetas
        self._bearings_time_s = now_s
        self._camera.add(distance_m, confidence, theta_deg, plates, rejected)

    @property
    def speed_mps(self) -> float:
        return 0.5 * (self.speed_l_mps + self.speed_r_mps)

    @property
    def controlled_stop(self) -> tuple[StopReason, str] | None:
        """The stop the core is braking to by itself (blind follower, leader without GPS)."""
        if self._gps_stop:
            return StopReason.GPS_DEAD_RECKONING, "gps dead reckoning: gps untrusted too long"
        if self.blind.engaged:
            return StopReason.BLIND_STOP, f"blind stop: {self.blind.reason}"
        return None

    # The loop -----------------------------------------------------------------------------

    def tick(self, now_s: float, allowed: bool) -> TickOutput:
        """One low-level tick; runs the high level first when it is due."""
        c, m = self._config, self.mode
        last = self._last
        out = TickOutput(last.accel, last.vel, last.curvature, self._setpoint_l, self._setpoint_r)
        if m.hl_active and self._tick_count % c.high_level_every == 0:
            self._run_high_level(out, now_s)
            out.high_level_ran = True
            self._setpoint_l, self._setpoint_r = out.vel_l, out.vel_r
        self._tick_count += 1

        pwm_l = pwm_r = 0.0
        if m.ll_active:
            pwm_l = self.pid_l.step(self._setpoint_l, self.speed_l_mps)
            pwm_r = self.pid_r.step(self._setpoint_r, self.speed_r_mps)
        if m.pwm_mode:
            pwm_l, pwm_r = m.pwm_l, m.pwm_r

        if not allowed:
            self.stop()
            pwm_l = pwm_r = 0.0
            out.vel_l = out.vel_r = out.vel = out.accel = 0.0
        out.pwm_l, out.pwm_r = pwm_l, pwm_r
        if allowed and m.pwm_mode:
            # PWM mode is for characterisation: the ESC must see exactly the step asked for
            # (the original added the deadband here too, which hides the deadband being fitted).
            out.pwm_out_l = clamp_pwm(pwm_l, c.pwm_sat)
            out.pwm_out_r = clamp_pwm(pwm_r, c.pwm_sat)
        elif allowed:
            out.pwm_out_l = deadband_compensate(pwm_l, c.deadband_left, c.pwm_sat)
            out.pwm_out_r = deadband_compensate(pwm_r, c.deadband_right, c.pwm_sat)
        self._last = out
        return out

    def stop(self) -> None:
        """Reset everything that integrates, so a re-armed car starts from rest."""
        self.pid_l.reset()
        self.pid_r.reset()
        self.integrator.reset()
        self._setpoint_l = self._setpoint_r = 0.0
        self.blind.reset()
        self._gps_stop = False

    def _target(self, now_s: float) -> tuple[float, float, float, float]:
        """(distance m, bearing rad, range rate m/s, bearing rate rad/s) of what to follow."""
        c = self._config
        if c.gps_mode:
            if self._path is None or self._gps is None:
                self.high_level = HighLevelState()
                return math.nan, 0.0, 0.0, 0.0
            goal = self._path.goal(*self._gps, lookahead_m=c.lookahead_m)
            self.high_level = HighLevelState(
                distance_m=goal.distance_m,
                theta_deg=math.degrees(goal.theta_rad),
                path_error_m=goal.path_error_m,
                range_source=RangeSource.GPS,
                alarms=self.integrity.alarms(now_s),
                blind_stop="gps untrusted too long" if self._gps_stop else "",
            )
            return goal.distance_m, goal.theta_rad, 0.0, 0.0
        gains = c.attack if self.mode.hl_atk_mode else c.nominal
        fresh = now_s - self._bearings_time_s <= c.camera_timeout_s
        camera = self._camera.take()
        decision = self.integrity.step(
            now_s, self.front_range_m, camera if fresh else CameraRange.none()
        )
        bearings = self._bearings_deg if fresh else []
        if c.integrity.enabled and self.integrity.multiple_plates:
            # A false target beside the real plate: only a bearing that continues the track
            # (near the filter's bearing) is the car ahead; a jump to another block is not.
            gate = c.integrity.target_gate_deg
            track = self.ekf.bearing_deg
            bearings = [b for b in bearings if abs(b - track) <= gate]
        update = self.ekf.step(
            dt_s=c.high_level_dt_s,
            range_m=decision.range_m,
            bearings_deg=bearings,
            fallback_range_m=gains.nominal_distance_m + gains.time_headway_s * self.speed_mps,
        )
        source = RangeSource.NONE
        if update.range_used and decision.source == Source.CAMERA:
            source = RangeSource.CAMERA  # the fallback: camera ranging
        elif update.range_used:
            source = RangeSource.FUSED if update.bearing_used else RangeSource.LIDAR
        elif update.bearing_used:
            source = RangeSource.CAMERA
        self.high_level = HighLevelState(
            distance_m=self.ekf.range_m,
            theta_deg=self.ekf.bearing_deg,
            range_source=source,
            ekf_update=update,
            alarms=decision.alarms,
            lidar_trusted=decision.lidar_trusted,
            camera_trusted=decision.camera_trusted,
        )
        return (
            self.ekf.range_m,
            math.radians(self.ekf.bearing_deg),
            self.ekf.range_rate_mps,
            math.radians(self.ekf.bearing_rate_degps),
        )

    def _run_high_level(self, out: TickOutput, now_s: float) -> None:
        c, m = self._config, self.mode
        distance, theta, range_rate, theta_rate = self._target(now_s)
        if m.vel_mode:
            since = self._vel_mode_since_s if self._vel_mode_since_s is not None else now_s
            out.vel = velocity_profile(now_s - since, m.command_velocity, m.d_amplitude, m.d_period)
            out.accel = 0.0
            if c.gps_mode and (self._gps_stop or self.gps_check.exhausted):
                # Dead reckoning has run too long to trust the path: brake to a stop (latched).
                self._gps_stop = True
                out.vel = max(
                    0.0, self._last.vel - c.integrity.blind_stop_decel_mps2 * c.high_level_dt_s
                )
                out.accel = -c.integrity.blind_stop_decel_mps2 if out.vel > 0.0 else 0.0
        elif math.isfinite(distance):
            gains = c.attack if m.hl_atk_mode else c.nominal
            out.accel = constant_time_headway_accel(distance, range_rate, self.speed_mps, gains)
            out.vel = self.integrator.step(out.accel, c.high_level_dt_s)
            if c.integrity.enabled and c.integrity.no_reverse:
                # The original reverses when too close; in a platoon the car behind is there.
                # And a car stopped closer than the standstill spacing stays put: with the
                # floor at 0 the range noise alone would make it creep into the car ahead.
                creeping = self.speed_mps < STANDSTILL_MPS and distance < gains.nominal_distance_m
                if out.vel < 0.0 or creeping:
                    out.vel = self.integrator.speed_mps = 0.0
        else:
            # Nothing to follow (a GPS leader without a fix): come to rest.
            out.accel = 0.0
            self.integrator.reset()
            out.vel = 0.0
        steer_confirmed = False
        if m.curv_auto:
            out.curvature = m.curv
        elif math.isfinite(distance):
            out.curvature = pure_pursuit_curvature(theta, distance, c.pp_damping_s, theta_rate)
            update = self.high_level.ekf_update
            if update is not None and update.bearing_used:
                # Pure pursuit on a noisy bearing jitters by more than the curve's curvature:
                # hold its mean over the last second or so, not the last sample.
                held, _ = self._held_curvature
                alpha = min(1.0, c.high_level_dt_s / CURVATURE_HOLD_TAU_S)
                self._held_curvature = (held + alpha * (out.curvature - held), now_s)
                steer_confirmed = True
            elif (
                update is not None
                and c.integrity.enabled
                and c.integrity.bearing_hold_s > 0.0
                and (
                    now_s - self._held_curvature[1] <= c.integrity.bearing_hold_s
                    or self.high_level.range_source in (RangeSource.LIDAR, RangeSource.FUSED)
                )
            ):
                # No bearing (camera lost): the car ahead drives the curve it drove; while the
                # lidar's narrow beam still hits it, the held curve is confirmed.
                out.curvature = self._held_curvature[0]
                steer_confirmed = self.high_level.range_source == RangeSource.LIDAR
        else:
            out.curvature = 0.0
        update = self.high_level.ekf_update
        if update is not None and not m.vel_mode and not c.gps_mode:
            self._blind_step(out, now_s, update.range_used, steer_confirmed or m.curv_auto)
        out.vel_l, out.vel_r = steering_split(
            out.vel, out.curvature, c.track_width_m, c.wheelbase_coefficient
        )

    def _blind_step(
        self, out: TickOutput, now_s: float, range_used: bool, steer_confirmed: bool
    ) -> None:
        """A follower that lost its range or its bearing brakes to a stop (``BlindStop``)."""
        if not self.blind.update(now_s, range_used, steer_confirmed):
            return
        c = self._config
        speed = self.blind.speed(self.integrator.speed_mps, c.high_level_dt_s)
        self.integrator.speed_mps = speed
        out.accel = -c.integrity.blind_stop_decel_mps2 if speed > 0.0 else 0.0
        out.vel = speed
        if c.integrity.bearing_hold_s > 0.0 and not self.mode.curv_auto:
            out.curvature = self._held_curvature[0]  # brake along the curve it was on
        camera_silent = now_s - self._bearings_time_s > c.camera_timeout_s
        if not self.integrity.false_target and (camera_silent or not self._bearings_deg):
            self.integrity.raise_alarm(ALARM_CAMERA_LOST, now_s)
        self.high_level = dataclasses.replace(
            self.high_level,
            blind_stop=self.blind.reason,
            alarms=self.high_level.alarms | self.integrity.alarms(now_s),
        )
