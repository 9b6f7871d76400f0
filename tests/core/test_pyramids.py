# SPDX-License-Identifier: GPL-3.0-or-later
"""Min/max pyramid: layout contract, exact level 0, conservative rectangle queries."""

from __future__ import annotations

import zlib

import numpy as np
import pytest
from pixel_displacement.core.heightfield import HeightField, sample_bilinear
from pixel_displacement.core.pyramids import build_minmax_pyramid, cell_of, cell_offset, query_minmax


def field(a, wrap: str = "REPEAT") -> HeightField:
    return HeightField(np.asarray(a, dtype=np.float32), wrap, 0.0, 1.0, False)


def test_cell_of_matches_contract():
    W = 4
    u = np.array([0.0, 0.5 / W, 0.99 / W, 1.5 / W, 3.6 / W, 1.0, 1.2, -0.3])
    np.testing.assert_array_equal(cell_of(u, W, "REPEAT"), [3, 0, 0, 1, 3, 3, 0, 2])
    np.testing.assert_array_equal(cell_of(u, W, "EXTEND"), [0, 1, 1, 2, 4, 4, 4, 0])
    assert cell_offset("REPEAT") == 0 and cell_offset("EXTEND") == 1 and cell_offset("CLIP") == 1


@pytest.mark.parametrize("wrap", ["REPEAT", "EXTEND", "CLIP"])
@pytest.mark.parametrize("shape", [(1, 1), (5, 3), (37, 100), (64, 64), (6, 12)])
def test_layout_and_levels(wrap, shape):
    rng = np.random.default_rng(0)
    a = rng.random(shape)
    p = build_minmax_pyramid(field(a, wrap))
    H, W = shape
    nu, nv = (W, H) if wrap == "REPEAT" else (W + 1, H + 1)
    assert p.cells == (nu, nv)
    assert p.levels[0] == (0, 0, nu, nv)
    assert p.levels[-1][2:] == (1, 1)
    for (ox, oy, w, h), nxt in zip(p.levels, p.levels[1:]):
        assert nxt[2:] == (-(-w // 2), -(-h // 2))
        assert nxt[1] == nv
    # Level rectangles are disjoint and inside the atlas; the atlas is compact.
    used = np.zeros(p.atlas.shape[:2], dtype=int)
    for ox, oy, w, h in p.levels:
        used[oy : oy + h, ox : ox + w] += 1
    assert used.max() == 1 and used.sum() == sum(w * h for _, _, w, h in p.levels)
    assert p.atlas.shape[0] * p.atlas.shape[1] <= 2 * nu * nv + 2 * max(nu, nv) + 8
    assert p.nbytes == p.atlas.nbytes
    # Level l node n is the min/max over cells [n 2^l, (n+1) 2^l).
    lo0, hi0 = p.level(0)
    for lv in range(1, len(p.levels)):
        lo, hi = p.level(lv)
        s = 2**lv
        for j in range(lo.shape[0]):
            for i in range(lo.shape[1]):
                assert lo[j, i] == lo0[j * s : (j + 1) * s, i * s : (i + 1) * s].min()
                assert hi[j, i] == hi0[j * s : (j + 1) * s, i * s : (i + 1) * s].max()
    if wrap == "REPEAT":
        m = p.max_level_repeat
        assert nu % 2**m == 0 and nv % 2**m == 0
        assert m + 1 >= len(p.levels) or nu % 2 ** (m + 1) or nv % 2 ** (m + 1)


@pytest.mark.parametrize("wrap", ["REPEAT", "EXTEND"])
def test_level0_exact_on_cells(wrap):
    rng = np.random.default_rng(1)
    a = rng.random((6, 7))
    f = field(a, wrap)
    p = build_minmax_pyramid(f)
    lo, hi = p.level(0)
    W, H = 7, 6
    off = cell_offset(wrap)
    # Dense samples inside each cell reach its corner extremes (the corners are samples).
    for j in range(p.cells[1]):
        for i in range(p.cells[0]):
            x0, y0 = i - off, j - off  # texel-space lower corner of the cell
            xs = np.linspace(x0, x0 + 1, 9)
            ys = np.linspace(y0, y0 + 1, 9)
            X, Y = np.meshgrid(xs, ys)
            hs = sample_bilinear(f, (X + 0.5) / W, (Y + 0.5) / H)
            assert hs.min() == pytest.approx(lo[j, i], abs=1e-7)
            assert hs.max() == pytest.approx(hi[j, i], abs=1e-7)
    # A query strictly inside one cell reads exactly that cell's level-0 bounds.
    k = 3
    u0, u1 = (k - off + 0.6) / W, (k - off + 1.4) / W
    v0, v1 = (k - off + 0.55) / H, (k - off + 1.3) / H
    assert cell_of(np.array([u0, u1]), W, wrap).tolist() == [k, k]
    ql, qh = query_minmax(p, u0, v0, u1, v1)
    assert (ql, qh) == (lo[k, k], hi[k, k])


@pytest.mark.parametrize("wrap", ["REPEAT", "EXTEND", "CLIP"])
@pytest.mark.parametrize("shape", [(1, 1), (5, 3), (37, 100), (64, 64), (33, 17)])
def test_query_is_conservative(wrap, shape):
    rng = np.random.default_rng(zlib.crc32(repr((wrap, shape)).encode()))
    # Smooth-ish plus noise so bounds are not trivially [0, 1].
    H, W = shape
    yy, xx = np.mgrid[0:H, 0:W]
    a = 0.5 + 0.3 * np.sin(xx / 5.0) * np.cos(yy / 7.0) + 0.1 * rng.random(shape)
    f = field(a, wrap)
    p = build_minmax_pyramid(f)
    n = 400
    u0 = rng.uniform(-1.5, 1.5, n)
    v0 = rng.uniform(-1.5, 1.5, n)
    u1 = u0 + rng.exponential(0.15, n)
    v1 = v0 + rng.exponential(0.15, n)
    lo, hi = query_minmax(p, u0, v0, u1, v1)
    s = rng.random((n, 300))
    us = u0[:, None] + s * (u1 - u0)[:, None]
    vs = v0[:, None] + rng.random((n, 300)) * (v1 - v0)[:, None]
    # Rectangle corners too: extremes of small rectangles often sit there.
    us = np.concatenate([us, np.column_stack([u0, u1, u0, u1])], axis=1)
    vs = np.concatenate([vs, np.column_stack([v0, v0, v1, v1])], axis=1)
    hs = sample_bilinear(f, us, vs)
    assert (hs >= lo[:, None] - 1e-7).all()
    assert (hs <= hi[:, None] + 1e-7).all()
    # Not trivially loose: small rectangles get bounds much narrower than the field's range.
    small = ((u1 - u0) * W < 1.5) & ((v1 - v0) * H < 1.5)
    if small.any() and a.max() - a.min() > 0.3:
        assert np.median(hi[small] - lo[small]) < 0.5 * (a.max() - a.min())


def test_repeat_seam_uses_wrap_or_split():
    rng = np.random.default_rng(2)
    for shape in [(16, 16), (12, 20), (37, 100)]:
        f = field(rng.random(shape), "REPEAT")
        p = build_minmax_pyramid(f)
        H, W = shape
        # A rectangle straddling u = 0 and v = 0 bounds the union of the cells it touches.
        lo, hi = query_minmax(p, -1.2 / W, -1.3 / H, 1.4 / W, 1.2 / H)
        l0, h0 = p.level(0)
        cols = [W - 2, W - 1, 0]  # cells touched along u (k = floor(u W - 0.5))
        rows = [H - 2, H - 1, 0]
        assert lo <= l0[np.ix_(rows, cols)].min()
        assert hi >= h0[np.ix_(rows, cols)].max()
        # 16x16: cells 14..16 need level 1 (nodes 7 and 8 = 0 after wrapping): cells 14, 15, 0, 1.
        if shape == (16, 16):
            c4 = [14, 15, 0, 1]
            assert (lo, hi) == (l0[np.ix_(c4, c4)].min(), h0[np.ix_(c4, c4)].max())
        # A full-period rectangle gives the global range.
        lo, hi = query_minmax(p, 0.3, 0.2, 1.4, 1.3)
        assert (lo, hi) == (l0.min(), h0.max())
