"""Bag benchmark: writer throughput, and the recorder at the nominal rates of 10 cars. Prints.

    source env.sh && python bench/bench_bag.py [--cars 10] [--seconds 20] [--writer 200000]

1. Writer alone: ``BagWriter.write`` of real serialized messages (a SensorData/BlockInfo/
   ControllerCommand/CarStatus mix) back to back, zstd chunks flushed every 0.5 s of a fake
   clock: messages/s, MB/s of CDR, compressed size.
2. ``sats-record`` as a process while this process publishes, per car, ``sensor_data``,
   ``camera/blocks`` and ``controller_command`` at 50 Hz and ``status``, ``kalman_data``,
   ``gps`` and ``sim/truth`` at 10 Hz (190 messages/s a car), plus ``/master`` at 10 Hz and
   ``/diagnostics`` at 1 Hz a car: messages published and recorded, the recorder's CPU share
   (its user+system time over wall time), bag bytes per minute.
Nothing is asserted; the figures go in the issue note.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import rclpy
from rclpy.qos import qos_profile_sensor_data
from rclpy.serialization import serialize_message

from sats_bag.bagio import BagWriter, TopicSpec, read_info
from sats_bag.qos import Qos
from sats_bag.schema import DefinitionCache
from sats_car_msgs.msg import (
    BlockInfo,
    CarStatus,
    ControllerCommand,
    GpsData,
    KalmanData,
    MasterCommand,
    SensorData,
)
from sats_car_ros.qos import COMMAND_QOS, OUTPUT_QOS, STATUS_QOS

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))


def bench_writer(n: int, folder: Path) -> None:
    defs = DefinitionCache()
    samples = {
        "/bb1/sensor_data": SensorData(),
        "/bb1/camera/blocks": BlockInfo(all_thetas=[1.0, 2.0]),
        "/bb1/controller_command": ControllerCommand(vel=1.0),
        "/bb1/status": CarStatus(stop_detail="armed"),
    }
    clock = [0.0]
    w = BagWriter(folder / "writer", clock=lambda: clock[0])
    for topic, msg in samples.items():
        t = f"sats_car_msgs/msg/{type(msg).__name__}"
        w.add_topic(TopicSpec(topic, t, defs.definition(t), (Qos(),)))
    data = [(topic, serialize_message(m)) for topic, m in samples.items()]
    cdr_bytes = 0
    t0 = time.perf_counter()
    for i in range(n):
        topic, raw = data[i % len(data)]
        clock[0] = i / 2000.0  # 2000 messages/s of log time: a flush every 1000 messages
        w.write(topic, raw, 1_700_000_000_000_000_000 + i * 500_000)
        cdr_bytes += len(raw)
    info = w.close()
    wall = time.perf_counter() - t0
    size = sum(f.size_bytes for f in info.files)
    print(
        f"writer: {n / wall:,.0f} messages/s, {cdr_bytes / wall / 1e6:.1f} MB/s of CDR "
        f"({n} messages, {cdr_bytes / n:.0f} B each), file {size / 1e6:.2f} MB "
        f"(compression x{cdr_bytes / size:.1f})"
    )


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def bench_recorder(cars: int, seconds: float, folder: Path) -> None:
    from conftest import reserve_domain  # noqa: PLC0415  (tests/ is on the path only now)

    os.environ["ROS_DOMAIN_ID"] = str(reserve_domain())
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    rclpy.init()
    node = rclpy.create_node("sats_bench_bag")
    names = [f"bb{i + 1}" for i in range(cars)]
    fast = []  # 50 Hz
    slow = []  # 10 Hz
    for c in names:
        fast += [
            (node.create_publisher(SensorData, f"/{c}/sensor_data", qos_profile_sensor_data),
             serialize_message(SensorData())),
            (node.create_publisher(BlockInfo, f"/{c}/camera/blocks", qos_profile_sensor_data),
             serialize_message(BlockInfo(all_thetas=[1.5]))),
            (node.create_publisher(ControllerCommand, f"/{c}/controller_command", OUTPUT_QOS),
             serialize_message(ControllerCommand(vel=2.0))),
        ]  # fmt: skip
        slow += [
            (node.create_publisher(CarStatus, f"/{c}/status", STATUS_QOS),
             serialize_message(CarStatus(stop_detail=""))),
            (node.create_publisher(KalmanData, f"/{c}/kalman_data", OUTPUT_QOS),
             serialize_message(KalmanData(covariance=[0.0] * 16))),
            (node.create_publisher(GpsData, f"/{c}/gps", qos_profile_sensor_data),
             serialize_message(GpsData())),
            (node.create_publisher(GpsData, f"/{c}/sim/truth", qos_profile_sensor_data),
             serialize_message(GpsData())),
        ]  # fmt: skip
    slow.append(
        (node.create_publisher(MasterCommand, "/master", COMMAND_QOS),
         serialize_message(MasterCommand(master_on=True)))
    )  # fmt: skip
    bag = folder / "recorded"
    proc = subprocess.Popen(
        ["sats-record", "--out", str(bag)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    deadline = time.monotonic() + 60
    pubs = [p for p, _ in fast + slow]
    while any(p.get_subscription_count() == 0 for p in pubs) and time.monotonic() < deadline:
        time.sleep(0.1)
    cpu0, t0 = cpu_seconds(proc.pid), time.monotonic()
    published = 0
    late = 0.0
    step = 0
    while True:
        due = t0 + step * 0.02
        now = time.monotonic()
        if due - t0 >= seconds:
            break
        if due > now:
            time.sleep(due - now)
        else:
            late = max(late, now - due)
        for pub, raw in fast:
            pub.publish(raw)
        published += len(fast)
        if step % 5 == 0:
            for pub, raw in slow:
                pub.publish(raw)
            published += len(slow)
        step += 1
    wall = time.monotonic() - t0
    cpu = cpu_seconds(proc.pid) - cpu0
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=60)
    node.destroy_node()
    rclpy.try_shutdown()
    info = read_info(bag)
    size = sum(f.size_bytes for f in info.files)
    print(
        f"recorder, {cars} cars: published {published / wall:,.0f} messages/s for {wall:.1f} s "
        f"(publisher at most {late * 1e3:.0f} ms late), recorded {info.message_count} of "
        f"{published} ({100 * info.message_count / published:.2f} %), recorder CPU "
        f"{100 * cpu / wall:.0f} % of one core, bag {size / 1e6 * 60 / wall:.1f} MB/min"
    )


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--cars", type=int, default=10)
    p.add_argument("--seconds", type=float, default=20.0)
    p.add_argument("--writer", type=int, default=200_000, help="messages for the writer bench")
    args = p.parse_args()
    print(f"load average before: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    with tempfile.TemporaryDirectory() as tmp:
        bench_writer(args.writer, Path(tmp))
        bench_recorder(args.cars, args.seconds, Path(tmp))
    return 0


if __name__ == "__main__":
    sys.exit(main())
