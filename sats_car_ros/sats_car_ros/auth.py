"""Command authentication against a rogue publisher on the network: the station signs each
``car_command`` with HMAC-SHA256 over the car's name, a station session id, a per-car sequence
number and every field; the controller accepts only a valid MAC with a sequence number above
the last one it accepted (replays and forgeries are rejected and counted,
``ALARM_COMMAND_REJECTED``). The signature travels in the existing ``header.frame_id`` string
(``bb2;s=<session>;n=<seq>;mac=<hex>``); no message definition changes. The key comes from a
file or an environment variable; without one, nothing is signed or checked (see the package
README for what this protects and what it does not).

Parameter pushes, the cars' ``status``, the station's audit log and ``/master`` are signed the
same way, each in its own MAC domain. Pure Python, no ROS.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import math
import os
import secrets
import struct
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

KEY_ENV = "SATS_COMMAND_KEY"
KEY_FILE_ENV = "SATS_COMMAND_KEY_FILE"
MIN_KEY_BYTES = 16
# How far a signed message's stamp may be from the receiver's clock (ROS time: the system
# clock on a car, simulated time in the SIL). Station and cars keep their clocks within this
# (NTP/chrony); 0 turns the window off (a car without a synchronised clock: only the session
# order and the sequence protect it then).
DEFAULT_WINDOW_S = 30.0
PUSH_SIGNATURE = "push_signature"  # the parameter that carries a signed push's tag

# CarCommand fields in message order, with their wire types: the MAC covers their float32 /
# bool values exactly as the message carries them.
COMMAND_FIELDS: tuple[tuple[str, str], ...] = (
    ("hl_active", "?"),
    ("hl_atk_mode", "?"),
    ("ll_active", "?"),
    ("vel_mode", "?"),
    ("command_velocity", "f"),
    ("d_amplitude", "f"),
    ("d_period", "f"),
    ("curv_auto", "?"),
    ("curv", "f"),
    ("pwm_mode", "?"),
    ("pwm_l", "f"),
    ("pwm_r", "f"),
)
_PACK = struct.Struct("<" + "".join(kind for _, kind in COMMAND_FIELDS))

# CarStatus fields in message order with their wire types (stop_detail, the one string, is
# appended as UTF-8 after them).
STATUS_FIELDS: tuple[tuple[str, str], ...] = (
    ("armed", "?"),
    ("stopped", "?"),
    ("latched", "?"),
    ("stop_reason", "B"),
    ("alarms", "I"),
    ("range_source", "B"),
    ("speed", "f"),
    ("distance", "f"),
    ("path_error", "f"),
    ("command_velocity", "f"),
    ("tick_duration_ms", "f"),
    ("tick_duration_max_ms", "f"),
    ("missed_ticks", "I"),
    ("master_age", "f"),
    ("sensor_age", "f"),
    ("camera_age", "f"),
    ("command_age", "f"),
)
_STATUS_PACK = struct.Struct("<" + "".join(kind for _, kind in STATUS_FIELDS))


def load_key(key_file: str = "", environ: Mapping[str, str] | None = None) -> bytes | None:
    """The shared command key: ``key_file`` (or ``$SATS_COMMAND_KEY_FILE``), else the text of
    ``$SATS_COMMAND_KEY``; ``None`` when none is configured (authentication off).

    Raises ValueError (one line) for a key that is configured but unusable: an unreadable file
    or fewer than 16 bytes. A key is never silently ignored, and its bytes never appear in an
    error.
    """
    env = os.environ if environ is None else environ
    path = key_file or env.get(KEY_FILE_ENV, "")
    if path:
        try:
            key = Path(path).read_bytes().strip()
        except OSError as err:
            raise ValueError(f"command key file {path}: {err.strerror or err}") from None
        source = f"command key file {path}"
    elif env.get(KEY_ENV):
        key = env[KEY_ENV].strip().encode("utf-8")
        source = f"${KEY_ENV}"
    else:
        return None
    if len(key) < MIN_KEY_BYTES:
        raise ValueError(f"{source}: at least {MIN_KEY_BYTES} bytes, got {len(key)}")
    return key


def default_key_file(environ: Mapping[str, str] | None = None) -> Path:
    """Where the set-up tools keep the fleet's key when none is configured:
    ``$XDG_CONFIG_HOME/sats/command.key`` (``~/.config/sats/command.key``)."""
    env = os.environ if environ is None else environ
    base = env.get("XDG_CONFIG_HOME") or str(Path(env.get("HOME") or Path.home()) / ".config")
    return Path(base) / "sats" / "command.key"


def write_key_file(path: Path, key: bytes) -> None:
    """Write ``key`` to ``path`` readable by its owner only (folder 0700, file 0600), replacing
    a previous one in one step (a reader sees the old key or the new one)."""
    path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        os.write(fd, key.strip() + b"\n")
    finally:
        os.close(fd)
    os.replace(tmp, path)


def ensure_key_file(path: Path) -> tuple[bytes, bool]:
    """The key in ``path``, made first when the file does not exist (256 random bits, hex);
    ``(key, created)``. Raises ValueError for a file that exists but is no usable key."""
    if not path.exists():
        try:
            path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        except FileExistsError:  # another set-up tool made it first: use that one
            pass
        except OSError as err:
            raise ValueError(f"command key file {path}: {err.strerror or err}") from None
        else:
            try:
                os.write(fd, secrets.token_hex(32).encode() + b"\n")
            finally:
                os.close(fd)
            key = load_key(str(path), {})
            assert key is not None
            return key, True
    key = load_key(str(path), {})
    assert key is not None
    return key, False


def key_fingerprint(key: bytes) -> str:
    """A short name of a key (never the key): the first 8 hex digits of its SHA-256."""
    return hashlib.sha256(key).hexdigest()[:8]


@dataclass(frozen=True)
class Tag:
    """A signed ``frame_id``: ``car;s=<session>;e=<epoch ns>;n=<seq>;t=<stamp ns>;mac=<hex>``.

    ``session`` names one start of the signer, ``epoch`` is when it started (wall clock, ns:
    a later start has a later epoch), ``seq`` counts its messages to this receiver and
    ``stamp`` is the signer's clock when it signed (ROS time, ns).
    """

    car: str
    session: str
    seq: int
    mac: str
    epoch_ns: int = 0
    stamp_ns: int = 0

    def text(self) -> str:
        return (
            f"{self.car};s={self.session};e={self.epoch_ns};n={self.seq};t={self.stamp_ns};"
            f"mac={self.mac}"
        )


def read_tag(frame_id: str) -> Tag | None:
    """The tag of a signed ``frame_id``; None when unsigned or malformed."""
    car, *parts = frame_id.split(";")
    items = dict(p.split("=", 1) for p in parts if "=" in p)
    try:
        return Tag(
            car,
            items["s"],
            int(items["n"]),
            items["mac"],
            int(items.get("e", "0")),
            int(items.get("t", "0")),
        )
    except (KeyError, ValueError):
        return None


def parse_tag(frame_id: str) -> tuple[str, str, int, str] | None:
    """``(car, session, seq, mac)`` of a signed ``frame_id``; None when unsigned or malformed."""
    tag = read_tag(frame_id)
    return None if tag is None else (tag.car, tag.session, tag.seq, tag.mac)


def format_tag(car: str, session: str, seq: int, mac: str, epoch_ns: int = 0,
               stamp_ns: int = 0) -> str:  # fmt: skip
    """The ``header.frame_id`` of a signed message: the car's name first, as before."""
    return Tag(car, session, seq, mac, epoch_ns, stamp_ns).text()


