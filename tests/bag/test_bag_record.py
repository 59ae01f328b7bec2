"""``sats-record`` as a process over real DDS, its bags read back by rosbags.

The test process publishes with the QoS of the real nodes (sensor streams best effort, outputs
reliable, status/commands/audit reliable and latched); the recorder discovers what to record by
itself, including a car that appears while it records and latched messages published before it
started. Counts and values are compared with what was published.
"""

from __future__ import annotations

import json
import signal
import subprocess
import time
from pathlib import Path
from typing import Any

import pytest
from bag_testkit import paced, rosbags_read, start_recorder, stop_recorder, wait_subscribed

from helpers.ros import SpinningNode, wait_for

pytestmark = pytest.mark.dds


def test_records_every_type_latched_history_and_a_car_that_appears(
    ros_context: Any, tmp_path: Path
) -> None:
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from rclpy.qos import qos_profile_sensor_data
    from std_msgs.msg import String

    from sats_car_msgs.msg import (
        Block,
        BlockInfo,
        CarStatus,
        ControllerCommand,
        MasterCommand,
        SensorData,
    )
    from sats_car_ros.qos import AUDIT_QOS, COMMAND_QOS, OUTPUT_QOS, STATUS_QOS

    side = SpinningNode(ros_context, "sats_test_bag_publisher")
    node = side.node
    try:
        # Latched before the recorder exists: it must still get them (transient local).
        status1 = node.create_publisher(CarStatus, "/bb1/status", STATUS_QOS)
        status1.publish(CarStatus(stop_detail="before recording", stop_reason=1))
        audit = node.create_publisher(String, "/station/audit", AUDIT_QOS)
        for k in range(3):
            audit.publish(String(data=json.dumps({"operation": "arm-request", "k": k})))

        bag = tmp_path / "bag"
        proc = start_recorder(bag)
        sensor1 = node.create_publisher(SensorData, "/bb1/sensor_data", qos_profile_sensor_data)
        camera1 = node.create_publisher(BlockInfo, "/bb1/camera/blocks", qos_profile_sensor_data)
        command1 = node.create_publisher(ControllerCommand, "/bb1/controller_command", OUTPUT_QOS)
        master = node.create_publisher(MasterCommand, "/master", COMMAND_QOS)
        diag = node.create_publisher(DiagnosticArray, "/diagnostics", OUTPUT_QOS)
        other = node.create_publisher(String, "/bb1/not_a_car_topic", OUTPUT_QOS)
        pubs = [status1, audit, sensor1, camera1, command1, master, diag]
        assert wait_subscribed(pubs, 60.0), "the recorder did not find the topics"

        def first_car(i: int) -> None:
            s = SensorData()
            s.header.frame_id = "bb1"
            s.front.distance, s.left.velocity, s.right.velocity = float(i), 0.5 * i, -0.5 * i
            sensor1.publish(s)
            b = BlockInfo()
            b.blocks = [Block(x=i, y=2 * i, angle=-i), Block(signature=7)]
            b.all_thetas = [float(i), float(-i), 0.5]
            camera1.publish(b)
            c = ControllerCommand()
            c.vel, c.pwm_l = float(i), -0.01 * i
            command1.publish(c)
            if i % 5 == 0:
                master.publish(MasterCommand(master_on=i % 10 == 0))
                d = DiagnosticArray()
                d.status = [DiagnosticStatus(name="bb1/controller",
                                             values=[KeyValue(key="i", value=str(i))])]  # fmt: skip
                diag.publish(d)
            other.publish(String(data="ignored"))

        paced(60, 50.0, first_car)
        # A second car starts while recording: its latched status first, then its sensors.
        status2 = node.create_publisher(CarStatus, "/bb2/status", STATUS_QOS)
        status2.publish(CarStatus(stop_detail="bb2 up", stop_reason=3))
        sensor2 = node.create_publisher(SensorData, "/bb2/sensor_data", qos_profile_sensor_data)
        assert wait_subscribed([status2, sensor2], 30.0), "the new car was not picked up"

        def both(i: int) -> None:
            first_car(60 + i)
            s = SensorData()
            s.header.frame_id = "bb2"
            s.front.distance = 1000.0 + i
            sensor2.publish(s)

        paced(40, 50.0, both)
        status1.publish(CarStatus(stop_detail="after", stop_reason=0))
        time.sleep(1.0)
        code, output = stop_recorder(proc, signal.SIGINT)
        assert code == 0, output
    finally:
        side.close()

    got = rosbags_read(bag)
    assert "/bb1/not_a_car_topic" not in got, "a topic outside the selection was recorded"
    values = lambda topic, f: [f(m) for _, m in got[topic]]  # noqa: E731
    assert values("/bb1/sensor_data", lambda m: m.front.distance) == [float(i) for i in range(100)]
    assert values("/bb1/sensor_data", lambda m: m.right.velocity) == [-0.5 * i for i in range(100)]
    blocks = [m for _, m in got["/bb1/camera/blocks"]]
    assert len(blocks) == 100
    assert [(b.blocks[0].x, b.blocks[0].angle, b.blocks[1].signature) for b in blocks[:3]] == [
        (0, 0, 7), (1, -1, 7), (2, -2, 7),
    ]  # fmt: skip
    assert list(blocks[99].all_thetas) == [99.0, -99.0, 0.5]
    assert values("/bb1/controller_command", lambda m: m.vel) == [float(i) for i in range(100)]
    assert values("/master", lambda m: m.master_on) == [i % 10 == 0 for i in range(0, 100, 5)]
    diag_values = values("/diagnostics", lambda m: m.status[0].values[0].value)
    assert diag_values == [str(i) for i in range(0, 100, 5)]
    assert values("/bb1/status", lambda m: m.stop_detail) == ["before recording", "after"]
    assert [json.loads(m.data)["k"] for _, m in got["/station/audit"]] == [0, 1, 2]
    assert values("/bb2/status", lambda m: (m.stop_detail, m.stop_reason)) == [("bb2 up", 3)]
    assert values("/bb2/sensor_data", lambda m: m.front.distance) == [1000.0 + i for i in range(40)]

    # The rosbag2 metadata: counts and the publishers' QoS, as ros2 bag would show them.
    from rosbags.rosbag2 import Reader

    with Reader(bag) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        qos = {c.topic: c.ext.offered_qos_profiles[0] for c in reader.connections}
        assert reader.message_count == sum(len(v) for v in got.values())
    assert counts == {t: len(v) for t, v in got.items()}
    assert qos["/bb1/sensor_data"].reliability.name == "BEST_EFFORT"
    assert qos["/bb1/status"].durability.name == "TRANSIENT_LOCAL"
    assert qos["/bb1/controller_command"].reliability.name == "RELIABLE"
    # The mcap library's reader sees the same messages.
    from sats_bag.bagio import iter_raw

    assert len(list(iter_raw(bag))) == sum(counts.values())


