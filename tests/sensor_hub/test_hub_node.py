"""The sensor_hub node in its own process, fed by the virtual Tiva C over a real pty, heard over
real DDS: values published equal values sent, unplug and replug, and no stale data."""

from __future__ import annotations

import itertools
import os
import shutil
import signal
import struct
import subprocess
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from hub_testkit import gps_values, sensor_values

from sats_sensor_hub.virtual_board import SentFrame, VirtualTivaC

pytestmark = pytest.mark.dds

PERFORMANCE_CAR = 0.8602


def f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


class Hub:
    """A sensor_hub process; its output goes to a file (a pipe could fill and block it)."""

    def __init__(self, tmp: Path, namespace: str, port: str, *params: str) -> None:
        exe = shutil.which("sats-sensor-hub")
        assert exe, "sats-sensor-hub is not on PATH: run `make setup` and `source env.sh`"
        self.log = tmp / f"{namespace.strip('/')}.log"
        args = [exe, "--ros-args", "-r", f"__ns:={namespace}", "-p", f"port:={port}"]
        for p in params:
            args += ["-p", p]
        self._out = self.log.open("w")
        self.proc = subprocess.Popen(args, stdout=self._out, stderr=subprocess.STDOUT)

    def output(self) -> str:
        return self.log.read_text()

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=15)
        self._out.close()
        return self.proc.returncode


class Listener:
    """Subscribes to one car's hub topics and /diagnostics in the test process."""

    def __init__(self, context: Any, namespace: str) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        from sats_car_msgs.msg import GpsData, SensorData

        self.node = rclpy.create_node("hub_test_listener", context=context)
        qos = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
        self.sensor: list[tuple[float, Any]] = []
        self.gps: list[tuple[float, Any]] = []
        self.diagnostics: list[Any] = []
        name = f"{namespace}/sensor_hub: Tiva C link"

        def keep(store: list[tuple[float, Any]]) -> Callable[[Any], None]:
            return lambda msg: store.append((time.monotonic(), msg))

        def diag(msg: Any) -> None:
            self.diagnostics += [s for s in msg.status if s.name == name]

        self.node.create_subscription(
            SensorData, f"{namespace}/sensor_data", keep(self.sensor), qos
        )
        self.node.create_subscription(GpsData, f"{namespace}/gps", keep(self.gps), qos)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", diag, 50)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)

    def spin_until(
        self, done: Callable[[], bool], timeout_s: float, hub: Hub | None = None
    ) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if done():
                return True
            if hub is not None and hub.proc.poll() is not None:
                raise AssertionError(f"the hub exited ({hub.proc.returncode}):\n{hub.output()}")
            self.executor.spin_once(timeout_sec=0.05)
        return done()

    def spin_for(self, seconds: float) -> None:
        self.spin_until(lambda: False, seconds)

    def status(self) -> dict[str, Any]:
        last = self.diagnostics[-1]
        return {
            "level": last.level[0],
            "message": last.message,
            **{kv.key: kv.value for kv in last.values},
        }

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()


@pytest.fixture
def listener_factory(ros_context: Any) -> Iterator[Callable[[str], Listener]]:
    made: list[Listener] = []

    def make(namespace: str) -> Listener:
        made.append(Listener(ros_context, namespace))
        return made[-1]

    yield make
    for listener in made:
        listener.close()


def counting(values: Callable[[int], list[float]]) -> Callable[[float], list[float]]:
    counter = iter(range(10**6))
    return lambda t: values(next(counter))


def by_front_distance(sent: list[SentFrame]) -> dict[float, SentFrame]:
    # sensor_values(k) has front_distance k/100: one frame per value for k < 4000.
    return {s.values[0]: s for s in sent}


WALL_MINUS_MONOTONIC = time.time() - time.monotonic()


def stamp_s(msg: Any) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


