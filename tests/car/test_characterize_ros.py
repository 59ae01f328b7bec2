"""`sats-characterize --car` over real DDS: the command it sends, the time-out when no car
answers, and whole runs against a stand-in car (a small node in the test that plays controller,
motors and sensor hub: it applies PWM-mode commands to the motor model and publishes
sensor_data and status). The real controller node is not used here: this tests the tool's side
of the topics, QoS and exit paths."""

from __future__ import annotations

import json
import math
import shutil
import signal
import subprocess
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from helpers.ros import SpunExecutor
from sats_car_ros.characterize_car import idle_fields, pwm_fields
from sats_car_ros.motor import MotorParams

TIMEOUT_S = 120
THESIS_LEFT = MotorParams(-2.7, 0.8, 0.13)
THESIS_RIGHT = MotorParams(-2.6, 0.77, 0.14)


def cli() -> str:
    path = shutil.which("sats-characterize")
    assert path, "sats-characterize is not on PATH: run `make setup` and `source env.sh`"
    return path


def test_pwm_command_is_pwm_mode_with_everything_else_off() -> None:
    from sats_car_msgs.msg import CarCommand

    msg = CarCommand(**pwm_fields(0.4, -0.3))
    assert msg.pwm_mode is True
    assert (msg.hl_active, msg.ll_active, msg.vel_mode, msg.hl_atk_mode) == (False,) * 4
    assert msg.pwm_l == pytest.approx(0.4) and msg.pwm_r == pytest.approx(-0.3)
    idle = CarCommand(**idle_fields())
    assert idle.pwm_mode is False and (idle.pwm_l, idle.pwm_r) == (0.0, 0.0)
    assert idle.hl_active is False and idle.ll_active is False


class StandInCar:
    """Controller + motors + hub of one car, reduced to what characterisation touches."""

    def __init__(
        self,
        context: Any,
        car: str,
        *,
        armed: bool = True,
        stop_detail: str = "",
        disarm_after_motion_s: float | None = None,
        key: bytes | None = None,
    ) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        from sats_car_ros.auth import CommandVerifier, StatusSigner

        # Keyed, it is as deaf as a keyed controller (the same verifier) to a command that is
        # not signed with its key, and signs its status as the controller does.
        self.verifier = CommandVerifier(key, car) if key else None
        self.signer = StatusSigner(key, car, "standin", time.time_ns()) if key else None
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

        from sats_car_msgs.msg import CarCommand, CarStatus, SensorData

        self.node = rclpy.create_node("stand_in_car", namespace=car, context=context)
        self.last_ns = self.node.get_clock().now().nanoseconds
        self.commands: list[Any] = []
        self.armed = armed
        self.stop_detail = stop_detail
        self.disarm_after_motion_s = disarm_after_motion_s
        self.first_motion: float | None = None
        self.v = [0.0, 0.0]
        self._lock = threading.Lock()
        command_qos = QoSProfile(
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
        self.node.create_subscription(CarCommand, "car_command", self._on_command, command_qos)
        # The hub's stream is reliable here: the tool's best-effort subscription must accept it.
        reliable = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE)
        self.sensor_pub = self.node.create_publisher(SensorData, "sensor_data", reliable)
        self.status_pub = self.node.create_publisher(CarStatus, "status", reliable)
        self._sensor_msg = SensorData
        self._status_msg = CarStatus
        self.node.create_timer(0.02, self._tick)
        self.node.create_timer(0.1, self._status)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(self.node)
        self.spun = SpunExecutor(executor)

    def _on_command(self, msg: Any) -> None:
        from sats_car_ros.auth import COMMAND_FIELDS

        if self.verifier is not None:
            fields = {name: getattr(msg, name) for name, _ in COMMAND_FIELDS}
            if not self.verifier.check(msg.header.frame_id, fields, time.monotonic()):
                return
        with self._lock:
            self.commands.append(msg)

    def _pwm(self, cmd: Any) -> tuple[float, float]:
        if cmd is None or not cmd.pwm_mode or not self.armed:
            return (0.0, 0.0)
        return (float(cmd.pwm_l), float(cmd.pwm_r))

    def _tick(self) -> None:
        now = time.monotonic()
        stamp = self.node.get_clock().now()  # the instant of the speeds below
        start_ns, end_ns = self.last_ns, stamp.nanoseconds
        self.last_ns = end_ns
        with self._lock:
            commands = list(self.commands)
        # The motors see each command from the instant the tool sent it (its header stamp, on
        # this machine's clock), not from the tick that read it: how late this test's thread
        # ran on a loaded machine is no dead time of the motors (it moved the fit by up to
        # 7.6 % at load 13-15). A command that came after a tick had passed its stamp counts
        # from that tick on.
        held, changes = None, []
        for cmd in commands:  # in the order sent (one reliable writer)
            sent_ns = cmd.header.stamp.sec * 1_000_000_000 + cmd.header.stamp.nanosec
            if sent_ns <= start_ns:
                held = cmd
            elif sent_ns <= end_ns:
                changes.append((sent_ns, cmd))
        t_ns = start_ns
        for until_ns, nxt in [*changes, (end_ns, None)]:
            pwm = self._pwm(held)
            dt = (until_ns - t_ns) * 1e-9
            for i, params in enumerate((THESIS_LEFT, THESIS_RIGHT)):
                # Exact first-order step with the command held (the ESC's view).
                v_ss = params.steady_state_speed(pwm[i])
                self.v[i] = v_ss + (self.v[i] - v_ss) * math.exp(params.a * dt)
            t_ns, held = until_ns, nxt if nxt is not None else held
        if any(self._pwm(held)) and self.first_motion is None:
            self.first_motion = now
        if (
            self.disarm_after_motion_s is not None
            and self.first_motion is not None
            and now - self.first_motion > self.disarm_after_motion_s
        ):
            self.armed, self.stop_detail = False, "e-stop from the station"
        msg = self._sensor_msg()
        msg.header.stamp = stamp.to_msg()
        msg.left.velocity, msg.right.velocity = self.v
        self.sensor_pub.publish(msg)

    def _status(self) -> None:
        msg = self._status_msg()
        msg.armed = self.armed
        msg.stop_reason = 0 if self.armed else 1
        msg.stop_detail = self.stop_detail
        msg.header.stamp = self.node.get_clock().now().to_msg()
        if self.signer is not None:
            from sats_car_ros.auth import STATUS_FIELDS

            fields = {name: getattr(msg, name) for name, _ in STATUS_FIELDS}
            fields["stop_detail"] = msg.stop_detail
            stamp_ns = self.node.get_clock().now().nanoseconds
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
            msg.header.frame_id = self.signer.sign(fields, stamp_ns)
        self.status_pub.publish(msg)

    def close(self) -> None:
        self.spun.close()
        self.node.destroy_node()

    def pwm_seen(self) -> list[tuple[bool, float, float]]:
        with self._lock:
            return [(c.pwm_mode, c.pwm_l, c.pwm_r) for c in self.commands]


