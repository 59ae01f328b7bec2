"""A station for the launch tests: the real ``MasterNode``, spun in a thread, driven by calls.

Used in the test process (``TestStation``) and, for the multi-host test, as a process in the
station's network namespace: ``python launch_station.py`` reads one command per line on stdin
and answers one JSON line each:

    wait CAR[,CAR]   -> {"ok": bool}         every car reports a status and hears /master
    arm CAR[,CAR]    -> {"ok": bool, ...}    push PWM_mode 0.3/0.3 to them, then arm all
    estop            -> {"ok": true}
    status           -> {"bb1": {...status fields, heard_age_s...}, ...}
    quit
"""

from __future__ import annotations

import contextlib
import json
import sys
import threading
import time
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor

from sats_car_ros.master_node import MasterNode

DRIVE = {"pwm_mode": True, "pwm_l": 0.3, "pwm_r": 0.3}
"""Straight PWM (no control law in the way): an armed car's PWM leaves neutral at once."""


class TestStation:
    __test__ = False  # not a pytest class

    def __init__(self, context: Context) -> None:
        self.master = MasterNode(context=context)
        self._executor = MultiThreadedExecutor(num_threads=2, context=context)
        self._executor.add_node(self.master)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        with contextlib.suppress(ExternalShutdownException):
            self._executor.spin()

    def statuses(self) -> dict[str, dict[str, Any]]:
        """Each car's latest status fields, and ``heard_age_s``: how long ago it came."""
        out = self.master.car_statuses()
        for car in self.master.snapshot()["cars"]:
            if car["name"] in out:
                heard = car["last_heard_s"]
                out[car["name"]]["heard_age_s"] = 99.0 if heard is None else heard
        return out

    def wait_for_cars(self, cars: list[str], timeout_s: float) -> bool:
        """Every car reports a status, has heard /master and its sensor hub lately (it can be
        armed: a controller armed before its hub's first frame reaches it stops at once,
        latched, "no sensor_data for inf s"; seen with three node processes on a loaded
        machine, where the controller discovers the hub seconds after the station)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            st = self.statuses()
            if all(
                c in st
                and 0 <= st[c].get("master_age", 99.0) < 0.5
                and 0 <= st[c].get("sensor_age", 99.0) < 0.5
                for c in cars
            ):
                return True
            time.sleep(0.1)
        return False

    def arm(self, cars: list[str]) -> dict[str, Any]:
        results = self.master.push(DRIVE, cars, "test").result(timeout=30)
        if any(r["result"] != "applied" for r in results.values()):
            return {"ok": False, "results": results}
        ok = self.master.confirm_arm(self.master.request_arm("test"), "test")
        return {"ok": ok, "results": results}

    def estop(self) -> None:
        self.master.estop("test")

    def close(self) -> None:
        self._executor.shutdown(timeout_sec=2.0)
        self.master.destroy_node()
        self._thread.join(timeout=2.0)


def main() -> int:
    context = Context()
    rclpy.init(context=context)
    station = TestStation(context)
    print(json.dumps({"ready": True}), flush=True)
    try:
        for line in sys.stdin:
            words = line.split()
            if not words:
                continue
            cars = words[1].split(",") if len(words) > 1 else []
            if words[0] == "wait":
                reply: Any = {"ok": station.wait_for_cars(cars, 60.0)}
            elif words[0] == "arm":
                reply = station.arm(cars)
            elif words[0] == "estop":
                station.estop()
                reply = {"ok": True}
            elif words[0] == "status":
                reply = station.statuses()
            elif words[0] == "quit":
                break
            else:
                reply = {"ok": False, "error": f"unknown command {words[0]}"}
            print(json.dumps(reply, default=str), flush=True)
    finally:
        station.close()
        context.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
