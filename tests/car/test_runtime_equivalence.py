"""The controller node over DDS and the bag replay compute the same ticks from the same inputs.

Both drive ``sats_car_ros.car_runtime.CarRuntime``; this pins that nothing around it differs:
the node's message conversion, its input queue, its clock, its status cadence, against
``sats_bag.replay.replay_controller``'s. The inputs are a follower's recorded ones (bb2 of the
fixture ``tests/data/platoon3``: its sensor frames, camera frames, car_command and /master, from
the command through the arming and 3 s of following, then the station's heartbeat cut so that
the watchdog stops it 1 s later), re-timed onto simulated time and fed to a real
``sats-controller`` in lockstep, the way the SIL's world does it
(``test_controller_node.SimCar``): the clock stands at a tick while the next tick's inputs go
out (stamped then) and are received, then moves one period on and that tick is waited for.
What went out and what the node published are written to a bag (log time: the simulated
instant of sending), and the replay of that bag (``ticks_first``: in lockstep an input logged
at a tick's instant came after that tick) must give every ``controller_command`` field, bit
for bit, at every tick, and a status at the same ticks with the same values (all of CarStatus
but the tick durations, the node's wall clock).
"""

from __future__ import annotations

import itertools
import json
import math
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from helpers.ros import SpinningNode, start_process, stop_process

pytestmark = pytest.mark.dds

DATA = Path(__file__).resolve().parent.parent / "data"
BAG = DATA / "platoon3"
CAR = "bb2"
NS = f"/{CAR}"
DT_NS = 20_000_000
T0_NS = 1_000_000_000  # simulated time at the node's first tick
FOLLOW_S = 5.0  # of sensor and camera frames after the arm pulse
HEARTBEAT_S = 3.0  # after the arm pulse the station falls silent (the watchdog's 1 s follows)
INPUTS = ("sensor_data", "camera/blocks", "car_command")
STATUS_COMPARED = (
    "armed", "stopped", "latched", "stop_reason", "stop_detail", "range_source", "alarms",
    "speed", "distance", "path_error", "command_velocity", "missed_ticks", "master_age",
    "sensor_age", "camera_age", "command_age",
)  # fmt: skip


def recorded_inputs() -> list[tuple[int, str, Any]]:
    """bb2's inputs of the fixture, each in the tick slot (from T0) its header stamp falls in,
    a sensor or camera frame no earlier than the slot after the one before it: the fixture
    has bursts (the publisher's thread stalled on a loaded machine), which one slot would
    hand a best-effort reader of depth 5 all at once."""
    from sats_bag.replay import replay, stamp_ns

    meta = json.loads((DATA / "platoon3.json").read_text())
    topics = [f"{NS}/{t}" for t in INPUTS] + ["/master"]
    items = sorted(
        ((stamp_ns(m.header.stamp), topic, m) for _, topic, m in replay(BAG, topics)),
        key=lambda item: item[0],
    )
    arm = next(t for t, topic, m in items if topic == "/master" and m.master_on)
    start = items[0][0]
    out = []
    last: dict[str, int] = {}
    for t, topic, msg in items:
        if t > arm + FOLLOW_S * 1e9:
            break
        if topic == "/master" and t > arm + HEARTBEAT_S * 1e9:
            continue
        slot = 1 + (t - start) // DT_NS
        if topic in (f"{NS}/sensor_data", f"{NS}/camera/blocks"):
            slot = last[topic] = max(slot, last.get(topic, 0) + 1)
        out.append((slot, topic, msg))
    assert meta["heartbeat_lost_ns"] > arm + FOLLOW_S * 1e9  # the cut is this test's own
    return out