def test_sigkill_then_salvage_keeps_all_but_the_last_second(
    ros_context: Any, tmp_path: Path
) -> None:
    from sats_car_msgs.msg import ControllerCommand
    from sats_car_ros.qos import OUTPUT_QOS

    side = SpinningNode(ros_context, "sats_test_bag_kill")
    try:
        pub = side.node.create_publisher(ControllerCommand, "/bb1/controller_command", OUTPUT_QOS)
        bag = tmp_path / "killed"
        proc = start_recorder(bag)
        assert wait_subscribed([pub], 60.0)

        def send(i: int) -> None:
            c = ControllerCommand()
            c.vel = float(i)
            pub.publish(c)

        sent = paced(250, 50.0, send)  # 5 s
        proc.send_signal(signal.SIGKILL)
        killed_at = time.time()
        proc.communicate(timeout=30)
    finally:
        side.close()

    # Truncated: the independent reader refuses it, and sats-bag says what to do.
    info = subprocess.run(["sats-bag", "info", str(bag)], capture_output=True, text=True)
    assert info.returncode == 2 and "salvage" in info.stderr, info.stderr
    assert not (bag / "metadata.yaml").exists()
    result = subprocess.run(
        ["sats-bag", "salvage", str(bag), "--json"], capture_output=True, text=True
    )
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert len(report) == 1 and not report[0]["was_complete"]

    got = [m.vel for _, m in rosbags_read(bag)["/bb1/controller_command"]]
    assert got == [float(i) for i in range(len(got))], "salvage must give an unbroken prefix"
    must_have = sum(1 for t in sent if t <= killed_at - 1.0)
    lost_s = killed_at - sent[len(got) - 1]
    print(f"SIGKILL: kept {len(got)}/{len(sent)} messages, lost the last {lost_s:.2f} s")
    assert len(got) >= must_have, f"lost {lost_s:.2f} s of data, more than 1 s"