def _mac(key: bytes, domain: bytes, tag: Tag, body: bytes) -> str:
    head = b"|".join(
        (
            tag.car.encode(),
            tag.session.encode(),
            str(tag.epoch_ns).encode(),
            str(tag.seq).encode(),
            str(tag.stamp_ns).encode(),
        )
    )
    return hmac.new(key, domain + b"|" + head + b"|" + body, hashlib.sha256).hexdigest()


def _command_body(fields: Mapping[str, Any]) -> bytes:
    values = [bool(fields.get(n, False)) if k == "?" else float(fields.get(n, 0.0))
              for n, k in COMMAND_FIELDS]  # fmt: skip
    return _PACK.pack(*values)


def command_mac(key: bytes, car: str, session: str, seq: int, fields: Mapping[str, Any],
                epoch_ns: int = 0, stamp_ns: int = 0) -> str:  # fmt: skip
    """HMAC-SHA256 (hex) of one command to ``car``; missing fields count as their default."""
    tag = Tag(car, session, seq, "", epoch_ns, stamp_ns)
    return _mac(key, b"sats-car-command", tag, _command_body(fields))


def _canonical(value: Any) -> Any:
    """A parameter value as JSON that tells its ROS type (1 and 1.0 and True differ)."""
    if isinstance(value, bool):
        return ["b", value]
    if isinstance(value, int):
        return ["i", value]
    if isinstance(value, float):
        return ["d", repr(value)]
    if isinstance(value, str):
        return ["s", value]
    if isinstance(value, bytes):
        return ["y", value.hex()]
    try:
        return ["l", [_canonical(v) for v in value]]
    except TypeError:
        return ["?", repr(value)]