class LockstepCar:
    """A real controller on simulated time, its inputs and outputs (see the module doc)."""

    def __init__(self, context: Any, tmp: Path, params_file: Path) -> None:
        from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
        from rosgraph_msgs.msg import Clock
        from std_msgs.msg import UInt64MultiArray

        from sats_car_msgs.msg import (
            BlockInfo,
            CarCommand,
            CarStatus,
            ControllerCommand,
            KalmanData,
            MasterCommand,
            SensorData,
        )
        from sats_car_ros.pwm import VirtualPwm
        from sats_car_ros.qos import RECEIVED_QOS

        self.pwm = VirtualPwm(tmp / "pwm")
        self.side = SpinningNode(context, "sats_test_equivalence")
        node = self.side.node
        self.cv = threading.Condition()
        self.received: tuple[int, ...] = (0,) * 7
        self.outputs: dict[str, list[Any]] = {"controller_command": [], "kalman_data": [],
                                              "status": []}  # fmt: skip
        node.create_subscription(UInt64MultiArray, f"{NS}/sim/received", self._on_received,
                                 RECEIVED_QOS)  # fmt: skip
        keep = QoSProfile(depth=2000, reliability=ReliabilityPolicy.RELIABLE)
        self.subs = [
            node.create_subscription(kind, f"{NS}/{name}", self._keeper(name), keep)
            for name, kind in (("controller_command", ControllerCommand),
                               ("kalman_data", KalmanData), ("status", CarStatus))
        ]  # fmt: skip
        self.clock_pub = node.create_publisher(
            Clock, "/clock", QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
        )
        self.pubs = {
            f"{NS}/sensor_data": node.create_publisher(
                SensorData, f"{NS}/sensor_data", qos_profile_sensor_data
            ),
            f"{NS}/camera/blocks": node.create_publisher(
                BlockInfo, f"{NS}/camera/blocks", qos_profile_sensor_data
            ),
            # Reliable and deeper than the station's depth 1: two /master of one slot (the
            # fixture has some) both reach the car, as they did when recorded.
            f"{NS}/car_command": node.create_publisher(CarCommand, f"{NS}/car_command", keep),
            "/master": node.create_publisher(MasterCommand, "/master", keep),
        }
        self._clock_type = Clock
        self.t_ns = T0_NS
        # Every reader matches before the first /clock: the node's first tick is recorded.
        args = ["sats-controller", "--ros-args", "-r", f"__ns:={NS}", "-p", "use_sim_time:=true"]
        args += ["-p", f"pwm_root:={tmp / 'pwm'}", "-p", f"params_file:={params_file}"]
        self.proc = start_process(args)

    def _keeper(self, name: str) -> Any:
        def keep(msg: Any) -> None:
            with self.cv:
                self.outputs[name].append(msg)
                self.cv.notify_all()

        return keep

    def _on_received(self, msg: Any) -> None:
        with self.cv:
            self.received = tuple(msg.data)
            self.cv.notify_all()

    def clock(self) -> None:
        msg = self._clock_type()
        msg.clock.sec, msg.clock.nanosec = divmod(self.t_ns, 10**9)
        self.clock_pub.publish(msg)

    def wait(self, predicate: Any, what: str, timeout_s: float = 30.0) -> None:
        deadline = time.monotonic() + timeout_s
        with self.cv:
            while not predicate():
                left = deadline - time.monotonic()
                if left <= 0 or self.proc.poll() is not None:
                    out = stop_process(self.proc)[-3000:]
                    raise AssertionError(f"no {what} at t={self.t_ns * 1e-9:.2f} s:\n{out}")
                self.cv.wait(min(0.25, left))
                self.clock()  # a late reader gets the time too

    def start(self) -> None:
        self.wait(
            lambda: (
                all(s.get_publisher_count() for s in self.subs)
                and all(p.get_subscription_count() for p in self.pubs.values())
            ),
            "the controller's readers and writers",
            60.0,
        )
        self.clock()
        self.wait(lambda: self.received[6] >= self.t_ns, "the first tick", 60.0)

    def commanded(self, t_ns: int) -> bool:
        return any(_ns(m.header.stamp) == t_ns for m in self.outputs["controller_command"][-3:])

    def step(self, inputs: list[tuple[str, Any]]) -> list[tuple[int, str, Any]]:
        """This slot's inputs at the tick the clock stands at, then the next tick."""
        base = self.received
        want = list(base)
        sent = []
        for topic, msg in inputs:
            if hasattr(msg, "header") and topic != f"{NS}/car_command":
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(self.t_ns, 10**9)
            self.pubs[topic].publish(msg)
            sent.append((self.t_ns, topic, msg))
            field = {f"{NS}/sensor_data": 0, f"{NS}/camera/blocks": 2, "/master": 3}.get(topic, 4)
            if field != 2 or msg.blocks:  # the node counts camera frames with blocks
                want[field] += 1
        self.wait(
            lambda: all(self.received[i] >= want[i] for i in range(5)),
            f"receipt of {[topic for topic, _ in inputs]} (counts {want[:5]}, {self.received[:5]})",
        )
        self.t_ns += DT_NS
        self.clock()
        t = self.t_ns
        self.wait(lambda: self.received[6] >= t and self.commanded(t), "the tick")
        return sent

    def settle(self) -> None:
        """Until no output has come for half a second (the last tick's status is a writer of
        its own: it may come after that tick's command)."""
        deadline = time.monotonic() + 10.0
        count = -1
        while time.monotonic() < deadline:
            now = sum(len(v) for v in self.outputs.values())
            if now == count:
                return
            count = now
            time.sleep(0.5)

    def close(self) -> str:
        out = stop_process(self.proc)
        self.side.close()
        return out


def _ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return bool(a == b)


