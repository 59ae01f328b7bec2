"""Secure by default (issue #18, probe 5's last finding: without a key, the default, any
process on the domain commanded the cars): the set-up makes the fleet's key and hands it to
the cars it starts; running without one takes ``--insecure``."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

import pytest
from sec_testkit import Probe, Spun

from helpers.ros import wait_for
from sats_car_ros.auth import default_key_file, ensure_key_file, key_fingerprint, load_key
from sats_launch import keys

DEPLOYMENT = Path(__file__).resolve().parents[1] / "deployment"


def test_a_key_is_made_once_private_and_kept(tmp_path: Path) -> None:
    path = default_key_file({"XDG_CONFIG_HOME": str(tmp_path / "cfg")})
    assert path == tmp_path / "cfg" / "sats" / "command.key"
    key, created = ensure_key_file(path)
    assert created and len(key) == 64 and int(key, 16) >= 0
    assert path.stat().st_mode & 0o777 == 0o600 and path.parent.stat().st_mode & 0o777 == 0o700
    again, created_again = ensure_key_file(path)
    assert again == key and not created_again
    path.write_text("short\n")
    with pytest.raises(ValueError, match="at least 16 bytes"):
        ensure_key_file(path)


def test_the_fleet_key_and_its_rotation(tmp_path: Path) -> None:
    env = {"XDG_CONFIG_HOME": str(tmp_path)}
    first = keys.fleet_key(False, env)
    assert first.key is not None and first.env == {keys.KEY_FILE_ENV: str(default_key_file(env))}
    assert first.key.decode() not in first.note and key_fingerprint(first.key) in first.note
    assert keys.fleet_key(False, env).key == first.key
    rotated = keys.fleet_key(False, env, new=True)
    assert rotated.key != first.key and load_key(str(default_key_file(env)), {}) == rotated.key
    assert keys.fleet_key(True, env).key is None
    with pytest.raises(keys.KeyUnavailableError, match="--new-key"):
        keys.fleet_key(False, {**env, "SATS_COMMAND_KEY": "x" * 20}, new=True)


def test_a_car_reads_exactly_one_key_line_from_its_session(tmp_path: Path) -> None:
    read_fd, write_fd = os.pipe()
    os.write(write_fd, b"0123456789abcdef0123456789abcdef\nthe rest is the stop channel")
    os.close(write_fd)
    got = keys.receive_key({"XDG_CONFIG_HOME": str(tmp_path)}, read_fd)
    assert got.key == b"0123456789abcdef0123456789abcdef"
    assert os.read(read_fd, 100) == b"the rest is the stop channel"  # nothing more was taken
    kept = tmp_path / "sats" / "command.key"
    assert kept.read_bytes().strip() == got.key and kept.stat().st_mode & 0o777 == 0o600
    short_r, short_w = os.pipe()
    os.write(short_w, b"tiny\n")
    os.close(short_w)
    with pytest.raises(keys.KeyUnavailableError, match="at least 16"):
        keys.read_key_line(short_r)


def test_the_sil_makes_a_key_of_its_own_unless_insecure(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from sats_sim.sil import run_key

    monkeypatch.delenv("SATS_COMMAND_KEY_FILE", raising=False)
    monkeypatch.delenv("SATS_COMMAND_KEY", raising=False)
    run_key(tmp_path, insecure=False)
    assert os.environ["SATS_COMMAND_KEY_FILE"] == str(tmp_path / "command.key")
    assert load_key() is not None
    run_key(tmp_path, insecure=True)
    assert "SATS_COMMAND_KEY_FILE" not in os.environ and load_key() is None


@pytest.mark.dds
def test_fleet_hands_the_key_to_its_cars_over_the_session_not_the_command_line(
    ros_context: Any, tmp_path: Path
) -> None:
    """``sats-launch fleet`` (the stand-in ssh runs the car here): a key is made, the car's
    command line says only ``--key-from-stdin``, the car runs keyed with the same key, obeys the
    station that has it and ignores one without it."""
    from sats_car_ros.master_node import MasterNode

    fleet_file = tmp_path / "fleet.yaml"
    fleet_file.write_text(
        "station: {host: 127.0.0.1, web_listen: 127.0.0.1}\n"
        f"bag_folder: {tmp_path / 'bags'}\n"
        f"defaults: {{workspace: {Path(__file__).resolve().parents[2]}}}\n"
        "cars:\n  bb1: {host: 127.0.0.1, role: leader, gps_mode: 'on'}\n"
    )
    log = tmp_path / "ssh.jsonl"
    proc = subprocess.Popen(
        ["sats-launch", "fleet", str(fleet_file), "--no-station",
         "--ssh-command", f"{sys.executable} {DEPLOYMENT / 'fake_ssh.py'}",
         "--car-args", f"--virtual-dir {tmp_path}/{{car}}"],
        stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        env={**os.environ, "FAKE_SSH_LOG": str(log)},
    )  # fmt: skip
    lines: list[str] = []
    reader = threading.Thread(
        target=lambda: lines.extend(line.rstrip() for line in proc.stdout),
        daemon=True,  # type: ignore[union-attr]
    )
    reader.start()
    probe = Probe(ros_context, "keys_probe")
    spun = Spun(ros_context, probe.node)
    masters: list[Any] = []
    try:
        key_path = default_key_file()
        assert wait_for(lambda: "bb1" in probe.diagnostics, 90.0), "\n".join(lines)
        key = key_path.read_bytes().strip()
        out = "\n".join(lines)
        assert f"command key: {key_path} (new, fingerprint {key_fingerprint(key)})" in out, out
        assert f"command key: from the station ({key_fingerprint(key)})" in out, out
        assert key.decode() not in out
        call = json.loads(log.read_text().splitlines()[0])
        assert "--key-from-stdin" in call["command"] and key.decode() not in call["command"]
        assert probe.diagnostics["bb1"]["command_auth"] == "on"
        rogue = MasterNode(insecure=True, context=ros_context)  # a station without the key
        masters.append(rogue)
        spun.executor.add_node(rogue)
        assert wait_for(lambda: probe.count("bb1", "master_rejected_unsigned") > 5, 10.0)
        assert probe.count("bb1", "master_accepted") == 0
        rogue.destroy_node()
        masters.remove(rogue)
        station = MasterNode(command_key_file=str(key_path), context=ros_context)
        masters.append(station)
        spun.executor.add_node(station)
        assert wait_for(lambda: probe.count("bb1", "master_accepted") > 5, 10.0)
    finally:
        for master in masters:
            master.destroy_node()
        spun.close()
        if proc.poll() is None:
            proc.terminate()
        proc.wait(timeout=60)
