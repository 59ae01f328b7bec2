"""Command authentication (sats_car_ros.auth): HMAC-signed car_command with a per-car
sequence, in the core and between a real master node and a real controller over DDS."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sats_car_ros.alarms import ALARM_COMMAND_REJECTED
from sats_car_ros.auth import CommandSigner, CommandVerifier, load_key, parse_tag
from sats_car_ros.control import Mode
from sats_car_ros.controller import CarController
from sats_car_ros.params import ControllerConfig

KEY = b"0123456789abcdef-test-key"
GO = Mode(hl_active=True, ll_active=True, vel_mode=True, command_velocity=1.0)
RAM = Mode(hl_active=True, ll_active=True, vel_mode=True, command_velocity=3.5)


def fields(mode: Mode) -> dict:
    return dataclasses.asdict(mode)


def test_signed_commands_pass_and_forgeries_replays_and_misdirected_ones_do_not() -> None:
    signer = CommandSigner(KEY, "s1")
    v = CommandVerifier(KEY, "bb2")
    first = signer.sign("bb2", fields(GO))
    assert v.check(first, fields(GO), 0.0)
    assert not v.check("bb2", fields(RAM), 1.0)  # unsigned
    assert not v.check(CommandSigner(b"a-guess-of-the-key!", "s1").sign("bb2", fields(RAM)),
                       fields(RAM), 1.0)  # fmt: skip
    assert not v.check(first, fields(GO), 2.0)  # replay of an accepted command
    assert not v.check(first, fields(RAM), 2.0)  # its tag on other values
    assert not v.check(signer.sign("bb3", fields(GO)), fields(GO), 3.0)  # for another car
    assert v.check(signer.sign("bb2", fields(RAM)), fields(RAM), 4.0)
    assert {k: n for k, n in v.rejected.items() if n} == {
        "unsigned": 1, "bad_mac": 2, "replay": 1, "wrong_car": 1
    }  # fmt: skip
    # A restarted station (a new session, started later) starts its sequence again.
    assert v.check(CommandSigner(KEY, "s2", epoch_ns=1).sign("bb2", fields(GO)), fields(GO), 5.0)


def test_without_a_key_everything_is_accepted() -> None:
    v = CommandVerifier(None, "bb2")
    assert v.check("bb2", fields(RAM), 0.0) and v.check("", fields(GO), 0.0)
    assert v.rejected_total == 0


def test_tag_keeps_the_car_name_first() -> None:
    tag = CommandSigner(KEY, "abcd").sign("bb7", fields(GO))
    assert tag.startswith("bb7;")
    car, session, seq, mac = parse_tag(tag)
    assert (car, session, seq, len(mac)) == ("bb7", "abcd", 1, 64)
    assert parse_tag("bb7") is None and parse_tag("bb7;s=x;n=notanumber;mac=00") is None


def test_mac_covers_the_float32_values_the_message_carries() -> None:
    import numpy as np

    signer = CommandSigner(KEY, "s")
    tag = signer.sign("bb1", {"command_velocity": 0.1})
    received = {"command_velocity": float(np.float32(0.1))}  # what the controller reads back
    assert CommandVerifier(KEY, "bb1").check(tag, received, 0.0)


def test_key_from_file_or_env_and_one_line_refusals(tmp_path: Path) -> None:
    f = tmp_path / "key"
    f.write_bytes(KEY + b"\n")
    assert load_key(str(f), environ={}) == KEY
    assert load_key("", environ={"SATS_COMMAND_KEY_FILE": str(f)}) == KEY
    assert load_key("", environ={"SATS_COMMAND_KEY": "x" * 20}) == b"x" * 20
    assert load_key("", environ={}) is None
    with pytest.raises(ValueError, match="at least 16 bytes"):
        load_key("", environ={"SATS_COMMAND_KEY": "short"})
    with pytest.raises(ValueError, match="command key file"):
        load_key(str(tmp_path / "missing"), environ={})


def test_controller_core_rejects_and_raises_the_alarm() -> None:
    core = CarController(ControllerConfig.from_values({"alarm_hold": 2.0}))
    core.set_command_key(KEY, "bb2")
    assert core.command(GO, CommandSigner(KEY, "s").sign("bb2", fields(GO)), 0.0)
    assert not core.command(RAM, "bb2", 1.0)
    assert core.mode == GO  # the forged command changed nothing
    assert core.alarms(1.5) & ALARM_COMMAND_REJECTED
    assert not core.alarms(3.5) & ALARM_COMMAND_REJECTED  # held 2 s, then cleared


ROGUE = r"""
import sys, time, rclpy
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sats_car_msgs.msg import CarCommand
rclpy.init()
node = rclpy.create_node("rogue")
qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                 durability=DurabilityPolicy.TRANSIENT_LOCAL)
pub = node.create_publisher(CarCommand, "/bb1/car_command", qos)
msg = CarCommand(hl_active=True, ll_active=True, vel_mode=True, command_velocity=3.5)
msg.header.frame_id = "bb1"
deadline = time.monotonic() + 10
while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
    time.sleep(0.05)
