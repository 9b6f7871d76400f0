# SPDX-License-Identifier: GPL-3.0-or-later
"""core/camera.ray_setup's kept projection part: a set-up made with the projection's part kept from other
views and sizes is the one made afresh, bit for bit, and the float cross product is numpy's."""

from __future__ import annotations

import numpy as np
from pixel_displacement.core import camera

FIELDS = ("origin0", "origin_dx", "origin_dy", "direction0", "direction_dx", "direction_dy")


def _fresh(view, projection, width, height, start_depth=None):
    camera._projection_rays_kept.clear()
    return camera.ray_setup(view, projection, width, height, start_depth)


def test_a_kept_projection_gives_the_set_up_made_afresh():
    rng = np.random.default_rng(7)
    projections = [
        camera.perspective(50.0, 1.5, 0.01, 1000.0),
        camera.orthographic(4.0, 1.5, -10.0, 100.0),
    ]
    shifted = projections[0].copy()
    shifted[0, 2], shifted[1, 2] = 0.2, -0.1  # lens shift
    projections.append(shifted)
    views = [camera.look_at(rng.normal(size=3) * 5.0, rng.normal(size=3)) for _ in range(4)]
    expected = {}
    for p_index, projection in enumerate(projections):
        for v_index, view in enumerate(views):
            for size in ((64, 48), (7, 3)):
                expected[p_index, v_index, size] = _fresh(view, projection, *size, start_depth=0.5)
    camera._projection_rays_kept.clear()
    for _ in range(2):  # the second round reads every projection's part from what the first kept
        for (p_index, v_index, size), want in expected.items():
            got = camera.ray_setup(views[v_index], projections[p_index], *size, start_depth=0.5)
            for name in FIELDS:
                assert getattr(got, name).tobytes() == getattr(want, name).tobytes(), name
            assert (got.near_depth, got.start_depth, got.perspective) == (
                want.near_depth,
                want.start_depth,
                want.perspective,
            )


def test_the_float_cross_product_is_numpys():
    rng = np.random.default_rng(3)
    for _ in range(200):
        a, b = rng.normal(size=3) * 10.0 ** rng.integers(-8, 8), rng.normal(size=3)
        assert camera._cross(a, b).tobytes() == np.cross(a, b).tobytes()
