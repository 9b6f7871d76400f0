# SPDX-License-Identifier: GPL-3.0-or-later
"""The viewport's draw_view on real bpy and a real GPU: same pixels as the offscreen API,
depth against other geometry, resources kept and rebuilt only on change, handlers cleaned up."""

from __future__ import annotations

import bpy
import gpu
import numpy as np
import pytest
from conftest import reset_factory_settings
from pixel_displacement.bake import height_materials
from pixel_displacement.core import camera, height_maps
from pixel_displacement.render import (
    choice_profiles,
    gpu_resources,
    offscreen,
    scene_cache,
    scene_reading,
    shaders,
    viewport,
)
from pixel_displacement.ui import viewport_feedback

W, H = 96, 72
# Every test here also runs on Blender 4.5 LTS (make test: -m compat).
pytestmark = pytest.mark.compat


def make_scene(name: str = "Plane", *, image_size: int = 64, location=(0.0, 0.0, 0.0)):
    """A 2 x 2 plane with a rock height image through a Displacement node, preview enabled."""
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata([(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0)], [], [(0, 1, 2, 3)])
    uv = mesh.uv_layers.new(name="UVMap")
    for loop, coord in zip(mesh.loops, [(0, 0), (1, 0), (1, 1), (0, 1)]):
        uv.data[loop.index].uv = coord
    obj = bpy.data.objects.new(name, mesh)
    obj.location = location
    bpy.context.scene.collection.objects.link(obj)
    image = height_materials.height_image(
        f"{name}_height", height_maps.make("rock_noise", image_size), pack=False
    )
    mat = height_materials.displacement_material(f"{name}_mat", image, 0.2)
    mesh.materials.append(mat)
    return obj, mat, image


def assert_drawn_as_rendered(target, view, depsgraph, mat, *, min_cover: float = 0.0, colours: bool = True):
    """What the viewport drew into ``target`` is what offscreen.render draws from the scene's surfaces read
    afresh, without the viewport's caches: the same coverage (0.2% of the pixels may differ: edge pixels)
    and, with ``colours``, the same colours where both cover (1e-4: one code path)."""
    got = read_color(target)
    read = scene_reading.read_surfaces(depsgraph)
    expected = offscreen.render(
        read.surfaces, view, scene_cache.settings_from_material(mat, read.surfaces[0])
    )
    mask = got[..., 3] > 0
    assert mask.sum() > min_cover * W * H
    assert np.mean(mask != expected.mask) < 0.002
    if colours:
        both = mask & expected.mask
        assert np.max(np.abs(got[both, :3] - expected.color[both])) < 1e-4
    return read


def make_camera(ortho: bool = False):
    cam_data = bpy.data.cameras.new("Cam")
    if ortho:
        cam_data.type = "ORTHO"
        cam_data.ortho_scale = 3.0
    cam = bpy.data.objects.new("Cam", cam_data)
    bpy.context.scene.collection.objects.link(cam)
    eye = camera.orbit_eye((0, 0, 0), 3.0, 40, -70)
    cam.matrix_world = np.linalg.inv(camera.look_at(eye, (0, 0, 0))).T.tolist()
    return cam


def offscreen_target():
    target = gpu.types.GPUOffScreen(W, H, format="RGBA32F")
    with target.bind():
        gpu.state.active_framebuffer_get().clear(color=(0.0, 0.0, 0.0, 0.0), depth=1.0)
    return target


def read_color(target) -> np.ndarray:
    return offscreen.read_texture(target.texture_color).reshape(H, W, 4)


@pytest.fixture
def scene(addon, gpu_info):
    reset_factory_settings()
    viewport.free_all()
    gpu_resources.free_all()
    yield
    viewport.free_all()


def view_for(cam):
    depsgraph = bpy.context.evaluated_depsgraph_get()
    return scene_reading.camera_view(depsgraph, cam, W, H), depsgraph


