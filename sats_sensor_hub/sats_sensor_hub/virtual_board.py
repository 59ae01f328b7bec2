"""A virtual Tiva C sensor hub: frames at 50 Hz (or any rate) into a pseudo-terminal.

The hub node opens the pty's path exactly as it opens ``/dev/ttyS5`` on a car, so the node,
its serial handling and its recovery are what is tested, not a mock. The values come from a
state source, a callable ``source(t_s) -> values`` (``t_s``: seconds since the board started;
values: a mapping of frame field names, or a sequence in field order, as the wire carries
them, i.e. raw wheel values; :func:`sats_sensor_hub.config.wire_values` converts from what the
car's messages should show). The simulator passes a callable that reads its car's state.

Faults (:class:`Faults`, changeable while running): garbage bursts between frames, a flipped
bit, a truncated frame, dropouts (the link goes silent), frozen fields (held at their value),
plus :meth:`VirtualTivaC.unplug`/:meth:`VirtualTivaC.replug`, which remove and recreate the
device as an unplugged USB adapter does. The board keeps a symlink to its current pty (like
``/dev/serial/by-id/...``): at ``link=PATH``, or in a private temporary folder. Readers open the
link (:attr:`VirtualTivaC.path`): a replugged board appears at the same path, and a reader left
retrying a stopped board's path never opens an unrelated pty that reused its ``/dev/pts``
number.

:class:`FrameGenerator` is the pure part (frame bytes and their faults, from a seeded RNG);
:class:`VirtualTivaC` adds the pty, the symlink and the pacing thread. Standard library only;
typed for ``mypy --strict``.
"""

from __future__ import annotations

import contextlib
import math
import os
import random
import tempfile
import threading
import time
import tty
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Final

from sats_sensor_hub.protocol import SATS_CAR_ROS, FrameFormat, Layout

StateSource = Callable[[float], "Mapping[str, float] | Sequence[float]"]
"""``source(t_s)``: the field values of the frame sent ``t_s`` seconds after the start."""

ALL_FIELDS: Final = "*"
"""In :attr:`Faults.frozen`: every field."""


@dataclass(frozen=True, slots=True)
class Faults:
    """What goes wrong on the link; probabilities are per frame, each drawn independently."""

    garbage_prob: float = 0.0
    """Chance of a burst of random bytes before a frame."""
    garbage_len: tuple[int, int] = (1, 64)
    """Burst length range, bytes, inclusive."""
    garbage_start_share: float = 0.1
    """Share of the burst's bytes that are start bytes (stray starts are what resync must
    survive)."""
    bit_flip_prob: float = 0.0
    """Chance that one random bit of the frame (start byte and CRC included) is flipped."""
    truncate_prob: float = 0.0
    """Chance that only a random prefix of the frame is sent."""
    dropout_prob: float = 0.0
    """Chance that the link goes silent, starting with this frame."""
    dropout_s: tuple[float, float] = (0.1, 0.5)
    """Dropout duration range, seconds."""
    frozen: tuple[str, ...] = ()
    """Fields held at the value they had when the freeze began (``"*"``: all)."""

    def __post_init__(self) -> None:
        for name in ("garbage_prob", "garbage_start_share", "bit_flip_prob", "truncate_prob"):
            _check_probability(name, getattr(self, name))
        _check_probability("dropout_prob", self.dropout_prob)
        low, high = self.garbage_len
        if not 0 <= low <= high:
            raise ValueError(f"garbage_len must be 0 <= low <= high, not {self.garbage_len}")
        low_s, high_s = self.dropout_s
        if not 0 <= low_s <= high_s or not math.isfinite(high_s):
            raise ValueError(f"dropout_s must be 0 <= low <= high, not {self.dropout_s}")


def _check_probability(name: str, value: float) -> None:
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"{name} must be in [0, 1], not {value}")


@dataclass(frozen=True, slots=True)
class SentFrame:
    """What the board sent for one frame (ground truth for tests and the simulator)."""

    seq: int
    t_s: float
    """Board time (seconds since start) of the frame."""
    values: tuple[float, ...]
    """The values as a receiver decodes them (float32-rounded), in field order."""
    gps: bool
    intact: bool
    """Whether the frame's bytes went out whole and unchanged."""
    fault: str = ""
    """``""``, ``"bit_flip"``, ``"truncated"`` or ``"overflow"`` (the pty buffer was full)."""
    garbage_before: int = 0
    """Garbage bytes sent just before the frame."""
    sent_at: float = 0.0
    """``time.monotonic()`` when the bytes were written (0 if not written)."""