@pytest.mark.parametrize(("gps_board", "gps_mode"), [(True, "auto"), (False, "off")])
def test_published_values_equal_the_values_sent(
    tmp_path: Path, listener_factory: Callable[[str], Listener], gps_board: bool, gps_mode: str
) -> None:
    ns = f"/bb{'5' if gps_board else '1'}"
    link = tmp_path / "ttyTIVA"
    source = counting(gps_values if gps_board else sensor_values)
    with VirtualTivaC(source, gps=gps_board, link=link, rate_hz=50) as board:
        listener = listener_factory(ns)
        hub = Hub(
            tmp_path, ns, str(link), f"gps_mode:={gps_mode}", f"performance_car:={PERFORMANCE_CAR}"
        )
        try:
            assert listener.spin_until(lambda: len(listener.sensor) >= 60, 60, hub), hub.output()
            listener.spin_until(lambda: bool(listener.diagnostics), 10, hub)
        finally:
            assert hub.stop() == 0, hub.output()
        sent = by_front_distance(board.sent())

    scale = -PERFORMANCE_CAR
    for _, msg in listener.sensor:
        frame = sent[msg.front.distance]
        raw = dict(
            zip(("fd", "fv", "rd", "rv", "rgd", "rgv", "ld", "lv"), frame.values, strict=False)
        )
        assert (msg.front.distance, msg.front.velocity) == (raw["fd"], raw["fv"])
        assert (msg.rear.distance, msg.rear.velocity) == (raw["rd"], raw["rv"])
        assert msg.left.distance == f32(raw["ld"] * scale)
        assert msg.left.velocity == f32(raw["lv"] * scale)
        assert msg.right.distance == f32(raw["rgd"] * scale)
        assert msg.right.velocity == f32(raw["rgv"] * scale)
        assert msg.header.frame_id == "base_link"
        # Stamped at reception: after the board wrote it, and never more than 100 ms late.
        lag = stamp_s(msg) - (frame.sent_at + WALL_MINUS_MONOTONIC)
        assert -0.01 <= lag <= 0.15, lag
    # Each frame is published once: no repeats of a held value.
    distances = [m.front.distance for _, m in listener.sensor]
    assert len(distances) == len(set(distances))

    if gps_board:
        # A fix every 0.1 s (gps_period_s, the original's every 5th frame), not every frame.
        assert len(listener.gps) >= 10
        gps_stamps = [stamp_s(m) for _, m in listener.gps]
        assert min(b - a for a, b in itertools.pairwise(gps_stamps)) >= 0.09
        assert len(listener.gps) <= len(listener.sensor) / 4
        by_lat = {s.values[14]: s for s in sent.values()}  # gps_values(k): lat unique per k
        stamps = {m.front.distance: stamp_s(m) for _, m in listener.sensor}
        for _, msg in listener.gps:
            v = by_lat[msg.gps.x].values
            assert stamp_s(msg) == stamps[v[0]]  # the same stamp as its frame's SensorData
            assert (msg.ypr.x, msg.ypr.y, msg.ypr.z) == (v[8], v[9], v[10])
            assert (msg.angular.x, msg.angular.y, msg.angular.z) == (v[11], v[12], v[13])
            assert (msg.gps.x, msg.gps.y, msg.gps.z) == (v[14], v[15], v[16])
            assert (msg.ned.x, msg.ned.y, msg.ned.z) == (v[17], v[18], v[19])
            assert (msg.accel.x, msg.accel.y, msg.accel.z) == (v[20], v[21], v[22])
    else:
        assert listener.gps == []
    status = listener.status()
    assert status["state"] == "open" and status["gps_mode"] == gps_mode
    assert int(status["frames"]) > 0


def test_unplugged_port_is_reported_and_replugged_port_recovered(
    tmp_path: Path, listener_factory: Callable[[str], Listener]
) -> None:
    ns = "/bb2"
    link = tmp_path / "ttyUSB-tiva"
    board = VirtualTivaC(counting(sensor_values), link=link, rate_hz=50)
    board.start()
    listener = listener_factory(ns)
    hub = Hub(tmp_path, ns, str(link), "gps_mode:=off")
    try:
        assert listener.spin_until(lambda: len(listener.sensor) >= 10, 60, hub), hub.output()
        board.unplug()
        unplugged_at = time.monotonic()
        assert listener.spin_until(
            lambda: bool(listener.diagnostics) and listener.status()["state"] == "missing", 15, hub
        ), hub.output()
        status = listener.status()
        assert status["level"] == 2 and "retrying every 1 s" in status["message"]
        listener.spin_for(2.5)  # several retries, while the device is gone
        assert hub.proc.poll() is None, "the hub died with its port"
        late = [m for t, m in listener.sensor if t > unplugged_at + 0.3]
        assert late == [], "data published while the port was gone"

        replugged_at = time.monotonic()
        board.replug()
        assert listener.spin_until(
            lambda: sum(1 for t, _ in listener.sensor if t > replugged_at) >= 20, 30, hub
        ), hub.output()
        sent = by_front_distance(board.sent())
        fresh = [m for t, m in listener.sensor if t > replugged_at]
        assert all(sent[m.front.distance].sent_at > replugged_at for m in fresh)
        assert listener.spin_until(
            lambda: listener.status()["state"] == "open" and listener.status()["level"] == 0,
            15,
            hub,
        )
        assert int(listener.status()["reconnects"]) >= 1
    finally:
        assert hub.stop() == 0, hub.output()
        board.stop()
    assert hub.output().count("lost") == 1  # reported once, not once per retry