@pytest.mark.parametrize("ortho", [False, True])
def test_draw_view_matches_offscreen_render(scene, ortho):
    obj, mat, _ = make_scene()
    view, depsgraph = view_for(make_camera(ortho))
    target = offscreen_target()
    drawn = viewport.draw_view(view.view_matrix, view.projection, (W, H), depsgraph, target=target)
    assert drawn == 1
    got = read_color(target)
    read = scene_reading.read_surfaces(depsgraph)
    assert len(read.surfaces) == 1, read.messages()
    settings = scene_cache.settings_from_material(mat, read.surfaces[0])
    assert settings.automatic and settings.uses_interval and settings.auto_steps  # the exact fallback
    # What the viewport drew with: the Automatic method's pick for this view (or its fallback).
    chosen = scene_cache.chosen_settings(obj.name, mat.name)
    assert chosen is not None and chosen.chosen_by
    expected = offscreen.render(read.surfaces, view, chosen)
    mask = got[..., 3] > 0
    assert mask.sum() > 0.2 * W * H  # the plane fills a good part of the view
    # Same coverage, same colours: one code path (lean vs full outputs differ only in alpha).
    assert np.mean(mask != expected.mask) < 0.002
    both = mask & expected.mask
    assert np.max(np.abs(got[both, :3] - expected.color[both])) < 1e-4
    target.free()


def test_the_automatic_method_draws_exact_while_its_map_is_profiled(scene):
    """A map seen for the first time is profiled by a worker thread, not in the draw callback: that
    frame draws the exact fallback and says why; once the worker is done the next frame takes the pick."""
    obj, mat, _ = make_scene(image_size=40)  # a size no other test uses: its profile is not cached
    view, depsgraph = view_for(make_camera())
    target = offscreen_target()
    assert viewport.draw_view(view.view_matrix, view.projection, (W, H), depsgraph, target=target) == 1
    first = scene_cache.chosen_settings(obj.name, mat.name)
    assert viewport.PROFILING_REASON in first.chosen_by and first.uses_interval
    choice_profiles.wait(timeout=120)
    assert viewport.draw_view(view.view_matrix, view.projection, (W, H), depsgraph, target=target) == 1
    picked = scene_cache.chosen_settings(obj.name, mat.name)
    assert viewport.PROFILING_REASON not in picked.chosen_by and picked.chosen_by
    assert choice_profiles.pending() == 0
    target.free()


def test_depth_against_other_geometry(scene):
    make_scene()
    view, depsgraph = view_for(make_camera())
    near_ndc, far_ndc = -0.999, 0.999  # depth written by the other geometry, NDC z
    for ndc, expect_ours in ((near_ndc, False), (far_ndc, True)):
        target = offscreen_target()
        with target.bind():
            fb = gpu.state.active_framebuffer_get()
            fb.clear(color=(0.0, 0.0, 1.0, 1.0), depth=(ndc * 0.5 + 0.5))  # a full-screen quad's depth
        viewport.draw_view(view.view_matrix, view.projection, (W, H), depsgraph, target=target)
        got = read_color(target)
        blue = np.all(np.isclose(got, (0.0, 0.0, 1.0, 1.0)), axis=-1)
        if expect_ours:
            assert blue.mean() < 0.8  # our surface overwrote the far geometry where it is
        else:
            assert blue.all()  # the near geometry hides everything of ours
        target.free()