class FrameGenerator:
    """Frame bytes for values, with the faults applied; deterministic for a given seed."""

    def __init__(
        self,
        layout: Layout = SATS_CAR_ROS,
        *,
        gps: bool = False,
        faults: Faults | None = None,
        seed: int | None = None,
    ) -> None:
        fmt = layout.gps if gps else layout.sensor
        if fmt is None:
            raise ValueError(f"layout {layout.name} has no GPS frame")
        self.layout = layout
        self.format: FrameFormat = fmt
        self._layout_names = set(layout.sensor.names) | set(layout.gps.names if layout.gps else ())
        self.gps = gps
        self.rng = random.Random(seed)
        self._faults = Faults()
        self._frozen: dict[str, float] = {}
        self._silent_until = -math.inf
        self.seq = 0
        self.faults = faults or Faults()

    @property
    def faults(self) -> Faults:
        return self._faults

    @faults.setter
    def faults(self, faults: Faults) -> None:
        unknown = set(faults.frozen) - set(self.format.names) - {ALL_FIELDS}
        if unknown:
            raise ValueError(f"frozen: unknown field(s) {', '.join(sorted(unknown))}")
        kept = set(self.format.names) if ALL_FIELDS in faults.frozen else set(faults.frozen)
        self._frozen = {k: v for k, v in self._frozen.items() if k in kept}
        self._faults = faults

    def silence(self, t_s: float, duration_s: float) -> None:
        """Send nothing from ``t_s`` for ``duration_s`` seconds."""
        self._silent_until = max(self._silent_until, t_s + duration_s)

    def silent(self, t_s: float) -> bool:
        return t_s < self._silent_until

    def make(
        self, t_s: float, values: Mapping[str, float] | Sequence[float]
    ) -> tuple[bytes, SentFrame] | None:
        """The bytes to send at ``t_s`` and their record, or None while the link is silent."""
        faults = self._faults
        rng = self.rng
        if self.silent(t_s):
            return None
        if faults.dropout_prob and rng.random() < faults.dropout_prob:
            self.silence(t_s, rng.uniform(*faults.dropout_s))
            return None
        fmt = self.format
        if isinstance(values, Mapping):
            # A source may describe the whole car (GPS fields too) whatever this board sends;
            # names no frame of the layout has are still an error (a typo must not become 0).
            unknown = set(values) - self._layout_names
            if unknown:
                raise ValueError(f"unknown field(s) {', '.join(sorted(unknown))}")
            payload_in = fmt.pack({k: v for k, v in values.items() if k in fmt.index})
        else:
            payload_in = fmt.pack(list(values))
        wire = list(fmt.unpack(payload_in))
        if faults.frozen:
            names = fmt.names if ALL_FIELDS in faults.frozen else faults.frozen
            for name in names:
                i = fmt.index[name]
                wire[i] = self._frozen.setdefault(name, wire[i])
        payload = fmt.pack(wire)
        frame = bytearray(self.layout.encode_payload(payload))
        fault = ""
        if faults.bit_flip_prob and rng.random() < faults.bit_flip_prob:
            frame[rng.randrange(len(frame))] ^= 1 << rng.randrange(8)
            fault = "bit_flip"
        if faults.truncate_prob and rng.random() < faults.truncate_prob:
            del frame[rng.randrange(1, len(frame)) :]
            fault = "truncated"
        garbage = b""
        if faults.garbage_prob and rng.random() < faults.garbage_prob:
            garbage = self.garbage(rng.randint(*faults.garbage_len))
        record = SentFrame(
            seq=self.seq,
            t_s=t_s,
            values=tuple(fmt.unpack(payload)),
            gps=self.gps,
            intact=not fault,
            fault=fault,
            garbage_before=len(garbage),
        )
        self.seq += 1
        return garbage + bytes(frame), record

    def garbage(self, size: int) -> bytes:
        """Random bytes, a share of them start bytes."""
        rng = self.rng
        share = self._faults.garbage_start_share
        start = self.layout.start_byte
        return bytes(start if rng.random() < share else rng.randrange(256) for _ in range(size))


