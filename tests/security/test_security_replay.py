"""No replays (issue #18, probe 2): a signed ``car_command`` or ``/master`` recorded from an
earlier station session is refused after any later session has been heard, and one stamped
outside the car's window is refused by a car that never heard a later one.

The probe found 10 of 10 alternating replays of two sessions obeyed: the verifier accepted
any session that differed from the last one and checked no time. Pinned here in the core and
with recorded commands across three real station restarts over DDS.
"""

from __future__ import annotations

import dataclasses
import time
from collections import Counter
from pathlib import Path
from typing import Any

import pytest
from sec_testkit import KEY, Probe, Spun, controller, key_file, stop

from helpers.ros import wait_for
from sats_car_ros.auth import CommandSigner, CommandVerifier, MasterSigner, MasterVerifier, read_tag
from sats_car_ros.control import Mode

S = 1_000_000_000  # ns per second
COUNTS = ("commands_accepted", *(f"commands_rejected_{r}" for r in CommandVerifier.REASONS))


def go(v: float) -> dict[str, Any]:
    return dataclasses.asdict(Mode(hl_active=True, ll_active=True, vel_mode=True,
                                   command_velocity=v))  # fmt: skip


def nonzero(counts: dict[str, int]) -> dict[str, int]:
    """The counts that are not 0, without their ``commands_`` prefix (for messages)."""
    return {k.removeprefix("commands_"): v for k, v in counts.items() if v}


def settled_counts(
    probe: Probe, car: str, timeout_s: float = 30.0
) -> tuple[dict[str, int], list[tuple[str, dict[str, int]]]]:
    """``car``'s command counts once they have stopped moving, with the reports seen.

    Settled: two successive diagnostics that agree, both published after this call (the
    report held when it starts may predate the last command sent). A car reports once a
    second, and a station sends a push's command more than once (it re-sends its current
    command to each subscriber it matches, and a match handled after the push's own send
    counts): a count taken as soon as it had reached one per push could still be short of the
    last station's commands, which the next report added (seen as 4 then 6, and 3 then 5,
    in 3 of 15 runs beside two CPU burners, load 8-10: two commands per station there).
    """
    seen: list[tuple[str, dict[str, int]]] = []
    start = probe.diagnostics.get(car, {}).get("ticks")
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        diag = dict(probe.diagnostics.get(car, {}))
        ticks = diag.get("ticks")
        if ticks is not None and ticks != start and (not seen or seen[-1][0] != ticks):
            counts = {k: int(diag.get(k, "-1")) for k in COUNTS}
            if seen and seen[-1][1] == counts:
                return counts, seen
            seen.append((ticks, counts))
        time.sleep(0.02)
    raise AssertionError(f"the command counts of {car} never settled in {timeout_s} s: {seen}")


def test_alternating_replays_of_two_recorded_sessions_are_refused() -> None:
    """The probe's 10 alternating replays: obeyed 10 of 10 before, refused 10 of 10 now."""
    v = CommandVerifier(KEY, "bb1")
    now = [100 * S]
    v.clock_ns = lambda: now[0]
    first = CommandSigner(KEY, "aaaa", epoch_ns=10 * S)
    second = CommandSigner(KEY, "bbbb", epoch_ns=20 * S)
    a = first.sign("bb1", go(0.5), 99 * S)
    b = second.sign("bb1", go(1.0), 99 * S)
    assert v.check(a, go(0.5), 0.0) and v.check(b, go(1.0), 0.0)
    obeyed = 0
    for i in range(10):
        tag, fields = (a, go(0.5)) if i % 2 == 0 else (b, go(1.0))
        obeyed += v.check(tag, fields, 1.0 + i)
    assert obeyed == 0
    assert v.rejected["old_session"] == 5 and v.rejected["replay"] == 5


