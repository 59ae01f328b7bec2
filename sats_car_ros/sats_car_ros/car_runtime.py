"""The car's runtime: everything between "an input arrived / a tick is due" and "these outputs,
this safety state, this status". No ROS, no clock of its own.

``CarRuntime`` owns one car's ``CarController`` (the control core) and ``SafetySupervisor`` and
the bookkeeping around them that the controller node, the bag replay and the fast simulator
all need and once wrote three times:

* inputs wait for the next tick, which applies them in one fixed order: wheel speeds and lidar
  (``sensor_data``) first, then GPS fixes, then camera frames, which are judged against them
  (the range checks compare the camera with the lidar of the same tick), whatever order they
  arrived in; within one kind, arrival order;
* a camera frame's per-block distances (``range_checks.block_distances``) are derived here,
  once, from the block heights the frame carries;
* a ``car_command`` with a non-finite number is refused before the verifier sees it; the rest
  go through the core's ``CommandVerifier`` (signature, car, replay window) and are counted;
* a ``/master`` message goes through the ``MasterVerifier``'s decision (a forged stop is
  obeyed, a forged arm ignored) before it reaches the supervisor as a heartbeat;
* every tick counts the ticks missed since the last one (from the gap between their times),
  evaluates safety, ticks the core, reports a controlled stop of the core as such
  (``safety.reported``) and says whether a status is due (every ``STATUS_EVERY_TICKS`` ticks or
  when the reported state changed);
* ``status()`` gives the values a ``CarStatus`` carries, but the signature (the node's).

Times: every method takes the car's clock from the caller, in seconds (``now_s``; a
measurement's own time ``measured_s``: when the hub or the camera took it, on that clock). The
command verifiers' replay window is judged on the ROS clock the station stamps with, so
``on_command`` and ``on_master`` take that too (``ros_ns``; None: the window is not applied, as
in a replay, which has no clock of the station's).
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

from sats_car_ros.auth import DEFAULT_WINDOW_S, MasterDecision
from sats_car_ros.control import Mode, TickOutput
from sats_car_ros.controller import STATUS_EVERY_TICKS, CarController
from sats_car_ros.params import ControllerConfig
from sats_car_ros.path import GeoPath
from sats_car_ros.range_checks import block_distances
from sats_car_ros.safety import SafetyState, SafetySupervisor, reported

# Inputs of one kind kept for the next tick: seconds of them, should the ticks stop (the
# oldest go first; a car whose loop stopped is stopped by the watchdog anyway).
MAX_PENDING_INPUTS = 200
NON_FINITE = "non_finite"  # on_command's reason for a command with a NaN or an infinity


def seconds(ns: int) -> float:
    """A clock reading in nanoseconds as the runtime's seconds. The node's clock and a
    replay's times both go through here, so one instant is one float in both."""
    return ns * 1e-9


def measurement_time(stamp_s: float, ros_now_s: float, car_now_s: float) -> float | None:
    """When a measurement stamped ``stamp_s`` (ROS time, s) was taken, on the car's clock.

    Its age is measured on the ROS clock it was stamped with (the hub and the camera run on
    the same machine) and taken back from the car's clock; a stamp from the future counts as
    now. An unstamped message (0, e.g. ``ros2 topic pub``) has no age to judge: None.
    """
    if stamp_s <= 0.0:
        return None
    return car_now_s - max(0.0, ros_now_s - stamp_s)


@dataclass(frozen=True)
class RuntimeSettings:
    """What the runtime needs besides the controller's parameters (``ControllerConfig``)."""

    car: str = "car"  # the car's name (namespace without the slash): commands are for it
    command_key: bytes | None = None  # the shared key (auth.load_key); None: authentication off
    command_window_s: float = DEFAULT_WINDOW_S  # command_window: the replay window, s