def _params_body(values: Mapping[str, Any]) -> bytes:
    items = sorted((str(k), _canonical(v)) for k, v in values.items())
    return json.dumps(items, separators=(",", ":")).encode()


def _status_body(fields: Mapping[str, Any]) -> bytes:
    values = []
    for name, kind in STATUS_FIELDS:
        raw = fields.get(name, 0)
        values.append(bool(raw) if kind == "?" else int(raw) if kind in "BI" else float(raw))
    return _STATUS_PACK.pack(*values) + str(fields.get("stop_detail", "")).encode("utf-8")


class Freshness:
    """The replay rules of one receiver for one signer's messages (pure).

    * the stamp must lie within ``window_s`` of the receiver's clock (``now_ns``; None: the
      caller has no clock and the window is not applied);
    * sessions are ordered by their epoch (the signer's start time): a message of a session
      that started before the newest one seen is refused, so a recording of an earlier
      station is refused after any later one has been heard; two sessions with the same
      epoch (signers that give none) are ordered by their stamps;
    * within a session the sequence must grow.
    """

    def __init__(self, window_s: float = DEFAULT_WINDOW_S) -> None:
        self.window_s = window_s
        self.epoch_ns = -1
        self.session = ""
        self.last_seq = 0
        self.last_stamp_ns = -1

    def judge(self, tag: Tag, now_ns: int | None) -> str:
        """'' when fresh (and then remembered), else ``stale``, ``old_session`` or ``replay``."""
        window_ns = self.window_s * 1e9
        if now_ns is not None and window_ns > 0.0 and abs(tag.stamp_ns - now_ns) > window_ns:
            return "stale"
        if tag.epoch_ns < self.epoch_ns:
            return "old_session"
        if tag.epoch_ns == self.epoch_ns:
            if tag.session == self.session:
                if tag.seq <= self.last_seq:
                    return "replay"
            elif tag.stamp_ns <= self.last_stamp_ns:
                return "old_session"
        self.epoch_ns, self.session = tag.epoch_ns, tag.session
        self.last_seq, self.last_stamp_ns = tag.seq, tag.stamp_ns
        return ""


ClockNs = Callable[[], int]


