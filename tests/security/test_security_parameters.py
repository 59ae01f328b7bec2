"""Parameters only from the station (issue #18, probe 1): with the command key on a car, its
parameter services refuse every change that is not the station's signed push; file
parameters name only files in the configured folders and no refusal echoes a file's
contents; the station's own parameters (use_sim_time) cannot be set from outside.

The probe found the controller taking ``pwm_sat`` 1.0, ``kp``/``kd`` -10, ``master_timeout``
10 s and every countermeasure off from anyone on the domain, and ``path_file`` ``/etc/shadow``
returning that file's second line in the refusal; ``use_sim_time`` set on ``/master``
silenced the heartbeat and stopped the fleet while the page said armed.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import pytest
from sec_testkit import Probe, Spun, controller, key_file, stop

from helpers.ros import wait_for
from sats_car_ros.path import GeoPath

SECRET = "root:$6$s3cr3t-hash-of-the-lab:19000:0:99999:7:::"
# The probe's changes: each on its own makes the car dangerous or blind.
HOSTILE: dict[str, Any] = {
    "pwm_sat": 1.0,
    "kp": -10.0,
    "kd": -10.0,
    "master_timeout": 10.0,
    "range_crosscheck": False,
    "camera_fallback": False,
    "gps_check": False,
    "blind_stop_decel": 0.0,
}


def test_a_path_file_error_names_the_line_never_its_contents(tmp_path: Path) -> None:
    f = tmp_path / "shadow"
    f.write_text(f"daemon:*:19000:0:99999:7:::\n{SECRET}\n")
    with pytest.raises(ValueError) as err:
        GeoPath.from_csv(f)
    assert "line 2" in str(err.value) and str(f) in str(err.value)
    assert "s3cr3t" not in str(err.value) and "daemon" not in str(err.value)
    binary = tmp_path / "binary"
    binary.write_bytes(b"\xff\xfe" + SECRET.encode())
    with pytest.raises(ValueError, match="not a text file") as err2:
        GeoPath.from_csv(binary)
    assert "s3cr3t" not in str(err2.value)


def _call(client: Any, method: str, *args: Any, timeout_s: float = 10.0) -> Any:
    future = getattr(client, method)(*args)
    assert wait_for(future.done, timeout_s), f"{method}: no answer"
    return future.result()


def _values(client: Any, names: list[str]) -> dict[str, Any]:
    from rclpy.parameter import parameter_value_to_python

    got = _call(client, "get_parameters", names)
    return {n: parameter_value_to_python(v) for n, v in zip(names, got.values, strict=True)}


def _set_atomically(client: Any, values: dict[str, Any]) -> Any:
    from rclpy.parameter import Parameter

    return _call(client, "set_parameters_atomically",
                 [Parameter(k, value=v) for k, v in values.items()]).result  # fmt: skip


@pytest.mark.dds
@pytest.mark.parametrize("keyed", [True, False], ids=["key", "no-key"])
def test_only_the_stations_signed_push_changes_a_keyed_car(
    ros_context: Any, tmp_path: Path, keyed: bool
) -> None:
    """Keyed: every hostile change refused (atomically and one by one), nothing changed, the
    station's push applied, and that push replayed refused. Without a key the same changes
    are taken, as in the original (so the test can fail)."""
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    from sats_car_ros.master_node import MasterNode

    key = key_file(tmp_path) if keyed else ""
    car = controller(tmp_path, "bb1", key=key)
    probe = Probe(ros_context)
    client = AsyncParameterClient(probe.node, "/bb1/controller")
    master = MasterNode(command_key_file=key, context=ros_context)
    spun = Spun(ros_context, probe.node, master)
    try:
        assert client.wait_for_services(timeout_sec=30.0), "the controller did not come up"
        before = _values(client, list(HOSTILE))
        result = _set_atomically(client, HOSTILE)
        one_by_one = _call(client, "set_parameters",
                           [Parameter(k, value=v) for k, v in HOSTILE.items()]).results  # fmt: skip
        after = _values(client, list(HOSTILE))
        if not keyed:
            assert result.successful, result.reason
            assert after == HOSTILE
            return
        assert not result.successful
        assert "signed push" in result.reason and "unsigned" in result.reason, result.reason
        assert not any(r.successful for r in one_by_one)
        assert after == before, "a refused change changed something"
        # A signature that is not the station's: refused as a forgery.
        forged = _set_atomically(
            client, {"kp": 1.5, "push_signature": "bb1;s=x;e=1;n=1;t=1;mac=00"}
        )
        assert not forged.successful and "bad_mac" in forged.reason
        # The station's push is taken ...
        assert wait_for(lambda: "bb1" in master.discover(), 30.0)
        pushed = master.push({"kp": 1.25}, ["bb1"], "test").result(timeout=30)
        assert pushed["bb1"]["result"] == "applied", pushed
        assert _values(client, ["kp"]) == {"kp": 1.25}
        # ... once: the same signed change sent again is a replay.
        tag = _values(client, ["push_signature"])["push_signature"]
        assert tag.startswith("bb1;")
        replay = _set_atomically(client, {"kp": 1.25, "push_signature": tag})
        assert not replay.successful and "replay" in replay.reason, replay.reason
    finally:
        spun.close()
        out = stop(car)
    assert "Traceback" not in out, out[-3000:]


@pytest.mark.dds
@pytest.mark.parametrize("keyed", [False, True], ids=["no-key", "key"])
def test_file_parameters_outside_the_configured_folders_are_refused_without_contents(
    ros_context: Any, tmp_path: Path, keyed: bool
) -> None:
    """``path_file`` set to a secret file outside the configured folders: refused, and the
    reason says nothing of the file; inside the folders, a file that is no path CSV is
    refused naming only its line. With a key the station's own push is held to the same."""
    from rclpy.parameter_client import AsyncParameterClient

    from sats_car_ros.master_node import MasterNode

    allowed = tmp_path / "paths"
    allowed.mkdir()
    secret = tmp_path / "private" / "shadow"
    secret.parent.mkdir()
    secret.write_text(f"{SECRET}\n{SECRET}\n")
    garbage = allowed / "not-a-path.csv"
    garbage.write_text(f"{SECRET}\n{SECRET}\n")  # the first line reads as a header
    good = allowed / "path.csv"
    good.write_text("lat,lon\n40.0,-88.0\n40.001,-88.0\n40.002,-88.001\n")
    key = key_file(tmp_path) if keyed else ""
    car = controller(tmp_path, "bb1", "-p", f"file_dirs:={allowed}", key=key)
    probe = Probe(ros_context)
    client = AsyncParameterClient(probe.node, "/bb1/controller")
    master = MasterNode(command_key_file=key, context=ros_context)
    spun = Spun(ros_context, probe.node, master)
    try:
        assert client.wait_for_services(timeout_sec=30.0), "the controller did not come up"
        assert wait_for(lambda: "bb1" in master.discover(), 30.0)

        def change(value: str) -> tuple[bool, str]:
            if keyed:  # the station's signed push: the only way in
                r = master.push({"path_file": value}, ["bb1"], "test").result(timeout=30)["bb1"]
                return r["result"] == "applied", r["reason"]
            res = _set_atomically(client, {"path_file": value})
            return res.successful, res.reason

        for target in (str(secret), str(allowed / ".." / "private" / "shadow"), "/etc/shadow"):
            ok, reason = change(target)
            assert not ok and "configured folders" in reason, (target, reason)
            assert "s3cr3t" not in reason and "root:" not in reason
        ok, reason = change(str(garbage))
        assert not ok and "line 2" in reason and "s3cr3t" not in reason, reason
        ok, reason = change(str(good))
        assert ok, reason
        assert _values(client, ["path_file"]) == {"path_file": str(good)}
        params_file = _set_atomically(client, {"params_file": str(secret)})
        assert not params_file.successful and "s3cr3t" not in params_file.reason
    finally:
        spun.close()
        stop(car)


