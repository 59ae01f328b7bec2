"""GPS plausibility on the leader (``GpsCheck``): fixes against wheel odometry, for position
jumps and the slow drift of a spoofer. Pure Python, no ROS."""

from __future__ import annotations

import math
from dataclasses import dataclass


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
