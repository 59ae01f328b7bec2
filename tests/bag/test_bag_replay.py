"""Deterministic replay of the fixture bag into the controller core (no DDS, no wall clock).

The fixture (tests/data/platoon3, from make_fixtures.py) holds what three real controller
processes received and published. Replaying a car's inputs into ``CarController`` must give
the same outputs every time (bit for bit), reproduce the recorded commands within the stated
tolerance (a regression test of the controller), and stop the car at the tick the node did.
"""

from __future__ import annotations

import itertools
import json
from pathlib import Path
from typing import Any

import pytest
from bag_testkit import DATA

from sats_bag.replay import (
    RECORDED_COMMAND_TOLERANCE,
    Tick,
    command_agreement,
    feed,
    recorded_commands,
    replay,
    replay_controller,
    stamp_ns,
    within_tolerance,
)

BAG = DATA / "platoon3"
META = json.loads((DATA / "platoon3.json").read_text())


def config(car: str, **changes: Any) -> Any:
    from sats_car_ros.params import ControllerConfig
    from sats_car_ros.track import track_file

    values = dict(META["cars"][car]["params"])  # what the recorded controllers ran with
    if values.get("path_file") == "<track>":
        values["path_file"] = str(track_file(META["track"]))
    values.update(changes)
    return ControllerConfig.from_values(values)


def test_replay_yields_every_message_in_time_order_as_rclpy_objects() -> None:
    from sats_bag.bagio import read_info
    from sats_car_msgs.msg import BlockInfo, SensorData

    info = read_info(BAG)
    items = list(replay(BAG))
    assert len(items) == info.message_count
    times = [t for t, _, _ in items]
    assert times == sorted(times)
    by_topic: dict[str, int] = {}
    for _, topic, _ in items:
        by_topic[topic] = by_topic.get(topic, 0) + 1
    assert by_topic == {t: i.count for t, i in info.topics.items() if i.count}
    first = {topic: msg for _, topic, msg in reversed(items)}
    assert isinstance(first["/bb2/sensor_data"], SensorData)
    assert isinstance(first["/bb2/camera/blocks"], BlockInfo)
    remapped = {topic for _, topic, _ in replay(BAG, ["/bb2/status"], remaps=[("/bb2", "/bb9")])}
    assert remapped == {"/bb9/status"}


def test_feed_order_messages_before_ticks_at_the_same_time() -> None:
    calls: list[tuple[str, int]] = []
    msgs = [(100, "/a", "m1"), (120, "/b", "m2"), (140, "/a", "m3"), (140, "/c", "unhandled")]
    handlers = {
        "/a": lambda t, m: calls.append((m, t)),
        "/b": lambda t, m: calls.append((m, t)),
    }
    n = feed(
        msgs,
        handlers,
        [Tick(lambda t: calls.append(("tick", t)), period_ns=20),
         Tick(lambda t: calls.append(("at", t)), times_ns=[130, 999])],
    )  # fmt: skip
    assert n == 3
    assert calls == [
        ("m1", 100), ("tick", 100), ("m2", 120), ("tick", 120), ("at", 130),
        ("m3", 140), ("tick", 140),
    ]  # fmt: skip


@pytest.mark.parametrize("car", ["bb1", "bb2", "bb3"])
def test_replaying_a_car_twice_gives_bit_identical_commands(car: str) -> None:
    first = replay_controller(BAG, car, config(car))
    second = replay_controller(BAG, car, config(car))
    assert len(first) > 900  # about 20 s of 50 Hz ticks
    assert first == second  # dataclass equality: every float bit for bit
    assert any(s.allowed for s in first) and any(s.high_level_ran for s in first)


@pytest.mark.parametrize("car", ["bb1", "bb2", "bb3"])
def test_replay_reproduces_the_recorded_commands_within_tolerance(car: str) -> None:
    steps = replay_controller(BAG, car, config(car))
    recorded = recorded_commands(BAG, car)
    assert [s.t_ns for s in steps] == [t for t, _ in recorded]  # one replayed tick per tick
    agreement = command_agreement(steps, recorded)
    assert agreement["vel"]["n"] > 600  # the armed part, about 16 s
    assert within_tolerance(agreement) == [], agreement