for _ in range(5):
    pub.publish(msg)
    time.sleep(0.1)
time.sleep(0.5)
node.destroy_node()
rclpy.shutdown()
"""


@pytest.mark.dds
@pytest.mark.parametrize("keyed", [True, False])
def test_rogue_publisher_is_rejected_by_a_car_with_the_key(
    ros_context: object, tmp_path: Path, keyed: bool
) -> None:
    """A real controller process and a real rogue rclpy publisher on the same domain. With
    the key the forged commands are rejected, counted and raise the status alarm; without
    one they are accepted (so this test can fail)."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor

    from sats_car_msgs.msg import CarStatus
    from sats_car_ros.pwm import VirtualPwm
    from sats_car_ros.qos import STATUS_QOS

    pwm = VirtualPwm(tmp_path / "pwm")
    env = dict(os.environ)
    env.pop("SATS_COMMAND_KEY", None)
    env.pop("SATS_COMMAND_KEY_FILE", None)
    if keyed:
        env["SATS_COMMAND_KEY"] = KEY.decode()
    ctrl = subprocess.Popen(
        ["sats-controller", "--ros-args", "-r", "__ns:=/bb1", "-p", f"pwm_root:={pwm.root}"],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    node = rclpy.create_node("auth_probe", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    statuses: list = []
    diagnostics: dict[str, str] = {}

    def on_diag(msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.name == "bb1/controller":
                diagnostics.update({kv.key: kv.value for kv in st.values})

    node.create_subscription(CarStatus, "/bb1/status", statuses.append, STATUS_QOS)
    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
    try:
        deadline = time.monotonic() + 30
        while not (statuses and diagnostics) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        assert statuses and diagnostics, "the controller did not come up"
        assert diagnostics["command_auth"] == ("on" if keyed else "off")
        rogue = subprocess.run(
            [sys.executable, "-c", ROGUE], env=env, timeout=60, capture_output=True, text=True
        )
        assert rogue.returncode == 0, rogue.stderr[-2000:]
        alarms: list[int] = []
        deadline = time.monotonic() + 2.5  # diagnostics come at 1 Hz
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
            alarms.append(statuses[-1].alarms)
        rejected = int(diagnostics["commands_rejected_unsigned"])
        accepted = int(diagnostics["commands_accepted"])
        if keyed:
            assert rejected >= 5 and accepted == 0
            assert any(a & ALARM_COMMAND_REJECTED for a in alarms)
        else:
            assert rejected == 0 and accepted >= 5
            assert not any(a & ALARM_COMMAND_REJECTED for a in alarms)
    finally:
        executor.shutdown()
        node.destroy_node()
        ctrl.terminate()
        ctrl.wait(timeout=10)
