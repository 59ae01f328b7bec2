"""Virtual camera for the simulator: the plate of the car ahead through a pinhole lens.

- :class:`PlateView` is where the plate is relative to the camera (range, bearing, relative
  heading, height offset, roll); the simulator computes one per car ahead and frame.
- :func:`project_plate` gives the plate's corners in the image (the renderer draws them).
- :class:`PlateProjector` turns views into the Pixy blocks the camera would send, with pixel
  noise, dropouts and false positives (the thesis saw a red tree and the blue sky).
- :class:`VirtualPixy` sends those blocks over a pseudo-terminal in the Pixy's serial protocol,
  so the camera node reads it exactly as it reads the real camera.

Camera frame: X right, Y down, Z forward (metres); bearing positive clockwise (to the right).
"""

from __future__ import annotations

import contextlib
import errno
import functools
import math
import os
import threading
import time
import tty
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from .estimators import PIXY_CAMERA, PLATE_HEIGHT_M, PLATE_SIGNATURE, PLATE_WIDTH_M, PinholeCamera
from .protocol import TYPE_COLOR_CODE, TYPE_NORMAL, Block, encode_frame

Array = npt.NDArray[np.float64]

IDLE_WORDS = bytes(4)
"""Two zero words: the Pixy has nothing (more) to send (``protocol`` module docstring)."""


@dataclass(frozen=True, slots=True)
class PlateView:
    """The plate of one car ahead as the camera sees it.

    ``range_m``: horizontal distance from the camera to the plate centre. ``bearing_deg``:
    direction of the plate centre, clockwise of the camera axis. ``relative_heading_deg``: the
    car ahead's heading minus ours, clockwise. ``height_offset_m``: plate centre above the
    camera. ``roll_deg``: plate rotated counter-clockwise as seen by the camera (the Pixy's
    colour-code angle).
    """

    range_m: float
    bearing_deg: float = 0.0
    relative_heading_deg: float = 0.0
    height_offset_m: float = 0.0
    roll_deg: float = 0.0


@dataclass(frozen=True, slots=True)
class Plate:
    """The thesis' plate: 7 × 4 in, red (signature 1) left half, blue (signature 2) right half."""

    width_m: float = PLATE_WIDTH_M
    height_m: float = PLATE_HEIGHT_M
    signature: int = PLATE_SIGNATURE


THESIS_PLATE = Plate()


Vec = tuple[float, float, float]


def _plate_frame(view: PlateView, plate: Plate) -> tuple[Vec, Vec, Vec, float, float]:
    """The plate centre and its right and down axes in the camera frame, and its half width and
    height: the corners are ``centre + du·u + dv·v`` for du = ±hw or 0, dv = ±hh.

    Plain floats: fast mode projects a plate per car and tick, where numpy's per-call overhead
    on six points cost ten times the arithmetic. The operations and their order are those of the
    former vector form, so the results agree to the last bit."""
    theta = math.radians(view.bearing_deg)
    psi = math.radians(view.relative_heading_deg)
    roll = math.radians(view.roll_deg)
    centre = (
        view.range_m * math.sin(theta),
        -view.height_offset_m,
        view.range_m * math.cos(theta),
    )
    c_psi, s_psi = math.cos(psi), math.sin(psi)
    c_roll, s_roll = math.cos(roll), math.sin(roll)
    # across = the car ahead's right (cos ψ, 0, −sin ψ), down = (0, 1, 0), rotated by the roll:
    # u = across·cos(roll) − down·sin(roll), v = down·cos(roll) + across·sin(roll).
    u = (c_psi * c_roll, -s_roll, -s_psi * c_roll)
    v = (c_psi * s_roll, c_roll, -s_psi * s_roll)
    return centre, u, v, plate.width_m / 2.0, plate.height_m / 2.0


def _offsets(hw: float, hh: float) -> tuple[tuple[float, float], ...]:
    """(du, dv) of the corners, in :func:`plate_corners_camera`'s row order."""
    return ((-hw, -hh), (0.0, -hh), (hw, -hh), (hw, hh), (0.0, hh), (-hw, hh))


