"""The car's safety supervisor: when may the motors be driven, and if not, why.

Rules (each a parameter, each pinned by a test):

* ``/master`` ``master_on = false`` stops the car at the next tick (e-stop);
* every stop latches: the car moves again only after an explicit re-arm, which is ``/master``
  going from ``master_on = false`` to ``true``. A freshly started controller is latched too
  (``NOT_ARMED``) and waits for that transition: a latched ``true`` that was already there when
  it started is not a re-arm, nor is a link that comes back;
* ground-station watchdog: no ``/master`` message for ``master_timeout_s`` stops and latches;
* stale sensor data: no ``sensor_data`` for ``sensor_timeout_s`` stops and latches;
* loop overrun: ``max_missed_ticks`` ticks missed in a row stops and latches;
* a fault (exception, shutdown) stops and latches.

Two more stops are decided by the control core, not here, because the car brakes itself
along its path instead of going to neutral: the follower's blind stop and the leader's stop
after too long on GPS dead reckoning (``controller.CarController.controlled_stop``). The
status reports them with their own reasons (``reported``), so no stop is ever "armed, no
reason".

Times are seconds on the car's one clock (steady on a car, simulated time in the
software-in-the-loop), supplied by the caller, so tests drive it exactly.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass


class StopReason(enum.IntEnum):
    """Why the car is stopped; values are ``CarStatus.REASON_*``."""

    NONE = 0
    NOT_ARMED = 1
    ESTOP = 2
    MASTER_TIMEOUT = 3
    SENSOR_STALE = 4
    LOOP_OVERRUN = 5
    FAULT = 6
    BLIND_STOP = 7  # the follower braked itself to a stop: it cannot see what it follows
    GPS_DEAD_RECKONING = 8  # the leader braked itself to a stop after too long without GPS


@dataclass(frozen=True)
class SafetyParams:
    master_timeout_s: float = 0.5
    sensor_timeout_s: float = 0.1
    max_missed_ticks: int = 10
    require_sensor: bool = True  # PWM mode on a bench without a hub may turn this off


@dataclass(frozen=True)
class SafetyState:
    """The decision: whether the motors may be driven, and if not, why. The ages of the
    inputs it was made on are the caller's to report (``car_runtime.StatusValues``): without
    them one state serves every tick until the decision changes."""

    allowed: bool
    latched: bool
    reason: StopReason
    detail: str


class SafetySupervisor:
    """Latching stop logic. Feed it events; ask ``evaluate(now)`` every tick."""

    def __init__(self, params: SafetyParams) -> None:
        self.params = params
        self._latched = True
        self._reason = StopReason.NOT_ARMED
        self._detail = "waiting for /master to go from off to on"
        self._last_master_on: bool | None = None
        self._last_master_s = -math.inf
        self._last_sensor_s = -math.inf
        self._state: SafetyState | None = None  # the decision, until it changes

    @property
    def latched(self) -> bool:
        return self._latched

    @property
    def reason(self) -> StopReason:
        return self._reason

    def _latch(self, reason: StopReason, detail: str) -> None:
        if not self._latched:
            self._latched = True
            self._reason = reason
            self._detail = detail
            self._state = None

    def on_master(self, master_on: bool, now_s: float) -> None:
        """A ``/master`` message (a heartbeat) arrived."""
        self._last_master_s = now_s
        previous = self._last_master_on
        self._last_master_on = master_on
        if not master_on:
            self._latch(StopReason.ESTOP, "e-stop: /master master_on = false")
        elif previous is False and self._latched:
            # The one way back: an operator turned the master off and on again.
            self._latched = False
            self._reason = StopReason.NONE
            self._detail = ""
            self._state = None

    def on_sensor(self, now_s: float) -> None:
        self._last_sensor_s = now_s

    def on_missed_ticks(self, consecutive: int) -> None:
        if consecutive >= self.params.max_missed_ticks:
            self._latch(StopReason.LOOP_OVERRUN, f"{consecutive} control ticks missed in a row")

    def fault(self, detail: str) -> None:
        self._latch(StopReason.FAULT, detail)

    def evaluate(self, now_s: float) -> SafetyState:
        """Check the timeouts at ``now_s`` and say whether the motors may be driven."""
        if not self._latched:
            master_age = now_s - self._last_master_s
            sensor_age = now_s - self._last_sensor_s
            if master_age > self.params.master_timeout_s:
                self._latch(
                    StopReason.MASTER_TIMEOUT,
                    f"no /master heartbeat for {master_age:.2f} s",
                )
            elif self.params.require_sensor and sensor_age > self.params.sensor_timeout_s:
                self._latch(
                    StopReason.SENSOR_STALE,
                    f"no sensor_data for {sensor_age:.2f} s",
                )
        state = self._state
        if state is None:
            # A new decision: one object until the next (a 50 Hz loop builds none meanwhile).
            latched = self._latched
            state = self._state = SafetyState(not latched, latched, self._reason, self._detail)
        return state


def reported(state: SafetyState, controlled: tuple[StopReason, str] | None) -> SafetyState:
    """The state the car reports: the supervisor's, or the core's own controlled stop.

    A controlled stop (``controlled``: its reason and detail) leaves the motors to the core,
    which brakes to a standstill and holds it until a new command or a re-arm, so it is
    reported as not armed and latched, with its reason; a latch of the supervisor comes first.
    """
    if controlled is None or not state.allowed:
        return state
    reason, detail = controlled
    return SafetyState(allowed=False, latched=True, reason=reason, detail=detail)
