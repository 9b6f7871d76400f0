# SPDX-License-Identifier: GPL-3.0-or-later
"""The Automatic method's model (core/method_choice.py), in plain numpy.

The GPU check of what it picks is tests/test_auto_method.py; here: the numpy twins of the shader's
searches converge to the exact reference, a view's travel is the geometry's, and the choice behaves
(nothing seen -> exact, a looser target never costs more, smooth and steep -> an approximate search,
single-texel spikes at grazing -> exact).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pixel_displacement.core import camera, height_maps, heightfield, meshes, method_choice
from pixel_displacement.core.records import View
from pixel_displacement.core.shell import grid_mesh
from pixel_displacement.core.surfaces import build_surface


def _field(name: str, size: int = 128) -> heightfield.HeightField:
    return heightfield.from_raw(height_maps.make(name, size))


@pytest.fixture(scope="module")
def smooth_profile():
    return method_choice.map_profile(_field("smooth_noise"), rays=256)


def test_the_numpy_searches_converge_to_the_exact_hit(smooth_profile):
    """A dense linear stage (2 steps per texel) and 6 secant iterations leave float rounding only: the
    twins bracket and refine the same function the reference solves (a wrong twin would not converge).

    A ray's error is inf where the reference misses it or the setting was not replayed, so no rung is
    skipped for holding one: up to 64 texels of travel (128 steps, under the step cap) every rung is
    replayed and its p99 taken with the infinities in it (more than 1% of rays missed reads as inf); the
    rungs not replayed (every ray inf: some ray would take more steps than the cap) are the ladder's top
    and cost more than every replayed rung, so the choice never takes one for cheap."""
    p = smooth_profile
    c = p.candidates.index(method_choice.Candidate("SECANT", 2.0, 6))
    replayed = np.isfinite(p.errors[c]).any(axis=-1)
    skipped = ~replayed
    assert replayed[p.travels <= 64].all(), p.travels[~replayed]
    first_skipped = int(np.argmax(skipped)) if skipped.any() else len(p.travels)
    assert not replayed[first_skipped:].any(), "a rung past the cap was replayed"
    if skipped.any():
        assert p.samples[c, skipped].min() > p.samples[c, replayed].max(), p.samples[c]
    dense = np.flatnonzero(p.travels <= 64)
    assert dense.size > 0
    for k in dense:
        assert np.percentile(p.errors[c, k], 99) < 2e-3, p.travels[k]


def test_errors_shrink_with_more_steps(smooth_profile):
    p = smooth_profile
    k = int(np.flatnonzero(p.travels == 16.0)[0])
    p99 = [
        np.percentile(p.errors[p.candidates.index(method_choice.Candidate("POM", d)), k], 99)
        for d in (0.25, 2.0)
    ]
    assert p99[1] < p99[0]


def _plane_surface(thickness: float, size: int = 64):
    raw = height_maps.make("rock_noise", size)
    field = heightfield.from_raw(raw, scale=thickness)
    surface, problems = build_surface(
        "plane", grid_mesh(2, 2), np.eye(4), field, midlevel=0.5, scale=thickness, model="FACETED"
    )
    assert surface is not None, problems
    return surface


@pytest.mark.parametrize("elevation", [20.0, 45.0, 70.0])
def test_a_plane_seen_orthographically_has_its_analytic_travel(elevation):
    """2 x 2 units, UV 0..1, a 64-texel map, shell `thickness` deep: travel = thickness * W / 2 * cot(elevation)."""
    thickness = 0.1
    surface = _plane_surface(thickness)
    eye = camera.orbit_eye((0, 0, 0), 6.0, elevation, -30.0)
    view = View(camera.look_at(eye, (0, 0, 0)), camera.orthographic(3.0, 1.0, 0.1, 20.0), 64, 64)
    travel, weight, _ = method_choice.surface_travels(surface, view)
    span = surface.field.raw_max - surface.field.raw_min  # the shell spans the map's range, times the scale
    expected = thickness * span * 64 / 2.0 / math.tan(math.radians(elevation))
    seen = weight > 0
    assert seen.mean() > 0.9
    np.testing.assert_allclose(travel[seen], expected, rtol=1e-6)
    # The pieces' projected areas add up to the plane's: 2 x 2 units at sin(elevation), 64 px per 3 units.
    np.testing.assert_allclose(
        weight.sum(), 4.0 * math.sin(math.radians(elevation)) * (64 / 3.0) ** 2, rtol=1e-6
    )


def _uniform(profile, travel: float, block_level: int = 2) -> tuple:
    """A view of 10 equal pixels at one travel (a block beam 2**block_level cells wide)."""
    return (profile, np.full(10, travel), np.ones(10), np.full(10, block_level))


def test_nothing_seen_chooses_exact(smooth_profile):
    choice = method_choice.choose([(smooth_profile, np.array([4.0, 8.0]), np.zeros(2), np.full(2, 2))], 0.5)
    assert choice.candidate.exact


def test_a_looser_target_never_costs_more(smooth_profile):
    costs = []
    for target in (0.01, 0.05, 0.2, 0.5, 1.0):
        c = method_choice.choose([_uniform(smooth_profile, 8.0)], target)
        costs.append(c.predicted_samples * method_choice.SAMPLE_COST[c.candidate.method_id])
    assert costs == sorted(costs, reverse=True)


def test_smooth_and_steep_takes_a_cheap_search_spikes_at_grazing_take_the_exact_grid(smooth_profile):
    # 4 texels of travel per height: at 2 the cell walk alone (two cells to the hit) costs what POM does.
    steep = method_choice.choose([_uniform(smooth_profile, 4.0)], 0.05)
    assert steep.candidate.method_id in {"POM", "SECANT"}
    costs = method_choice.SAMPLE_COST  # chosen for costing less than the cheapest exact walk, weighed
    exact_cost = steep.exact_samples * costs[steep.exact_candidate.method_id]
    assert steep.predicted_samples * costs[steep.candidate.method_id] < exact_cost
    spikes = method_choice.map_profile(_field("spikes"), rays=256)
    grazing = method_choice.choose([_uniform(spikes, 256.0)], 0.05)
    assert grazing.candidate.exact


def _translated(surface_mesh, offset, field, model="FACETED"):
    matrix = np.eye(4)
    matrix[:3, 3] = offset
    surface, problems = build_surface("s", surface_mesh, matrix, field, midlevel=0.5, scale=0.05, model=model)
    assert surface is not None, problems
    return surface


def _perspective_view(eye, size=96):
    return View(camera.look_at(eye, (0, 0, 0)), camera.perspective(50.0, 1.0, 0.1, 100.0), size, size)


def test_a_view_change_reuses_the_pieces_terms_and_gives_view_travels_own_answer():
    """surface_travels keeps each surface's view-independent terms; a new view is then a few products and
    must equal view_travels computed from the triangles afresh (the same arithmetic, reordered)."""
    field = heightfield.from_raw(height_maps.make("rock_noise", 64), scale=0.05)
    surface = _translated(meshes.uv_sphere(12, 6, 0.8), (0.2, 0.0, 0.1), field)
    shell = surface.shell
    count = shell.triangle_count
    top = np.asarray(shell.position[: 3 * count], dtype=np.float64).reshape(count, 3, 3)
    bottom = top - np.asarray(shell.tri_world_from_tex[:, :, 2], dtype=np.float64)[:, None, :]
    rows = np.array(shell.tri_tex_from_world, dtype=np.float64)
    rows[:, 0] *= field.width
    rows[:, 1] *= field.height
    for azimuth in (0.0, 37.0, 145.0):
        view = _perspective_view(camera.orbit_eye((0, 0, 0), 3.0, 25.0, azimuth))
        got = method_choice.surface_travels(surface, view)
        # The triangles' own centres and corners, outside the cache: the definition, unreordered.
        sub = method_choice._subdivide
        ref_top, ref_bottom = sub(top, 2), sub(bottom, 2)
        ref_rows = np.repeat(rows, 16, axis=0)
        eye = np.linalg.inv(view.view_matrix)[:3, 3]
        d = [np.einsum("tij,tj->ti", ref_rows[:, :, :3], c.mean(axis=1) - eye) for c in (ref_top, ref_bottom)]
        travel = np.maximum(
            *[
                np.where(
                    x[:, 2] < 0, np.hypot(x[:, 0], x[:, 1]) / np.abs(np.where(x[:, 2] < 0, x[:, 2], 1)), 0
                )
                for x in d
            ]
        )
        np.testing.assert_allclose(got[0], travel, rtol=1e-9, atol=1e-12)
        assert (got[1] > 0).sum() > 0.3 * got[1].size  # about half the sphere faces the eye
        assert not np.any((got[1] > 0) & (d[1][:, 2] >= 0))  # a piece seen from below the shell weighs 0


def test_many_surfaces_are_judged_as_one_set_of_pieces_that_stands_for_all_of_them():
    """Ten objects cost one object's pieces (MAX_VIEW_PIECES over all of them, each sampled piece weighted
    by the triangles it stands for): their weights still add up to what each judged alone sees, and the
    pick is the one made from every surface's full set of pieces."""
    field = heightfield.from_raw(height_maps.make("smooth_noise", 64), scale=0.05)
    sphere = meshes.uv_sphere(32, 16, 0.4)
    surfaces = [_translated(sphere, (i % 4 - 1.5, i // 4 - 1.0, 0.0), field) for i in range(10)]
    view = _perspective_view(camera.orbit_eye((0, 0, 0), 6.0, 55.0, -60.0), size=256)
    travel, weight, level = method_choice.surfaces_travels(surfaces, view)
    assert travel.size <= method_choice.MAX_VIEW_PIECES
    alone = [method_choice.surface_travels(s, view) for s in surfaces]
    full_weight = sum(a[1].sum() for a in alone)
    assert abs(weight.sum() / full_weight - 1.0) < 0.05  # every 3rd triangle of 960, each standing for 3
    profile = method_choice.map_profile(field, rays=256)
    for target in (0.05, 0.5):
        shared = method_choice.choose([(profile, travel, weight, level)], target)
        separate = method_choice.choose([(profile, *a) for a in alone], target)
        assert shared.candidate == separate.candidate, (target, shared.reason, separate.reason)
        assert shared == method_choice.choose_for_view(surfaces, view, target, [profile] * len(surfaces))


def test_the_choice_follows_the_weights_in_use(smooth_profile):
    """A calibration that finds the approximate searches dear (or the exact walks cheap) moves the pick."""
    view = [_uniform(smooth_profile, 4.0)]
    assert method_choice.choose(view, 0.05).candidate.method_id in {"POM", "SECANT"}
    try:
        dear = {**method_choice.SAMPLE_COST, "POM": 1000.0, "SECANT": 1000.0}
        method_choice.use_sample_costs(dear, "calibrated: approximate searches dear")
        assert method_choice.choose(view, 0.05).candidate.exact
    finally:
        method_choice.use_sample_costs(None)
    assert method_choice.choose(view, 0.05).candidate.method_id in {"POM", "SECANT"}


def test_the_cell_walk_alone_is_a_candidate_where_its_rays_hit_near_the_top(smooth_profile):
    """Issue 22: texel-sharp bricks seen steeply hit within a cell or two of the shell's top, so the cell
    walk alone (no pass 1) is the cheapest exact walk; its cost is the replayed cells to the hit, which
    grows with the travel, so at a grazing view of a smooth map a walk with pass 1 (or an approximate
    search) costs less."""
    bricks = method_choice.map_profile(_field("bricks"), rays=256)
    steep = method_choice.choose([_uniform(bricks, 1.0)], 0.05)
    assert steep.candidate == method_choice.Candidate(method_choice.EXACT_CELL_WALK)
    k = int(np.flatnonzero(bricks.travels == 1.0)[0])
    assert steep.exact_samples == pytest.approx(bricks.walk_samples[k])
    assert 1.0 <= bricks.walk_samples[k] <= 4.0  # about one cell per texel of travel, from z = 1 to the hit
    # The walk alone crosses every cell on the way: its samples grow about linearly with the travel.
    assert bricks.walk_samples[-1] > 100 * bricks.walk_samples[0]
    grazing = method_choice.choose([_uniform(smooth_profile, 256.0)], 0.05)
    assert grazing.candidate.method_id != method_choice.EXACT_CELL_WALK
    assert grazing.exact_candidate.method_id != method_choice.EXACT_CELL_WALK
    # Not where travels lie past the ladder: the top rung would understate the walk there.
    beyond = method_choice.choose([_uniform(bricks, 4.0 * bricks.travels[-1])], 0.05)
    assert beyond.candidate.method_id != method_choice.EXACT_CELL_WALK