def plate_corners_camera(view: PlateView, plate: Plate = THESIS_PLATE) -> Array:
    """The plate's corners in the camera frame, shape (6, 3).

    Rows: top-left, top-middle, top-right, bottom-right, bottom-middle, bottom-left, left and
    right as seen from behind the car ahead (from the camera).
    """
    (cx, cy, cz), (ux, uy, uz), (vx, vy, vz), hw, hh = _plate_frame(view, plate)
    return np.array(
        [
            (cx + du * ux + dv * vx, cy + du * uy + dv * vy, cz + du * uz + dv * vz)
            for du, dv in _offsets(hw, hh)
        ]
    )


def plate_visible(view: PlateView) -> bool:
    """The camera is in front of the plate's face (the car ahead faces away from us)."""
    if view.range_m <= 0.0:
        return False
    theta = math.radians(view.bearing_deg)
    psi = math.radians(view.relative_heading_deg)
    # The plate's face points along −(the car ahead's forward); the camera must lie on that
    # side: (−sin θ, −cos θ)·(−sin ψ, −cos ψ) > 0.
    return (-math.sin(theta)) * (-math.sin(psi)) + (-math.cos(theta)) * (-math.cos(psi)) > 0.0


@functools.lru_cache(maxsize=16)
def _intrinsics(camera: PinholeCamera) -> tuple[float, float, float, float]:
    """(fx, fy, cx, cy): properties that take a tangent each time, computed once per camera."""
    return camera.fx, camera.fy, camera.cx, camera.cy


def _image_points(
    view: PlateView, camera: PinholeCamera, plate: Plate
) -> tuple[tuple[float, ...], tuple[float, ...]] | None:
    """The u and v of :func:`project_plate`'s corners, or ``None`` as it says."""
    return _corners_uv(
        view.range_m,
        view.bearing_deg,
        view.relative_heading_deg,
        view.height_offset_m,
        view.roll_deg,
        _intrinsics(camera),
        plate,
    )


def _corners(
    c: float, u: float, v: float, hw: float, hh: float
) -> tuple[float, float, float, float, float, float]:
    """One coordinate of the corners ``c + du·u + dv·v`` in :func:`plate_corners_camera`'s
    row order: (−hw, −hh), (0, −hh), (hw, −hh), (hw, hh), (0, hh), (−hw, hh)."""
    a, b = hw * u, hh * v
    left, mid, right = c - a, c + 0.0 * u, c + a
    return left - b, mid - b, right - b, right + b, mid + b, left + b


def _facing(
    r: float, bearing_deg: float, relative_heading_deg: float
) -> tuple[float, float, float, float] | None:
    """(sin θ, cos θ, sin ψ, cos ψ) of a plate in front of the camera and facing it, else
    ``None`` (:func:`plate_visible`, each sine taken once)."""
    if r <= 0.0:
        return None
    theta = math.radians(bearing_deg)
    psi = math.radians(relative_heading_deg)
    s_t, c_t = math.sin(theta), math.cos(theta)
    s_psi, c_psi = math.sin(psi), math.cos(psi)
    # plate_visible's (−sin θ)(−sin ψ) + (−cos θ)(−cos ψ), whose negations cancel exactly.
    if not s_t * s_psi + c_t * c_psi > 0.0:
        return None
    return s_t, c_t, s_psi, c_psi


