"""The main job, short: 2 cars on the oval for 30 s with the real nodes, a bag and a report.

The bounds, and why:
* leader path error <= 1.0 m: the leader steers on GPS with 1 m (1 sigma) white noise per
  axis through an 8 m lookahead; fast mode on the same scenario stays near 0.3 m, and 1 m is
  the half-width the thesis' cars needed on the track;
* follower distance within the camera's working band, 0.5-3 m (thesis §6.3.2): the headway
  law holds d0 + h*v = 1.5 m at 2 m/s;
* no watchdog stop and no collision; the run judges itself ok (no alarm, no stop before the
  end), with the cars' real-car parameters.

And the point of simulated time: the same run again, at a lower priority beside two
CPU-burning processes of that priority (the rest of the machine is not slowed), gives the
same figures, only at a lower real-time factor.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from helpers.sil import run_sil
from sats_sim.fast import Scenario, run_fast

pytestmark = pytest.mark.dds


FIGURES = ("leader_path_error_max_m", "follower_distance_min_m", "follower_distance_max_m")


@pytest.fixture(scope="module")
def sil_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, Path]:
    out = tmp_path_factory.mktemp("sil")
    return run_sil(out), out


def test_platoon_drives_within_bounds(sil_run: tuple[dict, Path]) -> None:
    summary, _ = sil_run
    assert summary["cars"] == 2
    assert summary["leader_path_error_max_m"] <= 1.0
    assert 0.5 <= summary["follower_distance_min_m"] <= summary["follower_distance_max_m"] <= 3.0
    assert summary["watchdog_stops"] == 0
    assert summary["collisions"] == 0


def test_the_run_judges_itself_ok(sil_run: tuple[dict, Path]) -> None:
    summary, _ = sil_run
    assert summary["ok"] is True and summary["problems"] == [], summary["problems"]
    assert summary["alarms"] == 0
    # The only stop is the final e-stop, at the end of the 30 s.
    for car in ("bb1", "bb2"):
        (stop,) = summary["stops"][car]
        assert stop["reason"] == "e-stop", summary["stops"]
    assert summary["sim_time_s"] == pytest.approx(30.0, abs=0.05)
    assert summary["real_time_factor"] > 0.0 and summary["wall_time_s"] > 0.0
    assert summary["clock"].startswith("simulated")


def test_the_same_run_under_load_gives_the_same_figures(
    sil_run: tuple[dict, Path], tmp_path: Path
) -> None:
    summary, _ = sil_run
    burners = [
        subprocess.Popen(["nice", "-n", "10", sys.executable, "-c", "while True: pass"])
        for _ in range(2)
    ]
    try:
        loaded = run_sil(tmp_path / "loaded", prefix=("nice", "-n", "10"))
    finally:
        for b in burners:
            b.kill()
            b.wait()
    assert loaded["ok"] is True, loaded["problems"]
    for key in FIGURES:
        assert loaded[key] == pytest.approx(summary[key], abs=1e-6), key
    assert loaded["collisions"] == summary["collisions"] == 0


def test_bag_reads_back_with_rosbags(sil_run: tuple[dict, Path]) -> None:
    from rosbags.highlevel import AnyReader

    summary, _ = sil_run
    counts: dict[str, int] = {}
    speeds = []
    with AnyReader([Path(summary["bag"])]) as reader:
        for conn, _, raw in reader.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            if conn.topic == "/bb1/sensor_data":
                msg = reader.deserialize(raw, conn.msgtype)
                speeds.append(msg.left.velocity)
    # 30 s of driving at 50 Hz: well over a thousand sensor frames per car
    for topic in ("/bb1/sensor_data", "/bb2/sensor_data", "/bb2/camera/blocks"):
        assert counts.get(topic, 0) > 1000, (topic, counts.get(topic))
    for topic in ("/bb1/controller_command", "/bb2/status", "/bb1/gps", "/master"):
        assert counts.get(topic, 0) > 50, (topic, counts.get(topic))
    # The leader cruises at the commanded 2 m/s (on simulated time no stall can hold a PWM).
    cruise = np.array(speeds[len(speeds) // 3 :])
    assert float(np.median(cruise)) == pytest.approx(2.0, abs=0.1)
    assert float(np.max(speeds)) <= 2.4


def test_report_is_written(sil_run: tuple[dict, Path]) -> None:
    summary, out = sil_run
    assert Path(summary["report"]).is_file()
    pngs = list((out / "report").glob("*.png"))
    assert pngs and all(p.stat().st_size > 5000 for p in pngs)


def test_fast_mode_agrees_with_the_sil(sil_run: tuple[dict, Path]) -> None:
    """The same scenario in fast mode: the same control core, so the same platoon.

    Tolerance: 0.3 m on the leader's max path error (GPS noise draws differ, and the SIL has
    the camera's pixel noise and a control period of sensor latency) and 0.3 m on the
    follower's distance range.
    """
    summary, _ = sil_run
    fast = run_fast(Scenario(cars=2, duration_s=30.0)).summary(settle_s=10.0)
    assert abs(fast["leader_path_error_max_m"] - summary["leader_path_error_max_m"]) < 0.3
    lo, hi = fast["follower_gap_m"][0]
    assert abs(lo - summary["follower_distance_min_m"]) < 0.3
    assert abs(hi - summary["follower_distance_max_m"]) < 0.3
    assert np.isfinite([lo, hi]).all()
