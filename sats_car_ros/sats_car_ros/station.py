"""The ground station's core: e-stop and arming, the fleet's status, config pushes, the audit
log, and the live string-stability monitor (``StringMonitor``).

Pure Python: the master node (``master_node.py``) and the web server call it; tests drive it
with their own clock. Times are seconds on one monotonic clock supplied by the caller.
"""

from __future__ import annotations

import dataclasses
import math
import secrets
from collections import deque
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sats_car_ros import params as controller_params
from sats_car_ros.metrics import (
    disturbance_carrier,
    smoothed_speed_peaks,
    string_stability,
    velocity_spread,
)
from sats_car_ros.safety import StopReason

# An arm request must be confirmed within this time, or it lapses (two-step arming).
ARM_CONFIRM_WINDOW_S = 10.0

# CarCommand fields a push may set, with their types and ranges (the message has no ranges).
CAR_COMMAND_FIELDS: dict[str, tuple[type, float | None, float | None]] = {
    "hl_active": (bool, None, None),
    "hl_atk_mode": (bool, None, None),
    "ll_active": (bool, None, None),
    "vel_mode": (bool, None, None),
    "command_velocity": (float, -10.0, 10.0),
    "d_amplitude": (float, 0.0, 10.0),
    "d_period": (float, 0.0, 3600.0),
    "curv_auto": (bool, None, None),
    "curv": (float, -5.0, 5.0),
    "pwm_mode": (bool, None, None),
    "pwm_l": (float, -1.0, 1.0),
    "pwm_r": (float, -1.0, 1.0),
}

# The words for CarStatus.stop_reason (StopReason, whose values are the message's REASON_*).
REASON_NAMES = {
    int(StopReason.NONE): "none",
    int(StopReason.NOT_ARMED): "not armed",
    int(StopReason.ESTOP): "e-stop",
    int(StopReason.MASTER_TIMEOUT): "master timeout",
    int(StopReason.SENSOR_STALE): "sensor stale",
    int(StopReason.LOOP_OVERRUN): "loop overrun",
    int(StopReason.FAULT): "fault",
    int(StopReason.BLIND_STOP): "blind stop",
    int(StopReason.GPS_DEAD_RECKONING): "gps dead reckoning",
}


@dataclass(frozen=True)
class AuditEntry:
    """One control operation: who asked, what, when, and what came of it."""

    time_s: float
    who: str
    operation: str
    detail: str
    ok: bool

    def as_dict(self) -> dict[str, Any]:
        return {
            "time_s": self.time_s,
            "who": self.who,
            "operation": self.operation,
            "detail": self.detail,
            "ok": self.ok,
        }


@dataclass
class MasterState:
    """What ``/master`` says. Starts e-stopped: nothing moves until an operator arms."""

    master_on: bool = False
    _arm_challenge: str | None = None
    _arm_requested_s: float = -math.inf

    def estop(self) -> None:
        self.master_on = False
        self._arm_challenge = None

    def request_arm(self, now_s: float) -> str:
        """Step one of arming: returns the challenge that ``confirm_arm`` must echo."""
        self._arm_challenge = secrets.token_hex(8)
        self._arm_requested_s = now_s
        return self._arm_challenge

    def confirm_arm(self, challenge: str, now_s: float) -> bool:
        """Step two: arm if the challenge matches and has not lapsed."""
        ok = (
            self._arm_challenge is not None
            and secrets.compare_digest(challenge, self._arm_challenge)
            and now_s - self._arm_requested_s <= ARM_CONFIRM_WINDOW_S
        )
        self._arm_challenge = None
        if ok:
            self.master_on = True
        return ok


@dataclass
class CarRecord:
    name: str
    status: dict[str, Any] = field(default_factory=dict)
    status_time_s: float = -math.inf
    diagnostics: dict[str, dict[str, str]] = field(default_factory=dict)
    history: list[tuple[float, float, float]] = field(default_factory=list)  # t, speed, dist
    authentic: int = 0  # status messages taken (signed by the car's key, or no key in use)
    refused: dict[str, int] = field(default_factory=dict)  # status not taken, by reason
    refused_time_s: float = -math.inf