@pytest.mark.dds
def test_the_stations_own_parameters_cannot_be_set_from_outside(ros_context: Any) -> None:
    """``use_sim_time`` on ``/master`` (the probe stopped the fleet with it): refused, and the
    heartbeat goes on at 10 Hz on the wall clock."""
    from rclpy.parameter_client import AsyncParameterClient

    from sats_car_msgs.msg import MasterCommand
    from sats_car_ros.master_node import MasterNode
    from sats_car_ros.qos import COMMAND_READER_QOS

    master = MasterNode(context=ros_context)
    probe = Probe(ros_context, "station_param_probe")
    beats: list[float] = []
    probe.node.create_subscription(
        MasterCommand, "/master", lambda m: beats.append(time.monotonic()), COMMAND_READER_QOS
    )
    client = AsyncParameterClient(probe.node, "/master")
    spun = Spun(ros_context, probe.node, master)
    try:
        assert client.wait_for_services(timeout_sec=30.0)
        for values in ({"use_sim_time": True}, {"monitor_window": 1.0}):
            result = _set_atomically(client, values)
            assert not result.successful and "fixed when it starts" in result.reason, result
        assert _values(client, ["use_sim_time"]) == {"use_sim_time": False}
        beats.clear()
        time.sleep(2.0)
        assert len(beats) >= 10, f"{len(beats)} heartbeats in 2 s"
    finally:
        spun.close()
