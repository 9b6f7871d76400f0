# SPDX-License-Identifier: GPL-3.0-or-later
"""Clipping regions (Alt+B): the view's world-space planes clip the displaced surface per pixel.

The shell's vertices write gl_ClipDistance (displace_vert.glsl, PD_CLIP), so a
pixel is kept only where the ray entered the shell inside every plane; the
hit is tested by lib_clip.glsl's clipped_by_view_planes, tested here through
a small shader of its own."""

from __future__ import annotations

import bpy
import gpu
import numpy as np
import pytest
from gpu_extras.batch import batch_for_shader
from pixel_displacement.core.records import MethodSettings, View
from pixel_displacement.gpu_shaders import assemble
from pixel_displacement.render import offscreen, scene_cache, shaders, synthetic, viewport
from test_viewport import H, W, make_camera, make_scene, offscreen_target, read_color, view_for

pytestmark = pytest.mark.compat

SETTINGS = MethodSettings(method_id="INTERVAL", auto_steps=True, steps=256)
PLANE = (1.0, 0.0, 0.0, -0.2)  # inside where x >= 0.2: cuts the 2 x 2 plane in two
SECOND = (0.0, -1.0, 0.0, 0.5)  # inside where y <= 0.5


def _clipped(view: View, planes) -> View:
    return View(view.view_matrix, view.projection, view.width, view.height, clip_planes=tuple(planes))


def _world_entry(result, surface) -> np.ndarray:
    """World position where each pixel's ray entered the shell (the shell fragment that was drawn)."""
    m = surface.shell.tri_world_from_tex[0]  # the plane's triangles share one texture -> world map
    return result.ray_origin @ m[:, :3].T + m[:, 3]


def test_clip_planes_cut_the_surface_per_pixel(gpu_info):
    surface = synthetic.plane("rock_noise", 128)
    maps = surface.shell.tri_world_from_tex
    assert np.allclose(maps, maps[0])
    view = synthetic.orbit_view(30.0, width=160, height=90)
    full = offscreen.render([surface], view, SETTINGS)
    clipped = offscreen.render([surface], _clipped(view, [PLANE, SECOND]), SETTINGS)

    def inside(points, margin):
        return np.all([points @ np.asarray(p[:3]) + p[3] >= margin for p in (PLANE, SECOND)], axis=0)

    assert clipped.mask.sum() < 0.7 * full.mask.sum()  # the planes really cut
    assert not (clipped.mask & ~full.mask).any()  # clipping only removes pixels
    # Kept pixels entered the shell inside both planes (per-pixel clip distances, 1e-4: float32).
    entry = _world_entry(clipped, surface)
    assert inside(entry[clipped.mask], -1e-4).all()
    # Pixels whose entry and hit are both clearly inside are untouched, same colour.
    full_entry = _world_entry(full, surface)
    keep = full.mask & inside(full_entry, 1e-3) & inside(full.position, 1e-3)
    assert keep.sum() > 0.2 * full.mask.sum()
    assert clipped.mask[keep].all()
    np.testing.assert_allclose(clipped.color[keep], full.color[keep], atol=1e-5)
    # Pixels whose hit lies beyond a plane by more than the parallax between entry and hit are empty.
    parallax = np.linalg.norm(full.position - full_entry, axis=-1)[full.mask].max()
    assert not (clipped.mask & ~inside(full.position, -parallax)).any()
    # Without planes the permutation is the unclipped one: same pixels as before.
    again = offscreen.render([surface], view, SETTINGS)
    assert np.array_equal(again.mask, full.mask)


