"""The shortcuts fast mode takes through the camera's code give what the general paths give.

Fast mode projects one plate per car and tick without building a ``PlateView``
(``PlateProjector.project_one``), draws the pixel jitter of many frames at once
(``draw_ahead``) and takes only the target's bearing, distance and confidence from the
estimator (``FrameEstimator.estimate_target``). Each is compared here with the path the SIL and
the camera node take, on views and frames far from fast mode's own (turned, off-axis, several
plates, empty frames), so the golden digests of ``test_fast_golden.py`` are not the only check.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sats_pixy.estimators import EstimatorSettings, FrameEstimator, choose_target, range_valid
from sats_pixy.protocol import TYPE_COLOR_CODE, TYPE_NORMAL, Block
from sats_pixy.virtual import PixyNoise, PlateProjector, PlateView


def views(count: int, seed: int = 5) -> list[PlateView]:
    rng = np.random.default_rng(seed)
    return [
        PlateView(
            float(rng.uniform(0.05, 6.0)),
            float(rng.uniform(-45.0, 45.0)),
            float(rng.uniform(-120.0, 120.0)),
        )
        for _ in range(count)
    ]


def test_project_one_is_project_frame_of_that_one_plate() -> None:
    noise = PixyNoise(edge_sigma_px=0.7, dropout=0.2, false_positive=0.3)
    one, frame = PlateProjector(noise=noise, seed=3), PlateProjector(noise=noise, seed=3)
    got = [one.project_one(v.range_m, v.bearing_deg, v.relative_heading_deg) for v in views(800)]
    want = [frame.project_frame([v]) for v in views(800)]
    assert got == want
    assert sum(len(f) == 0 for f in got) > 50 and sum(len(f) == 2 for f in got) > 50


@pytest.mark.parametrize("ahead", [1, 3, 256])
def test_jitter_drawn_ahead_is_the_jitter_drawn_frame_by_frame(ahead: int) -> None:
    """The same blocks whatever the batch (1: a refill every plate, 3: refills mid-run)."""
    plain = PlateProjector(noise=PixyNoise(), seed=8)
    batched = PlateProjector(noise=PixyNoise(), seed=8, draw_ahead=ahead)
    got = [batched.plate_block(v) for v in views(1500)]
    want = [plain.plate_block(v) for v in views(1500)]
    assert got == want
    assert sum(b is not None for b in got) > 300
    # The jitter moved the boxes: the comparison covers the drawn numbers, not only geometry.
    exact = PlateProjector(noise=PixyNoise(edge_sigma_px=0.0))
    assert got != [exact.plate_block(v) for v in views(1500)]


def test_draw_ahead_refuses_a_noise_that_draws_between_plates() -> None:
    for noise in (PixyNoise(dropout=0.1), PixyNoise(false_positive=0.1)):
        with pytest.raises(ValueError, match="draw_ahead"):
            PlateProjector(noise=noise, draw_ahead=4)
    with pytest.raises(ValueError, match="draw_ahead"):
        PlateProjector(draw_ahead=-1)


def frames(count: int) -> list[list[Block]]:
    """Plates, false targets beside them, specks and empty frames."""
    rng = np.random.default_rng(11)
    out: list[list[Block]] = []
    for _ in range(count):
        blocks = []
        for _ in range(int(rng.integers(0, 4))):
            kind = TYPE_COLOR_CODE if rng.random() < 0.8 else TYPE_NORMAL
            h = int(rng.integers(1, 60))
            w = max(1, round(h * float(rng.uniform(0.3, 3.0))))
            signature = 0o12 if rng.random() < 0.85 else 0o21
            x, y = int(rng.integers(0, 320)), int(rng.integers(0, 200))
            blocks.append(Block(kind, signature, x, y, w, h, int(rng.integers(-20, 21))))
        out.append(blocks)
    return out


@pytest.mark.parametrize(
    "settings",
    [
        EstimatorSettings(bearing_model="pinhole"),
        EstimatorSettings(),
        EstimatorSettings(bearing_model="pinhole", off_axis_correction=True, memory_frames=2),
    ],
)
def test_estimate_target_is_the_estimates_target(settings: EstimatorSettings) -> None:
    full, target = FrameEstimator(settings), FrameEstimator(settings)
    found = 0
    for blocks in frames(1500):
        e = full.estimate(blocks)
        theta, distance, confidence = target.estimate_target(blocks)
        assert (theta, confidence) == (e.theta, e.confidence) or (
            math.isnan(theta) and math.isnan(e.theta) and confidence == e.confidence
        )
        assert distance == e.distance or (math.isnan(distance) and math.isnan(e.distance))
        found += e.target_found
    assert 300 < found < 1400  # frames with and without a target


def test_blocks_looked_up_give_what_choose_target_and_the_models_give() -> None:
    """The estimator keeps what it needs of each block (``FrameEstimator._learn``): recurring
    frames (its hits) give what the general functions give from scratch, the tracking state
    too: frames of one and of two blocks, a block that is no plate, the memory running out."""
    rng = np.random.default_rng(21)
    pool = [
        Block(TYPE_COLOR_CODE, 0o12, int(x), int(y), int(w), int(h), 0)
        for x, y, w, h in zip(
            rng.integers(150, 170, 12),
            rng.integers(95, 100, 12),
            rng.integers(24, 28, 12),
            rng.integers(10, 17, 12),
            strict=True,
        )
    ] + [Block(TYPE_COLOR_CODE, 0o21, 160, 99, 26, 15, 0), Block(TYPE_NORMAL, 1, 40, 20, 9, 9)]
    settings = EstimatorSettings(bearing_model="pinhole", memory_frames=2)
    estimator = FrameEstimator(settings)
    previous: tuple[float, float] | None = None
    since = lost = 0
    for _ in range(6000):
        frame = [pool[int(i)] for i in rng.integers(0, len(pool), 1 + int(rng.random() < 0.2))]
        thetas = [estimator.bearing(b) for b in frame]
        choice = choose_target(frame, thetas, previous=previous)
        theta, distance, confidence = estimator.estimate_target(frame)
        if choice.index < 0:
            assert math.isnan(theta) and math.isnan(distance) and confidence == 0.0
            since, lost = since + 1, lost + 1
            previous = None if since > settings.memory_frames else previous
        else:
            block = frame[choice.index]
            height = block.range_height_px
            valid = range_valid(settings.distance_model, height)
            assert theta == thetas[choice.index]
            assert confidence == choice.confidence * (1.0 if valid else 0.3)
            assert distance == settings.distance_model.distance(height)
            previous, since = (theta, height), 0
        assert estimator._previous == previous
    assert 300 < lost < 2000
    assert 0 < len(estimator._known) <= len(pool)  # it looked up, and it recurred
