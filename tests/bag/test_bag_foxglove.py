"""``sats-bag foxglove``: live topics over the Foxglove WebSocket protocol, read-only.

The test is a Foxglove client (aiohttp WebSocket, subprotocol foxglove.sdk.v1, the SDK's): it checks
that the bridge advertises every car topic with the bag's ros2msg schema, forwards the CDR bytes
unchanged, adds a LocationFix channel for GPS topics (the Map panel), offers no client
capability, and never publishes anything on the ROS side. Also checks the layout file.
"""

from __future__ import annotations

import asyncio
import json
import re
import socket
import struct
import threading
from pathlib import Path
from typing import Any

import pytest

from helpers.ros import SpinningNode, start_process, stop_process, wait_for

pytestmark = pytest.mark.dds

LAYOUT = Path(__file__).resolve().parents[2] / "sats_bag" / "foxglove" / "platoon_layout.json"

TOKEN = "viewer-token-0123456789abcdefXYZ"  # the bridge refuses viewers without it


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


async def subscribe(ws: Any, sid: int, channel_id: int) -> None:
    sub = {"op": "subscribe", "subscriptions": [{"id": sid, "channelId": channel_id}]}
    await ws.send_str(json.dumps(sub))


async def client(port: int, want: set[str], deadline_s: float = 60.0) -> dict[str, Any]:
    import aiohttp

    out: dict[str, Any] = {"channels": {}, "frames": {}}
    url = f"ws://127.0.0.1:{port}/?token={TOKEN}"
    async with aiohttp.ClientSession() as session:
        for _ in range(200):  # the server may still be starting
            try:
                ws = await session.ws_connect(url, protocols=["foxglove.sdk.v1"])
                break
            except aiohttp.ClientError:
                await asyncio.sleep(0.1)
        else:
            raise AssertionError("no Foxglove server")
        async with ws:
            assert ws.protocol == "foxglove.sdk.v1"
            # A client that tries to publish: must be refused (no clientPublish capability).
            await ws.send_str(json.dumps({"op": "advertise", "channels": [
                {"id": 1, "topic": "/bb1/car_command", "encoding": "cdr",
                 "schemaName": "sats_car_msgs/msg/CarCommand"}]}))  # fmt: skip
            subscribed: dict[int, str] = {}
            loop = asyncio.get_running_loop()
            end = loop.time() + deadline_s
            while loop.time() < end:
                if want <= set(out["frames"]):
                    break
                try:
                    msg = await ws.receive(timeout=max(0.1, end - loop.time()))
                except TimeoutError:
                    break
                if msg.type == aiohttp.WSMsgType.TEXT:
                    data = json.loads(msg.data)
                    if data["op"] == "serverInfo":
                        out["serverInfo"] = data
                    elif data["op"] == "advertise":
                        for ch in data["channels"]:
                            out["channels"][ch["topic"]] = ch
                            if ch["topic"] in want and ch["topic"] not in subscribed.values():
                                sid = len(subscribed) + 1
                                subscribed[sid] = ch["topic"]
                                await subscribe(ws, sid, ch["id"])
                    elif data["op"] == "status":
                        out.setdefault("status", []).append(data)
                        # foxglove-sdk 0.30 can advertise a channel a moment before it takes
                        # subscriptions to it ("Unknown channel ID: N"): subscribe again.
                        m = re.search(
                            r"unknown channel(?: id)?: (\d+)", data.get("message", ""), re.I
                        )
                        if m:
                            await asyncio.sleep(0.2)
                            cid = int(m.group(1))
                            sid = next(i for i, t in subscribed.items()
                                       if out["channels"][t]["id"] == cid)  # fmt: skip
                            await subscribe(ws, sid, cid)
                elif msg.type == aiohttp.WSMsgType.BINARY:
                    raw = msg.data
                    if raw[0] == 0x01:
                        sid, _t = struct.unpack_from("<IQ", raw, 1)
                        out["frames"].setdefault(subscribed[sid], raw[13:])
                else:
                    break
    return out


