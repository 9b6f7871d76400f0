# SPDX-License-Identifier: GPL-3.0-or-later
"""The viewport's debug views drawn by draw_view: the colour each pixel must have is computed
from the offscreen API's buffers for the same camera through debug_views.ramp (the shader's
ramp in numpy), drawn only where the surface is, at its depth."""

from __future__ import annotations

import gpu
import numpy as np
import pytest
from pixel_displacement.render import (
    accuracy,
    debug_views,
    offscreen,
    scene_cache,
    scene_reading,
    shaders,
    viewport,
)
from test_viewport import H, W, make_camera, make_scene, offscreen_target, read_color, scene, view_for  # noqa: F401

pytestmark = pytest.mark.compat


def _frame(view, depsgraph, clear_depth: float = 1.0) -> np.ndarray:
    target = offscreen_target()
    with target.bind():
        gpu.state.active_framebuffer_get().clear(color=(0.0, 0.0, 0.0, 0.0), depth=clear_depth)
    assert viewport.draw_view(view.view_matrix, view.projection, (W, H), depsgraph, target=target) == 1
    got = read_color(target)
    target.free()
    return got


def _expected(mode: str, result, view, corners, block: int, surfaces, settings) -> np.ndarray:
    rows, cols = np.mgrid[0:H, 0:W]
    if mode == "STEPS":
        fetches = result.fetches.copy()
        if result.intervals is not None:  # pass 1's fetches, amortised over each block's pixels
            valid = result.intervals[..., 3] > 0.5
            per_block = np.where(valid, result.block_fetches, 0.0) / (block * block)
            fetches += per_block[rows // block, cols // block]
        return debug_views.ramp(fetches / debug_views.STEPS_SCALE)
    if mode == "INTERVALS":
        if result.intervals is None:  # a method without pass 1 (the cell walk alone, max-mip): grey
            return np.full((H, W, 3), 0.5)
        cell = result.intervals[rows // block, cols // block]
        rgb = debug_views.ramp((cell[..., 0] - cell[..., 1]) / debug_views.INTERVAL_SCALE)
        rgb = np.where((cell[..., 3] > 0.5)[..., None], rgb, debug_views.FLAGGED)
        edge = (rows % block == 0) | (cols % block == 0)
        return rgb * np.where(edge, 0.75, 1.0)[..., None]
    if mode == "DEPTH":
        lo, hi = debug_views.depth_range(corners, view)
        return debug_views.ramp((result.view_depth - lo) / (hi - lo))
    error = debug_views.error_image(accuracy.evaluate_view(surfaces, view, settings), surfaces)
    rgb = debug_views.ramp(error / debug_views.ERROR_SCALE)
    return np.where((error < 0)[..., None], debug_views.FLAGGED, rgb)


@pytest.mark.parametrize("mode", ["STEPS", "INTERVALS", "DEPTH", "ERROR"])
def test_debug_view_colours_the_buffer_where_the_surface_is(scene, mode):  # noqa: F811 (the imported fixture)
    obj, mat, _ = make_scene()
    view, depsgraph = view_for(make_camera())
    shaded = _frame(view, depsgraph)
    assert viewport.legend_lines() == []  # SHADED: the fast path, no legend
    mat.pixel_displacement.debug_view = mode
    got = _frame(view, depsgraph)
    mask, shaded_mask = got[..., 3] > 0, shaded[..., 3] > 0
    assert mask.sum() > 0.2 * W * H
    assert np.mean(mask != shaded_mask) < 0.002  # drawn exactly where the surface is
    assert not np.allclose(got[mask, :3], shaded[mask, :3], atol=0.05)  # and not the shaded colours
    assert "debug_view" in shaders.compiled_keys()  # compiled through the one shader cache

    read = scene_reading.read_surfaces(depsgraph)
    entry = next(iter(scene_cache._state.entries.values()))
    # What the viewport drew with: the Automatic method's pick once the map's profile is ready (a worker
    # thread: ready or not by the second frame, depending on what ran before), else its exact fallback.
    settings = entry.chosen or scene_cache.settings_from_material(mat, read.surfaces[0])
    result = offscreen.render(read.surfaces, view, settings)
    expected = _expected(mode, result, view, entry.corners[None], settings.block, read.surfaces, settings)
    both = mask & result.mask
    np.testing.assert_allclose(got[both, :3], expected[both], atol=2e-3)
    lines = viewport.legend_lines()
    assert len(lines) == 1 and lines[0].split(":")[0] in {"Steps", "Interval grid", "Depth", "Error vs exact"}


def test_error_view_reference_only_recomputed_on_change(scene):  # noqa: F811 (the imported fixture)
    obj, mat, _ = make_scene()
    mat.pixel_displacement.debug_view = "ERROR"
    view, depsgraph = view_for(make_camera())
    _frame(view, depsgraph)
    assert debug_views.stats()["error_evaluations"] == 1
    _frame(view, depsgraph)  # same view and scene: the cached error image
    assert debug_views.stats()["error_evaluations"] == 1
    other = make_camera(ortho=True)
    view2, depsgraph = view_for(other)
    _frame(view2, depsgraph)
    assert debug_views.stats()["error_evaluations"] == 2
    assert "p99" in viewport.legend_lines()[0]


def test_debug_view_depth_against_other_geometry(scene):  # noqa: F811 (the imported fixture)
    obj, mat, _ = make_scene()
    mat.pixel_displacement.debug_view = "STEPS"
    view, depsgraph = view_for(make_camera())
    near = _frame(view, depsgraph, clear_depth=0.0005)  # other geometry right at the near plane
    assert not (near[..., 3] > 0).any()
    far = _frame(view, depsgraph, clear_depth=0.9995)
    assert (far[..., 3] > 0).sum() > 0.2 * W * H


def test_ramp_stops():
    np.testing.assert_allclose(
        debug_views.ramp([0.0, 0.25, 0.5, 0.75, 1.0, 2.0, -1.0]),
        [(0, 0, 1), (0, 1, 1), (0, 1, 0), (1, 1, 0), (1, 0, 0), (1, 0, 0), (0, 0, 1)],
    )
    np.testing.assert_allclose(debug_views.ramp(0.125), (0.0, 0.5, 1.0))