def test_resources_reused_rebuilt_and_freed(scene):
    obj, mat, image = make_scene()
    view, depsgraph = view_for(make_camera())
    target = offscreen_target()

    def frame():
        return viewport.draw_view(view.view_matrix, view.projection, (W, H), depsgraph, target=target)

    assert frame() == 1
    first = (gpu_resources.stats(), shaders.compiled_keys(), viewport.stats()["rebuilds"])
    entry = next(iter(scene_cache._state.entries.values()))
    shell_key, height_key = entry.surface.shell_key, entry.surface.height_key
    assert frame() == 1  # unchanged frame: nothing new
    assert (gpu_resources.stats(), shaders.compiled_keys(), viewport.stats()["rebuilds"]) == first

    # Mesh edit: the depsgraph reports geometry; the shell is rebuilt, the height texture kept.
    obj.data.vertices[0].co.z = 0.2
    obj.data.update()
    bpy.context.view_layer.update()
    frame()
    assert entry.surface.shell_key != shell_key and entry.surface.height_key == height_key
    assert gpu_resources.stats()["batches"] > first[0]["batches"]
    shell_key = entry.surface.shell_key

    # Transform only: shell rebuilt from the cached arrays, mesh not re-read.
    arrays = entry.arrays
    obj.location.x = 0.1
    bpy.context.view_layer.update()
    frame()
    assert entry.arrays is arrays and entry.surface.shell_key != shell_key

    # Image edit (pixels changed): new height key, new height texture.
    pixels = np.empty(len(image.pixels), dtype=np.float32)
    image.pixels.foreach_get(pixels)
    image.pixels.foreach_set(1.0 - pixels)
    image.update()
    image.update_tag()
    bpy.context.view_layer.update()
    heights = gpu_resources.stats()["heights"]
    frame()
    assert entry.surface.height_key != height_key
    assert gpu_resources.stats()["heights"] == heights + 1

    # A colour-space change re-reads the image: from data to colour (the per-frame signature too) and
    # between two colour spaces (the depsgraph's updates of the image and its users alone).
    for space in ("Linear Rec.709", "sRGB"):
        rebuilds = viewport.stats()["rebuilds"]
        image.colorspace_settings.name = space
        bpy.context.view_layer.update()
        frame()
        assert viewport.stats()["rebuilds"] > rebuilds, space

    # The Automatic method (the default) picks per frame; the panel reads what it drew with.  A map not
    # profiled yet is profiled by a worker while the exact fallback draws; the next frame takes the pick.
    assert entry.settings.automatic and entry.chosen is not None and entry.chosen.chosen_by
    choice_profiles.wait(timeout=120)
    frame()
    assert entry.chosen.chosen_by and viewport.PROFILING_REASON not in entry.chosen.chosen_by
    assert scene_cache.chosen_settings(entry.obj_name, entry.mat_name) is entry.chosen

    # A settings change from a script (no depsgraph update) is seen by the per-frame signature.
    mat.pixel_displacement.method = "INTERVAL"
    mat.pixel_displacement.quality_mode = "FIXED"
    frame()
    assert not entry.settings.auto_steps and not entry.settings.automatic

    # Free on unregister: nothing kept.
    target.free()
    viewport.unregister()
    try:
        assert viewport.stats()["entries"] == 0 and viewport.stats()["targets"] == 0
        assert gpu_resources.stats() == {"heights": 0, "batches": 0, "textures": 0, "shaders": 0}
    finally:
        viewport.register()


def test_failing_object_skipped_others_drawn(scene):
    make_scene("Good")
    bad, bad_mat, _ = make_scene("Bad", location=(0.5, 0.0, 0.0))
    bad.data.uv_layers.remove(bad.data.uv_layers[0])  # no UV map: the bad one cannot be drawn
    view, depsgraph = view_for(make_camera())
    target = offscreen_target()
    assert viewport.draw_view(view.view_matrix, view.projection, (W, H), depsgraph, target=target) == 1
    problems = scene_cache.entry_problems("Bad", bad_mat.name)
    assert any(p.severity == "ERROR" and "UV" in p.message for p in problems)
    target.free()


def test_outside_view_not_drawn_and_hidden_not_drawn(scene):
    obj, _, _ = make_scene()
    far, _, _ = make_scene("Far", location=(0.0, 0.0, -500.0))
    view, depsgraph = view_for(make_camera())
    target = offscreen_target()
    assert viewport.draw_view(view.view_matrix, view.projection, (W, H), depsgraph, target=target) == 1
    obj.hide_set(True)
    assert viewport.draw_view(view.view_matrix, view.projection, (W, H), depsgraph, target=target) == 0
    # A clipping region (Alt+B) that excludes the plane: nothing drawn either.
    obj.hide_set(False)
    plane_below = (0.0, 0.0, -1.0, -1.0)  # inside where z <= -1
    assert (
        viewport.draw_view(
            view.view_matrix, view.projection, (W, H), depsgraph, target=target, clip_planes=[plane_below]
        )
        == 0
    )
    target.free()


def test_register_unregister_leaves_no_handler(addon):
    for _ in range(3):
        assert viewport.handler_installed() and viewport_feedback.handler_installed()
        handlers = (len(bpy.app.handlers.depsgraph_update_post), len(bpy.app.handlers.load_pre))
        addon.unregister()
        assert not viewport.handler_installed() and not viewport_feedback.handler_installed()
        assert scene_cache._depsgraph_handler not in bpy.app.handlers.depsgraph_update_post
        assert viewport._load_pre_handler not in bpy.app.handlers.load_pre
        addon.register()
        assert (len(bpy.app.handlers.depsgraph_update_post), len(bpy.app.handlers.load_pre)) == handlers
    addon.register()  # registering twice does not add a second handler
    assert bpy.app.handlers.depsgraph_update_post[:].count(scene_cache._depsgraph_handler) == 1


