"""Bearing and distance of the car ahead from camera blocks (thesis §3.4).

Bearing θ (degrees, positive clockwise, i.e. to the right of the camera axis):

- ``original``: the calibrated form the 2016 controller used, ``θ = pixy_ofs + pixy_gain·θ_raw``
  with ``θ_raw = atan2(x − W/2, H − y)`` in degrees, the angle of the block seen from the middle
  of the image's bottom edge (thesis eq. 3.1, θ = c·arctan(…), with c = ``pixy_gain``). The
  unpublished driver's exact θ_raw is unknown; this is the form left commented out in
  ``controller.py``.
- ``pinhole``: ``θ = atan((x − cx)/fx)`` with ``fx`` from the horizontal field of view.

Distance ρ (metres) from the plate's height h in pixels:

- geometric, eq. 3.3: ``ρ = a·l / (2·tan(b·h/2))``, ``l`` the plate height (m), ``a``
  dimensionless, ``b`` radians per pixel;
- exponential, eq. 3.5 (the inverse of eq. 3.4, ``h = a·e^(−b·ρ) + c``):
  ``ρ = |−(1/b)·ln((h − c)/a)|``, ``a`` and ``c`` in pixels, ``b`` in 1/m.

The defaults are thesis Table 3.2's least-squares fits (Pixy, 320×200, the 4 × 7 in plate).

Pure: standard library only.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

from .protocol import PIXY_HEIGHT, PIXY_WIDTH, Block

PLATE_HEIGHT_M = 0.1016
"""The thesis' plate: a US motorcycle plate, 4 in tall …"""
PLATE_WIDTH_M = 0.1778
"""… and 7 in wide."""
PLATE_SIGNATURE = 0o12
"""Colour code of the plate: signature 1 (red) beside signature 2 (blue), octal digits."""

MODEL_NONE = 0
MODEL_GEOMETRIC = 1
MODEL_EXPONENTIAL = 2
"""The same numbers as ``sats_car_msgs/BlockInfo`` MODEL_*."""

# Thesis Table 3.2.
TABLE_3_2_GEOMETRIC = (0.2838, 0.0014)
TABLE_3_2_EXPONENTIAL = (75.52, 1.424, 6.154)

PIXY_HFOV_DEG = 75.0
PIXY_VFOV_DEG = 47.0
"""The CMUcam5's lens, as its maker states it."""


@dataclass(frozen=True, slots=True)
class PinholeCamera:
    """An ideal pinhole camera: image size (px) and fields of view (degrees).

    ``vfov_deg`` 0 means square pixels (``fy = fx``). The principal point is the image centre
    in pixel-index coordinates, ``((W − 1)/2, (H − 1)/2)``.
    """

    width: int = PIXY_WIDTH
    height: int = PIXY_HEIGHT
    hfov_deg: float = PIXY_HFOV_DEG
    vfov_deg: float = PIXY_VFOV_DEG

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"image size must be positive, got {self.width}×{self.height}")
        if not 0.0 < self.hfov_deg < 180.0:
            raise ValueError(f"hfov_deg must be in (0, 180), got {self.hfov_deg}")
        if not (self.vfov_deg == 0.0 or 0.0 < self.vfov_deg < 180.0):
            raise ValueError(
                f"vfov_deg must be 0 (square pixels) or in (0, 180), got {self.vfov_deg}"
            )

    @property
    def fx(self) -> float:
        """Horizontal focal length, pixels."""
        return (self.width / 2.0) / math.tan(math.radians(self.hfov_deg) / 2.0)

    @property
    def fy(self) -> float:
        """Vertical focal length, pixels."""
        if self.vfov_deg == 0.0:
            return self.fx
        return (self.height / 2.0) / math.tan(math.radians(self.vfov_deg) / 2.0)

    @property
    def cx(self) -> float:
        return (self.width - 1) / 2.0

    @property
    def cy(self) -> float:
        return (self.height - 1) / 2.0


PIXY_CAMERA = PinholeCamera()


