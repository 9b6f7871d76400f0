# SPDX-License-Identifier: GPL-3.0-or-later
"""The renderer's geometry on the real GPU: rays, Blender's displacement semantics, depth, shadows."""

from __future__ import annotations

import numpy as np
import pytest
from pixel_displacement.core import camera, height_maps, heightfield, rays
from pixel_displacement.core.records import MethodSettings
from pixel_displacement.core.shell import grid_mesh
from pixel_displacement.render import accuracy, offscreen, synthetic

# Blender 4.5 runs these too (make test: -m compat): the renderer's geometry is version-independent.
pytestmark = pytest.mark.compat

EXACT = MethodSettings(method_id="MAXMIP", steps=512)


def test_shader_rays_match_the_float64_camera_rays(gpu_info):
    """camera_ray + the triangle maps in float32 against numpy in float64: the set-up error the
    accuracy tests leave out.  Bound: 0.01 texel in origin, 1e-4 relative in direction (float32
    ray set-up of a camera 2 units away; a texel is 1/128 of the UV range; tests/test_ray_setup.py
    holds the set-up along independent camera rays at other clip ranges)."""
    surface = synthetic.plane("rock_noise", 128)
    view = synthetic.orbit_view(30.0, width=160, height=90)
    result = offscreen.render([surface], view, EXACT)
    origin, direction = camera.pixel_rays(view.view_matrix, view.projection, view.width, view.height)
    mask = result.mask
    expected = rays.texture_rays(
        origin[mask], direction[mask], surface.shell.tri_tex_from_world[0], uv_domain=surface.shell.uv_domain
    )
    texels = np.array([128.0, 128.0, 1.0])
    origin_error = np.abs(result.ray_origin[mask] - expected.o) * texels
    assert origin_error[:, :2].max() < 0.01, origin_error.max(axis=0)
    rel = np.abs(result.ray_dir[mask] - expected.d) / np.abs(expected.d).max(axis=1, keepdims=True)
    assert rel.max() < 1e-4


def test_hits_are_blenders_displacement_in_object_space(gpu_info):
    """P + N * (h - midlevel) * scale in object space, under a non-uniform, translated, rotated matrix."""
    raw = height_maps.make("smooth_noise", 64) * 0.8 + 0.1  # raw values in [0.1, 0.9]
    midlevel, scale = 0.3, 0.25
    field = heightfield.from_raw(raw, "REPEAT", scale=scale)
    angle = np.radians(20.0)
    rot = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    matrix = np.eye(4)
    matrix[:3, :3] = rot @ np.diag([1.5, 0.8, 0.6])
    matrix[:3, 3] = (0.2, -0.1, 0.05)
    surface = synthetic.surface(grid_mesh(1, 1), field, midlevel=midlevel, scale=scale, matrix_world=matrix)
    view = synthetic.orbit_view(45.0, width=160, height=90, distance=3.0)
    result = offscreen.render([surface], view, EXACT)
    mask = result.mask
    assert mask.sum() > 2000
    inv = np.linalg.inv(matrix)
    obj = result.position[mask] @ inv[:3, :3].T + inv[:3, 3]
    uv = result.uv[mask]
    # The grid spans [-1, 1]^2 with UV [0, 1]^2: object x, y follow the uv.
    np.testing.assert_allclose(obj[:, 0], uv[:, 0] * 2 - 1, atol=2e-5)
    np.testing.assert_allclose(obj[:, 1], uv[:, 1] * 2 - 1, atol=2e-5)
    bilinear_raw = heightfield.sample_bilinear(heightfield.from_raw(raw, "REPEAT"), uv[:, 0], uv[:, 1])
    raw_at_hit = field.raw_min + bilinear_raw * (field.raw_max - field.raw_min)
    np.testing.assert_allclose(obj[:, 2], (raw_at_hit - midlevel) * scale, atol=2e-5)