def _corners_uv(
    r: float,
    bearing_deg: float,
    relative_heading_deg: float,
    height_offset_m: float,
    roll_deg: float,
    intrinsics: tuple[float, float, float, float],
    plate: Plate,
) -> tuple[tuple[float, ...], tuple[float, ...]] | None:
    """:func:`_image_points` of a view given by its fields.

    :func:`plate_visible`, :func:`_plate_frame` and the corners of
    :func:`plate_corners_camera` in one pass, each sine taken once and the corners written
    out (fast mode projects a plate per car and tick): the same operations on the same values
    as those functions, so the same bits. A corner is ``c + du·u + dv·v`` with du = −hw, 0, hw
    and dv = ±hh; ``(−hw)·u`` is exactly ``−(hw·u)``, so the products are taken once.
    """
    facing = _facing(r, bearing_deg, relative_heading_deg)
    if facing is None:
        return None
    s_t, c_t, s_psi, c_psi = facing
    roll = math.radians(roll_deg)
    c_roll, s_roll = math.cos(roll), math.sin(roll)
    cx, cy, cz = r * s_t, -height_offset_m, r * c_t
    ux, uy, uz = c_psi * c_roll, -s_roll, -s_psi * c_roll
    vx, vy, vz = c_psi * s_roll, c_roll, -s_psi * s_roll
    hw, hh = plate.width_m / 2.0, plate.height_m / 2.0
    z0, z1, z2, z3, z4, z5 = _corners(cz, uz, vz, hw, hh)
    if z0 < 0.01 or z1 < 0.01 or z2 < 0.01 or z3 < 0.01 or z4 < 0.01 or z5 < 0.01:
        return None
    fx, fy, px, py = intrinsics
    x0, x1, x2, x3, x4, x5 = _corners(cx, ux, vx, hw, hh)
    y0, y1, y2, y3, y4, y5 = _corners(cy, uy, vy, hw, hh)
    us = (px + fx * x0 / z0, px + fx * x1 / z1, px + fx * x2 / z2,
          px + fx * x3 / z3, px + fx * x4 / z4, px + fx * x5 / z5)  # fmt: skip
    vs = (py + fy * y0 / z0, py + fy * y1 / z1, py + fy * y2 / z2,
          py + fy * y3 / z3, py + fy * y4 / z4, py + fy * y5 / z5)  # fmt: skip
    return us, vs


def _level_box(
    r: float,
    bearing_deg: float,
    relative_heading_deg: float,
    intrinsics: tuple[float, float, float, float],
    plate: Plate,
) -> tuple[float, float, float, float] | None:
    """(left, right, top, bottom) of :func:`_corners_uv`'s points for a plate level with the
    camera (no height offset, no roll: fast mode's plates), or ``None`` as it says.

    The same bits with a third of the arithmetic. With ``roll = 0`` and ``height = 0`` every
    term that :func:`_corners_uv` multiplies by ``sin(roll)`` or by the zero height is a
    signed zero, which adds nothing to a non-zero coordinate (and a zero coordinate gives the
    principal point either way): the corners' depths are ``cz`` and ``cz ∓ hw·sin ψ``, each
    twice (top and bottom), their x likewise, and their y exactly ``∓hh``. So the top edge is
    ``py − fy·hh/z`` of the nearest depth and the bottom ``py + fy·hh/z`` of it, rounding
    being monotonic (``tests/pixy/test_pixy_level_projection_golden.py``).
    """
    facing = _facing(r, bearing_deg, relative_heading_deg)
    if facing is None:
        return None
    s_t, c_t, s_psi, c_psi = facing
    hw = plate.width_m / 2.0
    cx, cz = r * s_t, r * c_t
    ax, az = hw * c_psi, hw * -s_psi
    z_l, z_r = cz - az, cz + az
    # min and max written out (the same values): the builtins cost more than the arithmetic.
    near = cz if cz < z_l else z_l
    near = z_r if z_r < near else near
    if near < 0.01:
        return None
    fx, fy, px, py = intrinsics
    u_l, u_m, u_r = px + fx * (cx - ax) / z_l, px + fx * cx / cz, px + fx * (cx + ax) / z_r
    q = fy * (plate.height_m / 2.0) / near
    left = u_m if u_m < u_l else u_l
    right = u_m if u_m > u_l else u_l
    left = u_r if u_r < left else left
    right = u_r if u_r > right else right
    return left, right, py - q, py + q


def project_plate(
    view: PlateView, camera: PinholeCamera = PIXY_CAMERA, plate: Plate = THESIS_PLATE
) -> Array | None:
    """Image coordinates (u, v) of :func:`plate_corners_camera`'s corners, shape (6, 2).

    ``None`` when the plate faces away or any corner is behind (or within 1 cm of) the lens.
    Coordinates are pixel-index based: (0, 0) is the centre of the top-left pixel.
    """
    uv = _image_points(view, camera, plate)
    return None if uv is None else np.column_stack(uv)


