# SPDX-License-Identifier: GPL-3.0-or-later
"""The ray set-up holds at any clip range: exact methods stay strictly accurate end to end.

The other accuracy tests trace the reference along the rays the shader
reported, so they measure the search; here the reference walks independent
float64 camera rays (built from the eye, the look-at basis and the field of
view, not from any matrix), so the float32 ray set-up is charged to the
method too.  Clip ranges: Blender's viewport default (0.01, 1000), a camera's
default (0.1, 100), a near plane at 1e-4 of the distance, an orthographic
viewport (clip range centred on the view, as Blender's), and a scene 1000
units from the world origin.
"""

from __future__ import annotations

import allowances
import numpy as np
import pytest
from pixel_displacement.core import camera, evaluate, method_choice
from pixel_displacement.core.records import MethodSettings, View
from pixel_displacement.core.shell import grid_mesh
from pixel_displacement.render import accuracy, offscreen, synthetic

pytestmark = pytest.mark.compat

# Strict accuracy, as the benchmark's strict level (bench/analysis.py): p99 uv error in texels, and the
# rates of wrong hits (over 1 texel off) and holes among the pixels the reference hits.
STRICT_P99_TEXELS = 0.05
STRICT_RATE = 1e-3
# No single pixel further off than this (texels): a float32 set-up error shows as isolated far-off pixels
# before it moves the p99 (the unprojected set-up put single pixels 3.8 texels off in the orthographic case).
MAX_TEXELS = 0.25

DISTANCE = 2.2
FOV_DEG = 45.0
WIDTH, HEIGHT = 192, 108
FAR_OFFSET = np.array([1000.0, -1000.0, 250.0])  # "far from the world origin": about 1400 units

# name -> (near, far, orthographic height or None, world offset of scene and camera)
CASES = {
    "viewport_default": (0.01, 1000.0, None, np.zeros(3)),
    "camera_default": (0.1, 100.0, None, np.zeros(3)),
    "near_1e-4_of_distance": (1e-4 * DISTANCE, 100.0, None, np.zeros(3)),
    "orthographic_viewport": (-500.0, 500.0, 2.0, np.zeros(3)),
    "far_from_origin": (0.01, 1000.0, None, FAR_OFFSET),
}
EXACT_SETTINGS = {
    "INTERVAL:CELLS": MethodSettings(),  # the default
    "CELLS": MethodSettings(method_id="CELLS", steps=512),
    "MAXMIP": MethodSettings(method_id="MAXMIP", steps=512),
}


def independent_rays(eye: np.ndarray, target: np.ndarray, near: float, ortho_height: float | None):
    """Pixel rays in float64 from the camera's own parameters: on the near plane, unit view depth."""
    forward = target - eye
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    aspect = WIDTH / HEIGHT
    x = ((np.arange(WIDTH) + 0.5) / WIDTH * 2.0 - 1.0)[None, :, None]
    y = ((np.arange(HEIGHT) + 0.5) / HEIGHT * 2.0 - 1.0)[:, None, None]
    if ortho_height is None:
        half = np.tan(np.radians(FOV_DEG) / 2.0)
        direction = forward + x * half * aspect * right + y * half * up
        return eye + near * direction, direction
    plane = eye + x * (ortho_height * aspect / 2.0) * right + y * (ortho_height / 2.0) * up + near * forward
    return plane, np.broadcast_to(forward, plane.shape)


def case_view(case: str):
    near, far, ortho, offset = CASES[case]
    target = offset + np.array([0.0, 0.0, 0.0])
    eye = camera.orbit_eye(target, DISTANCE, 30.0, -80.0)
    aspect = WIDTH / HEIGHT
    projection = (
        camera.perspective(FOV_DEG, aspect, near, far)
        if ortho is None
        else camera.orthographic(ortho, aspect, near, far)
    )
    view = View(camera.look_at(eye, target), projection, WIDTH, HEIGHT)
    return view, independent_rays(eye, target, near, ortho)


def case_surface(case: str):
    matrix = np.eye(4)
    matrix[:3, 3] = CASES[case][3]
    plane = synthetic.plane("bricks", 128)
    return synthetic.surface(grid_mesh(1, 1, size=(2.0, 2.0)), plane.field, scale=0.1, matrix_world=matrix)


def end_to_end_metrics(case: str, settings: MethodSettings) -> dict:
    surfaces = [case_surface(case)]
    view, rays_world = case_view(case)
    result = offscreen.render(surfaces, view, settings)
    ids = np.where(result.mask, result.map_id, offscreen.render_shell_ids(surfaces, view, settings))
    maps = accuracy.surface_maps(surfaces, settings)
    ref = evaluate.reference_view(
        maps, view.view_matrix, view.projection, WIDTH, HEIGHT, ids, camera_rays=rays_world
    )
    return evaluate.compare(result.mask, result.uv, result.height, ref, maps)