def bearing_original(
    x: float,
    y: float,
    pixy_ofs: float = 0.0,
    pixy_gain: float = 0.55,
    width: int = PIXY_WIDTH,
    height: int = PIXY_HEIGHT,
) -> float:
    """The original's calibrated bearing, degrees: ``pixy_ofs + pixy_gain·atan2(x − W/2, H − y)``.

    Defaults are the original controller's (ofs 0, gain 0.55); its cars bb1/bb9 used −2.5788 and
    0.6178, bb2 0 and 0.5.
    """
    raw = math.degrees(math.atan2(x - width / 2.0, height - y))
    return pixy_ofs + pixy_gain * raw


def bearing_pinhole(x: float, camera: PinholeCamera = PIXY_CAMERA) -> float:
    """Bearing of pixel column ``x`` through a pinhole lens, degrees, positive to the right."""
    return _bearing_pinhole(x, camera.cx, camera.fx)


def _bearing_pinhole(x: float, cx: float, fx: float) -> float:
    # The camera's cx and fx given: ``fx`` takes a tangent each time it is read.
    return math.degrees(math.atan((x - cx) / fx))


class DistanceModel(Protocol):
    """Pixel height of the plate ↔ distance to it."""

    @property
    def model_id(self) -> int: ...

    @property
    def name(self) -> str: ...

    def distance(self, height_px: float) -> float:
        """Distance (m) for a plate ``height_px`` tall; NaN outside the model's domain."""
        ...

    def height(self, distance_m: float) -> float:
        """Pixel height of the plate at ``distance_m``."""
        ...


@dataclass(frozen=True, slots=True)
class GeometricModel:
    """Thesis eq. 3.3: ``ρ = a·l / (2·tan(b·h/2))``; Table 3.2: a 0.2838, b 0.0014 rad/px."""

    a: float = TABLE_3_2_GEOMETRIC[0]
    b: float = TABLE_3_2_GEOMETRIC[1]
    plate_height_m: float = PLATE_HEIGHT_M

    def __post_init__(self) -> None:
        if not (self.a > 0.0 and self.b > 0.0 and self.plate_height_m > 0.0):
            raise ValueError(
                f"geometric model needs a, b and the plate height > 0, got "
                f"a={self.a}, b={self.b}, l={self.plate_height_m}"
            )

    @classmethod
    def for_camera(
        cls, camera: PinholeCamera, plate_height_m: float = PLATE_HEIGHT_M
    ) -> GeometricModel:
        """The uncalibrated physical model: a = 1, b = one pixel's angle (1/fy rad)."""
        return cls(1.0, 1.0 / camera.fy, plate_height_m)

    @property
    def model_id(self) -> int:
        return MODEL_GEOMETRIC

    @property
    def name(self) -> str:
        return "geometric"

    def distance(self, height_px: float) -> float:
        half_angle = self.b * height_px / 2.0
        if not 0.0 < half_angle < math.pi / 2.0:
            return math.nan
        return self.a * self.plate_height_m / (2.0 * math.tan(half_angle))

    def height(self, distance_m: float) -> float:
        if distance_m <= 0.0:
            return math.nan
        return (2.0 / self.b) * math.atan(self.a * self.plate_height_m / (2.0 * distance_m))


@dataclass(frozen=True, slots=True)
class ExponentialModel:
    """Thesis eq. 3.4 ``h = a·e^(−b·ρ) + c`` and its inverse eq. 3.5.

    Table 3.2: a 75.52 px, b 1.424 1/m, c 6.154 px. Heights at or below the asymptote ``c`` have
    no distance (NaN). Above ``a + c`` eq. 3.5's absolute value folds the negative distance back;
    that is the thesis' formula and it is kept, but :func:`range_valid` reports it.
    """

    a: float = TABLE_3_2_EXPONENTIAL[0]
    b: float = TABLE_3_2_EXPONENTIAL[1]
    c: float = TABLE_3_2_EXPONENTIAL[2]

    def __post_init__(self) -> None:
        if not (self.a > 0.0 and self.b > 0.0 and math.isfinite(self.c)):
            raise ValueError(
                f"exponential model needs a > 0, b > 0 and a finite c, got "
                f"a={self.a}, b={self.b}, c={self.c}"
            )

    @property
    def model_id(self) -> int:
        return MODEL_EXPONENTIAL

    @property
    def name(self) -> str:
        return "exponential"

    def distance(self, height_px: float) -> float:
        ratio = (height_px - self.c) / self.a
        if not ratio > 0.0:
            return math.nan
        return abs(-math.log(ratio) / self.b)

    def height(self, distance_m: float) -> float:
        return self.a * math.exp(-self.b * distance_m) + self.c


