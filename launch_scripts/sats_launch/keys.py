"""The fleet's command key: made by the set-up, handed to every car it starts (pure: stdlib).

Secure by default (issue #18): ``sats-launch station`` and ``fleet`` use the key configured
(``$SATS_COMMAND_KEY_FILE``, ``$SATS_COMMAND_KEY``), else ``~/.config/sats/command.key``, made
on first use (256 random bits, mode 0600). ``fleet`` hands it to each car over the SSH
session it already opens: the first line of the session's standard input (never the command
line, which every user of the car sees in ``ps``), which ``sats-launch car --key-from-stdin``
reads before it starts anything and keeps in the car's own ``~/.config/sats/command.key``.
``--insecure`` runs without a key, as the original did.

Rotation: ``sats-launch fleet --new-key`` makes a new key and hands it out; or replace the
file on the station and restart the fleet (every car takes the key it is given at each
start; a car started on its own keeps the last one it got).
"""

from __future__ import annotations

import os
import secrets
import sys
from collections.abc import Mapping
from dataclasses import dataclass

from sats_car_ros.auth import (
    KEY_ENV,
    KEY_FILE_ENV,
    MIN_KEY_BYTES,
    default_key_file,
    ensure_key_file,
    key_fingerprint,
    load_key,
    write_key_file,
)

MAX_KEY_LINE = 1024


class KeyUnavailableError(ValueError):
    """A key that cannot be had; the message is one line."""


@dataclass(frozen=True)
class FleetKey:
    """The key a station and its cars share (``key`` None: ``--insecure``)."""

    key: bytes | None
    env: dict[str, str]
    """What the station's processes need in their environment to use it."""
    note: str
    """One line for the operator: where it is and its fingerprint, never the key."""


def fleet_key(insecure: bool, environ: Mapping[str, str] | None = None,
              new: bool = False) -> FleetKey:  # fmt: skip
    """The station's key: ``$SATS_COMMAND_KEY_FILE``, ``$SATS_COMMAND_KEY``, else the default
    file, made when missing (``new``: replaced by a fresh one, a rotation)."""
    env = os.environ if environ is None else environ
    if insecure:
        return FleetKey(None, {}, "INSECURE (--insecure): no command key, the cars obey anyone "
                                  "on the DDS domain")  # fmt: skip
    try:
        if env.get(KEY_FILE_ENV) or env.get(KEY_ENV):
            if new:
                raise KeyUnavailableError("--new-key: the key is configured by the environment "
                                f"(${KEY_FILE_ENV} / ${KEY_ENV}); replace it there")  # fmt: skip
            key = load_key("", env)
            assert key is not None
            where = env.get(KEY_FILE_ENV) or f"${KEY_ENV}"
            return FleetKey(key, {}, f"command key: {where} (fingerprint {key_fingerprint(key)})")
        path = default_key_file(env)
        if new:
            write_key_file(path, secrets.token_hex(32).encode())
        key, created = ensure_key_file(path)
    except ValueError as err:
        raise KeyUnavailableError(str(err)) from None
    made = "new, " if created or new else ""
    return FleetKey(
        key,
        {KEY_FILE_ENV: str(path)},
        f"command key: {path} ({made}fingerprint {key_fingerprint(key)})",
    )


def read_key_line(fd: int) -> bytes:
    """One line from ``fd``, read a byte at a time so that nothing after it is taken (the rest
    of the stream is the car's stop channel). Raises KeyUnavailableError at end of input."""
    out = bytearray()
    while len(out) <= MAX_KEY_LINE:
        byte = os.read(fd, 1)
        if not byte:
            raise KeyUnavailableError("--key-from-stdin: the input ended before a key line")
        if byte == b"\n":
            break
        out += byte
    key = bytes(out).strip()
    if len(key) < MIN_KEY_BYTES or len(out) > MAX_KEY_LINE:
        raise KeyUnavailableError(f"--key-from-stdin: a key line of at least {MIN_KEY_BYTES} bytes")
    return key


def receive_key(environ: Mapping[str, str] | None = None, fd: int | None = None) -> FleetKey:
    """The car's side of ``fleet``: the key line from standard input, kept in the car's own
    key file (replacing an older key: a rotation reaches the car at its next start)."""
    key = read_key_line(sys.stdin.fileno() if fd is None else fd)
    path = default_key_file(os.environ if environ is None else environ)
    try:
        write_key_file(path, key)
    except OSError as err:
        raise KeyUnavailableError(f"command key file {path}: {err.strerror or err}") from None
    return FleetKey(
        key,
        {KEY_FILE_ENV: str(path)},
        f"command key: from the station ({key_fingerprint(key)}), kept in {path}",
    )


def key_line(key: bytes) -> bytes:
    """What ``fleet`` writes first to a car's SSH session."""
    return key.strip() + b"\n"
