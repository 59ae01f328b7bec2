"""The master node with two real controller processes: discovery, arming, e-stop, pushes."""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from helpers import ros

pytestmark = pytest.mark.dds

NEUTRAL = (1_500_000, 1_500_000)
CARS = ("bb1", "bb2")


class Fleet:
    def __init__(self, context: Any, tmp: Path) -> None:
        from rclpy.executors import MultiThreadedExecutor

        from sats_car_ros.master_node import MasterNode
        from sats_car_ros.pwm import VirtualPwm

        self.pwm = {c: VirtualPwm(tmp / c) for c in CARS}
        self.procs = [
            ros.start_process(
                # This test is about the station: a stale-data or heartbeat stop from a thread
                # starved on a loaded machine (each tested on its own in test_controller_node.py)
                # must not latch first and hide the e-stop's reason.
                ["sats-controller", "--ros-args", "-r", f"__ns:=/{c}", "-p",
                 f"pwm_root:={tmp / c}", "-p", "sensor_timeout:=0.5", "-p", "master_timeout:=1.0",
                 *ros.driving_args()]
            )
            for c in CARS
        ]  # fmt: skip
        self.master = MasterNode(context=context)
        self.executor = MultiThreadedExecutor(num_threads=2, context=context)
        self.executor.add_node(self.master)
        self._spun = ros.SpunExecutor(self.executor)
        self.side = ros.SpinningNode(context, "sats_test_hub")
        self.feed = ros.SensorFeed(self.side.node, [f"/{c}/sensor_data" for c in CARS])

    def arm(self) -> None:
        assert self.master.confirm_arm(self.master.request_arm("test"), "test")

    def moving(self, car: str) -> bool:
        left, right = self.pwm[car].read_duty_ns()
        return left > 1_510_000 and right < 1_490_000

    def close(self) -> None:
        self.feed.close()
        self._spun.close()
        for p in self.procs:
            ros.stop_process(p)
        self.side.close()
        self.master.destroy_node()


@pytest.fixture
def fleet(ros_context: Any, tmp_path: Path) -> Iterator[Fleet]:
    f = Fleet(ros_context, tmp_path)
    try:
        assert ros.wait_for(lambda: f.master.discover() == list(CARS), 30.0), "cars not discovered"
        assert ros.wait_for(
            lambda: all(c["last_heard_s"] is not None for c in f.master.snapshot()["cars"]), 20.0
        ), "no status from the cars"
        # Arm only once every car gets sensor data (else it latches on stale data at once) and
        # hears /master (a reader matched after the arm's off -> on gets only the latched on).
        assert ros.wait_for(
            lambda: all(
                s.get("sensor_age", 1e9) < 0.2 and s.get("master_age", 1e9) < 0.3
                for s in (f.master.car_statuses().get(c, {}) for c in CARS)
            ),
            20.0,
        ), "the cars do not receive sensor data or /master"
        yield f
    finally:
        f.close()


def test_arm_estop_and_push_to_chosen_cars(fleet: Fleet) -> None:
    m = fleet.master
    snap = m.snapshot()
    assert snap["master_on"] is False  # the station starts e-stopped
    assert [c["name"] for c in snap["cars"]] == list(CARS)
    assert all(c["reason"] == "not armed" for c in snap["cars"])

    # A drive command to both cars, then a two-step arm.
    drive = {"hl_active": True, "ll_active": True, "vel_mode": True, "command_velocity": 1.0}
    results = m.push(drive, None, "test").result(timeout=20)
    assert {c: r["result"] for c, r in results.items()} == {"bb1": "applied", "bb2": "applied"}
    assert not m.confirm_arm("wrong", "test")
    fleet.arm()
    assert ros.wait_for(lambda: fleet.moving("bb1") and fleet.moving("bb2"), 5.0), (
        m.car_statuses(),
        {c: p.read_duty_ns() for c, p in fleet.pwm.items()},
    )
    assert ros.wait_for(lambda: all(c["armed"] for c in m.snapshot()["cars"]), 3.0)

    # A parameter push to bb1 only.
    results = m.push({"kp": 1.3}, ["bb1"], "test").result(timeout=20)
    assert results == {"bb1": {"result": "applied", "reason": ""}}

    # Out of range: refused before anything is sent, and logged.
    with pytest.raises(ValueError, match="above the maximum"):
        m.push({"kp": 99.0, "command_velocity": 1.0}, ["bb1", "bb2"], "test")
    assert m.snapshot()["audit"][-1]["ok"] is False

    # An unknown car is reported unreachable, the others still get it.
    results = m.push({"kd": 1.5}, ["bb2", "bb9"], "test").result(timeout=20)
    assert results["bb2"]["result"] == "applied"
    assert results["bb9"]["result"] == "unreachable"

    # E-stop: every car at neutral, latched. Both still armed just before, so the reason
    # they report next can only come from this e-stop.
    assert all(c["armed"] for c in m.snapshot()["cars"]), m.car_statuses()
    t0 = time.monotonic()
    m.estop("test")
    assert ros.wait_for(lambda: all(p.read_duty_ns() == NEUTRAL for p in fleet.pwm.values()), 1.0)
    assert time.monotonic() - t0 < 0.25
    assert ros.wait_for(lambda: all(c["reason"] == "e-stop" for c in m.snapshot()["cars"]), 2.0), (
        m.car_statuses()
    )
    ops = [e["operation"] for e in m.snapshot()["audit"]]
    assert ops[-1] == "estop" and "arm" in ops and "push" in ops


def test_parameter_values_reach_exactly_the_chosen_car(fleet: Fleet) -> None:
    from sats_car_ros.car_client import CarClient

    m = fleet.master
    results = m.push({"kp": 0.9, "h": 0.8}, ["bb2"], "test").result(timeout=20)
    assert results["bb2"]["result"] == "applied"

    def values(car: str) -> tuple[float, float]:
        read = CarClient(fleet.side.node, car, watch=False).get_parameters(["kp", "h"], 10.0)
        assert read.ok, read
        return read.values["kp"], read.values["h"]

    assert values("bb2") == (0.9, 0.8)
    assert values("bb1") == (1.0, 0.5)


def test_audit_is_published_for_the_bags(fleet: Fleet) -> None:
    from std_msgs.msg import String

    from sats_car_ros.qos import AUDIT_QOS

    got: list[Any] = []
    fleet.side.node.create_subscription(String, "/station/audit", got.append, AUDIT_QOS)
    fleet.master.estop("operator@test")
    assert ros.wait_for(lambda: any(json.loads(m.data)["who"] == "operator@test" for m in got), 5.0)


def test_many_concurrent_pushes_all_complete(fleet: Fleet) -> None:
    """More pushes at once than worker threads: none may wait forever on another."""
    futures = [fleet.master.push({"kp": 1.0 + i / 100}, None, "test") for i in range(10)]
    for f in futures:
        results = f.result(timeout=60)
        assert {r["result"] for r in results.values()} == {"applied"}
