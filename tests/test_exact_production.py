# SPDX-License-Identifier: GPL-3.0-or-later
"""The exact walks at production map sizes (issue 26): 4096^2 and 8192^2 maps at 1-3 degrees and from an
eye inside the shell, where rays cross thousands to tens of thousands of cells.

Every exact walk (the cell walk, max-mip, and the interval grid with its default inner walk) must be
exact there as on small maps, judged against the float64 reference (core/reference.py) traced along the
very rays the shader searched: no hole, no extra or wrong hit, uv error p99 <= 1e-3 texel, and no walk
may run out of its budget.  Along float64 camera rays (which also charges the float32 ray set-up to the
method) the uv error p99 must stay <= 0.05 texel.

Before the fix (the walks located their cell afresh from a point nudged along the ray: past ~1,000
cells of travel the rounding of t times the travel outgrew the nudge and the walk stalled; the cell
walk then reported a hit where its budget ended, max-mip finished with a linear search) these views
gave, at this resolution (llvmpipe): fbm4096_repeat at 2 degrees, cell walk 38 extra and 130 wrong hits
(up to 2,680 texels), max-mip 2 holes and 16 wrong, the interval grid 3 holes and 16 wrong;
photo8192_repeat from inside, cell walk 7 extra and 83 wrong, max-mip and the interval grid 74 holes, 7
extra and 1 wrong at the 65,537-iteration budget; at 3 degrees, cell walk 19 extra and 134 wrong, max-mip
58 holes and 7 wrong.  bricks4096_extend at 1 degree (cliffs, rays ending on the first brick top) was
already exact; it guards EXTEND at this size.  After: none of these.  One more was left until the leaf
test was cut to its cell in a parameter local to the segment (lib_patch.glsl, cell_span): on
photo8192_repeat from inside at 96x64, max-mip missed one ray of 3,324 that dips 2.4e-5 of the range
under a crest for 2.1e-9 of t across a cell edge, about one float32 ulp of t there (rays cross 680,000
cells per unit of t): the cell's start, an ulp of t outside it, had its height read at the edge while
the patch's slope was taken at the point, which moved the root out of the cell.

Small targets (80x48) keep the CPU reference and llvmpipe fast; the maps are generated in a few seconds
(tests/hard_scenes.py) and each is built, uploaded and judged once for all its views.
"""

from __future__ import annotations

from functools import lru_cache

import hard_scenes
import numpy as np
import pytest
from pixel_displacement.core import camera, evaluate, heightfield
from pixel_displacement.core import shell as shell_mod
from pixel_displacement.core.records import MethodSettings, Surface, View
from pixel_displacement.render import accuracy, debug_views, gpu_resources, offscreen, passes

EXACT_WALKS = {
    "CELLS": MethodSettings(method_id="CELLS"),
    "MAXMIP": MethodSettings(method_id="MAXMIP"),
    "INTERVAL+CELLS_MAXMIP": MethodSettings(method_id="INTERVAL", inner="CELLS_MAXMIP"),
}
# Along the rays searched: float32 rounding of the hit's t (rays at 2 degrees over 3 tiles of 4096^2 travel
# 17,600 texels per unit of t: one ulp of t near 0.5 is 1e-3 texel) and of the written uv (half an ulp of u in [1, 2): 2.4e-4 texel of a 4096^2 map,
# 4.9e-4 of an 8192^2 one).  Measured p99 6e-5 to 9.8e-4 texel (the cell walk on fbm4096_repeat).
SAME_RAY_P99_TEXELS = 1e-3
# Along float64 camera rays: the float32 ray set-up moves a grazing ray by up to a few 1e-3 texel
# (measured p99 2.9e-4 to 4.4e-3).
CAMERA_RAY_P99_TEXELS = 0.05
MIN_REFERENCE_HITS = 600  # each view shows enough surface to judge

CASES = [
    (scene.name, view_name, walk)
    for scene in hard_scenes.PRODUCTION_SCENES
    for view_name in scene.views
    for walk in EXACT_WALKS
]


# ---- A budget end is a miss, counted and shown ------------------------------------------------------------