class _Signer:
    def __init__(self, key: bytes, session: str, epoch_ns: int, domain: bytes) -> None:
        self._key = key
        self.session = session
        self.epoch_ns = epoch_ns
        self._domain = domain
        self._seq: dict[str, int] = {}

    def _sign(self, car: str, body: bytes, stamp_ns: int) -> str:
        seq = self._seq.get(car, 0) + 1
        self._seq[car] = seq
        tag = Tag(car, self.session, seq, "", self.epoch_ns, stamp_ns)
        return format_tag(car, self.session, seq, _mac(self._key, self._domain, tag, body),
                          self.epoch_ns, stamp_ns)  # fmt: skip


class CommandSigner(_Signer):
    """The station's side: one session (id and start time), a sequence number per car."""

    def __init__(self, key: bytes, session: str, epoch_ns: int = 0) -> None:
        super().__init__(key, session, epoch_ns, b"sats-car-command")

    def sign(self, car: str, fields: Mapping[str, Any], stamp_ns: int = 0) -> str:
        """The ``frame_id`` for the next command to ``car`` with these field values, stamped
        ``stamp_ns`` (the station's clock, the message's header stamp)."""
        return self._sign(car, _command_body(fields), stamp_ns)


class PushSigner(_Signer):
    """The station's side of a parameter push: the tag travels as the ``push_signature``
    parameter in the same atomic set as the values it covers."""

    def __init__(self, key: bytes, session: str, epoch_ns: int = 0) -> None:
        super().__init__(key, session, epoch_ns, b"sats-params")

    def sign(self, car: str, values: Mapping[str, Any], stamp_ns: int = 0) -> str:
        return self._sign(car, _params_body(values), stamp_ns)


class StatusSigner(_Signer):
    """A car's side of its ``status``: its own session (one start of the controller)."""

    def __init__(self, key: bytes, car: str, session: str, epoch_ns: int = 0) -> None:
        super().__init__(key, session, epoch_ns, b"sats-status")
        self.car = car

    def sign(self, fields: Mapping[str, Any], stamp_ns: int = 0) -> str:
        return self._sign(self.car, _status_body(fields), stamp_ns)


class _Verifier:
    """A receiver of one kind of signed message (see ``Freshness`` for the replay rules)."""

    REASONS: tuple[str, ...] = ("unsigned", "bad_mac", "wrong_car", "replay", "old_session",
                                "stale")  # fmt: skip

    def __init__(self, key: bytes | None, car: str, domain: bytes) -> None:
        self._key = key
        self.car = car
        self._domain = domain
        self.clock_ns: ClockNs | None = None  # the receiver's ROS clock; None: no window
        self.freshness = Freshness()
        self.accepted = 0
        self.rejected: dict[str, int] = dict.fromkeys(self.REASONS, 0)
        self.last_rejected_s = -math.inf
        self.last_reason = ""

    @property
    def enabled(self) -> bool:
        return self._key is not None

    @property
    def rejected_total(self) -> int:
        return sum(self.rejected.values())

    def set_window(self, window_s: float) -> None:
        self.freshness.window_s = window_s

    def _check(self, frame_id: str, body: bytes, now_s: float) -> bool:
        if self._key is None:
            self.accepted += 1
            return True
        tag = read_tag(frame_id)
        reason = ""
        if tag is None:
            reason = "unsigned"
        elif not hmac.compare_digest(_mac(self._key, self._domain, tag, body), tag.mac):
            reason = "bad_mac"
        elif tag.car != self.car:
            reason = "wrong_car"
        else:
            now_ns = self.clock_ns() if self.clock_ns is not None else None
            reason = self.freshness.judge(tag, now_ns)
        if reason:
            self.rejected[reason] += 1
            self.last_rejected_s = now_s
            self.last_reason = reason
            return False
        self.accepted += 1
        return True


class CommandVerifier(_Verifier):
    """The car's side: accept a command only with a valid MAC, for this car, fresh.

    Fresh (``Freshness``): stamped within the window of the car's clock, of the newest
    station session the car has seen (or a newer one), and, within a session, with a sequence
    number above the last one accepted. Counts of what was rejected and why are kept for
    status and diagnostics.
    """

    def __init__(self, key: bytes | None, car: str) -> None:
        super().__init__(key, car, b"sats-car-command")

    def check(self, frame_id: str, fields: Mapping[str, Any], now_s: float) -> bool:
        """True when the command may be applied; otherwise counts the reason and says False."""
        return self._check(frame_id, _command_body(fields), now_s)


