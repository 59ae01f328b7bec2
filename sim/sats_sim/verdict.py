"""The verdict of a software-in-the-loop run: ok, or the list of what went wrong. No ROS.

``Judge`` is fed every car's ``status`` (in the SIL, as it arrives; any other caller the same
way, e.g. from a bag) from the arm to the end of driving, plus the world's collisions and the
lockstep's own problems, and says which of these happened:

* an alarm raised (any ``CarStatus.ALARM_*`` bit), in a run without ``--attack``;
* a car stopped before the end (not armed after the arm), with its reason and detail;
* a collision (the world saw a bumper gap of zero or less);
* a follower outside its band (the scenario's ``band_m``, 0.5-3 m by default: the camera's
  working range, thesis §6.3.2) after the settling time;
* a follower that lost the car ahead (no range source) after the settling time;
* the lockstep gave up waiting for a node (it stalled or died; the run was then no longer
  the same on any machine).

Under ``--attack`` the countermeasures' own responses are the point of the run (alarms, a
blind stop, a forged e-stop obeyed, a follower braking out of its band): only collisions, the
platform's stops (station watchdog, stale data, loop overrun, fault) and the lockstep count.
Times in the problems are seconds after the arm.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from sats_car_ros.alarms import ALARM_NAMES
from sats_car_ros.controller import RangeSource
from sats_car_ros.safety import StopReason
from sats_car_ros.station import REASON_NAMES

# A stop no attack excuses: the platform itself failed.
PLATFORM_REASONS = frozenset(
    {StopReason.MASTER_TIMEOUT, StopReason.SENSOR_STALE, StopReason.LOOP_OVERRUN, StopReason.FAULT}
)
RANGE_NONE = int(RangeSource.NONE)  # CarStatus.RANGE_NONE
DEFAULT_BAND_M = (0.5, 3.0)


@dataclass
class CarRecord:
    """What one car did between the arm and the end, as far as the verdict needs it."""

    alarms_first_s: dict[int, float] = field(default_factory=dict)
    stop: tuple[float, int, str] | None = None  # first stop: t, reason, detail
    distance_min_m: float = math.inf
    distance_max_m: float = -math.inf
    lost_since_s: float | None = None
    lost_first_s: float | None = None
    lost_s: float = 0.0
    last_t: float = math.nan


@dataclass
class Judge:
    """See the module docstring. ``followers``: the cars that follow the car ahead."""

    cars: Sequence[str]
    followers: frozenset[str]
    settle_s: float = 10.0
    band_m: tuple[float, float] = DEFAULT_BAND_M
    attack: bool = False
    armed_at_s: float | None = None
    end_s: float = math.inf
    collisions: int = 0
    lockstep: list[str] = field(default_factory=list)
    records: dict[str, CarRecord] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.records = {car: CarRecord() for car in self.cars}

    def status(
        self,
        car: str,
        t_s: float,
        armed: bool,
        reason: int,
        detail: str,
        alarms: int,
        range_source: int,
        distance_m: float,
    ) -> None:
        """One ``status`` of ``car`` at ``t_s`` (seconds on the run's clock)."""
        rec = self.records.get(car)
        # Before end_s only: the tick at end_s itself may already see the final e-stop.
        if rec is None or self.armed_at_s is None or not self.armed_at_s <= t_s < self.end_s:
            return
        t = t_s - self.armed_at_s
        for bit in ALARM_NAMES:
            if alarms & bit and bit not in rec.alarms_first_s:
                rec.alarms_first_s[bit] = t
        if not armed and rec.stop is None:
            rec.stop = (t, int(reason), detail)
        if car in self.followers and t >= self.settle_s and rec.stop is None:
            if range_source == RANGE_NONE or not math.isfinite(distance_m):
                if rec.lost_since_s is None:
                    rec.lost_since_s = t
                    rec.lost_first_s = rec.lost_first_s if rec.lost_first_s is not None else t
            else:
                if rec.lost_since_s is not None:
                    rec.lost_s += t - rec.lost_since_s
                    rec.lost_since_s = None
                rec.distance_min_m = min(rec.distance_min_m, distance_m)
                rec.distance_max_m = max(rec.distance_max_m, distance_m)
        rec.last_t = t

    def problems(self) -> list[str]:
        out: list[str] = []
        low, high = self.band_m
        for car in self.cars:
            rec = self.records[car]
            if not self.attack:
                for bit, t in sorted(rec.alarms_first_s.items(), key=lambda kv: kv[1]):
                    out.append(f"{car} raised {ALARM_NAMES[bit]} (first at {t:.1f} s)")
            if rec.stop is not None:
                t, reason, detail = rec.stop
                if not self.attack or reason in PLATFORM_REASONS:
                    name = REASON_NAMES.get(reason, f"reason {reason}")
                    why = detail if detail.startswith(name) else f"{name}: {detail}".rstrip(": ")
                    out.append(f"{car} stopped at {t:.1f} s ({why})")
            if self.attack or car not in self.followers:
                continue
            lost = rec.lost_s
            if rec.lost_since_s is not None and math.isfinite(rec.last_t):
                lost += rec.last_t - rec.lost_since_s
            if rec.lost_first_s is not None:
                out.append(
                    f"{car} lost the car ahead (no range) for {lost:.1f} s from "
                    f"{rec.lost_first_s:.1f} s"
                )
            if math.isfinite(rec.distance_min_m) and (
                rec.distance_min_m < low or rec.distance_max_m > high
            ):
                out.append(
                    f"{car} left its band after settling: {rec.distance_min_m:.2f}-"
                    f"{rec.distance_max_m:.2f} m (band {low:g}-{high:g} m)"
                )
        if self.collisions:
            out.append(f"{self.collisions} collision(s)")
        out.extend(f"lockstep: {text}" for text in self.lockstep)
        return out

    def alarms(self) -> dict[str, list[str]]:
        """The alarms each car raised after the arm, by name."""
        return {
            car: [ALARM_NAMES[b] for b in rec.alarms_first_s] for car, rec in self.records.items()
        }

    def stops(self) -> dict[str, str]:
        """The cars that stopped before the end, with the reason's name."""
        return {
            car: REASON_NAMES.get(rec.stop[1], str(rec.stop[1]))
            for car, rec in self.records.items()
            if rec.stop is not None
        }

    def verdict(self) -> dict[str, Any]:
        """``{"ok": bool, "problems": [str, ...]}``, JSON-ready."""
        problems = self.problems()
        return {"ok": not problems, "problems": problems}
