"""The controller node over real DDS with a virtual PWM folder: modes, safety, parameters.

The controller runs as its own process (``sats-controller``), as on the car; the test process
plays the sensor hub, the station and the person watching the wheels (the duty-cycle files).
"""

from __future__ import annotations

import math
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from helpers.ros import SpinningNode, driving_args, start_process, stop_process, wait_for

pytestmark = pytest.mark.dds

NEUTRAL_NS = 1_500_000
NS = "/bbt"


class Car:
    """One controller process and the test's side of its topics."""

    def __init__(self, context: Any, tmp: Path, extra: list[str] | None = None) -> None:
        from rclpy.qos import qos_profile_sensor_data

        from sats_car_msgs.msg import CarCommand, CarStatus, MasterCommand, SensorData
        from sats_car_ros.pwm import VirtualPwm
        from sats_car_ros.qos import COMMAND_QOS, STATUS_QOS

        self.pwm = VirtualPwm(tmp / "pwm")
        args = ["sats-controller", "--ros-args", "-r", f"__ns:={NS}"]
        args += ["-p", f"pwm_root:={tmp / 'pwm'}", *driving_args(), *(extra or [])]
        self.proc = start_process(args)
        self.side = SpinningNode(context, "sats_test_station")
        node = self.side.node
        self.sensor_pub = node.create_publisher(
            SensorData, f"{NS}/sensor_data", qos_profile_sensor_data
        )
        self.command_pub = node.create_publisher(CarCommand, f"{NS}/car_command", COMMAND_QOS)
        self.master_pub = node.create_publisher(MasterCommand, "/master", COMMAND_QOS)
        self.statuses: list[Any] = []
        node.create_subscription(CarStatus, f"{NS}/status", self.statuses.append, STATUS_QOS)
        self._msgs = (CarCommand, MasterCommand, SensorData)
        self.master_on: bool | None = True  # None: heartbeat silent
        self.last_master_s = -math.inf
        self.feeding = True
        self.speed = 0.0
        self._stop = threading.Event()
        self._threads = [
            threading.Thread(target=self._heartbeat, daemon=True),
            threading.Thread(target=self._sensors, daemon=True),
        ]
        for t in self._threads:
            t.start()

    def _heartbeat(self) -> None:
        self._msgs[1]
        while not self._stop.wait(0.1):
            if self.master_on is not None:
                self.send_master(self.master_on)

    def send_master(self, on: bool, update_param: bool = False) -> None:
        msg = self._msgs[1]()
        msg.master_on = on
        msg.update_param = update_param
        self.master_pub.publish(msg)
        self.last_master_s = time.monotonic()

    def _sensors(self) -> None:
        while not self._stop.wait(0.02):
            if self.feeding:
                msg = self._msgs[2]()
                msg.front.distance = 2.0
                msg.left.velocity = msg.right.velocity = self.speed
                self.sensor_pub.publish(msg)

    def drive(self, speed_mps: float = 1.0) -> None:
        cmd = self._msgs[0]()
        cmd.hl_active = cmd.ll_active = cmd.vel_mode = True
        cmd.command_velocity = speed_mps
        self.command_pub.publish(cmd)

    def arm(self) -> None:
        self.master_on = False
        self.send_master(False)
        time.sleep(0.3)
        self.send_master(True)
        self.master_on = True

    def duty(self) -> tuple[int, int]:
        return self.pwm.read_duty_ns()

    def moving(self) -> bool:
        left, right = self.duty()
        return left > NEUTRAL_NS + 10_000 and right < NEUTRAL_NS - 10_000  # right inverted

    def neutral(self) -> bool:
        return self.duty() == (NEUTRAL_NS, NEUTRAL_NS)

    def status(self) -> Any:
        return self.statuses[-1] if self.statuses else None

    def why(self) -> Any:
        """The PWM and why the car says it is stopped, for a failure message."""
        st = self.status()
        return self.duty(), (st.stop_reason, st.stop_detail, st.alarms) if st else None

    def close(self) -> str:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=1.0)
        out = stop_process(self.proc)
        self.side.close()
        return out