def test_three_station_restarts_each_newer_session_wins_and_no_older_one_comes_back() -> None:
    v = CommandVerifier(KEY, "bb1")
    now = [1000 * S]
    v.clock_ns = lambda: now[0]
    recorded = []
    for k in range(3):  # three starts of the station, a second apart
        signer = CommandSigner(KEY, f"s{k}", epoch_ns=(k + 1) * S)
        for n in range(3):
            tag = signer.sign("bb1", go(0.5 + k), now[0])
            assert v.check(tag, go(0.5 + k), float(k)), (k, n)
            recorded.append((tag, go(0.5 + k)))
    for tag, fields in recorded:  # every recorded command again, the newest session's too
        assert not v.check(tag, fields, 10.0)
    assert v.rejected["old_session"] == 6 and v.rejected["replay"] == 3
    assert v.accepted == 9


def test_a_stamp_outside_the_window_is_refused_and_counted() -> None:
    """A car that never heard a later session (it restarted) still refuses a recording older
    than its window: the stamp is signed, so it cannot be moved."""
    signer = CommandSigner(KEY, "s", epoch_ns=5 * S)
    recorded = signer.sign("bb1", go(1.0), 50 * S)
    fresh = CommandVerifier(KEY, "bb1")
    fresh.clock_ns = lambda: 50 * S + 31 * S
    assert not fresh.check(recorded, go(1.0), 0.0)
    assert fresh.rejected["stale"] == 1 and fresh.last_reason == "stale"
    ahead = CommandVerifier(KEY, "bb1")  # from the future (a clock set ahead) as well
    ahead.clock_ns = lambda: 50 * S - 31 * S
    assert not ahead.check(recorded, go(1.0), 0.0)
    within = CommandVerifier(KEY, "bb1")
    within.clock_ns = lambda: 50 * S + 29 * S
    assert within.check(recorded, go(1.0), 0.0)
    # The stamp is covered by the MAC: moved into the window, the tag is a forgery.
    tag = read_tag(recorded)
    assert tag is not None
    moved = dataclasses.replace(tag, stamp_ns=80 * S).text()
    assert not fresh.check(moved, go(1.0), 1.0) and fresh.rejected["bad_mac"] == 1


def test_master_of_an_earlier_session_is_refused_and_its_window_applies() -> None:
    v = MasterVerifier(KEY)
    now = [200 * S]
    v.clock_ns = lambda: now[0]
    old = MasterSigner(KEY, "old", epoch_ns=1 * S)
    new = MasterSigner(KEY, "new", epoch_ns=2 * S)
    arm_old = old.sign(True, False, 199 * S)
    assert v.decide(arm_old, True, False, 199 * S, 0.0).master_on
    assert v.decide(new.sign(True, False, 200 * S), True, False, 200 * S, 0.1).master_on
    assert not v.decide(arm_old, True, False, 199 * S, 0.2).heartbeat  # no keep-alive
    assert v.rejected["old_session"] == 1
    now[0] = 260 * S  # a minute on: a fresh car hears an old recording
    late = MasterVerifier(KEY)
    late.clock_ns = lambda: now[0]
    assert late.decide(new.sign(True, False, 200 * S), True, False, 200 * S, 1.0).reason == "stale"


