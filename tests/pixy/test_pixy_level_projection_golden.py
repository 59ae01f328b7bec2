"""The level plate's box (``virtual._level_box``, fast mode's projection) is, to the last bit,
the box of the general projection's six corners (``virtual._corners_uv``)."""

from __future__ import annotations

import numpy as np

from sats_pixy.virtual import PIXY_CAMERA, THESIS_PLATE, _corners_uv, _intrinsics, _level_box


def test_level_box_is_the_general_corners_box() -> None:
    intrinsics = _intrinsics(PIXY_CAMERA)
    rng = np.random.default_rng(7)
    boxes = hidden = 0
    for _ in range(60000):
        r = float(rng.choice([rng.uniform(-0.1, 10.0), rng.uniform(0.0, 0.2), 0.0]))
        bearing = float(rng.choice([rng.uniform(-90.0, 90.0), 0.0, rng.uniform(-200.0, 200.0)]))
        heading = float(
            rng.choice([rng.uniform(-180.0, 180.0), 0.0, -0.0, 90.0, rng.uniform(-100.0, -80.0)])
        )
        general = _corners_uv(r, bearing, heading, 0.0, 0.0, intrinsics, THESIS_PLATE)
        level = _level_box(r, bearing, heading, intrinsics, THESIS_PLATE)
        if general is None:
            assert level is None, (r, bearing, heading)
            hidden += 1
            continue
        us, vs = general
        assert level == (min(us), max(us), min(vs), max(vs)), (r, bearing, heading)
        boxes += 1
    assert boxes > 10000 and hidden > 10000