@pytest.fixture
def car(ros_context: Any, tmp_path: Path) -> Iterator[Car]:
    c = Car(ros_context, tmp_path)
    try:
        assert wait_for(lambda: c.status() is not None, 30.0), "controller never reported status"
        yield c
    finally:
        out = c.close()
        if os.environ.get("SATS_TEST_VERBOSE"):
            print(out)


def test_arming_driving_and_every_stop_rule(car: Car) -> None:
    from sats_car_msgs.msg import CarStatus

    car.drive(1.0)
    # A latched "on" that was there when the controller started is not a re-arm.
    time.sleep(1.0)
    assert car.neutral()
    assert car.status().stop_reason == CarStatus.REASON_NOT_ARMED and car.status().latched

    car.arm()
    assert wait_for(car.moving, 3.0), f"armed car does not drive: {car.duty()}"
    # The PWM file is written before the tick's status crosses DDS (test_standard_tools).
    assert wait_for(lambda: car.status().armed, 1.0), car.why()

    # E-stop: neutral at the next tick (well within 250 ms here).
    car.master_on = False
    t0 = time.monotonic()
    car.send_master(False)
    assert wait_for(car.neutral, 1.0)
    estop_s = time.monotonic() - t0
    assert estop_s < 0.25, estop_s
    assert wait_for(lambda: car.status().stop_reason == CarStatus.REASON_ESTOP, 1.0)

    # Stale sensor data: neutral within 250 ms, and it stays stopped when data returns.
    car.arm()
    assert wait_for(car.moving, 3.0), car.why()
    car.feeding = False
    t0 = time.monotonic()
    assert wait_for(car.neutral, 1.0)
    assert time.monotonic() - t0 < 0.25
    assert wait_for(lambda: car.status().stop_reason == CarStatus.REASON_SENSOR_STALE, 1.0)
    car.feeding = True
    time.sleep(0.5)
    assert car.neutral() and car.status().latched

    # Ground-station watchdog: silence on /master stops within 0.6 s of the last message.
    car.arm()
    assert wait_for(car.moving, 3.0), car.why()
    car.master_on = None
    last = car.last_master_s
    assert wait_for(car.neutral, 2.0)
    assert time.monotonic() - last < 0.6 + 0.05  # 0.05 s: this poll's own granularity
    assert wait_for(lambda: car.status().stop_reason == CarStatus.REASON_MASTER_TIMEOUT, 1.0)
    # The link comes back "on": no resume without an off -> on.
    car.master_on = True
    time.sleep(0.6)
    assert car.neutral()


def test_sigterm_writes_neutral_before_exit(car: Car) -> None:
    car.drive(1.0)
    car.arm()
    assert wait_for(car.moving, 3.0), car.why()
    car.proc.send_signal(signal.SIGTERM)
    car.proc.wait(timeout=10)
    assert car.neutral()


def test_parameters_validated_and_applied_atomically(car: Car, tmp_path: Path) -> None:
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    client = AsyncParameterClient(car.side.node, f"{NS}/controller")
    assert client.wait_for_services(timeout_sec=10.0)

    def call(future: Any) -> Any:
        assert wait_for(future.done, 10.0)
        return future.result()

    bad = call(
        client.set_parameters_atomically([Parameter("kp", value=50.0), Parameter("kd", value=1.0)])
    )
    assert not bad.result.successful
    values = call(client.get_parameters(["kp", "kd"])).values
    assert (values[0].double_value, values[1].double_value) == (1.0, 2.0)  # nothing applied

    good = call(client.set_parameters([Parameter("kp", value=1.25)]))
    assert good.results[0].successful
    assert call(client.get_parameters(["kp"])).values[0].double_value == 1.25

    wrong_type = call(client.set_parameters([Parameter("h", value="slow")]))
    assert not wrong_type.results[0].successful