def test_clipped_by_view_planes_glsl_matches_numpy(gpu_info):
    """lib_clip.glsl's hit test on a grid of world points, against the plane equations in float64."""
    size = 32
    info = gpu.types.GPUShaderCreateInfo()
    info.vertex_in(0, "VEC2", "co")
    info.typedef_source(shaders.PARAMS_TYPEDEF)
    info.uniform_buf(0, "PassParams", "pd")
    info.fragment_out(0, "VEC4", "out_color")
    for name, value in {**shaders.INTERFACE_DEFINES, **shaders.PARAMS_DEFINES}.items():
        info.define(name, value)
    info.vertex_source("void main() { gl_Position = vec4(co, 0.0, 1.0); }")
    info.fragment_source(
        assemble.read("lib_clip.glsl")
        + """
void main() {
  vec2 q = gl_FragCoord.xy / 32.0 * 2.0 - 1.0;  /* world x, y in [-1, 1], z = 0.25 */
  out_color = vec4(clipped_by_view_planes(vec3(q, 0.25)) ? 1.0 : 0.0, 0.0, 0.0, 1.0);
}"""
    )
    shader = gpu.shader.create_from_info(info)
    batch = batch_for_shader(shader, "TRIS", {"co": ((-1.0, -1.0), (3.0, -1.0), (-1.0, 3.0))})
    tex = gpu.types.GPUTexture((size, size), format="RGBA32F")
    fb = gpu.types.GPUFrameBuffer(color_slots=[tex])
    cols, rows = np.meshgrid(np.arange(size), np.arange(size))
    x, y = (cols + 0.5) / size * 2 - 1, (rows + 0.5) / size * 2 - 1
    slanted = (0.3, 0.5, -1.0, 0.1013)  # depends on z too; no grid point within float error of it
    eye = np.eye(4)
    for planes in ([], [PLANE], [PLANE, SECOND], [PLANE, SECOND, slanted]):
        data = shaders.pack_params(
            {
                "view_proj": eye,
                "inv_view_proj": eye,
                "view": eye,
                "target": (size, size, 1 / size, 1 / size),
                "clip_planes": planes or None,
                "clip_count": len(planes),
            }
        )
        ubo = gpu.types.GPUUniformBuf(data)
        with fb.bind():
            fb.clear(color=(-1.0, 0.0, 0.0, 0.0))
            gpu.state.viewport_set(0, 0, size, size)
            shader.bind()
            shader.uniform_block("pd", ubo)
            batch.draw(shader)
        got = offscreen.read_texture(tex)[..., 0] > 0.5
        expected = np.zeros((size, size), dtype=bool)
        for a, b, c, d in planes:
            expected |= a * x + b * y + c * 0.25 + d < 0.0
        assert np.array_equal(got, expected), planes


def test_draw_view_clips_like_the_offscreen_render(addon, gpu_info):
    from conftest import reset_factory_settings

    reset_factory_settings()
    viewport.free_all()
    try:
        obj, mat, _ = make_scene()
        view, depsgraph = view_for(make_camera())
        target = offscreen_target()
        assert (
            viewport.draw_view(
                view.view_matrix, view.projection, (W, H), depsgraph, target=target, clip_planes=[PLANE]
            )
            == 1
        )
        got = read_color(target)
        target.free()
        from pixel_displacement.render import scene_reading

        read = scene_reading.read_surfaces(depsgraph)
        settings = scene_cache.settings_from_material(mat, read.surfaces[0])
        expected = offscreen.render(read.surfaces, _clipped(view, [PLANE]), settings)
        unclipped = offscreen.render(read.surfaces, view, settings)
        mask = got[..., 3] > 0
        assert expected.mask.sum() < 0.8 * unclipped.mask.sum()
        assert np.mean(mask != expected.mask) < 0.002
        # Clip distances are reset after the draw: a later unclipped draw is whole again.
        target = offscreen_target()
        viewport.draw_view(view.view_matrix, view.projection, (W, H), depsgraph, target=target)
        assert np.mean((read_color(target)[..., 3] > 0) != unclipped.mask) < 0.002
        target.free()
    finally:
        viewport.free_all()
        bpy.ops.wm.read_factory_settings(use_empty=True)