@dataclass(slots=True)
class CameraFrame:
    """One ``camera/blocks`` frame in plain values (``BlockInfo``'s fields the car uses).

    ``all_thetas_deg`` are every block's calibrated bearing (degrees, NaN for a block without
    one); the target's ``distance_m``, ``confidence`` and ``theta_deg`` count only when
    ``target_found``. ``target_height_px`` and ``block_heights_px`` (one per bearing, pixels)
    give every block's distance; without heights the range checks cannot pick among plates.
    """

    all_thetas_deg: Sequence[float]
    target_found: bool = False
    distance_m: float = math.nan
    confidence: float = 0.0
    theta_deg: float = math.nan
    target_height_px: float = 0.0
    block_heights_px: Sequence[float] = ()


@dataclass(frozen=True)
class CommandResult:
    """What became of one ``car_command``: applied, or why not (``NON_FINITE`` or the
    verifier's reason: ``unsigned``, ``bad_mac``, ``wrong_car``, ``replay``, ...)."""

    accepted: bool
    reason: str = ""


@dataclass(slots=True)
class TickResult:
    """One tick: the core's outputs and what safety decided. The runtime refills one object
    every tick: read it before the next tick (or copy it)."""

    output: TickOutput
    state: SafetyState  # as reported (a controlled stop of the core counts as a stop)
    allowed: bool  # what the core was given: the supervisor's decision (or the caller's)
    missed_ticks: int  # ticks missed before this one (from the gap to the last tick)
    status_due: bool  # a status should go out: the cadence, or the reported state changed


@dataclass(frozen=True)
class StatusValues:
    """Everything ``CarStatus`` carries but its header (units as in CarStatus.msg)."""

    armed: bool
    stopped: bool
    latched: bool
    stop_reason: int
    stop_detail: str
    range_source: int
    alarms: int
    speed: float  # m/s
    distance: float  # m
    path_error: float  # m
    command_velocity: float  # m/s
    tick_duration_ms: float
    tick_duration_max_ms: float
    missed_ticks: int
    master_age: float  # s
    sensor_age: float  # s
    camera_age: float  # s
    command_age: float  # s