def make_model(
    name: str,
    a: float | None = None,
    b: float | None = None,
    c: float | None = None,
    plate_height_m: float = PLATE_HEIGHT_M,
) -> GeometricModel | ExponentialModel:
    """A model by name; parameters left ``None`` take Table 3.2's values."""
    if name == "geometric":
        if c is not None:
            raise ValueError("the geometric model (eq. 3.3) has no parameter c")
        ga, gb = TABLE_3_2_GEOMETRIC
        return GeometricModel(ga if a is None else a, gb if b is None else b, plate_height_m)
    if name == "exponential":
        ea, eb, ec = TABLE_3_2_EXPONENTIAL
        return ExponentialModel(
            ea if a is None else a, eb if b is None else b, ec if c is None else c
        )
    raise ValueError(f"unknown distance model {name!r}: use geometric or exponential")


def range_valid(model: DistanceModel, height_px: float) -> bool:
    """True when ``height_px`` is inside the part of the model that the fit describes."""
    return height_px > 0.0 and _range_valid(model, height_px, model.distance(height_px))


def _range_valid(model: DistanceModel, height_px: float, distance_m: float) -> bool:
    # :func:`range_valid` with the model's distance of ``height_px`` already at hand.
    if not (height_px > 0.0 and math.isfinite(distance_m)):
        return False
    if isinstance(model, ExponentialModel):
        return height_px < model.a + model.c
    return True


@dataclass(frozen=True, slots=True)
class TargetChoice:
    """Which block is the plate. ``index`` −1 when there is none."""

    index: int
    confidence: float
    scores: tuple[float, ...]
    """Plate likeness of every block (0 for those that cannot be the plate)."""


def _gauss_log(ratio: float, sigma: float) -> float:
    return math.exp(-0.5 * (math.log(ratio) / sigma) ** 2)


def plate_score(
    block: Block,
    plate_aspect: float,
    signature: int,
    previous: tuple[float, float] | None,
    theta_deg: float,
) -> float:
    """How much a block looks like the plate, 0..1: its :func:`shape_score`, times its
    :func:`continuity` with the previous target when there is one."""
    score = shape_score(block, plate_aspect, signature)
    if previous is None or score == 0.0:
        return score
    return score * continuity(theta_deg, block.range_height_px, previous)


def shape_score(block: Block, plate_aspect: float, signature: int) -> float:
    """How much a block alone looks like the plate, 0..1.

    Candidates are the blocks of the plate's ``signature`` (0: any colour code). A colour code
    whose width/height is between half the plate's (the plate turned 60° away) and 1.15 times
    it scores 1 on shape (a normal block, e.g. from the vertical-edge detector, was shaped by
    its detector and is not judged again); smaller blocks score less.
    """
    if block.height <= 0 or block.width <= 0:
        return 0.0
    if signature == 0 and not block.is_color_code:
        return 0.0
    if signature and block.signature != signature:
        return 0.0
    score = 1.0
    if block.is_color_code:
        aspect = block.width / block.height
        clamped = min(max(aspect, 0.5 * plate_aspect), 1.15 * plate_aspect)
        score = _gauss_log(aspect / clamped, 0.25)
    # A couple of pixels is a speck, not a plate one can range on.
    score *= min(1.0, max(0.0, (block.height - 1.0) / 3.0))
    return score


def continuity(theta_deg: float, height_px: float, previous: tuple[float, float]) -> float:
    """The factor, 0.5..1, of a block at ``theta_deg`` and ``height_px`` tall given the
    previous target's ``(θ deg, h px)``: a block far from its bearing and height is likelier a
    distractor (the car ahead can move, so a jump only halves the score)."""
    prev_theta, prev_height = previous
    near = math.exp(-0.5 * ((theta_deg - prev_theta) / 5.0) ** 2)
    near *= _gauss_log(height_px / prev_height, 0.3) if prev_height > 0 else 1.0
    return 0.5 + 0.5 * near