@pytest.mark.parametrize("method", sorted(EXACT_SETTINGS))
@pytest.mark.parametrize("case", sorted(CASES))
def test_exact_methods_are_strictly_accurate_along_float64_camera_rays(gpu_info, case, method):
    m = end_to_end_metrics(case, EXACT_SETTINGS[method])
    line = (
        f"{case} {method}: p99 {m['uv_error_texels']['p99']:.4f} max {m['uv_error_texels']['max']:.3f} "
        f"wrong {m['wrong_hit_rate']:.5f} holes {m['hole_rate']:.5f} hits {m['common_hits']}"
    )
    print(line)
    assert m["common_hits"] > 5000, line
    assert m["uv_error_texels"]["p99"] <= STRICT_P99_TEXELS, line
    assert m["uv_error_texels"]["max"] <= MAX_TEXELS, line
    assert m["wrong_hit_rate"] <= STRICT_RATE, line
    assert m["hole_rate"] <= STRICT_RATE, line


@pytest.mark.parametrize("target", [allowances.STRICT, allowances.LOOSE])
@pytest.mark.parametrize("case", sorted(CASES))
def test_the_automatic_methods_pick_meets_its_target_along_float64_camera_rays(gpu_info, case, target):
    """The default (Automatic) at every clip range, its float32 set-up charged to it: what it picks for the
    view meets the error target asked for (p99), wrong hits and holes within the benchmark's allowance."""
    view, _ = case_view(case)
    settings = method_choice.automatic_settings([case_surface(case)], view, {"error_target": target})
    m = end_to_end_metrics(case, settings)
    line = (
        f"{case} at {target}: {settings.chosen_by.partition(': ')[0]}: p99 {m['uv_error_texels']['p99']:.4f} "
        f"wrong {m['wrong_hit_rate']:.5f} holes {m['hole_rate']:.5f} hits {m['common_hits']}"
    )
    print(line)
    assert m["common_hits"] > 5000, line
    assert m["uv_error_texels"]["p99"] <= target, line
    allowed = allowances.for_target(target)  # the benchmark's wrong-hit and hole allowances at the target
    assert m["wrong_hit_rate"] <= allowed["wrong_hit_rate"], line
    assert m["hole_rate"] <= allowed["hole_rate"], line


def test_the_set_up_is_affine_in_the_pixel_and_on_the_camera_rays():
    """core.camera.ray_setup (what the shader evaluates) against the independent rays, in float64."""
    for case in CASES:
        view, (origin, direction) = case_view(case)
        got_o, got_d = camera.pixel_rays(view.view_matrix, view.projection, WIDTH, HEIGHT)
        scale = DISTANCE + np.linalg.norm(CASES[case][3])
        np.testing.assert_allclose(got_o, origin, atol=1e-12 * scale * 1e3, err_msg=case)
        np.testing.assert_allclose(got_d, direction, atol=1e-12, err_msg=case)


@pytest.mark.parametrize("automatic", [False, True], ids=["exact_default", "automatic_0.05"])
@pytest.mark.parametrize("near", [0.01, 1e-4 * 3.6], ids=["viewport_default", "near_1e-4_of_distance"])
def test_the_curved_march_holds_at_blenders_clip_ranges(gpu_info, near, automatic):
    """The curved march (issue 12) forms its rays with camera_ray too: at the viewport's clip start and at
    1e-4 of the distance it stays within the bounds tests/test_curved_accuracy.py states at clip 0.05 (the
    chords' 0.1-texel tolerance on the p99, 0.5% of pixels wrong or covered by one side only).  Automatic
    asked for 0.05 texel is held to what it promises, not to the exact walks' tolerance: p99 <= 0.05 and
    the benchmark's strict allowances for wrong hits and for pixels one side only (measured 0.019 texel,
    no pixel one side only, none wrong, at both clip starts, where it picks the exact grid)."""
    from pixel_displacement.core import height_maps, heightfield, meshes, metrics

    field = heightfield.from_raw(height_maps.make("bricks", 128), "REPEAT", scale=0.1)
    surface = synthetic.surface(meshes.uv_sphere(32, 16), field, scale=0.1, model="AUTO")
    base = synthetic.orbit_view(30.0, width=160, height=90, distance=3.6)
    view = View(base.view_matrix, camera.perspective(45.0, 160 / 90, near, 1000.0), 160, 90)
    settings = MethodSettings()
    bound = {"p99_texels": 0.1, "wrong_hit_rate": 0.005, "hole_rate": 0.005}  # the exact walks' tolerance
    if automatic:  # the default's pick at the strict target: held to that target and its allowances
        settings = method_choice.automatic_settings([surface], view, {"error_target": allowances.STRICT})
        bound = allowances.for_target(allowances.STRICT)
    result = offscreen.render([surface], view, settings)
    ref = accuracy.curved_view([surface], view)[0]
    both = result.mask & ref.mask
    one_side = int((result.mask ^ ref.mask).sum())
    err = metrics.uv_error_texels(result.uv[both], ref.uv[both], (field.width, field.height), field.wrap)
    line = (
        f"curved at near {near:g}, {settings.label()}: hits {int(both.sum())}, one side only {one_side}, "
        f"uv p99 {np.quantile(err, 0.99):.4f} max {err.max():.3f} texel"
    )
    print(line)
    assert both.sum() > 3000, line
    assert one_side / max(int(ref.mask.sum()), 1) <= bound["hole_rate"], line
    assert np.quantile(err, 0.99) <= bound["p99_texels"], line
    assert np.mean(err > 1.0) <= bound["wrong_hit_rate"], line
