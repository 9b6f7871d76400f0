# SPDX-License-Identifier: GPL-3.0-or-later
"""The Automatic method's pick in the viewport while the artist works (issue 20): one pick for the
objects of one material and map, kept while the view stays, redone at most every interval while it
moves, and at once when what it was picked for changes; a redraw from the kept uniform blocks draws the
same pixels as a fresh one."""

from __future__ import annotations

import bpy
import numpy as np
import pytest
from conftest import reset_factory_settings
from pixel_displacement.core import camera, method_choice
from pixel_displacement.render import (
    choice_profiles,
    gpu_resources,
    offscreen,
    passes,
    scene_cache,
    scene_reading,
    shaders,
    viewport,
)
from test_viewport import H, W, make_camera, make_scene, offscreen_target, read_color, view_for

pytestmark = pytest.mark.compat


@pytest.fixture
def three_planes(addon, gpu_info):
    """Three planes sharing one material and one mesh (linked duplicates), side by side."""
    reset_factory_settings()
    viewport.free_all()
    gpu_resources.free_all()
    # The pick counted below must be the one made once the map's profile is ready: a profile left by an
    # earlier test (the same generated map) would make the first draw pick already.
    method_choice.forget_profiles()
    first, mat, _ = make_scene(location=(-1.1, 0.0, 0.0))
    for i, x in enumerate((0.0, 1.1)):
        obj = first.copy()
        obj.name = f"Plane{i + 1}"
        obj.location = (x, 0.0, 0.0)
        bpy.context.scene.collection.objects.link(obj)
    for obj in bpy.data.objects:
        obj.scale = (0.5, 0.5, 0.5)
    bpy.context.view_layer.update()
    view, depsgraph = view_for(make_camera())
    yield mat, view, depsgraph
    viewport.free_all()


def _draw(view, depsgraph, interval=0.0, view_matrix=None):
    target = offscreen_target()
    matrix = view.view_matrix if view_matrix is None else view_matrix
    drawn = viewport.draw_view(
        matrix, view.projection, (W, H), depsgraph, target=target, pick_interval=interval
    )
    color = read_color(target)
    target.free()
    return drawn, color


def _chosen():
    return [e.chosen for e in scene_cache._state.entries.values()]


def test_objects_of_one_material_take_one_pick_and_draw_as_the_offscreen_api_does(three_planes):
    mat, view, depsgraph = three_planes
    _draw(view, depsgraph)
    choice_profiles.wait(timeout=120)
    picks = viewport.stats()["picks"]
    drawn, fresh = _draw(view, depsgraph)
    assert drawn == 3 and viewport.stats()["picks"] == picks + 1  # one pick for the three
    chosen = _chosen()
    assert chosen[0].chosen_by and all(c is chosen[0] for c in chosen)
    drawn, again = _draw(view, depsgraph)  # the same view: the pick and the uniform blocks kept
    assert viewport.stats()["picks"] == picks + 1
    np.testing.assert_array_equal(again, fresh)
    read = scene_reading.read_surfaces(depsgraph)
    assert len(read.surfaces) == 3
    expected = offscreen.render(read.surfaces, view, chosen[0])
    mask = fresh[..., 3] > 0
    assert mask.sum() > 0.1 * W * H and np.mean(mask != expected.mask) < 0.002
    both = mask & expected.mask
    assert np.max(np.abs(fresh[both, :3] - expected.color[both])) < 1e-4


def test_while_the_view_moves_the_pick_is_redone_at_most_every_interval(three_planes):
    _mat, view, depsgraph = three_planes
    _draw(view, depsgraph)
    choice_profiles.wait(timeout=120)
    _draw(view, depsgraph)
    held = _chosen()[0]
    picks = viewport.stats()["picks"]
    # A grazing view needs another setting; within the interval the last pick is kept and a redraw
    # is asked for when the interval is over (the view the artist stops at gets its own pick).
    grazing = camera.look_at(camera.orbit_eye((0, 0, 0), 3.0, 8, -70), (0, 0, 0))
    _draw(view, depsgraph, interval=60.0, view_matrix=grazing)
    assert viewport.stats()["picks"] == picks and _chosen()[0] is held
    assert bpy.app.timers.is_registered(viewport._redraw_views)
    _draw(view, depsgraph, interval=0.0, view_matrix=grazing)  # the interval over: picked for this view
    assert viewport.stats()["picks"] == picks + 1
    regrazed = _chosen()[0]
    _draw(view, depsgraph, interval=60.0, view_matrix=grazing)
    assert viewport.stats()["picks"] == picks + 1 and _chosen()[0] is regrazed
    # What it was picked for changes (an object moves): picked again at once, whatever the interval.
    bpy.data.objects["Plane1"].location.y += 0.2
    bpy.context.view_layer.update()
    _draw(view, depsgraph, interval=60.0, view_matrix=grazing)
    assert viewport.stats()["picks"] == picks + 2


def test_each_draws_uniform_block_is_what_pack_params_makes_of_all_its_parameters(three_planes):
    """The draws write their few own parameters into the view's packed words: the same bytes as packing
    every parameter afresh (the block layout is gpu_shaders/interface.py's, declared once)."""
    mat, view, depsgraph = three_planes
    read = scene_reading.read_surfaces(depsgraph)
    settings = scene_cache.settings_from_material(mat, read.surfaces[0]).with_(
        fade_distance=3.0, step_density=0.5, silhouettes=True
    )
    framed = view.__class__(view.view_matrix, view.projection, W, H, clip_planes=((0.0, 0.0, 1.0, 0.5),))
    frame = passes.frame_uniforms(framed)
    for surface in read.surfaces:
        for albedo, ndc_scale, map_params in (
            (False, (1.0, 1.0), (0.0, 0.0, 0.0, 0.0)),
            (True, (0.9, 0.8), (1, 2, 3, 4)),
        ):
            expected = shaders.pack_params(
                {
                    **passes.view_params(frame, settings, ndc_scale),
                    **passes.surface_params(settings, surface, albedo, map_params),
                    "ray": passes.surface_ray_rows(frame, surface),
                }
            )
            got = passes.block_words(frame, settings, surface, ndc_scale, albedo, map_params)
            assert got.tobytes() == expected