def test_the_tolerance_catches_a_changed_controller() -> None:
    """The regression check can fail: a follower 10 cm closer, a leader looking 2 m less far."""
    follower = command_agreement(
        replay_controller(BAG, "bb2", config("bb2", nom_dist=0.6)), recorded_commands(BAG, "bb2")
    )
    assert any(f.startswith("vel") for f in within_tolerance(follower))
    leader = command_agreement(
        replay_controller(BAG, "bb1", config("bb1", lookahead=6.0)), recorded_commands(BAG, "bb1")
    )
    assert any(f.startswith("curvature") for f in within_tolerance(leader))
    assert set(RECORDED_COMMAND_TOLERANCE) >= {"vel", "curvature", "pwm_l", "pwm_r"}


@pytest.mark.parametrize("car", ["bb1", "bb2", "bb3"])
def test_replayed_safety_arms_and_stops_at_the_ticks_the_node_did(car: str) -> None:
    """The supervisor fed from the recorded /master and sensor_data decides as the node did:
    armed at the off -> on of /master, stopped (master timeout) when the heartbeat went
    silent, each within one tick of the node's own status."""
    steps = replay_controller(BAG, car, config(car))
    changes = [(s.t_ns, s.allowed, s.reason) for a, s in itertools.pairwise(steps)
               if (a.allowed, a.reason) != (s.allowed, s.reason)]  # fmt: skip
    assert [(a, r) for _, a, r in changes] == [(True, 0), (False, 3)]
    statuses = [(stamp_ns(m.header.stamp), m.armed, m.stop_reason)
                for _, _, m in replay(BAG, [f"/{car}/status"])]  # fmt: skip
    node = [s for a, s in itertools.pairwise(statuses) if a[1:] != s[1:]]
    assert [(a, r) for _, a, r in node] == [(True, 0), (False, 3)]
    ticks = [s.t_ns for s in steps]
    for (t_replay, _, _), (t_node, _, _) in zip(changes, node, strict=True):
        assert abs(ticks.index(t_replay) - ticks.index(t_node)) <= 1
    # The heartbeat loss the fixture made, and the node's 1 s watchdog.
    lost = META["heartbeat_lost_ns"]
    assert lost + 0.9e9 <= changes[1][0] <= lost + 1.5e9


def test_replayed_core_ranges_on_the_lidar_and_stays_stopped_once_stopped() -> None:
    """Real properties of the replayed core on recorded data: while following, its range
    estimate (EKF of lidar and camera) agrees with the recorded lidar; after the heartbeat
    loss every tick writes neutral and commands no speed (the stop latches)."""
    import bisect
    import math

    for car in ("bb2", "bb3"):
        steps = replay_controller(BAG, car, config(car))
        lidar = [(t, m.front.distance) for t, _, m in replay(BAG, [f"/{car}/sensor_data"])]
        lidar_t = [t for t, _ in lidar]
        errors = []
        for s in steps:
            if s.allowed and s.high_level_ran and math.isfinite(s.distance_m):
                i = bisect.bisect_right(lidar_t, s.t_ns) - 1
                if i >= 0 and lidar[i][1] > 0:
                    errors.append(abs(s.distance_m - lidar[i][1]))
        assert len(errors) > 100, car
        assert sorted(errors)[len(errors) // 2] < 0.05, car  # m, median
        stop = next(k for k, s in enumerate(steps) if s.reason == 3)
        after = steps[stop:]
        assert len(after) > 50
        assert all(s.pwm_out_l == s.pwm_out_r == 0.0 and s.vel == 0.0 for s in after), car
        assert not any(s.allowed for s in after), car


def test_replay_of_a_missing_bag_says_so(tmp_path: Path) -> None:
    from sats_bag.bagio import BagError

    with pytest.raises(BagError, match="no such bag"):
        list(replay(tmp_path / "nothing"))