def test_update_param_rereads_the_car_yaml(ros_context: Any, tmp_path: Path) -> None:
    """update_param re-reads params_file; a file with an unknown key is refused whole (the
    key and the file named in the log), and nothing of it is applied."""
    from rclpy.parameter_client import AsyncParameterClient

    yaml_file = tmp_path / "bbt.yaml"
    # The original's flat bbX_motor.yaml keys load unchanged.
    yaml_file.write_text("kp: 1.0\naL: -2.74081632653\ndeadbandL: 0.1475\n")
    car = Car(ros_context, tmp_path, ["-p", f"params_file:={yaml_file}"])
    try:
        assert wait_for(lambda: car.status() is not None, 30.0)
        client = AsyncParameterClient(car.side.node, f"{NS}/controller")
        assert client.wait_for_services(timeout_sec=10.0)

        def values() -> tuple[float, float] | None:
            future = client.get_parameters(["kp", "deadbandL"])
            if not wait_for(future.done, 5.0):
                return None
            v = future.result().values
            return v[0].double_value, v[1].double_value

        yaml_file.write_text("kp: 0.7\ndeadbandL: 0.2\nunrelated_key: 3\n")
        car.send_master(True, update_param=True)
        time.sleep(1.0)
        assert values() == (1.0, 0.1475)  # refused whole
        yaml_file.write_text("kp: 0.7\ndeadbandL: 0.2\n")
        car.send_master(True, update_param=True)
        assert wait_for(lambda: values() == (0.7, 0.2), 5.0, period_s=0.1)
    finally:
        out = car.close()
    assert f"{yaml_file}: unknown key 'unrelated_key'" in out, out[-2000:]


def test_killed_or_frozen_master_process_stops_the_car(ros_context: Any, tmp_path: Path) -> None:
    """The station process dies (SIGKILL) or hangs (SIGSTOP): the car stops within 0.6 s."""
    car = Car(ros_context, tmp_path)
    car.master_on = None  # this test's /master comes from a separate process
    masters = []
    try:
        assert wait_for(lambda: car.status() is not None, 30.0)
        car.drive(1.0)
        for sig in (signal.SIGKILL, signal.SIGSTOP):
            off = start_process([sys.executable, "-m", "helpers.master", "off"])
            masters.append(off)
            assert off.stdout is not None and off.stdout.readline().strip() == "ready"
            # Discovery takes a moment: only once the car hears the "off" is off -> on a re-arm.
            assert wait_for(lambda: car.status() and car.status().master_age < 0.3, 10.0)
            time.sleep(0.3)
            off.kill()
            off.wait()
            on = start_process([sys.executable, "-m", "helpers.master", "on"])
            masters.append(on)
            assert wait_for(car.moving, 10.0), f"not armed by the master process ({sig.name})"
            t0 = time.monotonic()
            os.kill(on.pid, sig)
            assert wait_for(car.neutral, 3.0)
            # 0.1 s: the last heartbeat may have left up to one period before the signal
            assert time.monotonic() - t0 < 0.6 + 0.1, sig.name
            os.kill(on.pid, signal.SIGKILL)
            on.wait()
    finally:
        for m in masters:
            if m.poll() is None:
                m.kill()
                m.wait()
        car.close()


