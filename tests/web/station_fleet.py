"""The web tests' fleet: a real ``sats-station`` and four real controller processes.

Everything is real: ``sats-station`` (its master node and web server) and four
``sats-controller`` processes over DDS, each writing a virtual PWM folder; the test process
plays the sensor hubs (SensorData at 50 Hz) and reads the cars' parameters through their
parameter services. ``conftest.py`` starts one fleet per test module (each controller is ~2 s
and ~60 MB), so every test first puts the fleet into the state it needs.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import json
import math
import os
import re
import subprocess
import threading
import time
import urllib.request
from pathlib import Path
from typing import Any

from helpers.ros import SpinningNode, driving_args, start_process, stop_process, wait_for

CARS = ("bb1", "bb2", "bb3", "bb4")
NEUTRAL = (1_500_000, 1_500_000)
TOKEN = "test-token-4f9c2a7e1b-Q7xWm2Lp9Zr5"  # 128 bits at least (issue #18)
CHROMIUM = os.environ.get("SATS_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
ARTIFACTS = Path(__file__).resolve().parents[2] / "test-artifacts"
DRIVE = {"hl_active": True, "ll_active": True, "vel_mode": True, "command_velocity": 1.0}
# Behaviour deadlines, generous for a shared, loaded 2-core machine.
STOP_DEADLINE_S = 2.0
MOVE_DEADLINE_S = 10.0


def run_async(coro: Any) -> Any:
    """Run a coroutine on a fresh loop in another thread (Playwright's sync API owns ours)."""
    with concurrent.futures.ThreadPoolExecutor(1) as pool:
        return pool.submit(asyncio.run, coro).result(timeout=120)


RELAXED_TIMEOUTS = (
    "-p", "master_timeout:=2.0", "-p", "sensor_timeout:=1.0", "-p", "max_missed_ticks:=50",
)  # fmt: skip


class Fleet:
    """Four controllers, the station, and this process's side node (sensor feed, checks)."""

    def __init__(
        self, context: Any, tmp: Path, controller_args: tuple[str, ...] = RELAXED_TIMEOUTS
    ) -> None:
        from rclpy.qos import qos_profile_sensor_data
        from std_msgs.msg import String

        from sats_car_msgs.msg import CarCommand, CarStatus, SensorData
        from sats_car_ros.pwm import VirtualPwm
        from sats_car_ros.qos import AUDIT_QOS, COMMAND_READER_QOS, STATUS_QOS

        self.pwm = {c: VirtualPwm(tmp / c) for c in CARS}
        # The timeouts are relaxed from the car defaults (0.5 s master, 0.1 s sensor, 10 ticks):
        # these tests are about the station, and a loaded machine (Chromium beside four
        # controllers on two cores) must not latch a car for a late heartbeat or sensor frame.
        # One command key for the station and the cars, as a fleet set up by sats-launch has.
        self.key_file = tmp / "command.key"
        self.key_file.write_text("web-tests-command-key-0123456789abcdef\n")
        key = ["-p", f"command_key_file:={self.key_file}"]
        self.procs = [
            start_process(
                ["sats-controller", "--ros-args", "-r", f"__ns:=/{c}",
                 "-p", f"pwm_root:={tmp / c}", *driving_args(), *key, *controller_args]
            )
            for c in CARS
        ]  # fmt: skip
        self.station_log = tmp / "station.log"
        self._station_out = self.station_log.open("w")
        self.station = subprocess.Popen(
            [
                "sats-station",
                "--port",
                "0",
                "--token",
                TOKEN,
                "--command-key-file",
                str(self.key_file),
            ],
            stdout=self._station_out,
            stderr=subprocess.STDOUT,
            env=dict(os.environ),
        )
        first = wait_for(self._first_line, 60.0, period_s=0.05)
        assert first, f"sats-station printed no URL: {self.station_log.read_text()}"
        self.url = first
        self.port = int(first.rsplit(":", 1)[1].strip("/"))
        self.origin = f"http://127.0.0.1:{self.port}"

        self.side = SpinningNode(context, "sats_test_web_side")
        node = self.side.node
        self.sensor = {
            c: node.create_publisher(SensorData, f"/{c}/sensor_data", qos_profile_sensor_data)
            for c in CARS
        }
        self.commands: dict[str, Any] = {}
        for car in CARS:
            node.create_subscription(
                CarCommand, f"/{car}/car_command", self._command_cb(car), COMMAND_READER_QOS
            )
        # Each car's own status, read directly: whether it hears /master and gets sensor data.
        self.car_status: dict[str, Any] = {}
        for car in CARS:
            node.create_subscription(CarStatus, f"/{car}/status", self._status_cb(car), STATUS_QOS)
        self.audit: list[dict[str, Any]] = []
        node.create_subscription(
            String, "/station/audit", lambda m: self.audit.append(json.loads(m.data)), AUDIT_QOS
        )
        self._stop = threading.Event()
        self._feeder = threading.Thread(target=self._feed, daemon=True)
        self._feeder.start()

    def _first_line(self) -> str | None:
        text = self.station_log.read_text()
        match = re.search(r"^sats-station: (http://\S+)$", text, re.MULTILINE)
        return match.group(1) if match else None

    def _status_cb(self, car: str) -> Any:
        def on_status(msg: Any) -> None:
            self.car_status[car] = msg

        return on_status

    def ready_to_arm(self) -> bool:
        """Every car hears /master and gets sensor data now. Arming before that can miss a car:
        a reader matched after the arm's off -> on gets only the latched on, which is not an arm."""
        got = [self.car_status.get(c) for c in CARS]
        return all(s is not None and s.master_age < 0.3 and s.sensor_age < 0.2 for s in got)

    def _command_cb(self, car: str) -> Any:
        def on_command(msg: Any) -> None:
            self.commands[car] = msg

        return on_command

    def _feed(self) -> None:
        """The sensor hubs: wheel speeds and front lidar that vary, so the plots have curves."""
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

        from sats_car_msgs.msg import SensorData
        from sats_car_ros.qos import OUTPUT_QOS

        diag_pub = self.side.node.create_publisher(DiagnosticArray, "/diagnostics", OUTPUT_QOS)
        frames = 0
        while not self._stop.wait(0.02):
            t = time.monotonic()
            frames += 1
            for i, pub in enumerate(self.sensor.values()):
                msg = SensorData()
                # Below the 1 m/s command: a driving car's PWM stays clearly forward.
                speed = 0.4 + 0.2 * math.sin(0.8 * t + i)
                msg.left.velocity = msg.right.velocity = speed
                msg.front.distance = 2.0 + 0.6 * math.sin(0.4 * t + i)
                pub.publish(msg)
            if frames % 50 == 0:
                # Sensor-hub counters for bb1, named "car/component" as the master node
                # attributes diagnostics to cars.
                status = DiagnosticStatus(
                    name="bb1/sensor_hub",
                    hardware_id="bb1",
                    message=f"{50.0:.1f} frames/s",
                    values=[
                        KeyValue(key="frames_ok", value=str(frames)),
                        KeyValue(key="frames_bad", value="3"),
                    ],
                )
                diag_pub.publish(DiagnosticArray(status=[status]))

    # Reading the cars ----------------------------------------------------------------------

    def moving(self, car: str) -> bool:
        left, right = self.pwm[car].read_duty_ns()
        return left > 1_510_000 and right < 1_490_000

    def all_moving(self) -> bool:
        return all(self.moving(c) for c in CARS)

    def all_neutral(self) -> bool:
        return all(p.read_duty_ns() == NEUTRAL for p in self.pwm.values())

    def params(self, car: str, names: list[str]) -> list[float]:
        from sats_car_ros.car_client import CarClient

        client = CarClient(self.side.node, car, watch=False)
        try:
            read = client.get_parameters(names, 10.0)
        finally:
            client.close()
        assert read.ok, f"{car}: {read.reason}"
        return [float(read.values[n]) for n in names]

    def status(self) -> dict[str, Any]:
        with urllib.request.urlopen(self.url + "api/status", timeout=10) as response:
            return json.loads(response.read())

    def http_estop(self) -> None:
        request = urllib.request.Request(self.url + "api/estop", method="POST", data=b"")
        with urllib.request.urlopen(request, timeout=10) as response:
            assert response.status == 200

    # Talking to the station's WebSocket like a script would ---------------------------------

    def ws(self, messages: list[dict[str, Any]], origin: str | None = "own") -> list[Any]:
        """Send ``messages`` over one connection; return the hello and then each reply.

        A push's reply is followed by its push_result, which is returned in its place.
        """
        headers = {"Origin": self.origin if origin == "own" else origin} if origin else {}
        return run_async(self._ws(messages, headers))

    async def _ws(self, messages: list[dict[str, Any]], headers: dict[str, str]) -> list[Any]:
        import aiohttp

        out: list[Any] = []
        async with (
            aiohttp.ClientSession() as session,
            session.ws_connect(f"ws://127.0.0.1:{self.port}/ws", headers=headers) as ws,
        ):

            async def next_of(kinds: set[str]) -> dict[str, Any]:
                while True:
                    msg = json.loads((await ws.receive(timeout=60)).data)
                    if msg["type"] in kinds:
                        return msg

            out.append(await next_of({"hello"}))
            for i, message in enumerate(messages):
                await ws.send_json({"id": i, **message})
                reply = await next_of({"reply"})
                if message.get("op") == "push" and reply["ok"]:
                    reply = await next_of({"push_result"})
                out.append(reply)
        return out

    def drive_and_arm(self) -> None:
        """Every car gets a drive command and is armed (the way a script would, over /ws)."""
        push = {"op": "push", "token": TOKEN, "config": DRIVE, "cars": "all"}
        _, pushed = self.ws([push])
        # A flood before (test_web_estop's) may have left the station refusing every token for
        # a while (its wrong ones: the station-wide back-off, up to 60 s): wait it out, as an
        # operator would, then push.
        deadline = time.monotonic() + 70.0
        while "too many wrong tokens" in str(pushed.get("error", "")):
            assert time.monotonic() < deadline, pushed
            time.sleep(1.0)
            _, pushed = self.ws([push])
        assert "results" in pushed, pushed  # a refused push: its reason
        assert {c: r["result"] for c, r in pushed["results"].items()} == dict.fromkeys(
            CARS, "applied"
        ), pushed
        _, challenge = self.ws([{"op": "arm_request", "token": TOKEN}])
        _, armed = self.ws(
            [{"op": "arm_confirm", "token": TOKEN, "challenge": challenge["challenge"]}]
        )
        assert armed["ok"], armed
        assert wait_for(self.all_moving, MOVE_DEADLINE_S), self.pwm_state()

    def pwm_state(self) -> dict[str, Any]:
        """Each car's PWM and, for a failure message, why it says it is stopped."""
        out: dict[str, Any] = {}
        for c, p in self.pwm.items():
            st = self.car_status.get(c)
            why = (st.stop_reason, st.stop_detail, st.alarms) if st is not None else None
            out[c] = (p.read_duty_ns(), why)
        return out

    def close(self) -> None:
        self._stop.set()
        self._feeder.join(timeout=2)
        if self.station.poll() is None:
            self.station.terminate()
            try:
                self.station.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self.station.kill()
                self.station.wait()
        self._station_out.close()
        for proc in self.procs:
            stop_process(proc)
        self.side.close()


def open_station(page: Any, fleet: Fleet, token: str | None) -> None:
    page.goto(fleet.url)
    page.wait_for_selector(f"#cars tbody tr[data-car='{CARS[-1]}']")
    page.wait_for_selector("#f-kp")  # the form was generated from /api/schema
    if token is not None:
        page.fill("#token", token)
        page.keyboard.press("Tab")  # commits the field ("change"): the page checks the token


def rows_say(page: Any, text: str) -> bool:
    cells = page.locator("#cars tbody td.c-state").all_inner_texts()
    return len(cells) == len(CARS) and all(c == text for c in cells)
