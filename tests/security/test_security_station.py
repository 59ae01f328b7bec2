"""The station's smaller findings (issue #18, probe 5), on a real ``sats-station``:

* wrong tokens were limited per connection only (reconnecting reset it, ~295 guesses/s):
  now station-wide, with a back-off that doubles, before any token is compared;
* operator tokens could be 8 characters: now at least 128 bits;
* a frame 5000 levels deep or with a 400-digit number dropped the connection
  (RecursionError/OverflowError): now a clear refusal, and the connection serves on;
* pushes to unknown car names left publishers behind forever: now refused before any is made;
* ``--host 0.0.0.0`` trusted any IP-literal Origin: now only the machine's own addresses
  (``tests/web/test_web_rules.py``);
* plain HTTP only: ``--tls`` (a self-signed certificate made on first start, its fingerprint
  printed), on by default beyond loopback; the e-stop works over it.
"""

from __future__ import annotations

import asyncio
import hashlib
import json
import re
import ssl
import subprocess
import time
import urllib.request
from pathlib import Path
from typing import Any

import pytest
from sec_testkit import TOKEN, Station

from helpers.ros import wait_for
from sats_web import security

pytestmark = pytest.mark.dds


async def _ws_session(url: str, frames: list[Any], origin: str, ssl_ctx: Any = None) -> list[Any]:
    """Send each frame (a str as it is, else as JSON) and collect the reply to each."""
    import aiohttp

    replies: list[Any] = []
    async with (
        aiohttp.ClientSession() as session,
        session.ws_connect(url, headers={"Origin": origin}, ssl=ssl_ctx) as ws,
    ):
        hello = await ws.receive_json(timeout=10)
        assert hello["type"] == "hello" and hello["trusted"], hello
        for frame in frames:
            await ws.send_str(frame if isinstance(frame, str) else json.dumps(frame))
            while True:
                msg = await ws.receive(timeout=10)
                if msg.type != aiohttp.WSMsgType.TEXT:
                    replies.append(("closed", msg.type))
                    return replies
                data = json.loads(msg.data)
                if data.get("type") == "reply":
                    replies.append(data)
                    break
    return replies


def _ws(station: Station, frames: list[Any], ssl_ctx: Any = None) -> list[Any]:
    scheme = "wss" if station.url.startswith("https") else "ws"
    url = f"{scheme}://127.0.0.1:{station.port}/ws"
    origin = station.url.rstrip("/").replace("localhost", "127.0.0.1")
    return asyncio.run(_ws_session(url, frames, origin, ssl_ctx))


def test_weak_operator_tokens_are_refused(tmp_path: Path) -> None:
    for weak in ("short-12", "lab-token-1234", "0123456789abcdef"):
        result = subprocess.run(["sats-station", "--insecure", "--port", "0", "--token", weak],
                                capture_output=True, text=True, timeout=60)  # fmt: skip
        assert result.returncode == 2 and "--token: too weak" in result.stderr, result.stderr
    assert security.token_bits(security.new_token()) >= 128
    assert security.token_bits("0123456789abcdef0123456789abcdef") >= 128  # 32 hex digits


def test_deep_and_huge_frames_get_a_clear_refusal_and_the_connection_serves_on(
    tmp_path: Path,
) -> None:
    station = Station(["--insecure"], tmp_path)
    push = f'{{"op": "push", "token": "{TOKEN}", "cars": "all", "config": '
    deep = push + "[" * 5000 + "1" + "]" * 5000 + "}"
    medium = {"op": "push", "token": TOKEN, "cars": "all", "config": {"kp": 1}}
    inner: Any = 1
    for _ in range(40):  # 40 levels: within what Python parses, beyond what a frame may hold
        inner = [inner]
    medium["config"] = {"kp": inner}
    huge = push + '{"kp": ' + "9" * 400 + "}}"
    inf = push + '{"kp": 1e400}}'
    try:
        replies = _ws(station, [deep, medium, huge, inf, {"op": "auth", "token": TOKEN}])
        assert all(isinstance(r, dict) for r in replies), replies  # never closed
        errors = [r.get("error", "") for r in replies[:4]]
        assert all(e.startswith("expected a JSON object") or "refused" in e for e in errors)
        assert replies[-1]["ok"] is True, replies[-1]
        assert "Traceback" not in station.text() and "OverflowError" not in station.text()
    finally:
        station.stop()
    # What the refusals say (read_frame, the rule itself).
    assert "deeper than 32 levels" in security.read_frame(deep).problem
    assert "400 digits" in security.read_frame(huge).problem
    assert security.read_frame('{"op": "estop", "x": ' + "9" * 400 + "}").estop  # still stops


