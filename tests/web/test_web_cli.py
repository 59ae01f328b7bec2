"""The ``sats-station`` command line contract, on the real installed console script."""

from __future__ import annotations

import json
import os
import queue
import re
import signal
import socket
import subprocess
import threading
import urllib.request
from pathlib import Path
from typing import Any

import pytest

from helpers.ros import wait_for

URL_LINE = re.compile(r"^sats-station: http://(?P<host>[^/]+):(?P<port>\d+)/$")
TOKEN_LINE = re.compile(r"^token: (?P<token>\S+)$")


class Station:
    """A ``sats-station`` process; stdout is read line by line, stderr kept in a file."""

    def __init__(self, args: list[str], tmp: Path) -> None:
        self.stderr = (tmp / "station.stderr").open("w+")
        self.proc = subprocess.Popen(
            ["sats-station", *args],
            stdout=subprocess.PIPE,
            stderr=self.stderr,
            text=True,
            env=dict(os.environ),
        )
        self.lines: queue.Queue[str] = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put(line.rstrip("\n"))

    def line(self, timeout_s: float = 30.0) -> str:
        return self.lines.get(timeout=timeout_s)

    def stop(self, sig: int = signal.SIGTERM, timeout_s: float = 15.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            return self.proc.wait(timeout=timeout_s)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait()
            self.stderr.close()


def listeners(port: int) -> list[str]:
    """Local addresses (hex, as the kernel writes them) listening on ``port``, IPv4 and IPv6."""
    found = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for row in Path(table).read_text().splitlines()[1:]:
            fields = row.split()
            address, state = fields[1], fields[3]
            if state == "0A" and int(address.rsplit(":", 1)[1], 16) == port:  # 0A: LISTEN
                found.append(address.rsplit(":", 1)[0])
    return found


def get(url: str) -> tuple[int, str, Any]:
    with urllib.request.urlopen(url, timeout=10) as response:
        return response.status, response.headers.get("Content-Type", ""), response.read()


@pytest.mark.dds  # the station's master node is a real rclpy node
def test_prints_url_and_token_first_serves_the_page_and_binds_loopback(tmp_path: Path) -> None:
    station = Station(["--port", "0"], tmp_path)
    try:
        first, second = station.line(), station.line()
        url = URL_LINE.match(first)
        token = TOKEN_LINE.match(second)
        assert url, first
        assert token, second
        assert url["host"] == "127.0.0.1"
        port = int(url["port"])
        assert port != 0  # --port 0 prints the port it got
        assert len(token["token"]) >= 16  # a random token when none is given
        # Bound to 127.0.0.1 only: one IPv4 listener on 0100007F, none on any other address.
        assert listeners(port) == ["0100007F"]

        base = f"http://127.0.0.1:{port}"
        status, kind, body = get(base + "/")
        assert status == 200 and kind.startswith("text/html") and b'id="estop"' in body
        # The page's files are found from the colcon install (package data / symlink).
        for name, kind_prefix in (("app.js", "text/javascript"), ("style.css", "text/css")):
            status, kind, body = get(f"{base}/static/{name}")
            assert status == 200 and kind.startswith(kind_prefix) and len(body) > 1000
        form = json.loads(get(base + "/api/schema")[2])
        assert {f["name"] for f in form["parameters"]} >= {"kp", "kd", "h", "nom_dist"}
        assert "command_velocity" in {f["name"] for f in form["command_fields"]}
    finally:
        code = station.stop(signal.SIGTERM)
    assert code == 0  # SIGTERM is a clean stop


@pytest.mark.dds
def test_host_and_token_options_and_ctrl_c(tmp_path: Path) -> None:
    # 127.0.0.2 is loopback too (all of 127/8 is), so this proves --host without serving the LAN.
    token = "lab-token-0123456789-AbCdEfGhIjK"
    station = Station(["--host", "127.0.0.2", "--port", "0", "--token", token], tmp_path)
    try:
        url = URL_LINE.match(station.line())
        assert url and url["host"] == "127.0.0.2"
        assert station.line() == f"token: {token}"
        assert listeners(int(url["port"])) == ["0200007F"]
    finally:
        code = station.stop(signal.SIGINT)
    assert code == 0  # Ctrl-C is a clean stop


def test_a_plain_install_carries_the_page(tmp_path: Path) -> None:
    # Without --symlink-install the page must be copied with the modules (package_data). The
    # install colcon runs for an ament_python package, on a copy (no build/ or egg-info left in
    # the source tree), into a root of its own.
    import shutil
    import sys

    source = Path(__file__).resolve().parents[2] / "sats_web"
    copy = tmp_path / "sats_web"
    shutil.copytree(source, copy, ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    record = tmp_path / "installed.txt"
    subprocess.run(
        [sys.executable, "setup.py", "-q", "build", "--build-base", str(tmp_path / "build"),
         "install", "--root", str(tmp_path / "root"), "--prefix", "/usr",
         "--single-version-externally-managed", "--record", str(record)],
        cwd=copy, check=True, capture_output=True, timeout=300,
    )  # fmt: skip
    installed = record.read_text().splitlines()
    for name in ("index.html", "app.js", "style.css"):
        (path,) = [p for p in installed if p.endswith(f"/site-packages/sats_web/static/{name}")]
        assert (tmp_path / "root" / path.lstrip("/")).stat().st_size > 1000
    assert "/usr/bin/sats-station" in installed


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--port", "70000"], "--port"),
        (["--token", "short"], "--token"),
        (["--allow-origin", "evil"], "--allow-origin"),
    ],
)
def test_bad_input_exits_non_zero_with_a_reason(args: list[str], message: str) -> None:
    result = subprocess.run(["sats-station", *args], capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert result.stdout == ""
    assert message in result.stderr.strip().splitlines()[-1]


@pytest.mark.dds
def test_a_taken_port_fails_before_any_master_is_published(ros_context: Any) -> None:
    # A second station started by mistake must not disturb the running fleet: the master node
    # publishes master_on=false at start, which would e-stop every car.
    from helpers.ros import SpinningNode
    from sats_car_msgs.msg import MasterCommand
    from sats_car_ros.qos import COMMAND_READER_QOS

    side = SpinningNode(ros_context, "sats_test_listener")
    heard: list[Any] = []
    side.node.create_subscription(MasterCommand, "/master", heard.append, COMMAND_READER_QOS)
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        try:
            result = subprocess.run(
                ["sats-station", "--port", str(port)], capture_output=True, text=True, timeout=60
            )
            assert result.returncode == 1
            assert "cannot listen" in result.stderr.strip().splitlines()[-1]
            # Give a stray publisher every chance to be heard (discovery on a loaded machine).
            assert not wait_for(lambda: heard, 3.0)
        finally:
            side.close()