class CarRuntime:
    """One car's runtime; see the module docstring. Inputs by ``on_*``, then ``tick()``."""

    def __init__(
        self,
        config: ControllerConfig,
        path: GeoPath | None = None,
        settings: RuntimeSettings = RuntimeSettings(),
    ) -> None:
        self.settings = settings
        self.core = CarController(config, path)
        self.core.set_command_key(settings.command_key, settings.car)
        for verifier in (self.core.commands, self.core.master):
            verifier.freshness.window_s = settings.command_window_s
        self.safety = SafetySupervisor(config.safety)
        # Pending inputs, one queue per kind: the tick applies them kind by kind in the order
        # of the module docstring, each queue in its order of arrival.
        self._sensors: deque[tuple[float, float, float, float]] = deque(maxlen=MAX_PENDING_INPUTS)
        self._fixes: deque[tuple[float, float, float, float]] = deque(maxlen=MAX_PENDING_INPUTS)
        self._frames: deque[tuple[CameraFrame, float]] = deque(maxlen=MAX_PENDING_INPUTS)
        self.last_sensor_s = self.last_camera_s = -math.inf
        self.last_command_s = self.last_master_s = -math.inf
        self.last_yaw_deg = math.nan  # the newest GPS heading applied (heading_info)
        self.last_tick_s: float | None = None
        self.ticks = 0
        self.missed_total = 0
        self.non_finite_commands = 0  # car_command refused for a NaN or an infinity
        self.durations_ms: deque[float] = deque(maxlen=max(1, int(config.controller_rate_hz)))
        self.output = TickOutput()
        # Until the first tick: the supervisor's start (latched, not armed; no timeout can
        # latch a latched supervisor, so the instant does not matter).
        self.state = self.safety.evaluate(0.0)
        self._dt_s = config.dt_s
        # The last status's decision (none yet: the first tick's is a change).
        self._status_allowed: bool | None = None
        self._status_reason = -1
        # The one result object, refilled by every tick: a tick's result is read before the
        # next tick, and building one per car and tick costs fast mode more than the refill.
        self._result = TickResult(self.output, self.state, False, 0, False)

    @property
    def config(self) -> ControllerConfig:
        return self.core.config

    def reconfigure(self, config: ControllerConfig, path: GeoPath | None = None) -> None:
        """New parameters, between ticks (``CarController.reconfigure``, the supervisor's)."""
        self.core.reconfigure(config, path)
        self.safety.params = config.safety
        self._dt_s = config.dt_s

    # Inputs -------------------------------------------------------------------------------

    def on_sensor(
        self, left_speed_mps: float, right_speed_mps: float, front_range_m: float, measured_s: float
    ) -> None:
        """A ``sensor_data`` frame (wheel speeds, lidar range), applied at the next tick."""
        self._sensors.append((left_speed_mps, right_speed_mps, front_range_m, measured_s))

    def on_gps(self, lat_deg: float, lon_deg: float, yaw_deg: float, measured_s: float) -> None:
        """A GPS/INS fix (``gps``), applied at the next tick."""
        self._fixes.append((lat_deg, lon_deg, yaw_deg, measured_s))

    def on_camera(self, frame: CameraFrame, measured_s: float) -> None:
        """A camera frame, applied at the next tick."""
        self._frames.append((frame, measured_s))

    def on_command(
        self, mode: Mode, frame_id: str, now_s: float, ros_ns: int | None = None
    ) -> CommandResult:
        """A ``car_command`` (``frame_id``: its signature tag), applied at once when finite and
        authentic. Commands are not measurements: the link watchdog judges their arrival."""
        self.last_command_s = now_s
        m = mode
        numbers = (m.command_velocity, m.d_amplitude, m.d_period, m.curv, m.pwm_l, m.pwm_r)
        if not all(math.isfinite(v) for v in numbers):
            self.non_finite_commands += 1
            return CommandResult(False, NON_FINITE)
        verifier = self.core.commands
        verifier.clock_ns = None if ros_ns is None else (lambda: ros_ns)
        if not self.core.command(mode, frame_id, now_s):
            return CommandResult(False, verifier.last_reason)
        return CommandResult(True)

    def on_master(
        self,
        frame_id: str,
        master_on: bool,
        update_param: bool,
        stamp_ns: int,
        now_s: float,
        ros_ns: int | None = None,
    ) -> MasterDecision:
        """A ``/master`` message (header ``stamp_ns``), judged by the ``MasterVerifier``; a
        heartbeat it lets through reaches the supervisor. The caller re-reads its parameter
        file when the decision says ``update_param``."""
        verifier = self.core.master
        verifier.clock_ns = None if ros_ns is None else (lambda: ros_ns)
        decision = verifier.decide(frame_id, master_on, update_param, stamp_ns, now_s)
        if decision.heartbeat:
            self.last_master_s = now_s
            self.safety.on_master(decision.master_on, now_s)
        return decision

    def _apply_inputs(self) -> None:
        core = self.core
        # Conditionals, not max(): on this path a builtin call costs more than the comparison
        # (fast mode: sim/README.md).
        sensors = self._sensors
        if sensors:
            for left, right, front, measured in sensors:
                if measured > self.last_sensor_s:  # noqa: PLR1730
                    self.last_sensor_s = measured
                self.safety.on_sensor(self.last_sensor_s)
                core.on_sensor(left, right, front)
            sensors.clear()
        fixes = self._fixes
        if fixes:
            for lat, lon, yaw, measured in fixes:
                self.last_yaw_deg = yaw
                core.on_gps(lat, lon, yaw, measured)
            fixes.clear()
        frames = self._frames
        if frames:
            for f, measured in frames:
                if measured > self.last_camera_s:  # noqa: PLR1730
                    self.last_camera_s = measured
                if f.target_found:
                    heights = f.block_heights_px
                    distances = (
                        block_distances(f.distance_m, f.target_height_px, heights)
                        if heights
                        else ()
                    )
                    core.on_camera(f.all_thetas_deg, measured, f.distance_m, f.confidence,
                                   f.theta_deg, distances)  # fmt: skip
                else:
                    core.on_camera(f.all_thetas_deg, measured)
            frames.clear()

    # The loop -----------------------------------------------------------------------------

    def tick(self, now_s: float, allowed: bool | None = None) -> TickResult:
        """One control tick at ``now_s``: the pending inputs, safety, the core.

        ``allowed`` replaces the supervisor's decision (a replay comparing the control law
        alone with a recorded decision); the supervisor still runs."""
        missed = 0
        last = self.last_tick_s
        if last is not None:
            missed = int((now_s - last) / self._dt_s + 0.5) - 1
            if missed > 0:  # max_missed_ticks is 2 or more: 0 missed never latches
                self.missed_total += missed
                self.safety.on_missed_ticks(missed)
            else:
                missed = 0
        self.last_tick_s = now_s
        self._apply_inputs()
        state = self.safety.evaluate(now_s)
        given = state.allowed if allowed is None else allowed
        core = self.core
        out = core.tick(now_s, given)
        controlled = core.controlled_stop
        if controlled is not None:
            state = reported(state, controlled)
        self.state, self.output = state, out
        self.ticks += 1
        due = self.ticks % STATUS_EVERY_TICKS == 0
        if state.allowed != self._status_allowed or state.reason != self._status_reason:
            due = True
        if due:
            self._status_allowed, self._status_reason = state.allowed, state.reason
        result = self._result
        result.output, result.state, result.allowed = out, state, given
        result.missed_ticks, result.status_due = missed, due
        return result

    def tick_took(self, duration_ms: float) -> None:
        """How long the caller's tick took (its own clock: the runtime has none)."""
        self.durations_ms.append(duration_ms)

    def stalled(self, now_s: float) -> bool:
        """No tick for ``max_missed_ticks`` periods: the loop is stuck (the watchdog's test)."""
        last = self.last_tick_s
        c = self.core.config
        return last is not None and now_s - last > c.safety.max_missed_ticks * c.dt_s

    def on_stall(self) -> None:
        """The watchdog found the loop stuck: latch the overrun stop."""
        self.safety.on_missed_ticks(self.core.config.safety.max_missed_ticks)

    def fault(self, detail: str) -> None:
        """A failed tick (any exception): stop and latch."""
        self.safety.fault(detail)

    # Status -------------------------------------------------------------------------------

    def status(self, now_s: float) -> StatusValues:
        """The last tick's status values at ``now_s`` (ages are from it)."""
        state, out, hl, core = self.state, self.output, self.core.high_level, self.core
        durations = self.durations_ms
        return StatusValues(
            armed=bool(state.allowed),  # a controlled stop (safety.reported) is not armed
            stopped=bool(out.pwm_out_l == 0.0 and out.pwm_out_r == 0.0),
            latched=bool(state.latched),
            stop_reason=int(state.reason),
            stop_detail=state.detail,
            range_source=int(hl.range_source),
            alarms=core.alarms(now_s),
            speed=core.speed_mps,
            distance=hl.distance_m,
            path_error=hl.path_error_m,
            command_velocity=out.vel,
            tick_duration_ms=durations[-1] if durations else 0.0,
            tick_duration_max_ms=max(durations) if durations else 0.0,
            missed_ticks=self.missed_total,
            master_age=now_s - self.last_master_s,
            sensor_age=now_s - self.last_sensor_s,
            camera_age=now_s - self.last_camera_s,
            command_age=now_s - self.last_command_s,
        )


def status_fields(values: StatusValues) -> dict[str, object]:
    """``values`` by CarStatus field name (every field of StatusValues is one)."""
    return dataclasses.asdict(values)