class Fleet:
    """Every car the station has heard of, with its latest status and a short history.

    Which of them are real cars (``real``): with a command key only those that sent a status
    signed with it, and with a fleet file (``members``) only the cars it lists. The others
    (a node named ``controller`` anywhere, a car whose every status is forged) are kept
    apart (``untrusted``): never shown, monitored or pushed to as cars.
    """

    def __init__(self, history_s: float = 30.0) -> None:
        self.cars: dict[str, CarRecord] = {}
        self.history_s = history_s
        self.authenticated = False  # the station has a key: a car's status must be signed
        self.members: frozenset[str] | None = None  # the fleet file's cars (None: no file)

    def real(self, name: str) -> bool:
        rec = self.cars.get(name)
        if rec is None or (self.members is not None and name not in self.members):
            return False
        return rec.authentic > 0 or not self.authenticated

    def real_cars(self) -> dict[str, CarRecord]:
        return {n: r for n, r in self.cars.items() if self.real(n)}

    def refuse_status(self, name: str, reason: str, now_s: float) -> None:
        """A status message that is not the car's own (unsigned, forged, replayed): counted,
        never shown."""
        rec = self.car(name)
        rec.refused[reason] = rec.refused.get(reason, 0) + 1
        rec.refused_time_s = now_s

    def untrusted(self, now_s: float) -> list[dict[str, Any]]:
        """JSON-ready list of what was discovered but is no real car, and why."""
        out = []
        for name in sorted(self.cars, key=_natural_key):
            if self.real(name):
                continue
            rec = self.cars[name]
            if self.members is not None and name not in self.members:
                why = "not in the fleet file"
            elif rec.refused:
                why = "status not signed with the fleet's key: " + ", ".join(
                    f"{k} {v}" for k, v in sorted(rec.refused.items())
                )
            else:
                why = "no signed status yet"
            out.append({"name": name, "why": why, "refused": dict(rec.refused)})
        return out

    def car(self, name: str) -> CarRecord:
        if name not in self.cars:
            self.cars[name] = CarRecord(name)
        return self.cars[name]

    def update_status(self, name: str, status: Mapping[str, Any], now_s: float) -> None:
        rec = self.car(name)
        rec.authentic += 1
        rec.status = dict(status)
        rec.status_time_s = now_s
        rec.history.append(
            (now_s, float(status.get("speed", math.nan)), float(status.get("distance", math.nan)))
        )
        cutoff = now_s - self.history_s
        while rec.history and rec.history[0][0] < cutoff:
            rec.history.pop(0)

    def update_diagnostics(
        self, name: str, component: str, values: Mapping[str, str], now_s: float
    ) -> None:
        self.car(name).diagnostics[component] = {**values, "_time_s": f"{now_s:.3f}"}

    def snapshot(self, now_s: float) -> list[dict[str, Any]]:
        """JSON-ready summary of every real car, sorted by name (bb2 before bb10)."""
        out = []
        for name in sorted(self.real_cars(), key=_natural_key):
            rec = self.cars[name]
            s = rec.status
            out.append(
                {
                    "name": name,
                    "armed": bool(s.get("armed", False)),
                    "stopped": bool(s.get("stopped", True)),
                    "latched": bool(s.get("latched", True)),
                    "reason": REASON_NAMES.get(int(s.get("stop_reason", 1)), "unknown"),
                    "detail": s.get("stop_detail", ""),
                    "speed": _finite_or_none(s.get("speed")),
                    "distance": _finite_or_none(s.get("distance")),
                    "path_error": _finite_or_none(s.get("path_error")),
                    "alarms": int(s.get("alarms", 0)),
                    "missed_ticks": int(s.get("missed_ticks", 0)),
                    "last_heard_s": _finite_or_none(now_s - rec.status_time_s),
                    "diagnostics": rec.diagnostics,
                    "status_refused": sum(rec.refused.values()),
                    "status_refused_age_s": _finite_or_none(now_s - rec.refused_time_s),
                }
            )
        return out


