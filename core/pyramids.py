# SPDX-License-Identifier: GPL-3.0-or-later
"""Min/max pyramid over the bilinear cells of a height field.

The GPU max-mip traversal and the interval grid read this exactly as laid
out here (``gpu_shaders`` does ``texelFetch(atlas, ivec2(ox + n_u, oy + n_v))``).

Cells (between texel centres, where the bilinear patch is one polynomial):

* ``REPEAT``: ``Nu = W`` cells; cell k spans texel centres k and (k+1) % W,
  i.e. u in [(k+0.5)/W, (k+1.5)/W] (and periodically).
* ``EXTEND``/``CLIP``: ``Nu = W + 1`` cells; cell k spans texel centres k-1
  and k (clamped), i.e. u in [(k-0.5)/W, (k+0.5)/W].  Cells 0 and W are the
  constant half-cells at the border, and everything further out belongs to
  them (the clamped field does not change there).
* ``cell_of(u) = floor(u * W - 0.5) + cell_offset`` (wrapped or clamped);
  the same along v with H.

Level 0 holds each cell's min and max corner texel, the exact range of its
bilinear patch.  Level l node n covers cells [n 2^l, (n+1) 2^l) (the last
node is partial); level sizes are ceil(previous / 2) per axis, down to 1x1.

Atlas: float32 (Ha, Wa, 2), R = min, G = max.  Level 0 sits at (0, 0);
levels 1.. sit side by side in one row above it (oy = Nv).  ``levels[l]`` is
(ox, oy, w, h).  Texels of the atlas that no level uses hold (0, 1), the
trivially conservative range.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .heightfield import HeightField


@dataclass(frozen=True)
class MinMaxPyramid:
    atlas: np.ndarray  # (Ha, Wa, 2) float32, R = min, G = max
    levels: tuple[tuple[int, int, int, int], ...]  # (ox, oy, w, h) per level
    cell_offset: int  # 0 for REPEAT, 1 for EXTEND/CLIP
    cells: tuple[int, int]  # (Nu, Nv) cell counts at level 0
    max_level_repeat: int  # REPEAT: highest level whose node grid tiles the period
    build_seconds: float
    nbytes: int
    wrap: str = "REPEAT"
    texels: tuple[int, int] = (1, 1)  # (W, H) of the field

    def level(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """(min, max) arrays (h, w) of level ``index``, views into the atlas."""
        ox, oy, w, h = self.levels[index]
        block = self.atlas[oy : oy + h, ox : ox + w]
        return block[..., 0], block[..., 1]


def cell_offset(wrap: str) -> int:
    return 0 if wrap == "REPEAT" else 1


def cell_count(n_texels: int, wrap: str) -> int:
    return n_texels if wrap == "REPEAT" else n_texels + 1


def cell_of(u: np.ndarray, n_texels: int, wrap: str) -> np.ndarray:
    """Cell index (int64) holding coordinate u along an axis of ``n_texels`` texels."""
    k = np.floor(np.asarray(u, dtype=np.float64) * n_texels - 0.5).astype(np.int64) + cell_offset(wrap)
    if wrap == "REPEAT":
        return k % n_texels
    return np.clip(k, 0, n_texels)


def cell_corner_texels(n_texels: int, wrap: str) -> tuple[np.ndarray, np.ndarray]:
    """The two texel indices (along one axis) at the ends of every cell."""
    k = np.arange(cell_count(n_texels, wrap))
    if wrap == "REPEAT":
        return k, (k + 1) % n_texels
    return np.clip(k - 1, 0, n_texels - 1), np.clip(k, 0, n_texels - 1)


def cell_corners(field: HeightField) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Corner heights (Nv, Nu) of every cell: h00, h10, h01, h11 (float64)."""
    h = np.asarray(field.normalized, dtype=np.float64)
    i0, i1 = cell_corner_texels(field.width, field.wrap)
    j0, j1 = cell_corner_texels(field.height, field.wrap)
    return (h[np.ix_(j0, i0)], h[np.ix_(j0, i1)], h[np.ix_(j1, i0)], h[np.ix_(j1, i1)])


def _cell_ends(h: np.ndarray, axis: int, wrap: str) -> tuple[np.ndarray, np.ndarray]:
    """The texels at the two ends of every cell along ``axis`` (as cell_corner_texels picks them), by
    slicing: gathers along the fast axis of an 8192^2 map take seconds each."""
    if wrap == "REPEAT":
        return h, np.roll(h, -1, axis=axis)
    first = np.take(h, [0], axis=axis)
    last = np.take(h, [-1], axis=axis)
    return np.concatenate([first, h], axis=axis), np.concatenate([h, last], axis=axis)