def test_bridge_serves_car_topics_read_only(ros_context: Any) -> None:
    from rclpy.qos import qos_profile_sensor_data
    from rclpy.serialization import serialize_message

    from sats_bag.schema import build_definition
    from sats_car_msgs.msg import CarStatus, GpsData
    from sats_car_ros.qos import STATUS_QOS

    port = free_port()
    proc = start_process(["sats-bag", "foxglove", "--port", str(port), "--token", TOKEN])
    side = SpinningNode(ros_context, "sats_test_foxglove_source")
    stop = threading.Event()
    status_msg = CarStatus(stop_detail="seen in foxglove", speed=1.25)
    truth_msg = GpsData()
    truth_msg.gps.x, truth_msg.gps.y = 41.7594, -111.8172
    try:
        status = side.node.create_publisher(CarStatus, "/bb1/status", STATUS_QOS)
        truth = side.node.create_publisher(GpsData, "/bb1/sim/truth", qos_profile_sensor_data)

        def feed() -> None:
            while not stop.wait(0.05):
                status.publish(status_msg)
                truth.publish(truth_msg)

        thread = threading.Thread(target=feed, daemon=True)
        thread.start()
        want = {"/bb1/status", "/bb1/sim/truth", "/bb1/sim/truth/fix"}
        got = asyncio.run(client(port, want))
        # The bridge subscribes, and publishes nothing on the ROS side.
        assert wait_for(lambda: "sats_foxglove_bridge" in side.node.get_node_names(), 10.0)
        published = side.node.get_publisher_names_and_types_by_node("sats_foxglove_bridge", "/")
        assert {name for name, _ in published} <= {"/rosout", "/parameter_events"}
        assert "/bb1/car_command" not in dict(side.node.get_topic_names_and_types())
    finally:
        stop.set()
        output = stop_process(proc)
        side.close()

    assert want <= set(got["frames"]), (got["channels"], got.get("status"), output)
    caps = got["serverInfo"]["capabilities"]
    assert not {"clientPublish", "parameters", "parametersSubscribe", "services"} & set(caps)
    ch = got["channels"]["/bb1/status"]
    assert ch["encoding"] == "cdr" and ch["schemaName"] == "sats_car_msgs/msg/CarStatus"
    assert ch["schemaEncoding"] == "ros2msg"
    assert ch["schema"] == build_definition("sats_car_msgs/msg/CarStatus").text
    assert got["frames"]["/bb1/status"] == serialize_message(status_msg)
    assert got["frames"]["/bb1/sim/truth"] == serialize_message(truth_msg)
    fix = got["channels"]["/bb1/sim/truth/fix"]
    assert fix["schemaName"] == "foxglove.LocationFix"
    assert len(got["frames"]["/bb1/sim/truth/fix"]) > 16  # a LocationFix was sent


def test_layout_file_references_panels_and_car_topics() -> None:
    from sats_bag.topics import GLOBAL_TOPICS, car_topic

    layout = json.loads(LAYOUT.read_text())

    def leaves(node: Any) -> list[str]:
        if isinstance(node, str):
            return [node]
        return leaves(node["first"]) + leaves(node["second"])

    panels = leaves(layout["layout"])
    assert sorted(panels) == sorted(layout["configById"])  # every panel placed, none missing
    assert any(p.startswith("Map!") for p in panels) and any(p.startswith("Plot!") for p in panels)
    paths = [p["value"] for cfg in layout["configById"].values() for p in cfg.get("paths", [])] + [
        cfg["topicPath"] for cfg in layout["configById"].values() if "topicPath" in cfg
    ]
    assert paths
    for path in paths:
        # "/bb2/sensor_data.front.distance": the topic part must be one the bridge serves.
        topic = path.split(".", 1)[0]
        assert car_topic(topic) is not None or topic in GLOBAL_TOPICS, path
