"""Controller benchmark: per-tick CPU time, 50 Hz period error, CPU share. Prints figures.

    source env.sh && python bench/bench_controller.py [--seconds 600] [--ticks 5000]

1. Tick cost: the node's real tick (control core, PWM file writes on a virtual PWM folder,
   ControllerCommand/status publishing over DDS) called back to back, split into low-level
   ticks and the every-5th ticks that also run the high level (EKF, headway, pure pursuit).
2. Period error: the node spinning its 50 Hz rclpy timer for ``--seconds``, against a plain
   ``time.sleep`` loop at 50 Hz for the same time, measured one after the other in this run.
3. CPU share of the spinning node (process CPU time over wall time).
Goals (issue 4): tick p99 <= 0.2 ms here; timer period-error p99 within 2x the sleep loop's,
zero missed ticks.
"""

from __future__ import annotations

import argparse
import os
import resource
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from sats_car_msgs.msg import SensorData
from sats_car_ros.control import Mode
from sats_car_ros.controller_node import ControllerNode
from sats_car_ros.pwm import VirtualPwm


def percentiles(values_ms: list[float]) -> str:
    a = np.asarray(values_ms)
    return (
        f"p50 {np.percentile(a, 50):.3f} ms  p99 {np.percentile(a, 99):.3f} ms  "
        f"max {a.max():.3f} ms  (n={a.size})"
    )


def make_node(folder: Path) -> ControllerNode:
    VirtualPwm(folder)
    node = ControllerNode(
        namespace="/bench",
        parameter_overrides=[
            Parameter("pwm_root", value=str(folder)),
            Parameter("sensor_timeout", value=5.0),
            Parameter("master_timeout", value=10.0),
        ],
    )
    now = time.monotonic()
    node.safety.on_master(False, now)
    node.safety.on_master(True, now)
    node.core.set_mode(Mode(hl_active=True, ll_active=True), now)
    return node


def feed(node: ControllerNode, k: int) -> None:
    msg = SensorData()
    msg.front.distance = 2.0 + 0.3 * np.sin(k / 50.0)
    msg.left.velocity = msg.right.velocity = 1.0
    node._on_sensor(msg)
    node.core.on_camera([3.0, 40.0], time.monotonic())
    node.safety.on_master(True, time.monotonic())


def bench_ticks(node: ControllerNode, ticks: int) -> None:
    ll: list[float] = []
    hl: list[float] = []
    every = node.core.config.high_level_every
    node.runtime.last_tick_s = None
    for k in range(ticks):
        feed(node, k)
        node.runtime.last_tick_s = None  # back-to-back calls are not "missed ticks"
        t0 = time.perf_counter()
        node._tick()
        dt_ms = (time.perf_counter() - t0) * 1e3
        (hl if k % every == 0 else ll).append(dt_ms)
    print(f"tick cost, low-level ticks : {percentiles(ll)}")
    print(f"tick cost, high-level ticks: {percentiles(hl)}")


def bench_timer(node: ControllerNode, seconds: float) -> None:
    stamps: list[float] = []
    original = node._tick_body

    def recorded() -> None:
        stamps.append(time.monotonic())
        original()

    node._tick_body = recorded  # type: ignore[method-assign]
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    stop = threading.Event()

    def feeder() -> None:
        k = 0
        while not stop.wait(0.02):
            feed(node, k)
            k += 1

    thread = threading.Thread(target=feeder, daemon=True)
    thread.start()
    cpu0 = resource.getrusage(resource.RUSAGE_SELF)
    wall0 = time.monotonic()
    missed0 = node.runtime.missed_total
    while time.monotonic() - wall0 < seconds:
        executor.spin_once(timeout_sec=0.1)
    wall = time.monotonic() - wall0
    cpu1 = resource.getrusage(resource.RUSAGE_SELF)
    stop.set()
    thread.join()
    executor.remove_node(node)
    cpu = (cpu1.ru_utime - cpu0.ru_utime) + (cpu1.ru_stime - cpu0.ru_stime)
    err = np.abs(np.diff(stamps) - node.core.config.dt_s) * 1e3
    print(f"rclpy 50 Hz timer, period error: {percentiles(list(err))}")
    missed = node.runtime.missed_total - missed0
    print(f"  missed ticks: {missed}; CPU share {100 * cpu / wall:.1f} %")
    return float(np.percentile(err, 99))


def bench_sleep_loop(seconds: float, period: float = 0.02) -> float:
    stamps = []
    start = time.monotonic()
    next_t = start
    while time.monotonic() - start < seconds:
        next_t += period
        time.sleep(max(0.0, next_t - time.monotonic()))
        stamps.append(time.monotonic())
    err = np.abs(np.diff(stamps) - period) * 1e3
    print(f"plain sleep loop 50 Hz, period error: {percentiles(list(err))}")
    return float(np.percentile(err, 99))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--seconds", type=float, default=60.0, help="per timing phase (600 = 10 min)"
    )
    parser.add_argument("--ticks", type=int, default=5000)
    args = parser.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    rclpy.init()
    with tempfile.TemporaryDirectory() as tmp:
        node = make_node(Path(tmp) / "pwm")
        print(
            f"machine: {os.cpu_count()} cores; ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')}"
        )
        bench_ticks(node, args.ticks)
        timer_p99 = bench_timer(node, args.seconds)
        sleep_p99 = bench_sleep_loop(args.seconds)
        print(f"timer p99 / sleep-loop p99 = {timer_p99 / max(sleep_p99, 1e-6):.2f}")
        node.close()
        node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