def cell_minmax(field: HeightField) -> tuple[np.ndarray, np.ndarray]:
    """Exact (min, max) of the bilinear patch of every cell (Nv, Nu): of its corner texels, float32 as they
    are.  Reduced along u, then along v, by slicing: no (4, Nv, Nu) stack of gathered float64 corners (3 GB
    and half a minute for an 8192^2 map)."""
    h = np.asarray(field.normalized, dtype=np.float32)
    a, b = _cell_ends(h, 1, field.wrap)
    row_min, row_max = np.minimum(a, b), np.maximum(a, b)
    del a, b
    a, b = _cell_ends(row_min, 0, field.wrap)
    lo = np.minimum(a, b)
    a, b = _cell_ends(row_max, 0, field.wrap)
    return lo, np.maximum(a, b)


def reduce_max(a: np.ndarray, fill: float = -np.inf) -> np.ndarray:
    """One pyramid step of max: 2x2 blocks, odd sizes padded with ``fill`` (strided slices: a reshaped
    max over two axes is ten times slower)."""
    rows, cols = a.shape
    pr, pc = (-rows) % 2, (-cols) % 2
    if pr or pc:
        a = np.pad(a, ((0, pr), (0, pc)), constant_values=fill)
    return np.maximum(np.maximum(a[0::2, 0::2], a[1::2, 0::2]), np.maximum(a[0::2, 1::2], a[1::2, 1::2]))


def reduce_min(a: np.ndarray) -> np.ndarray:
    """One pyramid step of min (odd sizes padded with +inf)."""
    rows, cols = a.shape
    pr, pc = (-rows) % 2, (-cols) % 2
    if pr or pc:
        a = np.pad(a, ((0, pr), (0, pc)), constant_values=np.inf)
    return np.minimum(np.minimum(a[0::2, 0::2], a[1::2, 0::2]), np.minimum(a[0::2, 1::2], a[1::2, 1::2]))


def build_minmax_pyramid(field: HeightField) -> MinMaxPyramid:
    start = time.perf_counter()
    lo, hi = cell_minmax(field)
    nv, nu = lo.shape
    mins, maxs = [lo], [hi]
    while mins[-1].shape != (1, 1):
        mins.append(reduce_min(mins[-1]))
        maxs.append(reduce_max(maxs[-1]))

    levels = [(0, 0, nu, nv)]
    ox = 0
    for m in mins[1:]:
        levels.append((ox, nv, m.shape[1], m.shape[0]))
        ox += m.shape[1]
    wa = max(nu, ox)
    ha = nv + (mins[1].shape[0] if len(mins) > 1 else 0)
    atlas = np.empty((ha, wa, 2), dtype=np.float32)
    atlas[..., 0], atlas[..., 1] = 0.0, 1.0
    for (x, y, w, h), m, M in zip(levels, mins, maxs):
        # Min and max are corner texels, so float32 holds them exactly.
        atlas[y : y + h, x : x + w, 0] = m
        atlas[y : y + h, x : x + w, 1] = M

    mlr = len(levels) - 1
    if field.wrap == "REPEAT":
        mlr = 0
        while mlr + 1 < len(levels) and nu % (2 ** (mlr + 1)) == 0 and nv % (2 ** (mlr + 1)) == 0:
            mlr += 1
    return MinMaxPyramid(
        atlas=atlas,
        levels=tuple(levels),
        cell_offset=cell_offset(field.wrap),
        cells=(nu, nv),
        max_level_repeat=mlr,
        build_seconds=time.perf_counter() - start,
        nbytes=int(atlas.nbytes),
        wrap=field.wrap,
        texels=(field.width, field.height),
    )


def _finest_level(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray, top: int) -> np.ndarray:
    """Finest level where cell ranges [a, b] x [c, d] touch at most 2x2 nodes."""
    level = np.full(a.shape, top, dtype=np.int64)
    for lv in range(top - 1, -1, -1):
        fits = ((b >> lv) - (a >> lv) <= 1) & ((d >> lv) - (c >> lv) <= 1)
        level = np.where(fits, lv, level)
    return level