def on_the_wire(kind: Any, values: dict[str, Any]) -> Any:
    """``values`` as a ``kind`` message that went through DDS: its float32 fields rounded as
    the node's are when it publishes them."""
    from rclpy.serialization import deserialize_message, serialize_message

    msg = kind()
    for name, value in values.items():
        setattr(msg, name, value)
    return deserialize_message(serialize_message(msg), kind)


def write_bag(path: Path, messages: list[tuple[int, str, Any]]) -> None:
    from rclpy.serialization import serialize_message

    from sats_bag.bagio import BagWriter, TopicSpec
    from sats_bag.schema import build_definition

    writer = BagWriter(path)
    for t, topic, msg in sorted(messages, key=lambda m: m[0]):  # stable: sending order kept
        kind = type(msg)
        type_name = f"{kind.__module__.split('.')[0]}/msg/{kind.__name__}"
        writer.add_topic(TopicSpec(topic, type_name, build_definition(type_name)))
        writer.write(topic, serialize_message(msg), t)
    writer.close()


def test_the_node_over_dds_and_the_replay_give_the_same_ticks(
    ros_context: Any, tmp_path: Path
) -> None:
    import yaml

    from sats_bag.replay import COMMAND_FIELDS, replay_controller
    from sats_car_ros.controller_node import load_param_file
    from sats_car_ros.params import ControllerConfig

    meta = json.loads((DATA / "platoon3.json").read_text())
    params_file = tmp_path / "bb2.yaml"
    params_file.write_text(yaml.safe_dump(meta["cars"][CAR]["params"]))
    inputs = recorded_inputs()
    slots: dict[int, list[tuple[str, Any]]] = {}
    for k, topic, msg in inputs:
        slots.setdefault(int(k), []).append((topic, msg))
    last = max(slots) + round(1.5e9 / DT_NS)  # and on until the watchdog has stopped it

    car = LockstepCar(ros_context, tmp_path, params_file)
    sent: list[tuple[int, str, Any]] = []
    try:
        car.start()
        for k in range(1, last + 1):
            sent += car.step(slots.get(k, []))
        car.settle()
        outputs = car.outputs
    finally:
        log = car.close()
    bag = tmp_path / "bag"
    recorded = [(_ns(m.header.stamp), f"{NS}/{name}", m) for name, ms in outputs.items()
                for m in ms]  # fmt: skip
    write_bag(bag, sent + recorded)

    commands = outputs["controller_command"]
    ticks = [_ns(m.header.stamp) for m in commands]
    assert ticks == [T0_NS + i * DT_NS for i in range(last + 1)], log[-2000:]  # none lost
    config = ControllerConfig.from_values(load_param_file(str(params_file)))
    steps = replay_controller(bag, CAR, config, origin_ns=0, ticks_first=True)
    assert [s.t_ns for s in steps] == ticks

    from sats_car_msgs.msg import CarStatus, ControllerCommand
    from sats_car_ros.car_runtime import status_fields

    differ = []
    for s, m in zip(steps, commands, strict=True):
        wire = on_the_wire(ControllerCommand, {f: getattr(s, f) for f in COMMAND_FIELDS})
        differ += [(s.t_ns, f, getattr(wire, f), getattr(m, f)) for f in COMMAND_FIELDS
                   if not same(getattr(wire, f), getattr(m, f))]  # fmt: skip
    assert not differ, f"{len(differ)} fields differ, the first: {differ[:5]}"

    replayed = [s for s in steps if s.status is not None]
    node_status = {_ns(m.header.stamp): m for m in outputs["status"]}
    assert sorted(node_status) == [s.t_ns for s in replayed]  # the same cadence and changes
    status_differ = []
    for s in replayed:
        assert s.status is not None
        wire, m = on_the_wire(CarStatus, status_fields(s.status)), node_status[s.t_ns]
        status_differ += [(s.t_ns, f, getattr(wire, f), getattr(m, f)) for f in STATUS_COMPARED
                          if not same(getattr(wire, f), getattr(m, f))]  # fmt: skip
    assert not status_differ, f"{len(status_differ)} differ, the first: {status_differ[:5]}"

    # What was compared is a car that armed, followed on lidar and camera, and was stopped
    # by the watchdog when the heartbeat went silent, not a car at rest.
    decisions = [(m.armed, m.stop_reason) for m in outputs["status"]]
    changes = [b for a, b in itertools.pairwise(decisions) if a != b]
    assert changes == [(True, 0), (False, 3)], decisions
    assert max(m.vel for m in commands) > 1.0
    assert {m.range_source for m in outputs["status"]} >= {3}  # fused lidar and camera
    assert sum(s.high_level_ran for s in steps) > 50
