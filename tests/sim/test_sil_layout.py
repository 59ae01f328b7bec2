"""The SIL's cars in one process each (the default, as ``sats-launch car`` runs them, on
SingleThreadedExecutor), on the car's EventsExecutor (``--executor events``) and as three
processes (``--processes --executor single``, the layout of before): the lockstep makes the
run independent of how the nodes are hosted, so all give the same figures; and the leader's
Tiva C sends its GPS at 10 Hz, the followers' none.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import pytest

from helpers.sil import run_sil as run_sil_for

pytestmark = pytest.mark.dds

FIGURES = ("leader_path_error_max_m", "follower_distance_min_m", "follower_distance_max_m")
DURATION_S = 20.0


def run_sil(out: Path, *extra: str) -> dict:
    return run_sil_for(out, *extra, duration_s=DURATION_S)


@pytest.fixture(scope="module")
def one_process(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, Path]:
    out = tmp_path_factory.mktemp("sil-one")
    return run_sil(out), out


def test_each_car_is_one_process_by_default(one_process: tuple[dict, Path]) -> None:
    summary, out = one_process
    assert summary["ok"] is True, summary["problems"]
    assert summary["car_layout"] == "one process per car, single executor"
    logs = sorted(p.name for p in (out / "logs").glob("bb*.log"))
    assert logs == ["bb1.log", "bb2.log"], logs
    text = (out / "logs" / "bb2.log").read_text()
    assert "running sensor_hub, camera, controller in one process" in text
    assert "one SingleThreadedExecutor" in text


def test_the_events_executor_gives_the_same_figures(
    one_process: tuple[dict, Path], tmp_path: Path
) -> None:
    summary, _ = one_process
    events = run_sil(tmp_path / "events", "--executor", "events")
    assert events["ok"] is True, events["problems"]
    assert events["car_layout"] == "one process per car, events executor"
    assert "one EventsExecutor" in (tmp_path / "events" / "logs" / "bb2.log").read_text()
    for key in FIGURES:
        assert events[key] == pytest.approx(summary[key], abs=1e-6), key


def test_three_processes_give_the_same_figures(
    one_process: tuple[dict, Path], tmp_path: Path
) -> None:
    summary, _ = one_process
    three = run_sil(tmp_path / "three", "--processes", "--executor", "single")
    assert three["ok"] is True, three["problems"]
    assert three["car_layout"] == "three processes per car, single executor"
    logs = sorted(p.name for p in (tmp_path / "three" / "logs").glob("bb1*.log"))
    assert logs == ["bb1-camera.log", "bb1-controller.log", "bb1-sensor_hub.log"], logs
    for key in FIGURES:
        assert three[key] == pytest.approx(summary[key], abs=1e-6), key
    assert three["collisions"] == summary["collisions"] == 0


def test_the_leader_has_gps_at_10_hz_and_the_follower_none(
    one_process: tuple[dict, Path],
) -> None:
    from rosbags.highlevel import AnyReader

    summary, _ = one_process
    stamps: dict[str, list[int]] = {}
    with AnyReader([Path(summary["bag"])]) as reader:
        for conn, _, raw in reader.messages():
            if conn.topic in ("/bb1/gps", "/bb2/gps", "/bb1/sensor_data"):
                msg = reader.deserialize(raw, conn.msgtype)
                stamps.setdefault(conn.topic, []).append(
                    msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                )
    assert "/bb2/gps" not in stamps
    gps, sensor = stamps["/bb1/gps"], stamps["/bb1/sensor_data"]
    # Every fifth sensor frame carries the fix: 100 ms apart on simulated time, exactly.
    steps = {b - a for a, b in itertools.pairwise(gps)}
    assert steps == {100_000_000}, sorted(steps)[:5]
    assert len(sensor) / len(gps) == pytest.approx(5.0, abs=0.1)