class PushVerifier(_Verifier):
    """The car's side of parameter changes with a key: only the station's signed push."""

    def __init__(self, key: bytes | None, car: str) -> None:
        super().__init__(key, car, b"sats-params")

    def check(self, signature: str, values: Mapping[str, Any], now_s: float) -> bool:
        """``values``: every parameter of the change except ``push_signature`` itself."""
        return self._check(signature, _params_body(values), now_s)


class StatusVerifier(_Verifier):
    """The station's side of one car's ``status``."""

    def __init__(self, key: bytes | None, car: str) -> None:
        super().__init__(key, car, b"sats-status")

    def check(self, frame_id: str, fields: Mapping[str, Any], now_s: float) -> bool:
        return self._check(frame_id, _status_body(fields), now_s)


class AuditSigner(_Signer):
    """The station's side of ``/station/audit``: each entry's JSON carries a ``sig``."""

    def __init__(self, key: bytes, session: str, epoch_ns: int = 0) -> None:
        super().__init__(key, session, epoch_ns, b"sats-audit")

    def sign(self, entry: Mapping[str, Any], stamp_ns: int = 0) -> str:
        """``entry`` (without ``sig``) as the JSON text to publish, with its ``sig``."""
        tag = self._sign("station", audit_body(entry), stamp_ns)
        return json.dumps({**entry, "sig": tag})


def audit_body(entry: Mapping[str, Any]) -> bytes:
    """What an audit entry's signature covers: its JSON, keys sorted, without ``sig``."""
    rest = {k: v for k, v in entry.items() if k != "sig"}
    return json.dumps(rest, sort_keys=True, separators=(",", ":")).encode()


class AuditVerifier(_Verifier):
    """The station's check of what arrives on ``/station/audit``: its own entries only (this
    session, in order); any other is forged."""

    def __init__(self, key: bytes | None, session: str) -> None:
        super().__init__(key, "station", b"sats-audit")
        self.session = session

    def check_entry(self, entry: Mapping[str, Any], now_s: float) -> bool:
        sig = entry.get("sig")
        tag = read_tag(sig) if isinstance(sig, str) else None
        if self._key is not None and tag is not None and tag.session != self.session:
            self.rejected["old_session"] += 1
            self.last_rejected_s, self.last_reason = now_s, "old_session"
            return False
        return self._check(sig if isinstance(sig, str) else "", audit_body(entry), now_s)


# /master authentication --------------------------------------------------------------------

MASTER_TAG = "master"  # the first field of a signed /master frame_id


def master_mac(key: bytes, session: str, seq: int, stamp_ns: int, master_on: bool,
               update_param: bool, epoch_ns: int = 0) -> str:  # fmt: skip
    """HMAC-SHA256 (hex) of one ``/master`` message (its own domain: never a car_command's)."""
    tag = Tag(MASTER_TAG, session, seq, "", epoch_ns, stamp_ns)
    return _mac(key, b"sats-master", tag, struct.pack("<??", master_on, update_param))


class MasterSigner:
    """The station's side of ``/master``: a session (id, start time) and one sequence.

    The signature covers the header stamp (the station's clock, in ns) and the session's
    start time: a car refuses a message of an older session than the newest it has seen, and
    one stamped outside its window (``Freshness``).
    """

    def __init__(self, key: bytes, session: str, epoch_ns: int = 0) -> None:
        self._key = key
        self.session = session
        self.epoch_ns = epoch_ns
        self._seq = 0

    def sign(self, master_on: bool, update_param: bool, stamp_ns: int) -> str:
        self._seq += 1
        mac = master_mac(self._key, self.session, self._seq, stamp_ns, master_on, update_param,
                         self.epoch_ns)  # fmt: skip
        return format_tag(MASTER_TAG, self.session, self._seq, mac, self.epoch_ns, stamp_ns)