def test_split_by_duration_and_by_size(ros_context: Any, tmp_path: Path) -> None:
    from sats_car_msgs.msg import KalmanData
    from sats_car_ros.qos import OUTPUT_QOS

    side = SpinningNode(ros_context, "sats_test_bag_split")
    try:
        pub = side.node.create_publisher(KalmanData, "/bb3/kalman_data", OUTPUT_QOS)
        by_time = start_recorder(tmp_path / "by_time", "--max-bag-duration", "1")
        # Uncompressed, so that the 22 kB of messages fill several 6 kB files.
        by_size = start_recorder(
            tmp_path / "by_size", "--max-bag-size", "6K", "--chunk-size", "2K",
            "--compression", "none",
        )  # fmt: skip
        assert wait_subscribed([pub], 60.0, count=2)

        def send(i: int) -> None:
            k = KalmanData()
            k.r, k.covariance = float(i), [float(i)] * 16
            pub.publish(k)

        paced(200, 50.0, send)  # 4 s
        time.sleep(1.0)
        for proc in (by_time, by_size):
            code, output = stop_recorder(proc, signal.SIGTERM)
            assert code == 0, output
    finally:
        side.close()
    from sats_bag.bagio import bag_files, read_info

    for name in ("by_time", "by_size"):
        files = bag_files(tmp_path / name)
        assert len(files) >= 3, (name, files)
        got = rosbags_read(tmp_path / name)["/bb3/kalman_data"]
        assert [m.r for _, m in got] == [float(i) for i in range(200)], name
        assert list(got[-1][1].covariance) == [199.0] * 16
    for f in bag_files(tmp_path / "by_time"):
        assert read_info(f).duration_ns < 1_000_000_000


def test_bad_input_is_kept_and_never_crashes_anything(ros_context: Any, tmp_path: Path) -> None:
    from rclpy.qos import qos_profile_sensor_data

    from sats_car_msgs.msg import CarStatus, SensorData
    from sats_car_ros.qos import STATUS_QOS

    used = tmp_path / "used"
    used.mkdir()
    (used / "keep").write_text("x")
    refused = subprocess.run(["sats-record", "--out", str(used)], capture_output=True, text=True)
    assert refused.returncode == 2 and len(refused.stderr.strip().splitlines()) == 1
    bad_regex = subprocess.run(
        ["sats-record", "--out", str(tmp_path / "r"), "--exclude", "("],
        capture_output=True,
        text=True,
    )
    assert bad_regex.returncode == 2 and "regular expression" in bad_regex.stderr

    side = SpinningNode(ros_context, "sats_test_bag_garbage")
    try:
        status = side.node.create_publisher(CarStatus, "/bb1/status", STATUS_QOS)
        sensor = side.node.create_publisher(SensorData, "/bb1/sensor_data", qos_profile_sensor_data)
        bag = tmp_path / "garbage"
        proc = start_recorder(bag)
        assert wait_subscribed([status, sensor], 60.0)
        # Bytes that are no CarStatus at all, a truncated one, then good messages.
        status.publish(b"\x00\x01\x00\x00garbage that is not CDR")
        status.publish(b"\x00\x01\x00\x00\x01")
        sensor.publish(b"\x00\x01")
        for i in range(5):
            status.publish(CarStatus(stop_detail=f"good {i}"))
            sensor.publish(SensorData())
            time.sleep(0.05)
        assert wait_for(lambda: proc.poll() is None, 1.0)  # still running
        time.sleep(1.0)
        code, output = stop_recorder(proc, signal.SIGTERM)
        assert code == 0, output
    finally:
        side.close()
    from sats_bag.bagio import read_info

    info = read_info(bag)
    assert info.topics["/bb1/status"].count == 7 and info.topics["/bb1/sensor_data"].count == 6
    report = subprocess.run(
        ["sats-bag", "report", str(bag), "--out", str(tmp_path / "rep"), "--json"],
        capture_output=True,
        text=True,
    )
    assert report.returncode == 0, report.stderr
    summary = json.loads(report.stdout)
    assert summary["undecodable_messages"] >= 2 and summary["cars"] == ["bb1"]