def test_no_stale_data_is_published_after_a_dropout_or_a_stall(
    tmp_path: Path, listener_factory: Callable[[str], Listener]
) -> None:
    ns = "/bb3"
    link = tmp_path / "ttyS5"
    with VirtualTivaC(counting(sensor_values), link=link, rate_hz=50) as board:
        listener = listener_factory(ns)
        hub = Hub(tmp_path, ns, str(link), "gps_mode:=off")
        try:
            assert listener.spin_until(lambda: len(listener.sensor) >= 20, 60, hub), hub.output()

            # A dropout: the link goes quiet, and so do the topics (no held value repeated).
            board.silence(1.5)
            quiet_from = time.monotonic()
            listener.spin_for(1.3)
            during = [m for t, m in listener.sensor if t > quiet_from + 0.2]
            assert during == []
            assert listener.spin_until(lambda: listener.status()["level"] == 1, 5, hub)
            assert listener.status()["message"].startswith("no frames for")
            listener.spin_until(lambda: listener.sensor[-1][0] > quiet_from + 1.5, 10, hub)

            # A stall: the hub process is frozen while the board keeps sending; the backlog it
            # finds on waking is older than 100 ms except for its last few frames.
            os.kill(hub.proc.pid, signal.SIGSTOP)
            stopped_at = time.monotonic()
            time.sleep(0.6)
            resumed_at = time.monotonic()
            os.kill(hub.proc.pid, signal.SIGCONT)
            count_before = len(listener.sensor)
            listener.spin_until(lambda: len(listener.sensor) >= count_before + 20, 20, hub)
            sent = by_front_distance(board.sent())
            after = [sent[m.front.distance] for _, m in listener.sensor[count_before:]]
            backlog = [s for s in after if s.sent_at < resumed_at]
            # max_age_s, plus one frame period: the backlog's arrival times are interpolated.
            assert all(s.sent_at >= resumed_at - 0.1 - 0.03 for s in backlog), [
                round(resumed_at - s.sent_at, 3) for s in backlog
            ]
            assert not any(stopped_at < s.sent_at < resumed_at - 0.15 for s in after)
            assert listener.spin_until(lambda: int(listener.status()["stale_dropped"]) > 0, 5, hub)
        finally:
            assert hub.stop() == 0, hub.output()


@pytest.mark.parametrize(
    ("param", "reason"),
    [
        ("gps_mode:=sometimes", "gps_mode"),
        ("baud:=12345", "baud"),
        ("performance_car:=5.0", "performance_car"),
    ],
)
def test_bad_parameters_stop_the_node_with_one_line(
    tmp_path: Path, param: str, reason: str
) -> None:
    hub = Hub(tmp_path, "/bb4", "/dev/null", param)
    try:
        hub.proc.wait(timeout=60)
    finally:
        hub.stop()
    assert hub.proc.returncode != 0
    errors = [line for line in hub.output().splitlines() if "error" in line.lower()]
    assert len(errors) == 1 and reason in errors[0], hub.output()