def characterize(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([cli(), *args], capture_output=True, text=True, timeout=TIMEOUT_S)


def wait_until(condition: Any, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.02)
    return False


SHORT = ("--steps", "0.5,0.3,0.4", "--step-duration", "2", "--settle-window", "0.5")


@pytest.mark.dds
def test_no_sensor_data_times_out_with_one_clear_line(ros_context: Any) -> None:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    from sats_car_msgs.msg import CarCommand

    # Listen on the car's command topic: a tool that found no car must not command it.
    node = rclpy.create_node("listener", context=ros_context)
    heard: list[Any] = []
    qos = QoSProfile(
        depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
    )
    node.create_subscription(CarCommand, "/bbnone/car_command", heard.append, qos)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    proc = subprocess.Popen(
        [cli(), "--car", "bbnone", "--sensor-timeout", "1.5", "--json"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        while proc.poll() is None:
            executor.spin_once(timeout_sec=0.05)
        out, err = proc.communicate(timeout=TIMEOUT_S)
    finally:
        proc.kill()
        executor.shutdown()
        node.destroy_node()
    assert proc.returncode == 1
    lines = err.strip().splitlines()
    assert "must be armed by the station's /master" in lines[0]
    assert lines[-1].startswith(
        "sats-characterize: error: no SensorData on /bbnone/sensor_data within 1.5 s"
    )
    assert out == ""
    assert heard == []


@pytest.mark.dds
def test_full_run_on_a_stand_in_car(ros_context: Any, tmp_path: Path) -> None:
    car = StandInCar(ros_context, "bbfake")
    try:
        out = characterize(
            "--car", "bbfake", *SHORT, "--json", "--write-yaml", str(tmp_path / "c.yaml")
        )
    finally:
        car.close()
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    truth = {**THESIS_LEFT.to_yaml_dict("L"), **THESIS_RIGHT.to_yaml_dict("R")}
    # The samples are timed by the stand-in's stamps (its clock is ours), not by when they
    # arrived: a tool held up on a loaded machine takes samples late and in bunches; timed by
    # arrival (1 of 20 runs beside two CPU burners, its first sample 0.52 s late) the fit was
    # off by 4.8 %, and by 18 % with two more hold-ups (test_characterize_fit).
    assert "sample times: the car's header stamps" in out.stderr, out.stderr
    # Over DDS on a loaded machine the samples jitter; 10% here, the 5% accuracy is shown
    # without transport in test_characterize_fit.py.
    fits = {
        side: {k: report[side][k] for k in ("time_constant_s", "delay_s", "gain_m_per_s",
                                             "steady_state_speeds", "fit_rms_m_per_s")}
        for side in ("left", "right")
    }  # fmt: skip
    for key, value in truth.items():
        assert report["yaml"][key] == pytest.approx(value, rel=0.10), (
            key, report["yaml"], fits, report["samples"], out.stderr
        )  # fmt: skip
    seen = car.pwm_seen()
    assert seen[0] == (True, 0.0, 0.0)  # neutral PWM mode first, while waiting for arming
    levels = {round(p_l, 3) for mode, p_l, p_r in seen if mode and p_l == p_r}
    assert {0.5, 0.3, 0.4} <= levels
    assert seen[-2] == (True, 0.0, 0.0) and seen[-1] == (False, 0.0, 0.0)  # neutral, then off


@pytest.mark.dds
def test_a_keyed_car_is_driven_by_the_tools_signed_commands(
    ros_context: Any, tmp_path: Path
) -> None:
    """With the fleet's key the tool signs (a session of its own) and checks the car's status;
    the run completes on a car that takes signed commands only. Without the key the same car
    takes none of its commands: the run ends before the first step, nothing moved."""
    key = b"0123456789abcdef-characterize-key"
    (tmp_path / "key").write_bytes(key)
    car = StandInCar(ros_context, "bbkey", key=key)
    try:
        out = characterize(
            "--car", "bbkey", *SHORT, "--json", "--command-key-file", str(tmp_path / "key")
        )
        seen = car.pwm_seen()
        unsigned = characterize("--car", "bbkey", *SHORT, "--json")
    finally:
        car.close()
    assert out.returncode == 0, out.stderr
    assert "Commands signed" in out.stderr
    levels = {round(p_l, 3) for mode, p_l, p_r in seen if mode and p_l == p_r}
    assert {0.5, 0.3, 0.4} <= levels
    assert seen[-1] == (False, 0.0, 0.0)
    assert unsigned.returncode == 1
    # The unsigned tool hears the car's status (it does not check it) and is refused.
    assert "did not move" in unsigned.stderr.strip().splitlines()[-1], unsigned.stderr
    assert car.pwm_seen() == seen  # not one of its commands was taken


@pytest.mark.dds
def test_a_car_that_is_not_armed_is_never_driven(ros_context: Any) -> None:
    car = StandInCar(ros_context, "bbidle", armed=False, stop_detail="waiting for /master")
    try:
        out = characterize("--car", "bbidle", *SHORT, "--arm-timeout", "2")
    finally:
        car.close()
    assert out.returncode == 1
    last = out.stderr.strip().splitlines()[-1]
    assert last.startswith("sats-characterize: error: /bbidle not armed within 2.0 s")
    assert "waiting for /master" in last
    seen = car.pwm_seen()
    assert seen, "the tool should hold the car at neutral in PWM mode while it waits"
    assert all(p_l == 0.0 and p_r == 0.0 for _, p_l, p_r in seen)
    assert seen[-1] == (False, 0.0, 0.0)


@pytest.mark.dds
def test_a_stop_during_the_run_aborts_at_neutral(ros_context: Any) -> None:
    car = StandInCar(ros_context, "bbstop", disarm_after_motion_s=0.5)
    try:
        out = characterize("--car", "bbstop", *SHORT)
    finally:
        car.close()
    assert out.returncode == 1
    assert out.stderr.strip().splitlines()[-1] == (
        "sats-characterize: error: /bbstop stopped during the run (e-stop from the station)"
    )
    seen = car.pwm_seen()
    assert seen[-2] == (True, 0.0, 0.0) and seen[-1] == (False, 0.0, 0.0)


@pytest.mark.dds
def test_sigint_mid_run_sends_neutral(ros_context: Any) -> None:
    car = StandInCar(ros_context, "bbint")
    proc = subprocess.Popen(
        [cli(), "--car", "bbint", *SHORT], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        assert wait_until(lambda: car.first_motion is not None, 60), "the car never moved"
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=TIMEOUT_S)
        assert wait_until(lambda: car.pwm_seen()[-1] == (False, 0.0, 0.0), 10)
    finally:
        proc.kill()
        car.close()
    assert proc.returncode == 1
    assert err.strip().splitlines()[-1] == "sats-characterize: error: interrupted (neutral sent)"
    assert car.pwm_seen()[-2] == (True, 0.0, 0.0)
