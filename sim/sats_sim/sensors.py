"""What each car's sensors see of the simulated world: encoders, GPS/INS, lidar, camera.

The same models feed the fast simulator directly and the software-in-the-loop simulator
through the virtual Tiva C and the virtual Pixy, so both see the same world.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sats_sim.dynamics import CarParams, CarState, Dynamics

PIXY_HFOV_DEG = 75.0  # CMUcam5 horizontal field of view
LIDAR_MAX_RANGE_M = 40.0  # Garmin LIDAR-Lite v3
CAR_WIDTH_M = 0.19  # the rear of the car ahead that the single-beam lidar can hit


@dataclass(frozen=True)
class NoiseParams:
    """Sensor noise, standard deviations. The thesis measured the VN-200 at +/- 1 m (§6.3.1)."""

    gps_m: float = 1.0
    yaw_deg: float = 1.0
    encoder_mps: float = 0.02
    lidar_m: float = 0.02
    camera_deg: float = 0.5


PLATE_MIN_GAP_M = 0.05  # nearer than this the camera at the bumper sees no whole plate


def plate_view(
    me: CarState,
    ahead: CarState | None,
    target_ahead_m: float,
    target_right_m: float,
    length_m: float,
) -> tuple[float, float, float] | None:
    """The plate on the rear of the car ahead as the camera on the front bumper sees it, in
    a ``PlateView``'s terms: (range m, the bumper gap; bearing deg, clockwise; the plate's
    heading relative to the car's, deg in [-180, 180)). ``target_*``: a :class:`Reading`'s
    centre distances to the car ahead. None without a car ahead or nearer than
    ``PLATE_MIN_GAP_M``. Both simulators' cameras see through this one view."""
    gap = target_ahead_m - length_m
    if ahead is None or not gap > PLATE_MIN_GAP_M:
        return None
    relative = math.degrees(ahead.heading_rad - me.heading_rad)
    return (
        gap,
        math.degrees(math.atan2(target_right_m, gap)),
        (relative + 180.0) % 360.0 - 180.0,
    )


class Contacts:
    """The one collision rule of both simulators: a follower's body overlaps the car ahead's
    (its bumper gap at most 0, within two car lengths, and abreast within a car's width: a car
    that left the track beside the one ahead is no collision), counted once per contact, not
    once per step of it."""

    def __init__(self, cars: int) -> None:
        self.count = 0
        self._touching = [False] * cars

    def update(
        self, car: int, target_ahead_m: float, target_right_m: float, length_m: float
    ) -> bool:
        """This step's relative position of ``car`` (index, not the leader) to the car ahead;
        True while they touch."""
        gap = target_ahead_m - length_m
        touching = -2.0 * length_m < gap <= 0.0 and abs(target_right_m) < CAR_WIDTH_M
        if touching and not self._touching[car]:
            self.count += 1
        self._touching[car] = touching
        return touching


@dataclass(frozen=True)
class Reading:
    """One car's sensor values at one instant (what the Tiva C and the Pixy would report)."""

    left_speed_mps: float
    right_speed_mps: float
    front_range_m: float  # 0.0 = no return, as the hub reports it
    lat_deg: float
    lon_deg: float
    yaw_deg: float  # clockwise from north, degrees
    bearings_deg: tuple[float, ...]  # camera bearings of what looks like the plate
    target_ahead_m: float  # ground truth for reports: centre distance to the car ahead
    target_right_m: float


NORMALS_PER_READING = 7

Values = tuple[float, float, float, float, float, float, tuple[float, ...], float, float]
"""A :class:`Reading`'s fields in order (left, right, front, lat, lon, yaw, bearings, target
ahead, target right)."""


class SensorModel:
    """Noisy readings of every car, from the true states. One generator: seeded, repeatable."""

    def __init__(self, dynamics: Dynamics, noise: NoiseParams, seed: int = 0) -> None:
        self.dyn = dynamics
        self.noise = noise
        self.rng = np.random.default_rng(seed)

    def read(self, me: CarState, params: CarParams, ahead: CarState | None) -> Reading:
        return Reading(*self.values(me, params, ahead))

    def values(
        self,
        me: CarState,
        params: CarParams,
        ahead: CarState | None,
        normals: Sequence[float] | None = None,
    ) -> Values:
        """:meth:`read`'s fields as a plain tuple, in :class:`Reading`'s order, drawing the same
        noise: fast mode reads every car at every tick, where building a frozen dataclass each
        time cost a fifth of the reading.

        ``normals``: this reading's seven standard normal draws, when the caller drew several
        readings' at once from :attr:`rng` (the same numbers as one reading after the other).
        """
        n = self.noise
        # Python floats, not numpy scalars: they flow on into the controller core, whose
        # arithmetic on numpy scalars costs several times as much (the values are the same).
        g = self.rng.standard_normal(NORMALS_PER_READING).tolist() if normals is None else normals
        front = 0.0
        bearings: tuple[float, ...] = ()
        fwd = right = math.nan
        if ahead is not None:
            fwd, right = self.dyn.relative(me, ahead)
            gap = fwd - params.length_m  # my front bumper to its rear bumper
            # A single beam straight ahead: it hits the car ahead only if that car's rear
            # crosses the line of sight.
            if 0.0 < gap < LIDAR_MAX_RANGE_M and abs(right) < CAR_WIDTH_M / 2 + 0.05:
                front = gap + n.lidar_m * g[0]
                front = front if front > 0.01 else 0.01  # max(0.01, front)
            if gap > 0.0:
                # The camera sits at the front bumper, the plate on the rear of the car ahead.
                bearing = math.degrees(math.atan2(right, gap))
                if abs(bearing) < PIXY_HFOV_DEG / 2:
                    bearings = (bearing + n.camera_deg * g[1],)
        return (
            me.v_left_mps + n.encoder_mps * g[2],
            me.v_right_mps + n.encoder_mps * g[3],
            front,
            me.lat_deg + n.gps_m * g[4] / self.dyn.m_lat,
            me.lon_deg + n.gps_m * g[5] / self.dyn.m_lon,
            (math.degrees(me.heading_rad) + n.yaw_deg * g[6]) % 360.0,
            bearings,
            fwd,
            right,
        )
