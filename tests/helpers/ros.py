"""Test-side ROS helpers: a node spinning in a background thread, and process helpers."""

from __future__ import annotations

import os
import subprocess
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

TESTS = Path(__file__).resolve().parent.parent


class SpinningNode:
    """A node of the test process, spun by its own executor thread until ``close()``."""

    def __init__(self, context: Context, name: str) -> None:
        self.node: Node = rclpy.create_node(name, context=context)
        self._executor = SingleThreadedExecutor(context=context)
        self._executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._stop = threading.Event()
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set():
            try:
                self._executor.spin_once(timeout_sec=0.02)
            except Exception:  # the context was shut down under us at the end of a test
                if self._stop.is_set():
                    return
                raise

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._executor.shutdown()
        self.node.destroy_node()


class SpunExecutor:
    """An executor (a station's two-thread one, say) spun by a thread of the test until
    ``close()``, which also shuts it down."""

    def __init__(self, executor: Any) -> None:
        self.executor = executor
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set():
            self.executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.executor.shutdown()


class SensorFeed:
    """A hub's stand-in: ``SensorData`` (the car ahead 2 m away) on each of ``topics`` every
    20 ms, from a thread of its own, until ``close()``."""

    def __init__(self, node: Node, topics: list[str]) -> None:
        from rclpy.qos import qos_profile_sensor_data

        from sats_car_msgs.msg import SensorData

        self._msg = SensorData
        self._pubs = [node.create_publisher(SensorData, t, qos_profile_sensor_data) for t in topics]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._feed, daemon=True)
        self._thread.start()

    def _feed(self) -> None:
        while not self._stop.wait(0.02):
            for pub in self._pubs:
                msg = self._msg()
                msg.front.distance = 2.0
                pub.publish(msg)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)


def wait_for(predicate: Callable[[], Any], timeout_s: float, period_s: float = 0.005) -> Any:
    """Poll ``predicate`` until it returns something truthy; return it, or None on timeout."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(period_s)
    return None


def start_process(args: list[str], **kwargs: Any) -> subprocess.Popen[str]:
    """Start a process with the test run's environment (its DDS domain, localhost discovery)."""
    return subprocess.Popen(
        args,
        cwd=kwargs.pop("cwd", TESTS),
        env=kwargs.pop("env", dict(os.environ)),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        **kwargs,
    )


def stop_process(proc: subprocess.Popen[str], timeout_s: float = 10.0) -> str:
    """SIGTERM, then SIGKILL if needed; return everything it printed."""
    if proc.poll() is None:
        proc.terminate()
        try:
            return proc.communicate(timeout=timeout_s)[0]
        except subprocess.TimeoutExpired:
            proc.kill()
    return proc.communicate()[0]


def driving_args() -> list[str]:
    """``-p`` arguments for a controller that drives off within a second: the simulated car's
    own parameter file (its wheel gains are the original's params0.yaml ones). The defaults
    are what the original's params.yaml ran, 0.03/0.01/0.0025, which take about 100 s to bring
    a car to its speed."""
    from sats_sim.car_file import sim_car_file

    return ["-p", f"params_file:={sim_car_file()}"]