def plan_push(config: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """Split and validate a configuration into controller parameters and CarCommand fields.

    Raises ValueError naming every bad entry, before anything is sent to any car. The
    configuration may mix both kinds: ``{"kp": 1.2, "vel_mode": true, "command_velocity": 1}``.
    """
    param_values: dict[str, Any] = {}
    command: dict[str, Any] = {}
    errors: list[str] = []
    for key, value in config.items():
        if key in CAR_COMMAND_FIELDS:
            kind, low, high = CAR_COMMAND_FIELDS[key]
            try:
                command[key] = _check(key, value, kind, low, high)
            except ValueError as err:
                errors.append(str(err))
        elif key in controller_params.SPEC_BY_NAME:
            if controller_params.SPEC_BY_NAME[key].read_only:
                errors.append(f"{key}: read-only on a running car (needs a restart)")
                continue
            param_values[key] = value
        else:
            errors.append(f"{key}: neither a controller parameter nor a CarCommand field")
    try:
        param_values = controller_params.validate(param_values)
    except ValueError as err:
        errors.append(str(err))
    if errors:
        raise ValueError("; ".join(errors))
    return param_values, command


def select_cars(requested: Iterable[str] | None, known: Iterable[str]) -> list[str]:
    """The cars a push goes to: the named ones (unknown names kept: they report unreachable),
    or every known car when none are named."""
    names = list(requested) if requested is not None else []
    return sorted(set(names) if names else set(known), key=_natural_key)


def _check(key: str, value: Any, kind: type, low: float | None, high: float | None) -> Any:
    if kind is bool:
        if not isinstance(value, bool):
            raise ValueError(f"{key}: expected true/false, got {value!r}")
        return value
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{key}: expected a number, got {value!r}")
    number = float(value)
    if not math.isfinite(number):
        raise ValueError(f"{key}: must be finite")
    if low is not None and number < low:
        raise ValueError(f"{key}: {value} is below the minimum {low}")
    if high is not None and number > high:
        raise ValueError(f"{key}: {value} is above the maximum {high}")
    return number


def _finite_or_none(value: Any) -> float | None:
    try:
        number = float(value)
    except (TypeError, ValueError):
        return None
    return number if math.isfinite(number) else None


def natural_order(names: Iterable[str]) -> list[str]:
    """Car names in platoon order: bb2 before bb10 (the leader is the lowest number)."""
    return sorted(names, key=_natural_key)


def _natural_key(name: str) -> tuple[str, int, str]:
    head = name.rstrip("0123456789")
    tail = name[len(head) :]
    return (head, int(tail) if tail else -1, name)


# The string-stability monitor --------------------------------------------------------------

CAR_LENGTH_M = 0.55  # bumper to bumper, a 1/10-scale touring car (as the simulators' cars)


@dataclass(frozen=True)
class MonitorParams:
    """The station monitor's settings. The headway values are the controllers' defaults
    (``nom_dist``, ``h``): the spacing a car is meant to keep, for the spacing error and the
    utilisation; pushes that change them should change these too."""

    window_s: float = 16.0  # two periods of the thesis' 8 s disturbance
    rate_hz: float = 10.0  # the grid the cars' status is resampled on (status is 10 Hz)
    smooth_s: float = 1.0  # moving average before the peaks (wheel-loop jitter), as the sims
    tolerance: float = 0.10  # growth per car still called stable (noisy live data)
    disturbance_floor_mps: float = 0.1  # a smoothed speed peak below this carries nothing
    min_speed_mps: float = 0.3  # a leader slower than this: the platoon is not driving
    hold_s: float = 3.0  # unstable this long before the alarm
    coverage: float = 0.8  # a car's status must cover this fraction of the window
    nominal_distance_m: float = 0.5
    time_headway_s: float = 0.5
    car_length_m: float = CAR_LENGTH_M


@dataclass(frozen=True)
class MonitorVerdict:
    """One evaluation. ``state``: ``idle`` (too little data, or the platoon is not driving),
    ``quiet`` (no disturbance to judge), ``stable`` or ``unstable``; ``alarm`` once unstable
    for ``hold_s``. Per-car lists follow ``cars`` (the platoon order, leader first)."""

    time_s: float
    state: str
    alarm: bool
    cars: tuple[str, ...] = ()
    speed_peaks_mps: tuple[float, ...] = ()
    gains: tuple[float, ...] = ()  # peak of car i / peak of car i-1, from ``judged_from``
    judged_from: str = ""  # the first car that carries a disturbance
    amplification: float = math.nan  # last car's peak / judged_from's peak
    spacing_error_peak_m: tuple[float, ...] = ()  # per follower: max |d - (d0 + h v)|
    velocity_spread_mps: float = math.nan
    utilisation: float = math.nan
    suspect: str = ""  # the car with the largest gain above the tolerance
    alarm_since_s: float = math.nan
    detail: str = ""

    def as_dict(self) -> dict[str, Any]:
        def num(x: float) -> float | None:
            return round(x, 4) if math.isfinite(x) else None

        return {
            "time_s": self.time_s,
            "state": self.state,
            "alarm": self.alarm,
            "cars": list(self.cars),
            "speed_peaks_mps": [num(x) for x in self.speed_peaks_mps],
            "gains": [num(x) for x in self.gains],
            "judged_from": self.judged_from,
            "amplification": num(self.amplification),
            "spacing_error_peak_m": [num(x) for x in self.spacing_error_peak_m],
            "velocity_spread_mps": num(self.velocity_spread_mps),
            "utilisation": num(self.utilisation),
            "suspect": self.suspect,
            "alarm_since_s": num(self.alarm_since_s),
            "detail": self.detail,
        }


class StringMonitor:
    """The platoon's string stability, live, from the cars' ``status`` (speed, distance).

    Over the last ``window_s`` every car's status is resampled on one grid and smoothed (1 s),
    and the shared definitions (``sats_car_ros.metrics``) give the verdict: per-car peak speed
    deviation from the leader's mean speed, their ratios down the platoon from the first car
    that carries a disturbance, and the amplification. A ratio above ``1 + tolerance`` for
    ``hold_s`` raises the alarm and names the car with the largest ratio as the suspect: a
    car that amplifies what it receives runs gains that are not string stable (Dunn's attack,
    thesis chapter 5). Also:

    * spacing error per follower: ``distance - (d0 + h * speed)``, its peak over the window;
    * velocity spread: the standard deviation of every car's speed over the window (thesis
      Fig. 5.9), ``metrics.velocity_spread``;
    * utilisation: the platoon's flow against the flow it was designed for at the same mean
      speed, ``(L + d0 + h v) / (L + mean gap)`` with ``L`` the car length, ``v`` the mean speed
      and the gap the followers' mean ``distance``: 1 at the designed spacing, below 1 when
      gaps open (road wasted, thesis Fig. 5.10's "highway utilisation"), above 1 when the cars
      drive closer than designed.

    Pure: the master node feeds ``add`` and calls ``evaluate`` with its monotonic clock.
    """

    def __init__(self, params: MonitorParams | None = None) -> None:
        self.params = params or MonitorParams()
        self._samples: dict[str, deque[tuple[float, float, float]]] = {}
        self._unstable_since = math.nan
        self.alarm_count = 0
        self.last = MonitorVerdict(-math.inf, "idle", False, detail="no status yet")

    def add(self, car: str, t_s: float, speed_mps: float, distance_m: float) -> None:
        """One ``status`` of ``car`` (non-finite values are kept as gaps)."""
        q = self._samples.setdefault(car, deque())
        q.append((t_s, float(speed_mps), float(distance_m)))
        cutoff = t_s - 2.0 * self.params.window_s
        while q and q[0][0] < cutoff:
            q.popleft()

    def _grid(self, car: str, grid: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        q = self._samples.get(car)
        p = self.params
        if not q:
            return None
        a = np.asarray(q, dtype=float)
        inside = a[:, 0] >= grid[0]
        if a[-1, 0] < grid[-1] - 1.0 or np.sum(inside) < p.coverage * grid.size:
            return None  # silent, or too few samples in the window
        t, v, d = a[:, 0], a[:, 1], a[:, 2]
        ok_v = np.isfinite(v)
        if np.sum(ok_v) < 2:
            return None
        speed = np.interp(grid, t[ok_v], v[ok_v])
        ok_d = np.isfinite(d)
        dist = (
            np.interp(grid, t[ok_d], d[ok_d]) if np.sum(ok_d) >= 2 else np.full_like(grid, np.nan)
        )
        return speed, dist

    def evaluate(self, now_s: float, cars: Sequence[str]) -> MonitorVerdict:
        """The verdict on ``cars`` (platoon order, leader first) at ``now_s``."""
        p = self.params
        n = max(2, round(p.window_s * p.rate_hz))
        grid = np.linspace(now_s - p.window_s, now_s, n)
        series = [self._grid(c, grid) for c in cars]
        judged = [c for c, s in zip(cars, series, strict=True) if s is not None]
        data = [s for s in series if s is not None]
        if len(data) < 2 or data[0] is not series[0]:
            return self._idle(now_s, tuple(judged), "fewer than 2 cars reporting (or no leader)")
        speeds = np.vstack([d[0] for d in data])
        dists = np.vstack([d[1] for d in data[1:]])
        leader_mean = float(np.mean(speeds[0]))
        if leader_mean < p.min_speed_mps:
            return self._idle(now_s, tuple(judged), "the platoon is not driving")
        peaks = smoothed_speed_peaks(speeds, round(p.smooth_s * p.rate_hz), leader_mean)
        peaks = np.where(np.isfinite(peaks), peaks, 0.0)
        spacing = dists - (p.nominal_distance_m + p.time_headway_s * speeds[1:])
        spacing_peaks = tuple(
            float(np.nanmax(np.abs(row))) if np.isfinite(row).any() else math.nan for row in spacing
        )
        spread = velocity_spread(speeds)
        mean_speed = float(np.mean(speeds))
        mean_gap = float(np.nanmean(dists)) if np.isfinite(dists).any() else math.nan
        designed = p.car_length_m + p.nominal_distance_m + p.time_headway_s * mean_speed
        utilisation = (
            designed / (p.car_length_m + mean_gap) if mean_gap > -p.car_length_m else math.nan
        )
        base = MonitorVerdict(
            now_s,
            "quiet",
            False,
            cars=tuple(judged),
            speed_peaks_mps=tuple(float(x) for x in peaks),
            spacing_error_peak_m=spacing_peaks,
            velocity_spread_mps=spread,
            utilisation=utilisation,
            detail="no disturbance to judge",
        )
        first = disturbance_carrier(peaks, p.disturbance_floor_mps)
        if first is None:
            self._unstable_since = math.nan
            self.last = base
            return self.last
        verdict = string_stability(peaks[first:], tolerance=p.tolerance)
        gains = verdict.gains
        worst = int(np.argmax(gains))
        unstable = not verdict.string_stable
        if unstable and math.isnan(self._unstable_since):
            self._unstable_since = now_s
        elif not unstable:
            self._unstable_since = math.nan
        alarm = unstable and now_s - self._unstable_since >= p.hold_s
        if alarm and not self.last.alarm:
            self.alarm_count += 1
        suspect = judged[first + 1 + worst] if unstable else ""
        detail = (
            f"{suspect} amplifies x{gains[worst]:.2f}"
            if unstable
            else f"disturbance from {judged[first]} attenuates"
        )
        self.last = dataclasses.replace(
            base,
            state="unstable" if unstable else "stable",
            alarm=alarm,
            gains=gains,
            judged_from=judged[first],
            amplification=verdict.amplification,
            suspect=suspect,
            alarm_since_s=self._unstable_since + p.hold_s if alarm else math.nan,
            detail=detail,
        )
        return self.last

    def _idle(self, now_s: float, cars: tuple[str, ...], why: str) -> MonitorVerdict:
        self._unstable_since = math.nan
        self.last = MonitorVerdict(now_s, "idle", False, cars=cars, detail=why)
        return self.last
