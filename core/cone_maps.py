# SPDX-License-Identifier: GPL-3.0-or-later
"""Cone step maps for the bilinear surface (Dummer 2006; Policarpo & Oliveira 2007).

Units: horizontal distances are in texels of the field (x = u W, y = v H),
heights in normalized z.  A ratio r is texels per unit of z.

One entry per bilinear cell (the cell grid of ``pyramids``: ``cell_of`` with
its offset), stored as float32 (Nv, Nu, 2): R = ratio r_k, G = apex height a_k
= the cell's max corner height.

Conservative cone of cell k: C_k = {(p, z): dist(p, rect_k) <= r_k (z - a_k)}
contains no point strictly below the surface.  ``rect_k`` is the cell's
footprint (EXTEND/CLIP border cells reach to infinity outward).

Step rule (GLSL follows it): the ray P(t) = (x, y, z) in texel units, with
horizontal speed s_xy = |(du W, dv H)| and vertical speed dz.  At a point in
cell k with z >= a_k the ray stays in C_k, hence above the surface, for

    dt = r_k (z - a_k) / (s_xy - r_k dz)      (any dt when s_xy - r_k dz <= 0)

(dist(P(t+dt), rect_k) <= dt s_xy because P(t) is in rect_k).  When z < a_k the
cone gives no step: the caller must test the cell itself (e.g. the analytic
in-cell solve of ``reference``) and move to the cell exit.

Construction of r_k (a lower bound of the exact inf over all surface points):
for a surface point q with h(q) > a_k the constraint is dist(q, rect_k) / (h(q) - a_k).

* Adjacent cells d (sharing an edge or corner): the segment from q's nearest
  point of rect_k to q lies in d, where the derivative along it is bounded,
  and it starts at most at the highest shared corner (see ``_adjacent_ratio``).
* Farther cells and pyramid nodes (boxes rect x [0, max]): dist(rect_k,
  node) / (max_node - a_k).  Nodes come from the max pyramid in rings: at
  level 0 cells at Chebyshev distance 2..3, at level l >= 1 nodes at distance
  2..3 from the node holding k; the rings cover the whole plane, and a node
  gives a valid bound for every cell inside it.  REPEAT is handled by padding
  the cell grid with its periodic copies (the nearest copy of every cell lies
  within half a period).
* h is Lipschitz with G = max_d G_d, so 1 / G is a bound for every q; r_k is
  the larger of that and the min above.  Ratios are capped at
  ``4 * max(Nu, Nv)`` (flat fields) and rounded down to float32.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .heightfield import HeightField, bilinear_texels
from .pyramids import cell_corners, reduce_max

RING_RADIUS = 3


@dataclass(frozen=True)
class ConeMap:
    data: np.ndarray  # (Nv, Nu, 2) float32: R = cone ratio (texels per unit z), G = apex height
    wrap: str
    cells: tuple[int, int]  # (Nu, Nv)
    relaxed: bool
    build_seconds: float
    nbytes: int

    @property
    def ratio(self) -> np.ndarray:
        return self.data[..., 0]

    @property
    def apex(self) -> np.ndarray:
        return self.data[..., 1]


def cell_gradient_bound(field: HeightField) -> np.ndarray:
    """Upper bound of |grad h| (height per texel) inside every cell, (Nv, Nu)."""
    h00, h10, h01, h11 = cell_corners(field)
    # d/dx of a bilinear patch is linear in y, so its extremes are on the edges.
    gx = np.maximum(np.abs(h10 - h00), np.abs(h11 - h01))
    gy = np.maximum(np.abs(h01 - h00), np.abs(h11 - h10))
    return np.hypot(gx, gy)


def _round_down_f32(x: np.ndarray) -> np.ndarray:
    y = x.astype(np.float32)
    return np.where(y.astype(np.float64) > x, np.nextafter(y, np.float32(0)), y).astype(np.float32)


def _gap(delta: int, m: np.ndarray, size: int) -> np.ndarray:
    """Texel gap between a cell (offset m inside its node) and the node ``delta`` away."""
    if delta > 0:
        return (delta * size - m - 1).astype(np.float64)
    if delta < 0:
        return (m + (-delta - 1) * size).astype(np.float64)
    return np.zeros(m.shape)


def _padded_obstacles(cmax: np.ndarray, wrap: str) -> tuple[np.ndarray, int, int]:
    """Cell maxima with periodic copies around them (REPEAT) and the central offset."""
    nv, nu = cmax.shape
    if wrap != "REPEAT":
        return cmax, 0, 0
    pv, pu = nv // 2 + 2, nu // 2 + 2
    rows = np.arange(-pv, nv + pv) % nv
    cols = np.arange(-pu, nu + pu) % nu
    return cmax[np.ix_(rows, cols)], pv, pu


def _box_ratio(cmax: np.ndarray, wrap: str, cap: float) -> np.ndarray:
    """min over non-adjacent cells/nodes of dist / (max - a_k), the ring scheme above."""
    nv, nu = cmax.shape
    obst, pv, pu = _padded_obstacles(cmax, wrap)
    ys = np.arange(nv) + pv  # padded coordinates of the central cells
    xs = np.arange(nu) + pu
    a = cmax
    best = np.full(cmax.shape, cap)
    level_arr = obst
    level = 0
    r = RING_RADIUS
    pad = r + 1
    while True:
        size = 2**level
        lv = np.pad(level_arr, pad, constant_values=-np.inf)  # out of range = no obstacle
        ny, nx = ys >> level, xs >> level
        my, mx = ys & (size - 1), xs & (size - 1)
        inner = 1 if level == 0 else (r - 1) // 2
        for dy in range(-r, r + 1):
            gy = _gap(dy, my, size)
            rows = lv[ny + dy + pad]
            for dx in range(-r, r + 1):
                if max(abs(dx), abs(dy)) <= inner:
                    continue
                gx = _gap(dx, mx, size)
                m = rows[:, nx + dx + pad]
                dist = np.hypot(gy[:, None], gx[None, :])
                with np.errstate(divide="ignore", invalid="ignore"):
                    cand = np.where(m > a, dist / (m - a), np.inf)
                np.minimum(best, cand, out=best)
        if level_arr.shape == (1, 1):
            break
        level_arr = reduce_max(level_arr)
        level += 1
    return best


def _shift(a: np.ndarray, dy: int, dx: int, wrap: str, fill: float) -> np.ndarray:
    """b[j, i] = a[j + dy, i + dx] (wrapped under REPEAT, ``fill`` outside otherwise)."""
    if wrap == "REPEAT":
        return np.roll(a, (-dy, -dx), axis=(0, 1))
    nv, nu = a.shape
    b = np.full(a.shape, fill, dtype=np.float64)
    b[max(0, -dy) : nv - max(0, dy), max(0, -dx) : nu - max(0, dx)] = a[
        max(0, dy) : nv - max(0, -dy), max(0, dx) : nu - max(0, -dx)
    ]
    return b


def _adjacent_ratio(field: HeightField, cmax: np.ndarray, cap: float) -> np.ndarray:
    """Bound from the 8 neighbours, through the gradient inside the neighbour.

    For q in neighbour d, let q* be its nearest point of rect_k (on the shared
    edge or corner, so the segment q*q lies in d) and e the highest shared
    corner (h(q*) <= e <= a_k).  With G the bound of the derivative along
    q*q in d (|dh/dx| for a side neighbour, |grad h| for a diagonal one) and
    delta = |q q*| <= delta_max (1 or sqrt 2): h(q) - a_k <= G delta - (a_k - e),
    so delta / (h(q) - a_k) >= delta_max / (G delta_max - (a_k - e)).  Border
    cells of EXTEND/CLIP are unbounded outward, so there delta_max = inf and
    the bound is 1 / G.
    """
    h00, h10, h01, h11 = cell_corners(field)
    gx = np.maximum(np.abs(h10 - h00), np.abs(h11 - h01))
    gy = np.maximum(np.abs(h01 - h00), np.abs(h11 - h10))
    nv, nu = cmax.shape
    border = np.zeros(cmax.shape, dtype=bool)
    if field.wrap != "REPEAT":
        border[0, :] = border[-1, :] = border[:, 0] = border[:, -1] = True
    best = np.full(cmax.shape, cap)
    shared = {
        (1, 0): np.maximum(h10, h11),
        (-1, 0): np.maximum(h00, h01),
        (0, 1): np.maximum(h01, h11),
        (0, -1): np.maximum(h00, h10),
        (1, 1): h11,
        (1, -1): h10,
        (-1, 1): h01,
        (-1, -1): h00,
    }
    for (dx, dy), e in shared.items():
        m = _shift(cmax, dy, dx, field.wrap, -np.inf)
        if dx and dy:
            g = _shift(np.hypot(gx, gy), dy, dx, field.wrap, 0.0)
            dmax = np.sqrt(2.0)
        else:
            g = _shift(gx if dx else gy, dy, dx, field.wrap, 0.0)
            dmax = 1.0
        unbounded = border | _shift(border.astype(np.float64), dy, dx, field.wrap, 0.0).astype(bool)
        drop = np.where(unbounded, 0.0, cmax - e)
        with np.errstate(divide="ignore", invalid="ignore"):
            denom = np.where(unbounded, g, g - drop / dmax)
            cand = np.where((m > cmax) & (denom > 0), 1.0 / denom, np.inf)
        np.minimum(best, cand, out=best)
    return best


def conservative_ratios(field: HeightField) -> tuple[np.ndarray, np.ndarray]:
    """(ratio, apex) float64 (Nv, Nu) of the conservative cones, before float32 rounding."""
    h00, h10, h01, h11 = cell_corners(field)
    cmax = np.maximum(np.maximum(h00, h10), np.maximum(h01, h11))
    grad = cell_gradient_bound(field)
    nv, nu = cmax.shape
    cap = 4.0 * max(nu, nv)
    r = np.minimum(_box_ratio(cmax, field.wrap, cap), _adjacent_ratio(field, cmax, cap))
    g = float(grad.max())
    if g > 0:
        r = np.maximum(r, 1.0 / g)
    else:
        r = np.full(r.shape, cap)
    return np.minimum(r, cap), cmax


def build_cone_map(field: HeightField) -> ConeMap:
    """Conservative cone ratios per bilinear cell (see the module docstring for the rule)."""
    start = time.perf_counter()
    r, apex = conservative_ratios(field)
    data = np.stack([_round_down_f32(r), apex.astype(np.float32)], axis=-1)
    return ConeMap(
        data=data,
        wrap=field.wrap,
        cells=(apex.shape[1], apex.shape[0]),
        relaxed=False,
        build_seconds=time.perf_counter() - start,
        nbytes=int(data.nbytes),
    )


def cell_centres(n_texels: int, wrap: str) -> np.ndarray:
    """Texel-space coordinate (x = u W - 0.5) of each cell's centre along one axis."""
    k = np.arange(n_texels if wrap == "REPEAT" else n_texels + 1, dtype=np.float64)
    if wrap == "REPEAT":
        return k + 0.5
    c = k - 0.5
    # The border half-cells: the middle of their part inside the texel range.
    c[0], c[-1] = -0.25, n_texels - 0.75
    return c