class SimCar:
    """A controller on simulated time, the test driving its clock as the SIL's world does:
    ``/clock`` one control period at a time, each step waited for (the controller's tick
    stamped with it, then its receipt of this step's inputs), so nothing here depends on
    how loaded the machine is."""

    DT_NS = 20_000_000

    def __init__(self, context: Any, tmp: Path) -> None:
        from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
        from rosgraph_msgs.msg import Clock
        from std_msgs.msg import UInt64MultiArray

        from sats_car_msgs.msg import (
            CarCommand,
            CarStatus,
            MasterCommand,
            SensorData,
        )
        from sats_car_ros.pwm import VirtualPwm
        from sats_car_ros.qos import COMMAND_QOS, RECEIVED_QOS, STATUS_QOS

        self.pwm = VirtualPwm(tmp / "pwm")
        args = ["sats-controller", "--ros-args", "-r", f"__ns:={NS}", "-p", "use_sim_time:=true"]
        args += ["-p", f"pwm_root:={tmp / 'pwm'}", *driving_args()]
        self.proc = start_process(args)
        self.side = SpinningNode(context, "sats_test_world")
        node = self.side.node
        self.cv = threading.Condition()
        self.tick_ns = -1
        self.received: tuple[int, ...] = (0,) * 7
        self.statuses: list[Any] = []
        node.create_subscription(
            UInt64MultiArray, f"{NS}/sim/received", self._on_received, RECEIVED_QOS
        )
        node.create_subscription(
            CarStatus, f"{NS}/status", self.statuses.append, QoSProfile(depth=100)
        )
        self.clock_pub = node.create_publisher(
            Clock, "/clock", QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
        )
        self.sensor_pub = node.create_publisher(
            SensorData, f"{NS}/sensor_data", qos_profile_sensor_data
        )
        self.master_pub = node.create_publisher(MasterCommand, "/master", COMMAND_QOS)
        self.command_pub = node.create_publisher(CarCommand, f"{NS}/car_command", COMMAND_QOS)
        self._types = (Clock, SensorData, MasterCommand, CarCommand)
        self._status_qos = STATUS_QOS
        self.t_ns = 1_000_000_000

    def _on_received(self, msg: Any) -> None:
        with self.cv:
            self.received = tuple(msg.data)
            self.tick_ns = max(self.tick_ns, self.received[6])  # the newest tick's time
            self.cv.notify_all()

    def _stamp(self, msg: Any, t_ns: int) -> Any:
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t_ns, 10**9)
        return msg

    def clock(self) -> None:
        msg = self._types[0]()
        msg.clock.sec, msg.clock.nanosec = divmod(self.t_ns, 10**9)
        self.clock_pub.publish(msg)

    def wait(self, predicate: Any, timeout_s: float = 20.0) -> None:
        deadline = time.monotonic() + timeout_s
        with self.cv:
            while not predicate():
                left = deadline - time.monotonic()
                assert left > 0, f"no progress at t={self.t_ns * 1e-9:.2f} s:\n{self.proc.poll()}"
                self.cv.wait(min(0.25, left))
                self.clock()  # a late subscriber gets the time too

    def start(self) -> None:
        """Simulated time stands at 1 s until the controller ticks there and hears every
        input: a best-effort sensor frame sent before its reader matched would be lost."""
        pubs = (self.sensor_pub, self.master_pub, self.command_pub)
        self.wait(
            lambda: self.tick_ns >= self.t_ns and all(p.get_subscription_count() for p in pubs),
            60.0,
        )

    def send_master(self, on: bool, stamp_ns: int | None = None) -> None:
        msg = self._types[2]()
        msg.master_on = on
        self.master_pub.publish(self._stamp(msg, self.t_ns if stamp_ns is None else stamp_ns))

    def step(
        self, sensor: bool = True, master: bool | None = True, sensor_age_s: float = 0.0
    ) -> None:
        """This step's inputs (stamped now, or ``sensor_age_s`` earlier), then the next tick."""
        base = self.received
        sent = [0, 0, 0, 0]
        if sensor:
            msg = self._types[1]()
            msg.front.distance = 2.0
            self.sensor_pub.publish(self._stamp(msg, self.t_ns - round(sensor_age_s * 1e9)))
            sent[0] = 1
        if master is not None and (self.t_ns // self.DT_NS) % 5 == 0:  # a 10 Hz heartbeat
            self.send_master(master)
            sent[3] = 1
        self.wait(lambda: all(self.received[i] >= base[i] + sent[i] for i in range(4)))
        self.t_ns += self.DT_NS
        self.clock()
        self.wait(lambda: self.tick_ns >= self.t_ns)

    def arm_and_drive(self) -> None:
        cmd = self._types[3]()
        cmd.hl_active = cmd.ll_active = cmd.vel_mode = True
        cmd.command_velocity = 1.0
        base = self.received
        self.command_pub.publish(cmd)
        self.send_master(False)
        self.send_master(True)
        self.wait(lambda: self.received[4] > base[4] and self.received[3] >= base[3] + 2)

    def moving(self) -> bool:
        left, right = self.pwm.read_duty_ns()
        return left > NEUTRAL_NS + 10_000 and right < NEUTRAL_NS - 10_000

    def last_status(self) -> Any:
        return self.statuses[-1]

    def close(self) -> str:
        out = stop_process(self.proc)
        self.side.close()
        return out


@pytest.fixture
def sim_car(ros_context: Any, tmp_path: Path) -> Iterator[SimCar]:
    c = SimCar(ros_context, tmp_path)
    try:
        c.start()
        yield c
    finally:
        out = c.close()
        if os.environ.get("SATS_TEST_VERBOSE"):
            print(out)


def test_on_simulated_time_the_stops_come_at_exact_instants(sim_car: SimCar) -> None:
    """The stale-data and station-watchdog stops, on simulated time: at the first tick after
    their limit (0.1 s, 0.5 s: the car's own), never sooner, however long the real pauses."""
    from sats_car_msgs.msg import CarStatus

    car = sim_car
    for _ in range(10):
        car.step()
    car.arm_and_drive()
    for _ in range(25):
        car.step()
    assert car.moving() and car.last_status().armed
    # Simulated time standing still for longer than every limit is no stall.
    time.sleep(1.5)
    car.step()
    assert car.moving() and car.last_status().armed, car.last_status().stop_detail

    # The last sensor frame measured at t_last: the first tick more than 0.1 s later stops
    # the car, at t_last + 0.12 s (or 0.10 s where five periods in seconds round above 0.1).
    t_last = car.t_ns
    car.step(sensor=True)
    for _ in range(4):
        assert car.moving()
        car.step(sensor=False)
    car.step(sensor=False)
    if car.moving():
        car.step(sensor=False)
    assert not car.moving()
    assert car.t_ns - t_last in (5 * SimCar.DT_NS, 6 * SimCar.DT_NS)
    # The status of a change goes out right after the tick's controller_command.
    stop = wait_for(
        lambda: next(
            (s for s in car.statuses if s.stop_reason == CarStatus.REASON_SENSOR_STALE), None
        ),
        5.0,
    )
    assert stop is not None
    assert stop.header.stamp.sec * 10**9 + stop.header.stamp.nanosec == car.t_ns
    assert stop.stop_detail == f"no sensor_data for {(car.t_ns - t_last) * 1e-9:.2f} s"

    # The station watchdog the same way: the last heartbeat received at t_beat.
    car.arm_and_drive()
    for _ in range(10):
        car.step()
    assert car.moving()
    t_beat = car.t_ns - SimCar.DT_NS  # the step before last sent the last heartbeat
    while (t_beat // SimCar.DT_NS) % 5:
        t_beat -= SimCar.DT_NS
    ticks = 0
    while car.moving():
        car.step(master=None)
        ticks += 1
        assert ticks < 100
    # The first tick past 0.5 s: 0.52 s (or 0.50 s, should 25 periods round above 0.5).
    assert car.t_ns - t_beat in (25 * SimCar.DT_NS, 26 * SimCar.DT_NS), car.t_ns - t_beat
    assert wait_for(lambda: car.last_status().stop_reason == CarStatus.REASON_MASTER_TIMEOUT, 5.0)


def test_measurements_are_judged_by_their_stamps(sim_car: SimCar) -> None:
    """Sensor frames that arrive in time but were measured 0.15 s before are stale data: the
    car stops 0.12 s after the last fresh one, as if none had come."""
    from sats_car_msgs.msg import CarStatus

    car = sim_car
    for _ in range(10):
        car.step()
    car.arm_and_drive()
    for _ in range(10):
        car.step()
    assert car.moving()
    t_fresh = car.t_ns - SimCar.DT_NS  # the last fresh frame was sent in the step before
    while car.moving():
        car.step(sensor_age_s=0.15)
        assert car.t_ns - t_fresh <= 10 * SimCar.DT_NS
    assert car.t_ns - t_fresh in (5 * SimCar.DT_NS, 6 * SimCar.DT_NS)  # see below
    assert wait_for(lambda: car.last_status().stop_reason == CarStatus.REASON_SENSOR_STALE, 5.0)