def test_on_simulated_time_each_frame_carries_its_step_s_time(
    tmp_path: Path, listener_factory: Callable[[str], Listener]
) -> None:
    """With ``use_sim_time`` (the SIL): a simulator publishes ``/clock`` t, then writes the
    step's frame; the frame is stamped t even when the hub reads it before applying that
    ``/clock`` (the frame comes on the pty, the time over DDS), and it is fresh however long
    the simulator took in real time, since no simulated time passed."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock

    ns = "/bb6"
    link = tmp_path / "ttySIM"
    t = [1_000_000_000]
    board = VirtualTivaC(gps=False, link=link, rate_hz=0, clock=lambda: t[0] * 1e-9)
    board.start()
    listener = listener_factory(ns)
    clock = listener.node.create_publisher(
        Clock, "/clock", QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
    )

    def publish_clock() -> None:
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(t[0], 10**9)
        clock.publish(msg)

    hub = Hub(tmp_path, ns, str(link), "gps_mode:=off", "use_sim_time:=true")
    sent: dict[float, int] = {}
    try:
        # Up: the port open (bytes queued before are dropped), the time known, a first frame.
        # The hub's writer may match this listener only after its first frames (discovery
        # goes both ways, each at its own pace): those are lost, so the first frame is sent
        # again until one arrives, each time at a new instant as the simulator would.
        assert listener.spin_until(lambda: "open at" in hub.output(), 60, hub), hub.output()
        k = 0
        deadline = time.monotonic() + 60.0  # no frame at all: a failure, never a hang
        while not listener.sensor:
            assert time.monotonic() < deadline, f"the first frame never arrived: {hub.output()}"
            publish_clock()
            listener.spin_until(lambda: False, 0.25, hub)  # the hub applies the time first
            values = sensor_values(k)
            board.send(values)
            sent[f32(values[0])] = t[0]
            k += 1
            if not listener.spin_until(lambda: bool(listener.sensor), 1.0, hub):
                t[0] += 20_000_000
        listener.spin_for(1.0)  # a try that was only late arrives now, not among the steps
        first = len(listener.sensor)
        for step in range(60):
            t[0] += 20_000_000
            publish_clock()
            if step % 10 == 5:
                time.sleep(0.3)  # the simulator is slow: 3x max_age_s of real time
            values = sensor_values(k)
            board.send(values)  # at once: the hub may not have applied this /clock yet
            sent[f32(values[0])] = t[0]
            k += 1
            n = len(listener.sensor) + 1
            assert listener.spin_until(lambda n=n: len(listener.sensor) >= n, 10, hub), (
                f"step {step}: frame {k - 1} at t={t[0]} not published; first={first}, "
                f"stamps so far {[stamp_s(m) for _, m in listener.sensor]}, "
                f"diagnostics {listener.status() if listener.diagnostics else None}:\n"
                f"{hub.output()}"
            )
    finally:
        assert hub.stop() == 0, hub.output()
        board.stop()
    for _, msg in listener.sensor[first:]:
        stamp_ns = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        assert stamp_ns == sent[msg.front.distance], (stamp_ns, sent[msg.front.distance])
    assert len(listener.sensor) - first == 60  # none dropped as stale, none twice


def test_on_simulated_time_no_frame_goes_out_before_the_first_clock(
    tmp_path: Path, listener_factory: Callable[[str], Listener]
) -> None:
    """Before any ``/clock`` the hub has no time: a frame then is dropped after a bounded wait
    for it (stamped 0, it would also have made the next frame look a clock jump old), and
    said so once; with the clock, the next frames go out stamped with their step."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock

    ns = "/bb7"
    link = tmp_path / "ttySIM"
    t = [1_000_000_000]
    board = VirtualTivaC(gps=False, link=link, rate_hz=0, clock=lambda: t[0] * 1e-9)
    board.start()
    listener = listener_factory(ns)
    hub = Hub(tmp_path, ns, str(link), "gps_mode:=off", "use_sim_time:=true")
    sent: dict[float, int] = {}
    try:
        assert listener.spin_until(lambda: "open at" in hub.output(), 60, hub), hub.output()
        assert listener.spin_until(lambda: listener.node.count_subscribers("/clock") > 0, 30)
        board.send(sensor_values(0))  # waits SIM_INSTANT_WAIT_S for a clock, then is dropped
        assert listener.spin_until(lambda: "no /clock yet" in hub.output(), 10, hub), hub.output()
        listener.spin_for(0.5)
        assert not listener.sensor, [stamp_s(m) for _, m in listener.sensor]
        assert hub.output().count("no /clock yet") == 1

        clock = listener.node.create_publisher(
            Clock, "/clock", QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
        )
        k = 5
        deadline = time.monotonic() + 60.0
        while not listener.sensor:  # until the hub has the clock: each try a new instant
            assert time.monotonic() < deadline, hub.output()
            t[0] += 20_000_000
            msg = Clock()
            msg.clock.sec, msg.clock.nanosec = divmod(t[0], 10**9)
            clock.publish(msg)
            listener.spin_for(0.25)
            values = sensor_values(k)
            board.send(values)
            sent[f32(values[0])] = t[0]
            k += 1
            listener.spin_until(lambda: bool(listener.sensor), 1.0, hub)
    finally:
        assert hub.stop() == 0, hub.output()
        board.stop()
    for _, m in listener.sensor:
        assert m.header.stamp.sec * 10**9 + m.header.stamp.nanosec == sent[m.front.distance]