@dataclass(frozen=True, slots=True)
class PixyNoise:
    """What makes the virtual Pixy imperfect (all per frame).

    ``edge_sigma_px``: standard deviation of each box edge. ``dropout``: probability a visible
    plate is missed. ``false_positive``: probability of one false block in a frame; of those,
    ``false_cc_share`` are colour codes (the red tree against the blue sky), the rest normal
    red or blue blobs. ``min_area_px``: smaller blocks are not reported (PixyMon's default 20).
    """

    edge_sigma_px: float = 0.5
    dropout: float = 0.0
    false_positive: float = 0.0
    false_cc_share: float = 0.5
    min_area_px: float = 20.0

    def __post_init__(self) -> None:
        for name in ("dropout", "false_positive", "false_cc_share"):
            p = getattr(self, name)
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"{name} is a probability, got {p}")
        if self.edge_sigma_px < 0.0 or self.min_area_px < 0.0:
            raise ValueError("edge_sigma_px and min_area_px must be >= 0")


NO_NOISE = PixyNoise(edge_sigma_px=0.0, min_area_px=0.0)


class PlateProjector:
    """Views of plates → the Pixy blocks of one frame, with :class:`PixyNoise`.

    ``draw_ahead``: draw the edge jitter of that many plates in one call of :attr:`rng`
    instead of one call per plate (fast mode projects a plate per car and tick). The blocks
    are the same, since the generator gives the same numbers in one draw as in several, but
    only while nothing else draws from it in between: without dropouts and false positives.
    """

    def __init__(
        self,
        camera: PinholeCamera = PIXY_CAMERA,
        noise: PixyNoise = NO_NOISE,
        plate: Plate = THESIS_PLATE,
        seed: int | None = None,
        draw_ahead: int = 0,
    ) -> None:
        if draw_ahead < 0:
            raise ValueError(f"draw_ahead must be >= 0, got {draw_ahead}")
        if draw_ahead and (noise.dropout or noise.false_positive):
            raise ValueError("draw_ahead needs a noise without dropouts and false positives")
        self.camera = camera
        self.noise = noise
        self.plate = plate
        self.rng = np.random.default_rng(seed)
        self._draw_ahead = draw_ahead
        self._normals: list[float] = []  # standard normals drawn ahead, used from _next on
        self._next = 0
        self._intrinsics_of: tuple[PinholeCamera, tuple[float, float, float, float]] | None = None
        # Blocks are values: a plate at rest in the image gives the same one frame after
        # frame, which is looked up instead of built again (a frozen dataclass is slow to make).
        self._blocks: dict[tuple[int, int, int, int, int, int], Block] = {}

    def plate_block(self, view: PlateView) -> Block | None:
        """The colour-code block of one plate, or ``None`` when out of view or too small."""
        return self._plate_block(
            view.range_m,
            view.bearing_deg,
            view.relative_heading_deg,
            view.height_offset_m,
            view.roll_deg,
        )

    def _plate_block(
        self,
        range_m: float,
        bearing_deg: float,
        relative_heading_deg: float,
        height_offset_m: float,
        roll_deg: float,
    ) -> Block | None:
        camera = self.camera
        cached = self._intrinsics_of
        if cached is None or cached[0] is not camera:
            cached = self._intrinsics_of = (camera, _intrinsics(camera))
        if height_offset_m == 0.0 and roll_deg == 0.0:
            box = _level_box(range_m, bearing_deg, relative_heading_deg, cached[1], self.plate)
            if box is None:
                return None
            left, right, top, bottom = box
        else:
            uv = _corners_uv(
                range_m, bearing_deg, relative_heading_deg, height_offset_m, roll_deg,
                cached[1], self.plate,
            )  # fmt: skip
            if uv is None:
                return None
            us, vs = uv
            left, right, top, bottom = min(us), max(us), min(vs), max(vs)
        noise = self.noise
        sigma = noise.edge_sigma_px
        if sigma > 0.0:
            if self._draw_ahead:
                i = self._next
                if i == len(self._normals):
                    self._normals = self.rng.standard_normal(4 * self._draw_ahead).tolist()
                    i = 0
                z0, z1, z2, z3 = self._normals[i : i + 4]
                self._next = i + 4
                # Generator.normal(0, sigma) is 0 + sigma * (a standard normal), in doubles.
                j0, j1 = 0.0 + sigma * z0, 0.0 + sigma * z1
                j2, j3 = 0.0 + sigma * z2, 0.0 + sigma * z3
            else:
                j0, j1, j2, j3 = self.rng.normal(0.0, sigma, 4).tolist()
            left, right, top, bottom = left + j0, right + j1, top + j2, bottom + j3
        # The camera only reports the part of the plate inside the image.
        w, h = camera.width, camera.height
        # max(left, -0.5), min(right, w - 0.5) and so on, written out (the same values).
        left = -0.5 if left < -0.5 else left
        top = -0.5 if top < -0.5 else top
        right = w - 0.5 if w - 0.5 < right else right
        bottom = h - 0.5 if h - 0.5 < bottom else bottom
        width, height = right - left, bottom - top
        if width < 1.0 or height < 1.0 or width * height < noise.min_area_px:
            return None
        key = (
            self.plate.signature,
            _pixel(round((left + right) / 2.0), w),
            _pixel(round((top + bottom) / 2.0), h),
            round(width),
            round(height),
            round(roll_deg),
        )
        block = self._blocks.get(key)
        if block is None:
            if len(self._blocks) >= 4096:
                self._blocks.clear()
            block = self._blocks[key] = Block(TYPE_COLOR_CODE, *key)
        return block

    def false_block(self) -> Block:
        """One false positive: a red tree, a patch of blue sky, or the two side by side."""
        cam = self.camera
        rng = self.rng
        if rng.random() < self.noise.false_cc_share:
            height = float(rng.uniform(0.03, 0.4) * cam.height)
            width = height * float(np.exp(rng.uniform(np.log(0.3), np.log(6.0))))
            kind, signature = TYPE_COLOR_CODE, PLATE_SIGNATURE
        else:
            height = float(rng.uniform(0.05, 0.5) * cam.height)
            width = float(rng.uniform(0.05, 0.8) * cam.width)
            kind, signature = TYPE_NORMAL, int(rng.integers(1, 3))
        width = min(max(width, 2.0), cam.width)
        height = min(max(height, 2.0), cam.height)
        x = float(rng.uniform(width / 2.0, cam.width - width / 2.0))
        # Trees and sky sit in the upper part of the picture.
        y = float(rng.uniform(height / 2.0, max(height / 2.0, 0.6 * cam.height)))
        return Block(
            kind,
            signature,
            int(np.clip(round(x), 0, cam.width - 1)),
            int(np.clip(round(y), 0, cam.height - 1)),
            round(width),
            round(height),
            int(rng.integers(-30, 31)) if kind == TYPE_COLOR_CODE else 0,
        )

    def project_frame(self, views: Sequence[PlateView]) -> list[Block]:
        """Every block of one frame: the visible plates (nearest first), then a false positive.

        The Pixy sends the biggest blocks first; the nearest plate is the biggest.
        """
        blocks: list[Block] = []
        for view in sorted(views, key=_range) if len(views) > 1 else views:
            if self.noise.dropout and self.rng.random() < self.noise.dropout:
                continue
            block = self.plate_block(view)
            if block is not None:
                blocks.append(block)
        return self._false_positive(blocks)

    def project_one(
        self, range_m: float, bearing_deg: float = 0.0, relative_heading_deg: float = 0.0
    ) -> list[Block]:
        """:meth:`project_frame` of the one plate ``PlateView(range_m, bearing_deg,
        relative_heading_deg)``, without building the view (fast mode: a plate per car and
        tick)."""
        blocks: list[Block] = []
        noise = self.noise
        if not (noise.dropout and self.rng.random() < noise.dropout):
            block = self._plate_block(range_m, bearing_deg, relative_heading_deg, 0.0, 0.0)
            if block is not None:
                blocks.append(block)
        return self._false_positive(blocks)

    def _false_positive(self, blocks: list[Block]) -> list[Block]:
        if self.noise.false_positive and self.rng.random() < self.noise.false_positive:
            blocks.append(self.false_block())
        return blocks