def _long_ray_scene() -> tuple[Surface, View]:
    """Rays too long for the cell walk's cap (CELLS_MAX_BUDGET, 49,152 cells): an eye inside the shell of a
    plane whose UVs run over 164 tiles, level with the middle of the shell over a flat floor (one texel at 1
    in the image's middle gives the shell its height; the image is extended past its edges, so that bump
    stands once, at the plane's centre), looking almost level along the diagonal.  The steeper rays reach
    the floor within the cap, the others cross up to 80,000 cells before the floor or the plane's edge.
    With one bump on their way at most, the eight rays of an llvmpipe invocation step nearly in lockstep,
    so the walk's own cap, not the driver's 65,535 loop iterations per invocation, ends them: the same
    pixels in every render."""
    raw = np.zeros((256, 256), dtype=np.float32)
    raw[128, 128] = 1.0
    field = heightfield.from_raw(raw, "EXTEND")
    shell = shell_mod.build_shell(
        hard_scenes.production_plane(164.0), np.eye(4), field.displacement_range(0.5, 0.1)
    )
    surface = Surface(
        "long_rays",
        shell,
        field,
        field.z_of_displacement(0.0, 0.5, 0.1),
        gpu_resources.shell_key(shell),
        gpu_resources.height_key(field),
        wrap_domain=shell.has_boundary,
    )
    eye, heading = np.array([-0.95, -0.95, 0.0]), np.radians(45.0)
    target = eye + np.array([np.cos(heading), np.sin(heading), -0.025])
    width, height = 32, 16
    view = View(
        camera.look_at(eye, target), camera.perspective(3.0, width / height, 0.005, 100.0), width, height
    )
    return surface, view


def test_a_budget_end_is_a_counted_miss_shown_by_the_error_view(gpu_info):
    # First in the file: run after the production maps (1 GB each, freed) its error view once showed the
    # budget ends as hits (magenta) in a full run; alone, and after any one of them, it shows them white.
    gpu_resources.free_all()
    debug_views.free_all()
    surface, view = _long_ray_scene()
    settings = MethodSettings(method_id="CELLS")
    # The error view (its exact reference traced once, the one slow step here) first, then the buffers.
    colors, _depth, fb = offscreen._targets((view.width, view.height), 1)
    with fb.bind():
        fb.clear(color=(0.0, 0.0, 0.0, 0.0), depth=1.0)
        with passes.GPUState():
            legend = debug_views.draw([surface], view, settings, "ERROR", region_key="budget end test")
    shown = offscreen.read_texture(colors[0])
    result = offscreen.render([surface], view, settings)
    gave_up = result.budget_end
    assert int(gave_up.sum()) > 20, "the scene must take the cell walk past its cap"
    assert not (gave_up & result.mask).any(), "a walk that ran out of iterations reported a hit"
    assert np.allclose(shown[gave_up, :3], debug_views.GAVE_UP), "the error view shows budget ends in white"
    assert not np.allclose(shown[result.mask, :3], debug_views.GAVE_UP, atol=0.05)
    assert f"{int(gave_up.sum())} out of steps" in legend, legend
    # Max-mip skips the flat floor tile by tile: the same rays fit its budget, and it finds their hits.
    mm = offscreen.render([surface], view, MethodSettings(method_id="MAXMIP"))
    assert not mm.budget_end.any()
    assert (mm.mask & gave_up).sum() > 10


# ---- Production maps ----------------------------------------------------------------------------------------


@lru_cache(maxsize=1)  # one production map in memory at a time (an 8192^2 map and its pyramid: ~1 GB)
def _surface(name: str) -> Surface:
    gpu_resources.free_all()
    return hard_scenes.production_surface(hard_scenes.PRODUCTION[name])


@lru_cache(maxsize=2)
def _view(name: str, view_name: str) -> View:
    return hard_scenes.PRODUCTION[name].views[view_name]()


@lru_cache(maxsize=2)
def _camera_reference(name: str, view_name: str) -> evaluate.ReferenceView:
    return accuracy.reference([_surface(name)], _view(name, view_name), MethodSettings())


# The reference along the rays searched, per view: every walk sets its rays up with the same code, so one
# walk's traced reference serves the others when their hits and rays are the same (checked; else traced).
_traced: dict[tuple[str, str], accuracy.Evaluation] = {}