def test_wrong_tokens_are_limited_station_wide_with_a_growing_back_off(tmp_path: Path) -> None:
    station = Station(["--insecure"], tmp_path)
    wrong = {"op": "auth", "token": "wrong-token-wrong-token-wrong"}
    right = {"op": "auth", "token": TOKEN}
    try:
        first = _ws(station, [wrong] * 5)
        assert all(r["error"] == "refused: token wrong" for r in first), first
        # A new connection does not start over: the next guess is refused without a compare,
        # and so is the right token, until the back-off ends.
        second = _ws(station, [wrong, right])
        assert all("too many wrong tokens" in r["error"] for r in second), second
        time.sleep(2.2)  # 1 s after the 5th, 2 s after the 6th guess
        third = _ws(station, [right])
        assert third[0]["ok"] is True, third
        estop = _ws(station, [{"op": "estop"}])  # the e-stop never waits for a back-off
        assert estop[0]["ok"] is True
    finally:
        station.stop()


def test_a_push_to_unknown_cars_leaves_no_publisher_behind(ros_context: Any) -> None:
    from sats_car_ros.master_node import MasterNode

    master = MasterNode(context=ros_context)
    try:
        result = master.push({"vel_mode": True}, ["ghost1", "ghost2"], "test").result(timeout=30)
        assert {r["result"] for r in result.values()} == {"unreachable"}, result
        assert all("not a car of this fleet" in r["reason"] for r in result.values())
        topics = {name for name, _ in master.get_topic_names_and_types()}
        assert not any(t.startswith("/ghost") for t in topics), topics
        assert master._car_clients == {}
    finally:
        master.destroy_node()


def _https_get(url: str, cafile: Path) -> tuple[int, bytes]:
    ctx = ssl.create_default_context(cafile=str(cafile))
    with urllib.request.urlopen(url, timeout=10, context=ctx) as response:
        return response.status, response.read()


def test_tls_with_a_certificate_made_on_first_start_and_its_fingerprint(tmp_path: Path) -> None:
    import os

    station = Station(["--insecure", "--tls"], tmp_path)
    cert = Path(os.environ["XDG_CONFIG_HOME"]) / "sats" / "tls" / "cert.pem"
    try:
        assert station.url.startswith("https://127.0.0.1:"), station.url
        assert wait_for(lambda: "TLS certificate: " in station.text(), 10.0), station.text()
        line = re.search(r"^TLS certificate: (\S+) \(made now, self-signed; SHA-256 ([0-9A-F:]+)",
                         station.text(), re.MULTILINE)  # fmt: skip
        assert line and Path(line.group(1)) == cert, station.text()
        der = ssl.PEM_cert_to_DER_cert(cert.read_text())
        assert line.group(2).replace(":", "") == hashlib.sha256(der).hexdigest().upper()
        assert (cert.parent / "key.pem").stat().st_mode & 0o077 == 0
        status, body = _https_get(station.url + "api/status", cert)
        assert status == 200 and "master_on" in json.loads(body)
        request = urllib.request.Request(station.url + "api/estop", method="POST", data=b"")
        ctx = ssl.create_default_context(cafile=str(cert))
        with urllib.request.urlopen(request, timeout=10, context=ctx) as response:
            assert json.loads(response.read())["ok"] is True
        with pytest.raises((ConnectionError, OSError)):  # plain HTTP on the TLS port: no page
            urllib.request.urlopen(f"http://127.0.0.1:{station.port}/api/status", timeout=5)
        replies = _ws(station, [{"op": "auth", "token": TOKEN}], ssl.create_default_context(
            cafile=str(cert)))  # fmt: skip
        assert replies[0]["ok"] is True
    finally:
        station.stop()
    again = Station(["--insecure", "--tls"], tmp_path)  # the second start keeps the certificate
    try:
        assert wait_for(lambda: "TLS certificate: " in again.text(), 10.0), again.text()
        assert "made now" not in again.text()
    finally:
        again.stop()


def test_tls_is_on_by_default_beyond_loopback(tmp_path: Path) -> None:
    station = Station(["--insecure", "--host", "0.0.0.0"], tmp_path)
    try:
        assert station.url.startswith("https://"), station.url
        assert wait_for(lambda: "TLS certificate: " in station.text(), 10.0), station.text()
    finally:
        station.stop()
    plain = Station(["--insecure", "--host", "0.0.0.0", "--no-tls"], tmp_path)
    try:
        assert plain.url.startswith("http://")
        assert wait_for(lambda: "crosses the network in clear" in plain.text(), 10.0), plain.text()
    finally:
        plain.stop()