def _read(
    pyr: MinMaxPyramid, level: np.ndarray, nu: np.ndarray, nv: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    lv = np.asarray(pyr.levels)
    texel = pyr.atlas[lv[level, 1] + nv, lv[level, 0] + nu]
    return texel[..., 0].astype(np.float64), texel[..., 1].astype(np.float64)


def _query_cells(
    pyr: MinMaxPyramid, a, b, c, d, wrap_nodes: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bounds over cell ranges u: [a, b], v: [c, d] with <= 4 reads each."""
    top = len(pyr.levels) - 1
    level = _finest_level(a, b, c, d, top)
    lv = np.asarray(pyr.levels)
    w, h = lv[level, 2], lv[level, 3]
    lo = np.full(a.shape, np.inf)
    hi = np.full(a.shape, -np.inf)
    for nu in (a >> level, b >> level):
        for nv in (c >> level, d >> level):
            if wrap_nodes:
                nu_, nv_ = nu % w, nv % h
            else:
                nu_, nv_ = np.minimum(nu, w - 1), np.minimum(nv, h - 1)
            m, M = _read(pyr, level, nu_, nv_)
            lo, hi = np.minimum(lo, m), np.maximum(hi, M)
    return lo, hi, level


def query_minmax(pyr: MinMaxPyramid, u0, v0, u1, v1) -> tuple[np.ndarray, np.ndarray]:
    """Conservative (lo, hi) of the bilinear field over uv rectangles (vectorised).

    Picks, per rectangle, the finest level at which its cells touch at most
    2x2 nodes (<= 4 atlas reads, as the GPU does it).  EXTEND/CLIP clamp the
    cell indices to the grid.  REPEAT: a rectangle spanning a whole period in
    an axis uses the full range there; otherwise it is shifted into the tile.
    If it then crosses the tile seam, node indices wrap, which is only valid
    at levels <= ``max_level_repeat``; when the needed level is above that,
    the rectangle is split at the seam into up to 4 pieces, each queried
    without wrapping (up to 16 reads).
    """
    u0, v0, u1, v1 = np.broadcast_arrays(*(np.asarray(x, dtype=np.float64) for x in (u0, v0, u1, v1)))
    shape = u0.shape
    ua, ub = np.minimum(u0, u1).ravel(), np.maximum(u0, u1).ravel()
    va, vb = np.minimum(v0, v1).ravel(), np.maximum(v0, v1).ravel()
    W, H = pyr.texels
    nu, nv = pyr.cells
    off = pyr.cell_offset
    a = np.floor(ua * W - 0.5).astype(np.int64) + off
    b = np.floor(ub * W - 0.5).astype(np.int64) + off
    c = np.floor(va * H - 0.5).astype(np.int64) + off
    d = np.floor(vb * H - 0.5).astype(np.int64) + off
    if pyr.wrap != "REPEAT":
        lo, hi, _ = _query_cells(
            pyr,
            np.clip(a, 0, nu - 1),
            np.clip(b, 0, nu - 1),
            np.clip(c, 0, nv - 1),
            np.clip(d, 0, nv - 1),
            wrap_nodes=False,
        )
        return lo.reshape(shape), hi.reshape(shape)

    def into_tile(p, q, n):
        full = q - p + 1 >= n
        shift = np.floor_divide(p, n) * n
        p, q = np.where(full, 0, p - shift), np.where(full, n - 1, q - shift)
        return p, q  # 0 <= p < n, p <= q < p + n

    a, b = into_tile(a, b, nu)
    c, d = into_tile(c, d, nv)
    crosses = (b >= nu) | (d >= nv)
    lo, hi, _ = _query_cells(pyr, a, np.minimum(b, nu - 1), c, np.minimum(d, nv - 1), wrap_nodes=False)
    if crosses.any():
        wlo, whi, wlevel = _query_cells(pyr, a, b, c, d, wrap_nodes=True)
        use_wrap = crosses & (wlevel <= pyr.max_level_repeat)
        split = crosses & ~use_wrap
        slo, shi = lo.copy(), hi.copy()  # the in-tile piece [a, min(b)] x [c, min(d)] is already in lo/hi
        pieces_u = ((a, np.minimum(b, nu - 1), np.ones_like(crosses)), (np.zeros_like(a), b - nu, b >= nu))
        pieces_v = ((c, np.minimum(d, nv - 1), np.ones_like(crosses)), (np.zeros_like(c), d - nv, d >= nv))
        for pu in pieces_u:
            for pv in pieces_v:
                if pu is pieces_u[0] and pv is pieces_v[0]:
                    continue
                valid = split & pu[2] & pv[2]
                if not valid.any():
                    continue
                p_lo, p_hi, _ = _query_cells(
                    pyr,
                    np.maximum(pu[0], 0),
                    np.maximum(pu[1], 0),
                    np.maximum(pv[0], 0),
                    np.maximum(pv[1], 0),
                    wrap_nodes=False,
                )
                slo = np.where(valid, np.minimum(slo, p_lo), slo)
                shi = np.where(valid, np.maximum(shi, p_hi), shi)
        lo = np.where(use_wrap, wlo, np.where(split, slo, lo))
        hi = np.where(use_wrap, whi, np.where(split, shi, hi))
    return lo.reshape(shape), hi.reshape(shape)