def _pixel(i: int, size: int) -> int:
    """``min(max(i, 0), size - 1)``."""
    i = 0 if i < 0 else i
    return size - 1 if size - 1 < i else i


def _range(view: PlateView) -> float:
    return view.range_m


@dataclass(slots=True)
class VirtualPixyStats:
    frames_written: int = 0
    """Frames that carried at least one block (an empty frame sends nothing)."""
    bytes_written: int = 0
    bytes_dropped: int = 0
    """Bytes the pseudo-terminal would not take (nobody reading): a UART overrun."""
    last_blocks: list[Block] = field(default_factory=list)


class VirtualPixy:
    """A Pixy on a pseudo-terminal: open :attr:`port` with pyserial like the real camera.

    Feed it per frame with :meth:`write_frame` (the simulator's clock: a simulator on
    simulated time calls it once per camera frame of its own steps), or let :meth:`start`
    send :meth:`set_views`' plates at ``rate_hz`` from a real-time thread (``sats-pixy
    virtual``, benches). :meth:`write_raw` injects any bytes (line noise) between frames.
    """

    def __init__(self, projector: PlateProjector | None = None, rate_hz: float = 50.0) -> None:
        if rate_hz <= 0.0:
            raise ValueError(f"rate_hz must be positive, got {rate_hz}")
        self.projector = projector or PlateProjector()
        self.rate_hz = rate_hz
        self.stats = VirtualPixyStats()
        self._master, self._slave = os.openpty()
        # Raw: the line discipline must not turn 0x0D into 0x0A or swallow XON/XOFF bytes.
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)
        self.port = os.ttyname(self._slave)
        self._lock = threading.Lock()
        self._views: list[PlateView] = []
        self._hook: Callable[[], None] | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._closed = False

    def __enter__(self) -> VirtualPixy:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def set_views(self, views: Sequence[PlateView]) -> None:
        with self._lock:
            self._views = list(views)

    def set_before_frame(self, hook: Callable[[], None] | None) -> None:
        """Call ``hook`` in the sending thread before each frame (e.g. to inject garbage)."""
        with self._lock:
            self._hook = hook

    def write_raw(self, data: bytes) -> int:
        """Write bytes to the line as they are; returns how many the terminal took."""
        with self._lock:
            return self._write(data)

    def write_frame(
        self, views: Sequence[PlateView] | None = None, end_with_idle: bool = False
    ) -> list[Block]:
        """Project ``views`` (default: those of :meth:`set_views`) and send one frame.

        ``end_with_idle``: follow the frame with the camera's idle words (two zero words,
        "nothing more to send"), which end the frame at the reader at once; otherwise it ends
        at the next frame or when the line has been quiet for the reader's frame gap (a few
        milliseconds of real time per frame, which a simulator stepping as fast as it can
        should not wait for).
        """
        with self._lock:
            if views is None:
                views = self._views
            blocks = self.projector.project_frame(views)
            data = encode_frame(blocks)
            if data:
                self._write(data + IDLE_WORDS if end_with_idle else data)
                self.stats.frames_written += 1
            self.stats.last_blocks = blocks
            return blocks

    def _write(self, data: bytes) -> int:
        view = memoryview(data)
        sent = 0
        while sent < len(view):
            try:
                sent += os.write(self._master, view[sent:])
            except OSError as exc:
                if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK, errno.EIO):
                    break
                raise
        self.stats.bytes_written += sent
        self.stats.bytes_dropped += len(view) - sent
        return sent

    def start(self) -> None:
        """Send frames at ``rate_hz`` from a background thread until :meth:`stop`."""
        if self._thread is not None:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="virtual-pixy", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        period = 1.0 / self.rate_hz
        next_frame = time.monotonic()
        while not self._stop.is_set():
            with self._lock:
                hook = self._hook
            if hook is not None:
                hook()
            self.write_frame()
            next_frame += period
            delay = next_frame - time.monotonic()
            if delay < -period:
                next_frame = time.monotonic()  # fell behind (loaded machine): do not burst
            elif delay > 0.0:
                self._stop.wait(delay)

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None

    def close(self) -> None:
        if self._closed:
            return
        self.stop()
        self._closed = True
        for fd in (self._master, self._slave):
            with contextlib.suppress(OSError):
                os.close(fd)
