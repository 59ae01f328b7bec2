"""The shared platoon metrics: string stability verdicts and peak deviations."""

from __future__ import annotations

import numpy as np
import pytest

from sats_sim.metrics import peak_deviation, string_stability, velocity_spread


def test_attenuating_disturbance_is_string_stable() -> None:
    t = np.linspace(0, 10, 501)
    signals = np.array([0.5**k * np.sin(t) for k in range(4)]) + 2.0
    peaks = peak_deviation(signals, 2.0)
    assert peaks == pytest.approx([1.0, 0.5, 0.25, 0.125], rel=1e-3)
    verdict = string_stability(peaks)
    assert verdict.string_stable
    assert verdict.amplification == pytest.approx(0.125, rel=1e-3)


def test_growth_beyond_the_tolerance_is_unstable() -> None:
    verdict = string_stability([1.0, 0.9, 1.0], tolerance=0.05)
    assert not verdict.string_stable  # 0.9 -> 1.0 is 11 % growth
    assert verdict.gains == pytest.approx((0.9, 1.0 / 0.9))
    assert string_stability([1.0, 1.04], tolerance=0.05).string_stable


def test_per_car_reference_and_nans() -> None:
    x = np.array([[1.0, np.nan, 3.0], [np.nan, np.nan, np.nan]])
    peaks = peak_deviation(x, np.array([[1.0], [0.0]]))
    assert peaks[0] == 2.0 and np.isnan(peaks[1])


@pytest.mark.parametrize("bad", [[1.0], [1.0, np.nan], [1.0, -0.1], [[1.0, 2.0]]])
def test_bad_peaks_are_refused(bad: list) -> None:
    with pytest.raises(ValueError):
        string_stability(bad)


def test_velocity_spread() -> None:
    assert velocity_spread([[1.0, 3.0], [1.0, 3.0]]) == pytest.approx(1.0)


def test_table_5_1_and_the_quoted_dunn_condition() -> None:
    from sats_sim.research.gains import TABLE_5_1

    # The thesis says its attack gains come from kd <= -kp*h; they do not (-1 > -1.5).
    assert not TABLE_5_1["attack"].satisfies_dunn_condition()
    assert not any(TABLE_5_1[a].satisfies_dunn_condition() for a in ("1", "2", "3"))


def test_the_smoothing_keeps_the_disturbance_and_drops_the_wheel_jitter() -> None:
    """The one smoothing of the station monitor and fast mode: a 1 s average at 10 Hz keeps an
    8 s oscillation's peak within 3 % and takes out a tick-to-tick jitter twice its size."""
    from sats_car_ros.metrics import smoothed_speed_peaks

    t = np.arange(0.0, 32.0, 0.1)
    disturbance = 2.0 + 0.5 * np.sin(2 * np.pi * t / 8.0)
    jitter = 0.2 * np.where(np.arange(t.size) % 2, 1.0, -1.0)
    speeds = np.vstack([disturbance + jitter, disturbance])
    assert peak_deviation(speeds, 2.0)[0] == pytest.approx(0.7, abs=0.01)
    peaks = smoothed_speed_peaks(speeds, 10, 2.0)
    assert peaks[0] == pytest.approx(peaks[1], abs=1e-9)  # the jitter averaged out
    assert 0.97 * 0.5 <= peaks[1] <= 0.5
    with pytest.raises(ValueError, match="fewer than"):
        smoothed_speed_peaks(speeds[:, :5], 10, 2.0)


def test_the_disturbance_carrier_needs_a_car_behind_it() -> None:
    from sats_car_ros.metrics import disturbance_carrier

    assert disturbance_carrier([0.01, 0.3, 0.2], 0.1) == 1
    assert disturbance_carrier([0.3, 0.3, 0.2], 0.1) == 0
    assert disturbance_carrier([0.01, 0.02, 0.3], 0.1) is None  # the last car: nobody to judge
    assert disturbance_carrier([0.01, 0.02], 0.1) is None