def _same_rays(a: offscreen.RenderResult, b: offscreen.RenderResult) -> bool:
    m = a.mask
    return bool(
        np.array_equal(m, b.mask)
        and np.array_equal(a.ray_origin[m], b.ray_origin[m])
        and np.array_equal(a.ray_dir[m], b.ray_dir[m])
        and np.array_equal(a.ray_end[m], b.ray_end[m])
    )


def _evaluate(name: str, view_name: str, walk: str) -> accuracy.Evaluation:
    surfaces, view, settings = [_surface(name)], _view(name, view_name), EXACT_WALKS[walk]
    first = _traced.get((name, view_name))
    if first is not None:
        ev = accuracy.evaluate_view(surfaces, view, settings, first.reference)
        if _same_rays(ev.result, first.result):
            return ev
    ev = accuracy.evaluate_view(surfaces, view, settings)
    _traced.setdefault((name, view_name), ev)
    return ev


@pytest.mark.parametrize("name, view_name, walk", CASES)
def test_exact_walks_at_production_sizes(gpu_info, name, view_name, walk):
    surface = _surface(name)
    ev = _evaluate(name, view_name, walk)
    m = ev.metrics
    both = ev.result.mask & ev.reference.mask
    same_ray = evaluate.uv_error_texels(ev.result.uv[both], ev.reference.uv[both], surface.field)
    cam = _camera_reference(name, view_name)
    cam_both = ev.result.mask & cam.mask
    camera_ray = evaluate.uv_error_texels(ev.result.uv[cam_both], cam.uv[cam_both], surface.field)
    where = (
        f"{walk} on {name} ({view_name}): holes {m['holes']} extra {m['extra']} wrong {m['wrong_hits']} "
        f"budget ends {m['budget_ends']} of {m['reference_hits']}; uv p99 {np.percentile(same_ray, 99):.3g} "
        f"max {m['uv_error_texels']['max']:.3g} texel; camera rays p99 {np.percentile(camera_ray, 99):.3g}"
    )
    assert m["reference_hits"] >= MIN_REFERENCE_HITS, where
    assert m["budget_ends"] == 0, where
    assert m["holes"] == 0 and m["extra"] == 0 and m["wrong_hits"] == 0, where
    assert np.percentile(same_ray, 99) <= SAME_RAY_P99_TEXELS, where
    assert np.percentile(camera_ray, 99) <= CAMERA_RAY_P99_TEXELS, where


def test_a_crest_touched_across_a_cell_edge_for_an_ulp_of_t_is_found(gpu_info):
    # Last in the file: the photograph-like 8192^2 map is the one still built.  At 96x64 one ray of this
    # inside view dips under a crest for 2.1e-9 of t across a cell edge (about one float32 ulp of t): max-mip
    # and the interval grid over it missed it until the leaf test was cut to its cell in s (cell_span).  The
    # cell walk alone is not judged here: on llvmpipe this view's longest rays (35,000-45,000 cells) run it
    # into the driver's 65,535 loop iterations per 8-pixel invocation (LP_MAX_TGSI_LOOP_ITERATIONS), 72
    # counted misses (as test_a_budget_end_is_a_counted_miss_shown_by_the_error_view checks: never a hit).
    surface = _surface("photo8192_repeat")
    view = hard_scenes.inside_view((0.9, 0.8), 215.0, size=(96, 64))
    first = None
    for walk in ("MAXMIP", "INTERVAL+CELLS_MAXMIP"):
        ev = accuracy.evaluate_view([surface], view, EXACT_WALKS[walk], first and first.reference)
        if first is not None and not _same_rays(ev.result, first.result):
            ev = accuracy.evaluate_view([surface], view, EXACT_WALKS[walk])  # its own rays: traced afresh
        first = first or ev
        m = ev.metrics
        where = (
            f"{walk}: holes {m['holes']} extra {m['extra']} wrong {m['wrong_hits']} of {m['reference_hits']}"
        )
        assert m["reference_hits"] >= MIN_REFERENCE_HITS, where
        assert m["budget_ends"] == 0 and m["holes"] == 0 and m["extra"] == 0 and m["wrong_hits"] == 0, where