@dataclass(frozen=True)
class MasterDecision:
    """What the controller does with one ``/master`` message."""

    heartbeat: bool  # pass it to the safety supervisor at all
    master_on: bool  # the value to pass (a forged "on" after a forged "off" is passed as off)
    update_param: bool
    reason: str  # "" for an authentic message, else why it was refused or downgraded


# Without a key every /master is obeyed as it is: one decision object per value, not one per
# message and car (the fast simulator heartbeats every car at 10 Hz).
_OBEYED = {(on, update): MasterDecision(True, on, update, "") for on in (False, True)
           for update in (False, True)}  # fmt: skip


class MasterVerifier:
    """The car's side of ``/master`` with a key: arming needs the station's signature.

    * authentic (valid MAC, fresh: ``Freshness``, the header stamp in the window of the car's
      clock, of the newest session seen, the sequence growing): obeyed as it is;
    * not authentic and ``master_on = false`` (update_param dropped): **obeyed**, a stop is
      always allowed (a lab's e-stop must work even from a tool without the key), but it is
      counted, raises ``ALARM_COMMAND_REJECTED``, and it latches: until the station's signed
      ``off`` arrives (the first half of its arm pulse), its signed ``on`` heartbeats are
      passed as ``off``, so a forged stop cannot be turned into a re-arm by the next beat;
    * not authentic and ``master_on = true`` or ``update_param = true``: ignored entirely (not
      even as a heartbeat: a rogue cannot keep a car alive after the station died).

    Without a key every message is obeyed as it is (the original's behaviour).
    """

    def __init__(self, key: bytes | None) -> None:
        self._key = key
        self.clock_ns: ClockNs | None = None
        self.freshness = Freshness()
        self._forged_stop = False
        self.accepted = 0
        self.rejected: dict[str, int] = dict.fromkeys(
            ("unsigned", "bad_mac", "replay", "old_session", "stale"), 0
        )
        self.forged_stops = 0  # unauthenticated e-stops, obeyed
        self.last_rejected_s = -math.inf
        self.last_reason = ""

    @property
    def enabled(self) -> bool:
        return self._key is not None

    def _authentic(self, frame_id: str, master_on: bool, update_param: bool, stamp_ns: int) -> str:
        """'' when authentic and fresh (and then remembered), else the reason."""
        assert self._key is not None
        tag = read_tag(frame_id)
        if tag is None or tag.car != MASTER_TAG:
            return "unsigned"
        if tag.stamp_ns != stamp_ns:
            return "bad_mac"  # the tag was made for another header stamp
        expected = master_mac(self._key, tag.session, tag.seq, stamp_ns, master_on,
                              update_param, tag.epoch_ns)  # fmt: skip
        if not hmac.compare_digest(expected, tag.mac):
            return "bad_mac"
        now_ns = self.clock_ns() if self.clock_ns is not None else None
        return self.freshness.judge(tag, now_ns)

    def decide(
        self, frame_id: str, master_on: bool, update_param: bool, stamp_ns: int, now_s: float
    ) -> MasterDecision:
        if self._key is None:
            self.accepted += 1
            return _OBEYED[bool(master_on), bool(update_param)]
        reason = self._authentic(frame_id, master_on, update_param, stamp_ns)
        if not reason:
            self.accepted += 1
            if not master_on:
                self._forged_stop = False  # the station's own off: the arm pulse may follow
            elif self._forged_stop:
                return MasterDecision(True, False, update_param, "stopped by a forged e-stop")
            return MasterDecision(True, master_on, update_param, "")
        self.rejected[reason] += 1
        self.last_rejected_s = now_s
        self.last_reason = reason
        if not master_on:
            self.forged_stops += 1
            self._forged_stop = True
            return MasterDecision(True, False, False, reason)
        return MasterDecision(False, False, False, reason)