def test_negative_scale_displaces_the_other_way(gpu_info):
    raw = height_maps.make("bricks", 64)
    for scale in (0.2, -0.2):
        field = heightfield.from_raw(raw, "REPEAT", scale=scale)
        surface = synthetic.surface(grid_mesh(1, 1), field, scale=scale)
        result = offscreen.render([surface], synthetic.orbit_view(50.0, width=120, height=70), EXACT)
        z_obj = result.position[result.mask][:, 2]
        bilinear = heightfield.sample_bilinear(heightfield.from_raw(raw, "REPEAT"), *result.uv[result.mask].T)
        raw_at_hit = field.raw_min + bilinear * (field.raw_max - field.raw_min)
        np.testing.assert_allclose(z_obj, (raw_at_hit - 0.5) * scale, atol=2e-5)


def test_depth_buffer_holds_the_displaced_hit_and_nearer_surfaces_win(gpu_info):
    """gl_FragDepth is the hit's depth: the depth buffer equals the projected world position, and a
    surface lifted above another hides it wherever both are hit."""
    low = synthetic.plane("rock_noise", 64, scale=0.1)
    high_field = heightfield.from_raw(height_maps.make("bricks", 64), "REPEAT", scale=0.1)
    lift = np.eye(4)
    lift[:3, 3] = (0.5, 0.0, 0.3)
    high = synthetic.surface(
        grid_mesh(1, 1), high_field, scale=0.1, matrix_world=lift, id_offset=low.shell.map_count
    )
    view = synthetic.orbit_view(55.0, width=160, height=90, distance=3.0)
    colors, depth, _ = offscreen.draw([low, high], view, EXACT, full_outputs=True)
    result = offscreen.render([low, high], view, EXACT)
    depth = offscreen.read_texture(depth)
    mask = result.mask
    clip = np.c_[result.position[mask], np.ones(mask.sum())] @ view.view_projection.T
    expected = clip[:, 2] / clip[:, 3] * 0.5 + 0.5
    np.testing.assert_allclose(depth[mask], expected, atol=1e-5)
    only_low = offscreen.render([low], view, EXACT).mask
    only_high = offscreen.render([high], view, EXACT).mask
    overlap = only_low & only_high
    assert overlap.sum() > 300
    high_ids = result.map_id[overlap] >= low.shell.map_count
    assert high_ids.mean() > 0.999, "the lifted surface must hide the one below it"


def test_self_shadowing(gpu_info):
    surface = synthetic.plane("rock_noise", 64, scale=0.2)
    view = synthetic.orbit_view(50.0, width=120, height=70)
    lit = offscreen.render([surface], view, EXACT.with_(light_dir=(0.0, 0.0, 1.0)))
    overhead = offscreen.render([surface], view, EXACT.with_(light_dir=(0.0, 0.0, 1.0), shadow=True))
    # A height field has no overhangs: light straight above never shadows it.
    np.testing.assert_allclose(overhead.color[lit.mask], lit.color[lit.mask], atol=1e-6)
    low_light = EXACT.with_(light_dir=(1.0, 0.2, 0.25))
    plain = offscreen.render([surface], view, low_light)
    shadowed = offscreen.render([surface], view, low_light.with_(shadow=True))
    darker = (shadowed.color.sum(axis=2) < plain.color.sum(axis=2) - 1e-3) & plain.mask
    assert 0.02 < darker.sum() / plain.mask.sum() < 0.9


