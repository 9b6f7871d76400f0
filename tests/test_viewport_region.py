# SPDX-License-Identifier: GPL-3.0-or-later
"""The draw callback's adapter: region size, RegionView3D-style matrices and clip planes to a View.

No 3D view exists without a window, so the inputs are what a RegionView3D holds, made from real
bpy data: mathutils matrices from a real camera object and mathutils plane vectors.
"""

from __future__ import annotations

import bpy
import numpy as np
import pytest
from mathutils import Matrix, Vector
from pixel_displacement.render import passes, scene_reading, viewport
from test_viewport import H, W, make_camera, make_scene, offscreen_target, read_color, scene  # noqa: F401

pytestmark = pytest.mark.compat


def region_inputs(cam: bpy.types.Object) -> tuple[Matrix, Matrix]:
    """view_matrix and window_matrix as a RegionView3D looking through `cam` gives them (mathutils)."""
    depsgraph = bpy.context.evaluated_depsgraph_get()
    cam_eval = cam.evaluated_get(depsgraph)
    return cam_eval.matrix_world.inverted(), cam_eval.calc_matrix_camera(depsgraph, x=W, y=H)


def test_region_view_reads_mathutils_matrices_and_planes(scene):  # noqa: F811
    cam = make_camera()
    view_matrix, window_matrix = region_inputs(cam)
    planes = [Vector((0.0, 0.0, 1.0, -0.25)), Vector((1.0, 0.0, 0.0, 0.5))]  # exact in float32
    view = viewport.region_view((W, H), view_matrix, window_matrix, planes)
    assert isinstance(view, passes.View) and (view.width, view.height) == (W, H)
    assert view.view_matrix.dtype == np.float64 and view.projection.shape == (4, 4)
    assert np.allclose(view.view_matrix, np.array(view_matrix)) and np.allclose(
        view.projection, np.array(window_matrix)
    )
    # Row-major, as mathutils indexes them: a point in front of the camera lands on the view's -Z.
    ahead = cam.matrix_world.translation - cam.matrix_world.col[2].xyz
    assert (view.view_matrix @ np.array([*ahead, 1.0]))[2] < 0
    assert view.clip_planes == ((0.0, 0.0, 1.0, -0.25), (1.0, 0.0, 0.0, 0.5))
    assert all(isinstance(c, float) for p in view.clip_planes for c in p)
    assert viewport.region_view((W, H), view_matrix, window_matrix, None).clip_planes == ()
    assert viewport.region_view((0, H), view_matrix, window_matrix) is None


def test_region_view_is_the_cameras_view_and_draws_the_same_pixels(scene):  # noqa: F811
    make_scene()
    cam = make_camera()
    depsgraph = bpy.context.evaluated_depsgraph_get()
    view_matrix, window_matrix = region_inputs(cam)
    view = viewport.region_view((W, H), view_matrix, window_matrix, [Vector((0.0, 1.0, 0.0, 0.3))])
    expected = scene_reading.camera_view(depsgraph, cam, W, H)
    assert np.allclose(view.view_matrix, expected.view_matrix) and np.allclose(
        view.projection, expected.projection
    )
    target = offscreen_target()
    assert viewport.draw_region_view(view, depsgraph, target) == 1
    got = read_color(target)
    target.free()
    reference = offscreen_target()
    viewport.draw_view(
        expected.view_matrix,
        expected.projection,
        (W, H),
        depsgraph,
        target=reference,
        clip_planes=[(0.0, 1.0, 0.0, 0.3)],
    )
    want = read_color(reference)
    reference.free()
    assert (got[..., 3] > 0).sum() > 100 and np.array_equal(got, want)
    # The plane y >= -0.3 clips: nothing drawn where the surface is at y < -0.3 only.
    unclipped = offscreen_target()
    viewport.draw_view(expected.view_matrix, expected.projection, (W, H), depsgraph, target=unclipped)
    assert (read_color(unclipped)[..., 3] > 0).sum() > (got[..., 3] > 0).sum()
    unclipped.free()