class VirtualTivaC:
    """The board: a pty, a pacing thread, and the ground truth of what was sent.

    Use as a context manager, or :meth:`start`/:meth:`stop`. :meth:`send` writes one frame
    immediately (for a simulator that steps the board itself; then pass ``rate_hz=0``).

    Board time (:meth:`now_s`, the sources' ``t_s``, dropouts) runs on ``clock`` when one is
    given (a callable returning seconds: the simulator passes its simulated time, so a board it
    steps lives on simulated time), else on the wall clock from the board's creation; the
    pacing thread of ``rate_hz`` always runs in real time (``sats-hub virtual``, benches).
    """

    def __init__(
        self,
        source: StateSource | None = None,
        *,
        layout: Layout = SATS_CAR_ROS,
        gps: bool = False,
        rate_hz: float = 50.0,
        faults: Faults | None = None,
        seed: int | None = None,
        link: str | os.PathLike[str] | None = None,
        history: int = 100_000,
        clock: Callable[[], float] | None = None,
    ) -> None:
        if not (rate_hz == 0 or 0 < rate_hz <= 2000) or not math.isfinite(rate_hz):
            raise ValueError(f"rate_hz must be 0 (manual) or in (0, 2000], not {rate_hz}")
        self.source: StateSource = source if source is not None else ScriptedProfile()
        self.rate_hz = rate_hz
        self.generator = FrameGenerator(layout, gps=gps, faults=faults, seed=seed)
        self._own_dir: Path | None = None
        if link is None:
            self._own_dir = Path(tempfile.mkdtemp(prefix="sats-tiva-"))
            link = self._own_dir / "tty"
        self.link = Path(link)
        self.history: deque[SentFrame] = deque(maxlen=history)
        self.bytes_written = 0
        self.bytes_dropped = 0
        self.last_error: BaseException | None = None
        self._master: int | None = None
        self._slave: int | None = None
        self._pts: str | None = None
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._t0 = time.monotonic()
        self._clock = clock

    # -- device ---------------------------------------------------------------------------

    @property
    def path(self) -> str:
        """Where a reader opens the board: the symlink to the current pty."""
        return str(self.link)

    @property
    def pts(self) -> str | None:
        """The current pty device, or None while unplugged."""
        return self._pts

    @property
    def plugged(self) -> bool:
        return self._master is not None

    def plug(self) -> str:
        """Create the device (a new pty, and the symlink); return :attr:`path`."""
        with self._lock:
            if self._master is not None:
                return self.path
            master, slave = os.openpty()
            tty.setraw(slave)
            # A full buffer (nobody reading) drops bytes, as a UART with no listener does,
            # instead of blocking the pacing thread.
            os.set_blocking(master, False)
            self._master, self._slave = master, slave
            self._pts = os.ttyname(slave)
            tmp = self.link.with_name(f".{self.link.name}.{os.getpid()}.tmp")
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
            tmp.symlink_to(self._pts)
            os.replace(tmp, self.link)
            return self.path

    replug = plug

    def unplug(self) -> None:
        """Remove the device: the pty closes (a reader gets an error) and the symlink goes."""
        with self._lock:
            if self.link.is_symlink():
                self.link.unlink()
            for fd in (self._master, self._slave):
                if fd is not None:
                    with contextlib.suppress(OSError):
                        os.close(fd)
            self._master = self._slave = None
            self._pts = None

    # -- streaming ------------------------------------------------------------------------

    @property
    def faults(self) -> Faults:
        return self.generator.faults

    @faults.setter
    def faults(self, faults: Faults) -> None:
        with self._lock:
            self.generator.faults = faults

    def now_s(self) -> float:
        """Board time: ``clock()``, or seconds since the board was created."""
        if self._clock is not None:
            return self._clock()
        return time.monotonic() - self._t0

    def silence(self, duration_s: float) -> None:
        """A dropout starting now."""
        with self._lock:
            self.generator.silence(self.now_s(), duration_s)

    def freeze(self, *names: str) -> None:
        """Hold these fields (none given: all) at their current value."""
        self.faults = _replace_frozen(self.faults, names or (ALL_FIELDS,))

    def unfreeze(self) -> None:
        self.faults = _replace_frozen(self.faults, ())

    def send(self, values: Mapping[str, float] | Sequence[float] | None = None) -> SentFrame | None:
        """Send one frame now (``values``, or the source's at the board time)."""
        t_s = self.now_s()
        with self._lock:
            if self._master is None:
                return None
            if values is None:
                try:
                    values = self.source(t_s)
                except Exception as exc:  # the simulator's bug must not stop the board
                    self.last_error = exc
                    return None
            made = self.generator.make(t_s, values)
            if made is None:
                return None
            data, record = made
            written = self._write(data)
            fault = record.fault
            if written < len(data):
                self.bytes_dropped += len(data) - written
                fault = fault or "overflow"
            record = SentFrame(
                seq=record.seq,
                t_s=record.t_s,
                values=record.values,
                gps=record.gps,
                intact=record.intact and written == len(data),
                fault=fault,
                garbage_before=record.garbage_before,
                sent_at=time.monotonic(),
            )
            self.history.append(record)
            return record

    def _write(self, data: bytes) -> int:
        assert self._master is not None
        try:
            written = os.write(self._master, data)
        except BlockingIOError:
            written = 0
        self.bytes_written += written
        return written

    def sent(self) -> list[SentFrame]:
        """A copy of the history, oldest first."""
        with self._lock:
            return list(self.history)

    def start(self) -> str:
        """Plug in and, unless ``rate_hz`` is 0, start streaming; return :attr:`path`."""
        path = self.plug()
        if self.rate_hz and self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name="virtual-tiva-c", daemon=True)
            self._thread.start()
        return path

    def stop(self) -> None:
        """Stop streaming and unplug (and remove the board's own link folder)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        self.unplug()
        if self._own_dir is not None:
            with contextlib.suppress(OSError):
                self._own_dir.rmdir()

    def _run(self) -> None:
        period = 1.0 / self.rate_hz
        next_s = time.monotonic()
        while not self._stop.is_set():
            self.send()
            next_s += period
            delay = next_s - time.monotonic()
            if delay < -period:
                next_s = time.monotonic()  # after a stall, resume the rate; no burst
                delay = 0.0
            if delay > 0:
                self._stop.wait(delay)

    def __enter__(self) -> VirtualTivaC:
        self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()


def _replace_frozen(faults: Faults, frozen: tuple[str, ...]) -> Faults:
    return Faults(
        garbage_prob=faults.garbage_prob,
        garbage_len=faults.garbage_len,
        garbage_start_share=faults.garbage_start_share,
        bit_flip_prob=faults.bit_flip_prob,
        truncate_prob=faults.truncate_prob,
        dropout_prob=faults.dropout_prob,
        dropout_s=faults.dropout_s,
        frozen=frozen,
    )


TRACK_CENTRE: Final = (41.75937, -111.81719)
"""Centroid of the 2016 test track (sats_car_ros path.csv), degrees."""
M_PER_DEG_LAT: Final = 111226.0
M_PER_DEG_LON: Final = 82969.0
"""True metres per degree at the track's latitude."""


