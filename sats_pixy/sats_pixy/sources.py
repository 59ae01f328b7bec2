"""Block sources for the camera node: the Pixy over a serial line, or OpenCV on a webcam.

Both give :class:`Frame` objects from :meth:`read_frame`, which waits at most ``timeout``
seconds and returns ``None`` when no frame came (a Pixy that sees nothing sends nothing).
They raise :class:`SourceError` when the device fails; the node then closes
and reopens them.
"""

from __future__ import annotations

import os
import select
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from .protocol import Block, PixyDecoder

READ_CHUNK = 4096


class SourceError(RuntimeError):
    """A camera source could not be opened or stopped delivering; one line for the user."""


@dataclass(frozen=True, slots=True)
class Frame:
    """One camera frame's blocks and when it was received (``time.monotonic()``)."""

    blocks: tuple[Block, ...]
    received: float


class BlockSource(Protocol):
    description: str

    def open(self) -> None: ...

    def read_frame(self, timeout: float) -> Frame | None: ...

    def counters(self) -> dict[str, int]: ...

    def close(self) -> None: ...


def _serial_factory(port: str, baud: int) -> Any:
    import serial  # type: ignore[import-untyped]  # noqa: PLC0415 - only real ports need it

    return serial.Serial(port, baudrate=baud, timeout=0.0)


class PixySerialSource:
    """The Pixy CMUcam5 on a UART (pyserial), decoded by :class:`PixyDecoder`.

    A frame is handed over when the next one starts or when the line has been quiet for
    ``frame_gap`` seconds, whichever comes first.
    """

    def __init__(
        self,
        port: str,
        baud: int = 19200,
        frame_gap: float = 0.004,
        serial_factory: Callable[[str, int], Any] = _serial_factory,
    ) -> None:
        self.port = port
        self.baud = baud
        self.frame_gap = frame_gap
        self.description = f"Pixy on {port} at {baud} baud"
        self._factory = serial_factory
        self._serial: Any = None
        self.decoder = PixyDecoder()
        self._frames: deque[Frame] = deque()

    def open(self) -> None:
        if self._serial is not None:
            return
        try:
            self._serial = self._factory(self.port, self.baud)
        except Exception as exc:  # pyserial raises SerialException, OSError or ValueError
            raise SourceError(f"cannot open {self.port}: {_reason(exc)}") from exc
        self._serial.timeout = self.frame_gap

    def read_frame(self, timeout: float) -> Frame | None:
        if self._serial is None:
            raise SourceError(f"{self.port} is not open")
        deadline = time.monotonic() + timeout
        fileno = getattr(self._serial, "fileno", None)
        if fileno is not None:
            return self._read_frame_fd(fileno(), deadline)
        while True:
            if self._frames:
                return self._frames.popleft()
            try:
                waiting = self._serial.in_waiting
                data = self._serial.read(max(1, waiting))
            except Exception as exc:
                raise SourceError(f"reading {self.port} failed: {_reason(exc)}") from exc
            now = time.monotonic()
            # No byte for frame_gap: the camera finished its frame (or has nothing to say).
            done = self.decoder.feed(data) if data else self.decoder.flush()
            self._frames.extend(Frame(blocks, now) for blocks in done)
            if not self._frames and now >= deadline:
                return None

    def _read_frame_fd(self, fd: int, deadline: float) -> Frame | None:
        """``read_frame`` on the port's descriptor: between frames one ``select`` until a byte
        comes or the deadline (pyserial's read woke every ``frame_gap`` to find the line quiet,
        and costs several times this in Python, at 50 frames a second on the car's core);
        inside a frame, ``frame_gap`` of silence ends it, as before."""
        while True:
            if self._frames:
                return self._frames.popleft()
            in_frame = self.decoder.in_frame
            wait = self.frame_gap if in_frame else max(0.0, deadline - time.monotonic())
            try:
                ready = select.select([fd], [], [], wait)[0]
                data = os.read(fd, READ_CHUNK) if ready else b""
            except OSError as exc:
                raise SourceError(f"reading {self.port} failed: {_reason(exc)}") from exc
            if ready and not data:
                raise SourceError(f"reading {self.port} failed: the device went away")
            now = time.monotonic()
            done = self.decoder.feed(data) if data else self.decoder.flush()
            self._frames.extend(Frame(blocks, now) for blocks in done)
            if not self._frames and now >= deadline and not (in_frame and data):
                return None

    def counters(self) -> dict[str, int]:
        return self.decoder.counters.as_dict()

    def close(self) -> None:
        if self._serial is not None:
            try:
                self._serial.close()
            finally:
                self._serial = None


class Detector(Protocol):
    def detect(self, frame: Any) -> list[Block]: ...


class OpenCvSource:
    """Frames from a :class:`~sats_pixy.vision.WebcamSource`, blocks from a detector."""

    def __init__(
        self,
        device: str,
        width: int,
        height: int,
        fps: float,
        detector: Detector,
    ) -> None:
        self.device = device
        self.width, self.height, self.fps = width, height, fps
        self.detector = detector
        self.description = f"OpenCV camera {device} with {type(detector).__name__}"
        self._camera: Any = None
        self._next_frame = 0.0
        self._counts = {"frames": 0, "blocks": 0, "read_failures": 0}
        self._failures_in_row = 0

    def open(self) -> None:
        if self._camera is None:
            from .vision import WebcamSource  # noqa: PLC0415 - keeps cv2 off the Pixy path

            self._camera = WebcamSource(self.device, self.width, self.height, self.fps)

    def read_frame(self, timeout: float) -> Frame | None:
        if self._camera is None:
            raise SourceError(f"camera {self.device} is not open")
        # A webcam paces itself; a video file would otherwise play as fast as it decodes.
        wait = self._next_frame - time.monotonic()
        if wait > 0.0:
            time.sleep(min(wait, timeout))
            if wait > timeout:
                return None
        self._next_frame = max(self._next_frame, time.monotonic()) + 1.0 / self.fps
        got = self._camera.read()
        if got is None:
            self._counts["read_failures"] += 1
            self._failures_in_row += 1
            if self._failures_in_row > 3 * max(1.0, self.fps):
                raise SourceError(f"camera {self.device} stopped delivering frames")
            time.sleep(min(timeout, 0.05))
            return None
        stamp, image = got
        if image.shape[1] != self.width or image.shape[0] != self.height:
            raise SourceError(
                f"camera {self.device} delivers {image.shape[1]}×{image.shape[0]}, "
                f"not the configured {self.width}×{self.height}: set opencv.width/height"
            )
        blocks = tuple(self.detector.detect(image))
        self._counts["frames"] += 1
        self._counts["blocks"] += len(blocks)
        self._failures_in_row = 0
        return Frame(blocks, stamp)

    def counters(self) -> dict[str, int]:
        return dict(self._counts)

    def close(self) -> None:
        self._failures_in_row = 0
        if self._camera is not None:
            self._camera.close()
            self._camera = None


def _reason(exc: BaseException) -> str:
    code = getattr(exc, "errno", None)
    if isinstance(code, int) and code > 0:
        return os.strerror(code)
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__
