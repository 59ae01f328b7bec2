"""``sats-bag report`` / ``make_report`` and ``sats-bag info`` on the fixture bags.

The fixture's platoon is known: a 2 m/s leader on the oval and two constant-time-headway
followers (nom_dist 0.5 m + h 0.5 s x 2 m/s = 1.5 m), armed for 16 s, then the /master
heartbeat goes silent and all three cars stop on the watchdog. The report must find exactly
that; and with the track moved 10 m, the path error must move by 10 m.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from bag_testkit import DATA, rosbags_read

from sats_bag.report import alarms_raised, make_report, stops, watchdog_stops

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
# The track the fixture's platoon drove (make_fixtures.py): the report judges against it.
TRACK = json.loads((DATA / "platoon3.json").read_text())["track"]


def track() -> str:
    from sats_car_ros.track import track_file

    return str(track_file(TRACK))


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> dict:
    return make_report(
        DATA / "platoon3", tmp_path_factory.mktemp("report"), track_file=track(), settle_s=8.0
    )


def test_report_figures_are_the_platoon_s(report: dict) -> None:
    assert report["cars"] == ["bb1", "bb2", "bb3"]
    assert report["followers"] == ["bb2", "bb3"]
    assert report["position_source"] == {c: "sim/truth" for c in report["cars"]}
    for car in report["cars"]:
        assert 0.0 <= report["path_error_max_m"][car] < 0.5, car  # on the track
        assert 1.3 <= report["speed_mean_mps"][car] <= 2.1, car  # 2 m/s, then the stop
        assert report["speed_max_mps"][car] < 2.5, car
    for car in report["followers"]:
        assert 1.2 <= report["distance_min_m"][car] <= 1.5, car  # CTH gap 1.5 m
        assert 1.5 <= report["distance_max_m"][car] <= 1.9, car
        assert abs(report["distance_mean_m"][car] - 1.5) < 0.1, car
        assert 1.2 <= report["lidar_distance_min_m"][car] <= report["lidar_distance_max_m"][car]
    assert "bb1" not in report["distance_min_m"]  # the leader follows the path, not a car
    assert report["watchdog_stops"] == 3
    assert report["watchdog_stops_by_car"] == {"bb1": 1, "bb2": 1, "bb3": 1}
    # The same stop, named, with its time: after the 16 s the fixture is armed.
    for car in report["cars"]:
        (stop,) = report["stops_by_car"][car]
        assert stop["reason"] == "master timeout" and stop["t_s"] > 16.0, stop
    assert report["alarms_by_car"] == {c: {} for c in report["cars"]}
    assert report["undecodable_messages"] == 0


def test_report_writes_pngs_and_the_table(report: dict) -> None:
    names = sorted(Path(p).name for p in report["png"])
    assert names == ["distance.png", "path_error.png", "speed.png", "track.png"]
    for p in report["png"]:
        data = Path(p).read_bytes()
        assert data[:8] == PNG_MAGIC and len(data) > 10_000, p  # a drawn figure, not empty
    table = Path(report["table"]).read_text()
    rows = [r for r in table.splitlines() if r.startswith("| bb")]
    assert [r.split("|")[1].strip() for r in rows] == ["bb1", "bb2", "bb3"]
    assert "| bb2 | follower | sim/truth |" in table and "| bb1 | leader |" in table
    assert "| master timeout at " in rows[0]  # the stops column
    saved = json.loads((Path(report["table"]).parent / "summary.json").read_text())
    assert saved["watchdog_stops"] == 3


def test_settling_time_changes_what_is_counted(tmp_path: Path, report: dict) -> None:
    whole = make_report(DATA / "platoon3", tmp_path / "whole", track_file=track())
    # From the start the followers are at rest close behind: the minimum gap is smaller.
    for car in ("bb2", "bb3"):
        assert whole["distance_min_m"][car] < report["distance_min_m"][car]
    assert whole["watchdog_stops"] == 3  # events count over the whole bag


def test_moved_track_moves_the_path_error(tmp_path: Path, report: dict) -> None:
    """--track is used: the oval shifted 10 m north gives path errors of about 10 m."""
    from sats_car_ros.path import metres_per_degree
    from sats_car_ros.track import write_csv

    lat, lon = np.loadtxt(track(), delimiter=",")
    m_lat, _ = metres_per_degree(float(lat.mean()))
    moved = tmp_path / "moved.csv"
    write_csv(moved, lat + 10.0 / m_lat, lon)
    r = subprocess.run(
        ["sats-bag", "report", str(DATA / "platoon3"), "--out", str(tmp_path / "moved"),
         "--track", str(moved), "--settle", "8", "--json"],
        capture_output=True, text=True,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    moved_report = json.loads(r.stdout)
    for car in ("bb1", "bb2", "bb3"):
        assert 9.0 < moved_report["path_error_max_m"][car] < 10.6, car
        assert report["path_error_max_m"][car] < 0.5
    # The printed form is the Markdown table.
    text = subprocess.run(
        ["sats-bag", "report", str(DATA / "platoon3"), "--out", str(tmp_path / "t"),
         "--track", track()],
        capture_output=True, text=True,
    )  # fmt: skip
    assert text.returncode == 0 and "| bb3 | follower |" in text.stdout


def test_split_bag_without_truth_falls_back_to_gps(tmp_path: Path) -> None:
    r = make_report(DATA / "platoon3_split", tmp_path, track_file=track(), settle_s=8.0)
    assert r["position_source"] == {"bb1": "gps", "bb2": None, "bb3": None}
    # GPS with 1 m noise (sensors.NoiseParams) on a car that is really on the path.
    assert 0.5 < r["path_error_max_m"]["bb1"] < 5.0
    assert r["path_error_max_m"]["bb2"] is None
    assert r["watchdog_stops"] == 3 and r["followers"] == ["bb2", "bb3"]
    assert abs(r["distance_mean_m"]["bb2"] - 1.5) < 0.1


def test_info_json_lists_each_topic_with_type_and_count() -> None:
    r = subprocess.run(
        ["sats-bag", "info", str(DATA / "platoon3"), "--json"], capture_output=True, text=True
    )
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    theirs = rosbags_read(DATA / "platoon3")
    assert {t["name"]: t["count"] for t in info["topics"]} == {t: len(v) for t, v in theirs.items()}
    types = {t["name"]: t["type"] for t in info["topics"]}
    assert types["/bb2/camera/blocks"] == "sats_car_msgs/msg/BlockInfo"
    assert types["/diagnostics"] == "diagnostic_msgs/msg/DiagnosticArray"
    assert info["message_count"] == sum(len(v) for v in theirs.values())
    assert 20.0 < info["duration_s"] < 40.0
    split = json.loads(
        subprocess.run(
            ["sats-bag", "info", str(DATA / "platoon3_split"), "--json"],
            capture_output=True, text=True,
        ).stdout
    )  # fmt: skip
    assert len(split["files"]) >= 4
    assert not any(t["name"].endswith("sim/truth") for t in split["topics"])
    human = subprocess.run(
        ["sats-bag", "info", str(DATA / "platoon3")], capture_output=True, text=True
    )
    assert "/bb2/camera/blocks" in human.stdout and "best_effort" in human.stdout


def test_salvaged_fixture_holds_all_but_the_last_second(tmp_path: Path) -> None:
    """The recorder SIGKILLed by make_fixtures.py: salvage recovers every message that the
    clean recorder of the same run has, up to one second before the kill."""
    from sats_bag.bagio import iter_raw

    killed = tmp_path / "platoon3_killed"
    shutil.copytree(DATA / "platoon3_killed", killed)
    before = subprocess.run(["sats-bag", "info", str(killed)], capture_output=True, text=True)
    assert before.returncode == 2 and "salvage" in before.stderr
    r = subprocess.run(["sats-bag", "salvage", str(killed)], capture_output=True, text=True)
    assert r.returncode == 0 and "recovered" in r.stdout, r.stderr
    meta = json.loads((DATA / "platoon3.json").read_text())
    salvaged = {(m.topic, m.publish_time_ns, m.data) for m in iter_raw(killed)}
    first = {}
    for topic, t, _ in sorted(salvaged, key=lambda x: x[1]):
        first.setdefault(topic, t)
    reference = [
        m for m in iter_raw(DATA / "platoon3")
        if m.topic in first and first[m.topic] <= m.publish_time_ns <= meta["kill_ns"] - 1e9
    ]  # fmt: skip
    assert len(reference) > 3000
    missing = [m for m in reference if (m.topic, m.publish_time_ns, m.data) not in salvaged]
    assert missing == []
    last = max(t for _, t, _ in salvaged)
    print(f"salvaged fixture: data up to {(meta['kill_ns'] - last) / 1e9:.2f} s before the kill")
    assert rosbags_read(killed)  # and the independent reader opens it


def test_watchdog_stop_counting() -> None:
    assert watchdog_stops([3, 3, 0, 3, 1, 3, 3, 2]) == 2  # the first sample is a state
    assert watchdog_stops([]) == 0


def test_bad_report_input_exits_2(tmp_path: Path) -> None:
    for args in (
        [str(tmp_path / "missing")],
        [str(DATA / "platoon3"), "--track", str(tmp_path / "no.csv")],
        [str(DATA / "platoon3"), "--settle", "-1"],
    ):
        r = subprocess.run(["sats-bag", "report", *args, "--out", str(tmp_path / "o")],
                           capture_output=True, text=True)  # fmt: skip
        assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, (args, r.stderr)


def test_stops_and_alarms_are_named_with_their_first_time() -> None:
    # Not armed at the start is no stop; each change into a stop reason is one (7: blind stop,
    # 8: GPS dead reckoning, 2: e-stop), held reasons count once.
    t = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    reasons = [1, 0, 7, 7, 0, 8, 2]
    assert stops(t, reasons) == [
        {"t_s": 2.0, "reason": "blind stop"},
        {"t_s": 5.0, "reason": "gps dead reckoning"},
        {"t_s": 6.0, "reason": "e-stop"},
    ]
    assert alarms_raised(t, [0, 0, 4, 4 | 8, 8, 0, 16]) == {
        "camera_lost": 2.0,
        "gps_implausible": 3.0,
        "command_rejected": 6.0,
    }
