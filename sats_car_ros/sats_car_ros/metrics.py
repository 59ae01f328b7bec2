"""Platoon metrics shared by the simulators and the station's live monitor: string stability.

One place for the definitions, so a verdict in the research simulations, the attack scenarios,
the SIL report and the station page means the same thing.

String stability (Ploeg et al., 2014; thesis §5.3): a disturbance entering the platoon at the
leader must not grow as it travels back. Per car ``i`` (0 = the first car whose signal is
measured) take the peak deviation ``p_i = max_t |x_i(t) - r_i|`` of a signal ``x`` (speed or
spacing error) from its reference ``r`` (the steady speed, or 0 for a spacing error). The
platoon is string stable over the measured cars when ``p_i <= (1 + tolerance) * p_{i-1}`` for
every consecutive pair; the amplification from the first car to the last is ``p_last / p_0``.
The tolerance absorbs sensor noise on nearly flat signals, stated wherever a verdict is given.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

DEFAULT_TOLERANCE = 0.05  # 5 % growth per car is still called stable (noise, finite horizon)


@dataclass(frozen=True)
class StringStability:
    """The verdict on one platoon run."""

    peaks: tuple[float, ...]  # peak deviation per measured car, signal units
    gains: tuple[float, ...]  # peaks[i] / peaks[i - 1], one fewer than peaks
    amplification: float  # peaks[-1] / peaks[0]
    string_stable: bool
    tolerance: float


def peak_deviation(signals: npt.ArrayLike, reference: npt.ArrayLike = 0.0) -> FloatArray:
    """Per-row ``max |x - r|``. ``signals`` is (cars, samples); ``reference`` broadcasts
    (a scalar, one value per car as shape (cars, 1), or a full array). NaNs are ignored."""
    x = np.atleast_2d(np.asarray(signals, dtype=float))
    dev = np.abs(x - np.asarray(reference, dtype=float))
    with np.errstate(invalid="ignore"):
        out = np.nanmax(np.where(np.isnan(dev), -np.inf, dev), axis=1)
    return np.where(np.isfinite(out), out, np.nan)


def smoothed_speed_peaks(
    speeds_mps: npt.ArrayLike, window: int, reference_mps: npt.ArrayLike
) -> FloatArray:
    """Per-car ``peak_deviation`` of the speeds from ``reference_mps`` after a moving average
    of ``window`` samples. A verdict is on the disturbance, not on the jitter the wheel loops
    leave on a 10 Hz speed: raw peaks of noisy runs do not attenuate car to car where the
    disturbance does, and a 1 s average keeps an 8 s oscillation's peak within 3 % (the same
    factor for every car). ``speeds_mps``: (cars, samples), at least ``window`` samples."""
    v = np.atleast_2d(np.asarray(speeds_mps, dtype=float))
    window = max(1, int(window))
    if v.shape[1] < window:
        raise ValueError(f"{v.shape[1]} samples, fewer than the {window} of the average")
    kernel = np.ones(window) / window
    smooth = np.vstack([np.convolve(row, kernel, mode="valid") for row in v])
    return peak_deviation(smooth, reference_mps)


def disturbance_carrier(peaks: Sequence[float] | FloatArray, floor_mps: float) -> int | None:
    """The first car (index) whose peak is above ``floor_mps`` with a car behind it to judge:
    ahead of it the speeds are flat and their ratios noise. None: nothing to judge."""
    carriers = np.flatnonzero(np.asarray(peaks, dtype=float) > floor_mps)
    if not carriers.size or carriers[0] >= len(peaks) - 1:
        return None
    return int(carriers[0])


def string_stability(
    peaks: Sequence[float] | FloatArray, tolerance: float = DEFAULT_TOLERANCE
) -> StringStability:
    """The verdict from per-car peak deviations ordered from the front of the platoon back."""
    p = np.asarray(peaks, dtype=float)
    if p.ndim != 1 or p.size < 2:
        raise ValueError(f"need the peaks of at least 2 cars, got shape {p.shape}")
    if not np.all(np.isfinite(p)) or np.any(p < 0):
        raise ValueError(f"peaks must be finite and non-negative, got {p.tolist()}")
    tiny = 1e-12  # a car with no disturbance at all: any later growth is amplification
    gains = p[1:] / np.maximum(p[:-1], tiny)
    return StringStability(
        peaks=tuple(float(v) for v in p),
        gains=tuple(float(g) for g in gains),
        amplification=float(p[-1] / max(p[0], tiny)),
        string_stable=bool(np.all(gains <= 1.0 + tolerance)),
        tolerance=tolerance,
    )


def velocity_spread(speeds_mps: npt.ArrayLike) -> float:
    """Standard deviation of every vehicle's speed over every sample (thesis Fig. 5.9), m/s."""
    v = np.asarray(speeds_mps, dtype=float)
    return float(np.nanstd(v))
