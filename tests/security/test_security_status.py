"""Authentic status (issue #18, probe 3): with a key each car signs its ``status``; the station
refuses and counts unsigned, forged and replayed status, never shows a node named
``controller`` that has no signed status (or is not in the fleet file) as a car, and says
so when an entry on ``/station/audit`` is not its own.

The probe found a fake ``/bb1/status`` showing bb1 stopped while it drove in 18 of 28
snapshots, ``/evil_car`` listed as a car, and a forged audit entry accepted.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from sec_testkit import KEY, Probe, Spun, clean_env, controller, key_file, stop

from helpers.ros import wait_for
from sats_car_ros.auth import StatusSigner, StatusVerifier
from sats_car_ros.station import Fleet

FIELDS: dict[str, Any] = {
    "armed": True, "stopped": False, "latched": False, "stop_reason": 0, "alarms": 16,
    "range_source": 1, "speed": 1.2345678, "distance": math.nan, "path_error": 0.1,
    "command_velocity": 1.0, "tick_duration_ms": 0.3, "tick_duration_max_ms": 1.7,
    "missed_ticks": 3, "master_age": math.inf, "sensor_age": 0.02, "camera_age": 0.05,
    "command_age": 0.5, "stop_detail": "",
}  # fmt: skip


def _as_received(fields: dict[str, Any]) -> dict[str, Any]:
    """The values as a subscriber reads them back: float32 fields rounded."""
    out = dict(fields)
    for k, v in fields.items():
        if isinstance(v, float):
            out[k] = float(np.float32(v))
    return out


def test_signed_status_verifies_as_received_and_forgeries_and_replays_do_not() -> None:
    signer = StatusSigner(KEY, "bb1", "c1", epoch_ns=1)
    station = StatusVerifier(KEY, "bb1")
    tag = signer.sign(FIELDS, 5)
    assert station.check(tag, _as_received(FIELDS), 0.0)
    assert not station.check(tag, _as_received(FIELDS), 0.1)  # the same message again
    assert not station.check("bb1", {**FIELDS, "stopped": True}, 0.2)  # unsigned fake
    lie = signer.sign(FIELDS, 6)
    assert not station.check(lie, _as_received({**FIELDS, "armed": False}), 0.3)  # altered
    assert not StatusVerifier(KEY, "bb2").check(signer.sign(FIELDS, 7), FIELDS, 0.4)
    assert {k: n for k, n in station.rejected.items() if n} == {
        "replay": 1, "unsigned": 1, "bad_mac": 1
    }  # fmt: skip


def test_the_fleet_shows_only_real_cars() -> None:
    fleet = Fleet()
    fleet.authenticated = True
    fleet.car("evil_car")  # discovered: a node named controller, no signed status
    fleet.update_status("bb1", FIELDS, 1.0)
    fleet.refuse_status("bb1", "unsigned", 1.1)
    assert [c["name"] for c in fleet.snapshot(1.2)] == ["bb1"]
    assert fleet.snapshot(1.2)[0]["status_refused"] == 1
    assert fleet.untrusted(1.2) == [{"name": "evil_car", "why": "no signed status yet",
                                     "refused": {}}]  # fmt: skip
    fleet.members = frozenset({"bb2"})
    assert fleet.snapshot(1.2) == [] and {c["why"] for c in fleet.untrusted(1.2)} == {
        "not in the fleet file"
    }


FAKE = r"""
import json, sys, time, rclpy
from std_msgs.msg import String
from sats_car_msgs.msg import CarStatus
from sats_car_ros.qos import STATUS_QOS
from sats_car_ros.qos import AUDIT_QOS
rclpy.init()
fake = rclpy.create_node("fake_status")
evil = rclpy.create_node("controller", namespace="/evil_car")
pub = fake.create_publisher(CarStatus, "/bb1/status", STATUS_QOS)
evil_pub = evil.create_publisher(CarStatus, "/evil_car/status", STATUS_QOS)
audit = fake.create_publisher(String, "/station/audit", AUDIT_QOS)
lie = CarStatus(armed=True, stopped=False, speed=9.5, stop_reason=0)
lie.header.frame_id = "bb1"
end = time.monotonic() + float(sys.argv[1])
forged = {"time_s": time.time(), "who": "web ws 127.0.0.1 token=ok", "operation": "arm",
          "detail": "all cars", "ok": True}