def build_relaxed_cone_map(field: HeightField, window: int = 6, step_texels: float = 0.25) -> ConeMap:
    """Relaxed cone ratios (Policarpo & Oliveira 2007), per bilinear cell.

    Construction, following the paper's preprocess at cell level: for source
    cell k with apex A = (c_k, a_k) (cell centre, cell max) and every
    destination cell centre D = c_k + delta within ``window`` texels, cast the
    ray from (c_k, z = 1) through the surface point (D, h(D)) and walk past D
    in ``step_texels`` steps while it stays under the surface.  The last
    sample still under the surface, X, bounds the cone: if X is above the apex
    plane, r <= dist(X, c_k) / (z_X - a_k) (the ratio grows along the ray, so
    the last sample under the surface is on the safe side of the true exit).
    The cone is also kept inside the window at z = 1
    (r <= window / (1 - a_k)) and never narrower than the conservative cone.

    Meaning: a ray entering the column of cell k from the top crosses the
    surface at most once inside the cone (the paper's guarantee; exits
    between two walk samples can be missed).  Rays starting lower may cross
    twice, so this map is not "safe": the GLSL steps with the same rule as the
    conservative map (``dt = r (z - a) / (s_xy - r dz)``) and, once a step ends
    under the surface, binary-searches between the last two points.
    """
    start = time.perf_counter()
    r_cons, apex = conservative_ratios(field)
    h = np.asarray(field.normalized, dtype=np.float64)
    H, W = h.shape
    repeat = field.wrap == "REPEAT"
    cy, cx = cell_centres(H, field.wrap), cell_centres(W, field.wrap)
    CX, CY = np.meshgrid(cx, cy)
    nv, nu = apex.shape
    cap = 4.0 * max(nu, nv)

    def height(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return bilinear_texels(h, x, y, repeat)

    with np.errstate(divide="ignore"):
        best = np.where(apex < 1, window / (1 - apex), cap)
    ax, ay, aa = CX.ravel(), CY.ravel(), apex.ravel()
    best = best.ravel()
    for oy in range(-window, window + 1):
        for ox in range(-window, window + 1):
            length = np.hypot(ox, oy)
            if length == 0 or length > window:
                continue
            hd = height(ax + ox, ay + oy)
            slope = (1 - hd) / length  # z lost per texel travelled
            live = np.nonzero(hd > aa)[0]  # D below the apex plane: outside every cone
            dist = np.full(live.size, length)
            while live.size:
                nxt = dist + step_texels
                f = nxt / length
                x, y = ax[live] + f * ox, ay[live] + f * oy
                z = 1 - nxt * slope[live]
                under = z <= height(x, y)
                inside = under & (z > aa[live]) & (nxt <= window)
                done = ~inside
                # Still under the surface when dropping through the apex plane:
                # this solid interval ends below every cone, no constraint.
                free = (under & (z <= aa[live]) & (nxt <= window))[done]
                # Otherwise the last sample under the surface bounds the cone.
                zl = 1 - dist[done] * slope[live[done]]
                idx = live[done]
                with np.errstate(divide="ignore", invalid="ignore"):
                    cand = np.where(free | (zl <= aa[idx]), np.inf, dist[done] / (zl - aa[idx]))
                best[idx] = np.minimum(best[idx], cand)
                live, dist = live[inside], nxt[inside]
    best = np.maximum(best.reshape(apex.shape), r_cons)
    data = np.stack([_round_down_f32(np.minimum(best, cap)), apex.astype(np.float32)], axis=-1)
    return ConeMap(
        data=data,
        wrap=field.wrap,
        cells=(nu, nv),
        relaxed=True,
        build_seconds=time.perf_counter() - start,
        nbytes=int(data.nbytes),
    )
