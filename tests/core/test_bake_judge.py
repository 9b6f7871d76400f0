# SPDX-License-Identifier: GPL-3.0-or-later
"""The bake's judge without Blender: one comparison for every truth (Cycles' passes included), Cycles'
occlusion edges, and the ground truth's triangle budget."""

from __future__ import annotations

import numpy as np
import pytest
from pixel_displacement.core import comparison, cycles_compare, displaced_mesh


def _buffers(depth, mask=None, uv=None, normal=None) -> comparison.Buffers:
    depth = np.asarray(depth, np.float64)
    mask = np.ones(depth.shape, bool) if mask is None else mask
    uv = np.zeros(depth.shape + (2,)) if uv is None else uv
    normal = np.tile([0.0, 0.0, 1.0], depth.shape + (1,)) if normal is None else normal
    return comparison.Buffers(mask=mask, uv=uv, height=None, view_depth=depth, normal=normal)


SURFACE = [comparison.SurfaceInfo(64, 64, "REPEAT", 0, 0, 0.5)]  # displacement range 0.5 world units


def test_cycles_row_reads_the_one_judge_in_percent_of_the_range():
    truth = _buffers(np.full((10, 10), 3.0))
    depth = np.full((10, 10), 3.0)
    depth[0, :] += 0.05  # 10% of the range on one row in ten
    mask = np.ones((10, 10), bool)
    mask[9, 9] = False  # one hole
    fig, err = comparison.compare_buffers(_buffers(depth, mask), truth, SURFACE, error_map="depth")
    row = comparison.cycles_row(fig, fig, edge_pixels=0)
    assert row["coverage_mismatch_pct"] == pytest.approx(1.0)  # 1 of 100 covered pixels
    assert row["depth_p50_pct"] == pytest.approx(0.0)
    assert row["depth_p99_pct"] == pytest.approx(10.0)
    assert row["depth_p99_all_pct"] == pytest.approx(10.0)
    assert np.isnan(err[9, 9]) and err[0, 0] == pytest.approx(0.1)
    assert set(row) >= {"depth_p95_pct", "normal_p95_deg", "uv_p99_texels", "edge_pct"}
    with pytest.raises(ValueError, match="one surface"):
        comparison.compare_buffers(_buffers(depth), truth, SURFACE * 2)


def test_the_curved_proofs_figures_are_the_same_judge():
    """cycles_compare.compare (tests/test_cycles_curved.py's figures) is compare_buffers on one surface."""
    rng = np.random.default_rng(1)
    depth = 2.0 + 0.01 * rng.random((12, 16))
    ours = cycles_compare.PixelBuffers(
        np.ones((12, 16), bool), depth, np.tile([0, 0, 1.0], (12, 16, 1)), 0 * depth[..., None].repeat(2, -1)
    )
    truth = cycles_compare.PixelBuffers(ours.mask, np.full((12, 16), 2.0), ours.normal, ours.uv)
    fig = cycles_compare.compare(ours, truth, displacement_range=0.5, image_size=(64, 64))
    same, _ = comparison.compare_buffers(
        cycles_compare.as_buffers(ours), cycles_compare.as_buffers(truth), SURFACE
    )
    assert fig["depth"] == same["depth_error_relative"] and fig["coverage_mismatch"] == 0.0


def test_occlusion_edges_are_breaks_not_slopes():
    """A steep but even slope (a floor at a grazing angle) has no edge; a step in depth has, on its two sides."""
    y = np.arange(20, dtype=np.float64)[:, None] * np.ones((1, 8))
    slope = 1.0 + 0.9 * y  # 0.9 per pixel: more than the jump, but linear
    mask = np.ones(slope.shape, bool)
    edges = cycles_compare.occlusion_edges(slope, mask, 0.5)
    assert not edges[1:-1, 1:-1].any() and edges[0].all()  # the image border counts as a silhouette
    step = slope.copy()
    step[10:] += 5.0
    edges = cycles_compare.occlusion_edges(step, mask, 0.5)
    assert edges[9, 1:-1].all() and edges[10, 1:-1].all() and not edges[5, 1:-1].any()


def test_the_budget_meets_texels_first_then_pixels():
    per_level2 = [2, 1]  # triangles per level^2 of two surfaces

    def count(i, level):
        return per_level2[i] * level * level

    # Both criteria fit: each surface gets the finer of the two.
    assert displaced_mesh.budget_levels([10, 20], [30, 5], count, 10_000, even=[False, False]) == [30, 20]
    # The texel levels fit but not the pixel ones: texel levels kept, pixel levels scaled into the budget.
    levels = displaced_mesh.budget_levels([10, 20], [100, 5], count, 3000, even=[False, False])
    assert levels[0] >= 10 and levels[1] == 20 and count(0, levels[0]) + count(1, levels[1]) <= 3000
    # Even the texel levels exceed it: all scaled by one factor, within the budget.
    levels = displaced_mesh.budget_levels([100, 100], [1, 1], count, 3000, even=[True, False])
    assert sum(count(i, lv) for i, lv in enumerate(levels)) <= 3000 and levels[0] % 2 == 0