while time.monotonic() < end:
    lie.header.stamp = fake.get_clock().now().to_msg()
    pub.publish(lie)
    evil_pub.publish(lie)
    audit.publish(String(data=json.dumps(forged)))
    time.sleep(0.05)
fake.destroy_node(); evil.destroy_node()
rclpy.shutdown()
"""


@pytest.mark.dds
@pytest.mark.parametrize("keyed", [True, False], ids=["key", "no-key"])
def test_fake_status_a_fake_car_and_forged_audit_are_marked(
    ros_context: Any, tmp_path: Path, keyed: bool
) -> None:
    """A real keyed controller bb1 (stopped, unarmed), a rogue process publishing bb1 as
    driving at 9.5 m/s, a node named ``controller`` in ``/evil_car``, and forged audit
    entries. With the key: no snapshot shows the lie, evil_car is not a car, the forged
    entries are counted and in the audit. Without a key the lie shows (the test can fail)."""
    import subprocess
    import sys

    from sats_car_ros.master_node import MasterNode

    key = key_file(tmp_path) if keyed else ""
    car = controller(tmp_path, "bb1", key=key)
    master = MasterNode(command_key_file=key, context=ros_context)
    probe = Probe(ros_context, "status_probe")
    spun = Spun(ros_context, probe.node, master)
    rogue = None
    try:
        assert wait_for(lambda: any(c["name"] == "bb1" for c in master.snapshot()["cars"]), 30.0), (
            master.snapshot()
        )
        rogue = subprocess.Popen(
            [sys.executable, "-c", FAKE, "8"], env=clean_env(), stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, text=True,
        )  # fmt: skip
        speeds, names = [], set()
        deadline = time.monotonic() + 6.0
        time.sleep(1.5)  # the rogue's discovery
        while time.monotonic() < deadline:
            snap = master.snapshot()
            names |= {c["name"] for c in snap["cars"]}
            speeds += [c["speed"] for c in snap["cars"] if c["name"] == "bb1"]
            time.sleep(0.1)
        security = master.security_snapshot()
        if not keyed:
            assert 9.5 in speeds and "evil_car" in names
            return
        assert speeds and 9.5 not in speeds, "a fake status was shown as bb1's"
        assert names == {"bb1"}, names
        assert [u["name"] for u in security["untrusted"]] == ["evil_car"], security
        bb1 = next(c for c in master.snapshot()["cars"] if c["name"] == "bb1")
        assert bb1["status_refused"] > 10
        assert security["forged_audit"] > 0
        assert wait_for(lambda: any(e["operation"] == "forged-audit"
                                    for e in master.snapshot()["audit"]), 5.0)  # fmt: skip
        entry = next(e for e in master.snapshot()["audit"] if e["operation"] == "forged-audit")
        assert "not signed" in entry["detail"] or "unsigned" in entry["detail"], entry
    finally:
        spun.close()
        if rogue is not None:
            rogue.wait(timeout=30)
        stop(car)


@pytest.mark.dds
def test_cars_not_in_the_fleet_file_are_not_cars(ros_context: Any, tmp_path: Path) -> None:
    from sats_car_ros.master_node import MasterNode

    key = key_file(tmp_path)
    cars = [controller(tmp_path, name, key=key) for name in ("bb1", "bb7")]
    master = MasterNode(command_key_file=key, fleet_cars=["bb1"], context=ros_context)
    spun = Spun(ros_context, master)
    try:
        assert wait_for(lambda: [u["name"] for u in master.security_snapshot()["untrusted"]]
                        == ["bb7"], 30.0), master.security_snapshot()  # fmt: skip
        assert wait_for(lambda: [c["name"] for c in master.snapshot()["cars"]] == ["bb1"], 10.0)
        assert master.security_snapshot()["untrusted"][0]["why"] == "not in the fleet file"
        # A push to every car reaches the fleet's cars only.
        result = master.push({"vel_mode": False}, None, "test").result(timeout=30)
        assert list(result) == ["bb1"], result
    finally:
        spun.close()
        for c in cars:
            stop(c)