def choose_target(
    blocks: Sequence[Block],
    thetas: Sequence[float],
    plate_aspect: float = PLATE_WIDTH_M / PLATE_HEIGHT_M,
    signature: int = PLATE_SIGNATURE,
    previous: tuple[float, float] | None = None,
) -> TargetChoice:
    """Pick the plate among the frame's blocks.

    The best :func:`plate_score` wins (the taller block on a tie: the nearer car). Confidence is
    its score, reduced by up to a half when a runner-up looks nearly as good: two plausible
    plates mean one of them is a false positive.
    """
    scores = tuple(
        [plate_score(b, plate_aspect, signature, previous, t)
         for b, t in zip(blocks, thetas, strict=True)]
    )  # fmt: skip
    index, confidence = _rank(scores, [b.range_height_px for b in blocks])
    return TargetChoice(index, confidence, scores)


def _rank(scores: Sequence[float], heights: Sequence[float]) -> tuple[int, float]:
    """:func:`choose_target`'s (index, confidence) of blocks of these scores and heights."""
    if len(scores) == 1:
        # The usual frame, one plate: nothing to rank (the same numbers as the general case).
        (score,) = scores
        if score <= 0.0:
            return -1, 0.0
        return 0, score * (1.0 - 0.5 * 0.0 / score)
    if not scores or max(scores) <= 0.0:
        return -1, 0.0
    order = sorted(range(len(scores)), key=lambda i: (scores[i], heights[i]), reverse=True)
    best = order[0]
    runner_up = scores[order[1]] if len(order) > 1 else 0.0
    return best, scores[best] * (1.0 - 0.5 * runner_up / scores[best])


@dataclass(frozen=True, slots=True)
class FrameEstimate:
    """Everything ``camera/blocks`` carries for one frame."""

    blocks: tuple[Block, ...]
    all_thetas: tuple[float, ...]
    target_index: int
    theta: float
    """Bearing of the target, degrees; NaN when none."""
    distance: float
    """Distance to the target, metres; NaN when none or outside the model."""
    model: int
    confidence: float

    @property
    def target_found(self) -> bool:
        return self.target_index >= 0

    @property
    def target(self) -> Block | None:
        return self.blocks[self.target_index] if self.target_index >= 0 else None


@dataclass(frozen=True, slots=True)
class EstimatorSettings:
    """How a frame's blocks become bearing and distance."""

    camera: PinholeCamera = PIXY_CAMERA
    bearing_model: str = "original"
    pixy_ofs: float = 0.0
    pixy_gain: float = 0.55
    distance_model: GeometricModel | ExponentialModel = ExponentialModel()
    plate_width_m: float = PLATE_WIDTH_M
    plate_height_m: float = PLATE_HEIGHT_M
    plate_signature: int = PLATE_SIGNATURE
    off_axis_correction: bool = False
    """Divide the distance by cos θ (pinhole θ): the height gives depth, not range, off axis."""
    memory_frames: int = 25
    """Frames the previous target is remembered for the continuity score (0.5 s at 50 Hz)."""

    def __post_init__(self) -> None:
        if self.bearing_model not in ("original", "pinhole"):
            raise ValueError(
                f"bearing_model must be original or pinhole, got {self.bearing_model!r}"
            )
        if not (self.plate_width_m > 0.0 and self.plate_height_m > 0.0):
            raise ValueError("plate width and height must be positive")
        if self.memory_frames < 0:
            raise ValueError("memory_frames must be >= 0")


