"""Signed ``/master`` (sats_car_ros.auth.MasterSigner / MasterVerifier): only the station
arms, a stop is always obeyed; in the core, and between a real master node, a real controller
process and a real rogue rclpy publisher over DDS."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from sats_car_ros.auth import MasterSigner, MasterVerifier

KEY = b"0123456789abcdef-master-key"


def test_only_authentic_fresh_messages_arm() -> None:
    station = MasterSigner(KEY, "s1")
    v = MasterVerifier(KEY)
    on = station.sign(True, False, 100)
    d = v.decide(on, True, False, 100, 0.0)
    assert d == (d.__class__(True, True, False, ""))
    assert v.decide(on, True, False, 100, 0.1).heartbeat is False  # the same message again
    assert v.rejected["replay"] == 1
    assert not v.decide("", True, False, 200, 0.2).heartbeat  # unsigned arm: ignored
    guess = MasterSigner(b"a-guess-of-the-key!", "s1").sign(True, False, 300)
    assert not v.decide(guess, True, False, 300, 0.3).heartbeat
    assert {k: n for k, n in v.rejected.items() if n} == {"unsigned": 1, "bad_mac": 1, "replay": 1}
    # The MAC covers the values: a signed "off" relabelled "on" is a forgery.
    off = station.sign(False, False, 400)
    assert not v.decide(off, True, False, 400, 0.4).heartbeat
    assert not v.decide(station.sign(True, True, 500), True, False, 500, 0.5).heartbeat


def test_a_new_station_session_must_be_later_than_the_last_message() -> None:
    v = MasterVerifier(KEY)
    old = MasterSigner(KEY, "old")
    recorded = old.sign(True, False, 1_000)
    assert v.decide(recorded, True, False, 1_000, 0.0).reason == ""
    new = MasterSigner(KEY, "new")
    assert v.decide(new.sign(True, False, 2_000), True, False, 2_000, 1.0).reason == ""
    # Replaying the old session's message after the new one started: refused.
    assert v.decide(recorded, True, False, 1_000, 2.0).reason == "old_session"


def test_forged_stop_is_obeyed_and_holds_until_the_stations_signed_off() -> None:
    station = MasterSigner(KEY, "s")
    v = MasterVerifier(KEY)
    assert v.decide(station.sign(True, False, 1), True, False, 1, 0.0).master_on
    forged = v.decide("", False, True, 2, 0.1)  # unsigned e-stop (with update_param)
    assert forged.heartbeat and not forged.master_on and not forged.update_param
    assert v.forged_stops == 1 and v.last_rejected_s == 0.1
    # The station keeps beating "on": passed as "off" (a forged stop is no re-arm pulse).
    beat = v.decide(station.sign(True, False, 3), True, False, 3, 0.2)
    assert beat.heartbeat and not beat.master_on and beat.reason
    # The operator re-arms: the station's signed off, then on.
    assert not v.decide(station.sign(False, False, 4), False, False, 4, 0.3).master_on
    assert v.decide(station.sign(True, False, 5), True, False, 5, 0.4).master_on


def test_without_a_key_every_message_is_obeyed() -> None:
    v = MasterVerifier(None)
    assert v.decide("", True, True, 0, 0.0) == v.decide("x", True, True, 9, 0.0)
    assert v.decide("", True, True, 0, 0.0).master_on and v.accepted == 3


ROGUE = r"""
import sys, time, rclpy
from sats_car_msgs.msg import MasterCommand
from sats_car_ros.qos import COMMAND_QOS
rclpy.init()
node = rclpy.create_node("rogue_master")
pub = node.create_publisher(MasterCommand, "/master", COMMAND_QOS)
deadline = time.monotonic() + 10
while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
    time.sleep(0.05)
def send(on):
    msg = MasterCommand(master_on=on)
    msg.header.stamp = node.get_clock().now().to_msg()
    msg.header.frame_id = "master"
    pub.publish(msg)
if sys.argv[1] == "arm":  # an arm pulse, then a heartbeat of its own
    send(False); send(True)
    for _ in range(20):
        send(True); time.sleep(0.1)