def make_smooth_sphere():
    """A smooth-shaded 16x8 UV sphere with make_scene's displacement material (preview enabled)."""
    plane, mat, _ = make_scene()
    bpy.data.objects.remove(plane)
    bpy.ops.mesh.primitive_uv_sphere_add(segments=16, ring_count=8, radius=0.8)
    sphere = bpy.context.object
    bpy.ops.object.shade_smooth()
    sphere.data.materials.append(mat)
    return sphere, mat


def test_a_smooth_sphere_draws_with_the_curved_march(scene):
    """A smooth-shaded UV sphere takes the curved march in the viewport too (Surface.curved), drawn as
    the offscreen API draws it, and its outline follows the displaced surface."""
    sphere, mat = make_smooth_sphere()
    view, depsgraph = view_for(make_camera())
    target = offscreen_target()
    assert viewport.draw_view(view.view_matrix, view.projection, (W, H), depsgraph, target=target) == 1
    read = assert_drawn_as_rendered(target, view, depsgraph, mat, min_cover=0.1)
    assert read.surfaces[0].curved is not None, "a smooth sphere needs Blender's curved surface"
    target.free()


def test_moving_a_curved_object_places_its_polytopes_without_rebuilding_them(scene):
    """A transform-only change keeps the curved shell's face data (chord constants, planes) and only
    places its polytopes again; what is drawn follows the object."""
    sphere, mat = make_smooth_sphere()
    view, depsgraph = view_for(make_camera())
    target = offscreen_target()
    viewport.draw_view(view.view_matrix, view.projection, (W, H), depsgraph, target=target)
    first = next(
        e.surface.curved for e in scene_cache._state.entries.values() if e.surface.curved is not None
    )
    sphere.location.x += 0.3
    depsgraph = bpy.context.evaluated_depsgraph_get()
    depsgraph.update()
    target.free()
    target = offscreen_target()  # a cleared frame
    viewport.draw_view(view.view_matrix, view.projection, (W, H), depsgraph, target=target)
    after = next(
        e.surface.curved for e in scene_cache._state.entries.values() if e.surface.curved is not None
    )
    assert after is not first and after.face_data is first.face_data  # placed again, not rebuilt
    assert after.bounds[0][0] == pytest.approx(first.bounds[0][0] + 0.3, abs=1e-6)
    assert_drawn_as_rendered(target, view, depsgraph, mat, colours=False)
    target.free()


def test_linked_duplicates_share_one_curved_build_and_an_edit_rebuilds_only_its_faces(scene):
    """Ten objects on one mesh build its curved shell once (each places it under its own matrix); moving
    some of the mesh's vertices updates the faces around them (one incremental update, no new build), and
    what is drawn is what a fresh build draws."""
    sphere, mat = make_smooth_sphere()
    for k in range(1, 10):
        twin = sphere.copy()  # a linked duplicate: the same mesh datablock
        twin.location = (0.25 * k, 0.0, -0.2 * k)
        bpy.context.scene.collection.objects.link(twin)
    view, depsgraph = view_for(make_camera())
    depsgraph.update()
    target = offscreen_target()
    assert viewport.draw_view(view.view_matrix, view.projection, (W, H), depsgraph, target=target) == 10
    entries = [e for e in scene_cache._state.entries.values() if e.surface is not None]
    assert len(entries) == 10
    assert scene_cache.stats()["curved_builds"] == 1
    assert scene_cache.stats()["faceted_builds"] == 1, "one faceted shell, moved for the others"
    assert len({id(e.surface.curved.face_data) for e in entries}) == 1, "one face texture's data"
    assert len({e.surface.curved_key for e in entries}) == 10, "each object's polytopes placed apart"
    # An edit that keeps the topology: a few vertices pushed out.
    for v in sphere.data.vertices[20:23]:
        v.co = (v.co[0] * 1.1, v.co[1] * 1.1, v.co[2] * 1.1)
    sphere.data.update()
    depsgraph = bpy.context.evaluated_depsgraph_get()
    depsgraph.update()
    target.free()
    target = offscreen_target()
    viewport.draw_view(view.view_matrix, view.projection, (W, H), depsgraph, target=target)
    stats = scene_cache.stats()
    assert (stats["curved_builds"], stats["curved_updates"]) == (1, 1)
    assert_drawn_as_rendered(target, view, depsgraph, mat)
    target.free()