@dataclass(frozen=True)
class ScriptedProfile:
    """A follower driving round the 400 m track behind a leader: a default state source.

    Car speed ``speed_m_s`` ± ``speed_swing_m_s`` (period ``period_s``); the gap to the car
    ahead ``gap_m`` ± ``gap_swing_m``; position on a circle of the track's length round its
    centre. Values are wire values (wheels raw, ``wheel_scale`` undone).
    """

    speed_m_s: float = 1.0
    speed_swing_m_s: float = 0.3
    gap_m: float = 0.5
    gap_swing_m: float = 0.2
    period_s: float = 10.0
    rear_m: float = 2.0
    track_m: float = 404.9
    wheel_scale: float = -1.0
    altitude_m: float = 1382.0
    _omega: float = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_omega", 2 * math.pi / self.period_s)

    def __call__(self, t_s: float) -> dict[str, float]:
        w = self._omega
        speed = self.speed_m_s + self.speed_swing_m_s * math.sin(w * t_s)
        travelled = self.speed_m_s * t_s + self.speed_swing_m_s / w * (1 - math.cos(w * t_s))
        gap = self.gap_m + self.gap_swing_m * math.sin(w * t_s / 2)
        gap_rate = self.gap_swing_m * w / 2 * math.cos(w * t_s / 2)
        radius = self.track_m / (2 * math.pi)
        theta = travelled / radius  # clockwise from north
        heading = math.degrees(theta + math.pi / 2) % 360.0
        car = {
            "front_distance": gap,
            "front_velocity": gap_rate,
            "rear_distance": self.rear_m,
            "rear_velocity": 0.0,
            "right_distance": travelled,
            "right_velocity": speed,
            "left_distance": travelled,
            "left_velocity": speed,
            "yaw": heading if heading <= 180 else heading - 360,
            "pitch": 0.0,
            "roll": 0.0,
            "rate_x": 0.0,
            "rate_y": 0.0,
            "rate_z": speed / radius,
            "lat": TRACK_CENTRE[0] + radius * math.cos(theta) / M_PER_DEG_LAT,
            "lon": TRACK_CENTRE[1] + radius * math.sin(theta) / M_PER_DEG_LON,
            "alt": self.altitude_m,
            "vel_n": -speed * math.sin(theta),
            "vel_e": speed * math.cos(theta),
            "vel_d": 0.0,
            "accel_x": self.speed_swing_m_s * w * math.cos(w * t_s),
            "accel_y": speed * speed / radius,
            "accel_z": 9.81,
        }
        for name in ("right_distance", "right_velocity", "left_distance", "left_velocity"):
            car[name] /= self.wheel_scale
        return car