else:  # an e-stop, repeated until the test has seen the car stop and ends this process (60 s
    # at most): this writer has matched the car's reader, but the reader may match it only
    # later (discovery goes both ways, each at its own pace), and until then nothing arrives
    for _ in range(600):
        send(False); time.sleep(0.1)
time.sleep(0.3)
node.destroy_node()
rclpy.shutdown()
"""


@pytest.mark.dds
def test_rogue_master_cannot_arm_a_keyed_car_but_its_estop_is_obeyed(
    ros_context: object, tmp_path: Path
) -> None:
    import rclpy
    from rclpy.executors import MultiThreadedExecutor

    from sats_car_msgs.msg import CarStatus, SensorData
    from sats_car_ros.master_node import MasterNode
    from sats_car_ros.pwm import VirtualPwm
    from sats_car_ros.qos import STATUS_QOS

    key_file = tmp_path / "key"
    key_file.write_bytes(KEY)
    pwm = VirtualPwm(tmp_path / "pwm")
    env = {k: v for k, v in os.environ.items() if not k.startswith("SATS_COMMAND_KEY")}
    ctrl = subprocess.Popen(
        ["sats-controller", "--ros-args", "-r", "__ns:=/bb1", "-p", f"pwm_root:={pwm.root}",
         "-p", f"command_key_file:={key_file}", "-p", "master_timeout:=2.0",
         "-p", "sensor_timeout:=1.0"],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    master = MasterNode(command_key_file=str(key_file), context=ros_context)
    probe = rclpy.create_node("master_auth_probe", context=ros_context)
    executor = MultiThreadedExecutor(num_threads=3, context=ros_context)
    executor.add_node(master)
    executor.add_node(probe)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    statuses: list = []
    probe.create_subscription(CarStatus, "/bb1/status", statuses.append, STATUS_QOS)
    sensor = probe.create_publisher(SensorData, "/bb1/sensor_data", 10)
    feeding = threading.Event()

    def feed() -> None:
        while not feeding.wait(0.02):
            sensor.publish(SensorData())

    feeder = threading.Thread(target=feed, daemon=True)
    feeder.start()

    def until(pred: object, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if statuses and pred(statuses[-1]):  # type: ignore[operator]
                return True
            time.sleep(0.05)
        return False

    def rogue(what: str) -> None:
        r = subprocess.run([sys.executable, "-c", ROGUE, what], env=env, timeout=60,
                           capture_output=True, text=True)  # fmt: skip
        assert r.returncode == 0, r.stderr[-2000:]

    try:
        assert until(lambda s: s.sensor_age < 0.5 and s.master_age < 0.5, 30), "no controller"
        assert master.confirm_arm(master.request_arm("test"), "test")
        assert until(lambda s: s.armed, 5), "the station's signed arm did not arm the car"
        master.estop("test")
        assert until(lambda s: not s.armed and s.stop_reason == 2, 5)
        # A rogue arms (off -> on) and beats for 2 s: the car stays stopped, the alarm is up.
        n = len(statuses)
        rogue("arm")
        during = statuses[n:]
        assert during and not any(s.armed for s in during)
        assert any(s.alarms & 16 for s in during)
        # The station re-arms; a rogue's e-stop stops the car (always allowed) ...
        assert master.confirm_arm(master.request_arm("test"), "test")
        assert until(lambda s: s.armed, 5)
        stopper = subprocess.Popen(
            [sys.executable, "-c", ROGUE, "stop"],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        stopped = until(lambda s: not s.armed and s.stop_reason == 2, 30)
        alive = stopper.poll() is None
        stopper.terminate()
        _, err = stopper.communicate(timeout=60)
        assert stopped, f"the rogue's e-stop did not stop the car: {statuses[-1]}\n{err[-2000:]}"
        assert alive, f"the rogue ended early ({stopper.returncode}): {err[-2000:]}"
        # ... and the station's next "on" beats do not re-arm it: only a new arm does.
        time.sleep(1.0)
        assert not statuses[-1].armed
        assert master.confirm_arm(master.request_arm("test"), "test")
        assert until(lambda s: s.armed, 5)
    finally:
        feeding.set()
        feeder.join(timeout=2)
        executor.shutdown()
        master.destroy_node()
        probe.destroy_node()
        ctrl.terminate()
        ctrl.wait(timeout=10)