class FrameEstimator:
    """Turns each frame's blocks into a :class:`FrameEstimate`, remembering the last target."""

    def __init__(self, settings: EstimatorSettings | None = None) -> None:
        self.settings = settings or EstimatorSettings()
        self._previous: tuple[float, float] | None = None
        self._frames_since_target = 0

    @property
    def settings(self) -> EstimatorSettings:
        return self._settings

    @settings.setter
    def settings(self, settings: EstimatorSettings) -> None:
        # What every frame would otherwise derive again from the settings (the camera's
        # focal length takes a tangent each time): the camera node and fast mode estimate
        # at 50 Hz per car.
        self._settings = settings
        self._pinhole = settings.bearing_model == "pinhole"
        self._cx, self._fx = settings.camera.cx, settings.camera.fx
        self._plate_aspect = settings.plate_width_m / settings.plate_height_m
        self._known: dict[Block, tuple[float, float, float, float, bool]] = {}

    def bearing(self, block: Block) -> float:
        if self._pinhole:
            return _bearing_pinhole(block.x, self._cx, self._fx)
        s = self._settings
        return bearing_original(
            block.x, block.y, s.pixy_ofs, s.pixy_gain, s.camera.width, s.camera.height
        )

    def distance(self, block: Block) -> float:
        return self._distance(block, self._settings.distance_model.distance(block.range_height_px))

    def _distance(self, block: Block, model_distance_m: float) -> float:
        # :meth:`distance` of ``block``, its model's distance given.
        rho = model_distance_m
        if self._settings.off_axis_correction and math.isfinite(rho):
            rho /= math.cos(math.radians(_bearing_pinhole(block.x, self._cx, self._fx)))
        return rho

    def estimate(self, blocks: Sequence[Block]) -> FrameEstimate:
        blocks = tuple(blocks)
        thetas, index, theta, rho, confidence = self._estimate(blocks)
        model = self._settings.distance_model.model_id if index >= 0 else MODEL_NONE
        return FrameEstimate(blocks, thetas, index, theta, rho, model, confidence)

    def estimate_target(self, blocks: Sequence[Block]) -> tuple[float, float, float]:
        """:meth:`estimate`'s ``(theta, distance, confidence)`` (NaN, NaN, 0 without a
        target), the same step of the tracking state, without the :class:`FrameEstimate`
        (fast mode needs no more, at 50 Hz per car)."""
        _, _, theta, rho, confidence = self._estimate(blocks)
        return theta, rho, confidence

    def _lost(self) -> None:
        # A frame without a target: the previous one is forgotten after memory_frames.
        self._frames_since_target += 1
        if self._frames_since_target > self._settings.memory_frames:
            self._previous = None

    def _estimate(
        self, blocks: Sequence[Block]
    ) -> tuple[tuple[float, ...], int, float, float, float]:
        """(every bearing, target index, its bearing, distance and confidence) of a frame."""
        known, previous = self._known, self._previous
        thetas: tuple[float, ...]
        if len(blocks) == 1:
            # The usual frame, written without the comprehensions (each costs a call).
            block = blocks[0]
            fact = known.get(block) or self._learn(block)
            facts, thetas = [fact], (fact[0],)
            score = fact[1]
            if previous is not None and score != 0.0:
                score *= continuity(fact[0], fact[2], previous)
            index, confidence = _rank((score,), (fact[2],))
        else:
            facts = [known.get(b) or self._learn(b) for b in blocks]
            thetas = tuple([f[0] for f in facts])
            # plate_score: the shape's score, times the continuity with the previous target.
            scores = [
                f[1] * continuity(f[0], f[2], previous)
                if previous is not None and f[1] != 0.0
                else f[1]
                for f in facts
            ]
            index, confidence = _rank(scores, [f[2] for f in facts])
        if index < 0:
            self._lost()
            return thetas, -1, math.nan, math.nan, 0.0
        theta, _, height, rho, valid = facts[index]
        if not valid:
            # Seen but outside what the fit covers: a bearing is still worth something.
            confidence *= 0.3
        self._previous = (theta, height)
        self._frames_since_target = 0
        return thetas, index, theta, rho, confidence

    def _learn(self, block: Block) -> tuple[float, float, float, float, bool]:
        """What a block's estimate needs of it alone (bearing, shape score, height, distance,
        whether the model covers it), kept: the Pixy's integer blocks recur frame after frame
        (a plate at rest in the image), and only the continuity with the previous target
        differs."""
        s = self._settings
        height = block.range_height_px
        model_distance = s.distance_model.distance(height)
        facts = (
            self.bearing(block),
            shape_score(block, self._plate_aspect, s.plate_signature),
            height,
            self._distance(block, model_distance),
            _range_valid(s.distance_model, height, model_distance),
        )
        if len(self._known) >= 4096:
            self._known.clear()
        self._known[block] = facts
        return facts
