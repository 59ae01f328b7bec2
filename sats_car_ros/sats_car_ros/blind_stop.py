"""The blind stop of a follower (``BlindStop``): the range checks' last resort when neither
range nor bearing is left to follow on. Pure Python, no ROS."""

from __future__ import annotations

import math

from sats_car_ros.range_checks import IntegrityParams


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
        return self.engaged

    def speed(self, current_mps: float, dt_s: float) -> float:
        """The braking speed command one step on from ``current_mps`` (never above the last
        one: a headway law that wants to speed up, a target reappearing, cannot undo a stop)."""
        start = min(current_mps, self._braking_mps)
        self._braking_mps = max(0.0, start - self.params.blind_stop_decel_mps2 * dt_s)
        return self._braking_mps