@pytest.mark.dds
def test_recorded_commands_across_three_station_restarts_are_refused_by_a_real_car(
    ros_context: Any, tmp_path: Path
) -> None:
    """A real keyed controller, three real master nodes one after another (each pushes a
    command), every signed car_command recorded off the wire, then replayed by a plain
    publisher: none is obeyed, each is counted. Then the car restarts (forgetting every
    session) with a 1 s window: the newest recording, 2 s old, is refused as stale."""
    import rclpy

    from sats_car_msgs.msg import CarCommand
    from sats_car_ros.master_node import MasterNode
    from sats_car_ros.qos import COMMAND_READER_QOS

    key = key_file(tmp_path)
    car = controller(tmp_path, "bb1", key=key)  # the default window, 30 s
    probe = Probe(ros_context)
    recorded: list[Any] = []
    probe.node.create_subscription(CarCommand, "/bb1/car_command", recorded.append,
                                   COMMAND_READER_QOS)  # fmt: skip
    replayer = probe.node.create_publisher(CarCommand, "/bb1/car_command", 10)
    spun = Spun(ros_context, probe.node)
    car2 = None
    try:
        for k in range(3):
            master = MasterNode(command_key_file=key, context=ros_context)
            station = Spun(ros_context, master)
            try:
                assert wait_for(lambda m=master: "bb1" in m.discover(), 30.0), "no car"
                taken = settled_counts(probe, "bb1")[0]["commands_accepted"]  # the others'
                before = len(recorded)
                pushed = master.push({"vel_mode": True, "command_velocity": 0.5 + k}, ["bb1"],
                                     "test").result(timeout=30)  # fmt: skip
                assert pushed["bb1"]["result"] == "applied", pushed
                assert wait_for(lambda b=before: len(recorded) > b, 10.0)
                # The station stays until the car has taken its command: "applied" says that
                # some reader of car_command was matched, which may be this recorder alone
                # (the car's reader, matched later, gets the station's re-send if the station
                # still runs: at load 15 one station was gone first, the car took 2 in all).
                assert wait_for(
                    lambda t=taken: probe.count("bb1", "commands_accepted") > t, 10.0
                ), f"station {k}: the car took none of its commands: {probe.diagnostics.get('bb1')}"
            finally:
                station.close()
        sessions = {read_tag(m.header.frame_id).session for m in recorded}  # type: ignore[union-attr]
        assert len(sessions) == 3, sessions
        # What the car took from the stations: every one of their commands, refused none.
        counts, reports = settled_counts(probe, "bb1")
        accepted = counts["commands_accepted"]
        heard = Counter(read_tag(m.header.frame_id).session for m in recorded)  # type: ignore[union-attr]
        assert accepted >= 3 and sum(counts.values()) == accepted, (
            f"accepted {accepted}, {nonzero(counts)}; the recorder heard {dict(heard)}; "
            f"the car's reports: {[(t, nonzero(c)) for t, c in reports]}"
        )
        # The probe's alternating replays, and every recording once more.
        sessions_of = [read_tag(m.header.frame_id) for m in recorded]
        newest = sessions_of[-1].session  # type: ignore[union-attr]
        old = [m for m, t in zip(recorded, sessions_of, strict=True) if t and t.session != newest]
        replays = [old[0], old[-1]] * 5 + recorded
        for msg in replays:
            replayer.publish(msg)
            time.sleep(0.1)  # the car reads 10 deep: paced so that none is dropped unread
        want = len(replays)

        def refused() -> int:
            return sum(probe.count("bb1", f"commands_rejected_{r}")
                       for r in ("old_session", "replay"))  # fmt: skip

        assert wait_for(lambda: refused() >= want, 10.0), (
            want,
            sorted(probe.diagnostics.get("bb1", {}).items()),
        )
        after = {k: probe.count("bb1", k) for k in COUNTS}
        # Not one obeyed, each refused once.
        assert after["commands_accepted"] == accepted and refused() == want, (
            f"{after['commands_accepted'] - accepted} of {want} replays accepted, "
            f"{refused()} refused; before the replays {nonzero(counts)}, after {nonzero(after)}; "
            f"the recorder heard {dict(heard)}; the car's reports before the replays: "
            f"{[(t, nonzero(c)) for t, c in reports]}"
        )
        assert after["commands_rejected_old_session"] >= 10, nonzero(after)

        # The car restarts: it has heard no session at all now, only its window protects it.
        stop(car)
        probe.diagnostics.clear()
        car2 = controller(tmp_path, "bb1", "-p", "command_window:=1.0", key=key)
        assert wait_for(lambda: "bb1" in probe.diagnostics, 30.0)
        time.sleep(2.0)
        newest = recorded[-1]
        replayer.publish(newest)
        assert wait_for(lambda: probe.count("bb1", "commands_rejected_stale") >= 1, 10.0), (
            probe.diagnostics.get("bb1")
        )
        assert probe.count("bb1", "commands_accepted") == 0
    finally:
        spun.close()
        stop(car)
        if car2 is not None:
            stop(car2)
        del rclpy