def test_orthographic_camera_and_flipped_tangent_stay_exact(gpu_info):
    surface = synthetic.plane("steps", 64)
    ortho = synthetic.orbit_view(35.0, width=140, height=80, orthographic_height=2.5)
    interval = EXACT.with_(method_id="INTERVAL", inner="MAXMIP")
    for settings in (
        EXACT,
        EXACT.with_(flip_u=True),
        EXACT.with_(flip_v=True),
        interval,
        interval.with_(flip_u=True, flip_v=True),
    ):
        ev = accuracy.evaluate_view([surface], ortho, settings)
        assert ev.metrics["reference_hits"] > 1000
        assert ev.metrics["hole_rate"] == 0.0 and ev.metrics["wrong_hit_rate"] == 0.0
        assert ev.metrics["uv_error_texels"]["p99"] < 1e-3
    flipped = offscreen.render([surface], ortho, EXACT.with_(flip_u=True))
    plain = offscreen.render([surface], ortho, EXACT)
    both = flipped.mask & plain.mask
    assert np.abs(flipped.uv[both] - plain.uv[both]).max() > 1e-3, "flipping the tangent must change the look"


def test_fade_to_normal_mapping_with_distance(gpu_info):
    """Past fade_distance the base surface is drawn with the height map's normal (BUMP); well
    inside it the method is untouched; in between the hit blends and stays finite."""
    surface = synthetic.plane("bricks", 64, scale=0.15)
    view = synthetic.orbit_view(35.0, width=120, height=70)
    bump = offscreen.render([surface], view, MethodSettings(method_id="BUMP"))
    exact = offscreen.render([surface], view, EXACT)
    near_fade = offscreen.render([surface], view, EXACT.with_(fade_distance=0.05))
    far_fade = offscreen.render([surface], view, EXACT.with_(fade_distance=1000.0))
    mid_fade = offscreen.render([surface], view, EXACT.with_(fade_distance=2.4))
    np.testing.assert_allclose(near_fade.uv[near_fade.mask], bump.uv[near_fade.mask], atol=1e-6)
    assert near_fade.fetches[near_fade.mask].max() <= 1.0, "faded pixels must not search"
    np.testing.assert_array_equal(far_fade.mask, exact.mask)
    np.testing.assert_allclose(far_fade.uv[exact.mask], exact.uv[exact.mask], atol=1e-6)
    both = mid_fade.mask & exact.mask & bump.mask
    assert np.isfinite(mid_fade.uv[mid_fade.mask]).all()
    moved = np.abs(mid_fade.uv[both] - exact.uv[both]).max(axis=1) > 1e-4
    assert 0.0 < moved.mean() < 1.0, "some pixels fade, the nearest do not"


def test_far_from_the_uv_origin_the_search_stays_exact(gpu_info):
    """UVs 1000 tiles from the origin (REPEAT): searches run in the ray's own tile, so float32 keeps
    sub-texel precision; the interval grid stays conservative there too."""
    from dataclasses import replace

    field = heightfield.from_raw(height_maps.make("rock_noise", 128), "REPEAT", scale=0.1)
    mesh = grid_mesh(1, 1)
    far = replace(mesh, loop_uv=mesh.loop_uv + 1000.0)
    surface = synthetic.surface(far, field, scale=0.1)
    view = synthetic.orbit_view(25.0, width=160, height=90)
    for settings in (
        EXACT,
        EXACT.with_(method_id="INTERVAL", inner="CELLS"),
        EXACT.with_(method_id="INTERVAL", inner="SECANT", steps=64),
    ):
        ev = accuracy.evaluate_view([surface], view, settings)
        m = ev.metrics
        assert m["reference_hits"] > 2000
        if settings.search_method != "SECANT":
            assert m["hole_rate"] == 0.0 and m["wrong_hit_rate"] == 0.0, m
            assert m["uv_error_texels"]["p99"] < 1e-2, m["uv_error_texels"]
        if settings.uses_interval:
            r, ref = ev.result, ev.reference
            used = r.used_interval & r.mask & ref.mask
            ys, xs = np.nonzero(used)
            block = r.intervals[ys // settings.block, xs // settings.block]
            z = ref.z[ys, xs]
            assert used.sum() > 1000
            assert ((z <= block[:, 0] + 2e-5) & (z >= block[:, 1] - 2e-5)).all()
