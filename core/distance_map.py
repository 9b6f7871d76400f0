# SPDX-License-Identifier: GPL-3.0-or-later
"""3D distance map for sphere tracing (Donnelly 2005), conservative for the bilinear surface.

Metric: texel units of the field.  Between (u, v, z) and (u', v', z'):

    dist = sqrt(((u - u') W)^2 + ((v - v') H)^2 + ((z - z') z_scale)^2)

with ``z_scale`` texels per unit of z (stored on the map; by default chosen
so voxels are cubes: ``z_scale = (W / nx) * nz``).

Voxel (i, j, k) of a map of ``size = (nx, ny, nz)`` is the box u in [i/nx,
(i+1)/nx], v in [j/ny, (j+1)/ny], z in [k/nz, (k+1)/nz].  ``data[k, j, i]``
(float32, rounded down) is a lower bound of the distance from *every point
of that box* to the solid {z <= h(u, v)} (so a fortiori from its centre).
It is 0 where the box may touch the solid.

Step rule (GLSL follows it): at a ray point P, fetch the voxel holding P
(nearest, no filtering; indices wrap under REPEAT and clamp otherwise, which
stays valid because the clamped field is constant outward and z > 1 only
moves away from the solid); with the ray direction (du, dv, dz) the ray may
advance

    dt = d / sqrt((du W)^2 + (dv H)^2 + (dz z_scale)^2)

without reaching the solid.  d = 0 means "refine locally" (e.g. the exact
in-cell test or a binary search).

Construction: the solid lies in the union of boxes rect_n x [0, max_n] of
the max-pyramid nodes at a level whose grid has at most ``max_nodes`` nodes
per axis (level 0, the bilinear cells, for small fields).  The distance to
that union is a lower bound.  It is computed exactly per height bucket:
nodes with max >= z_b (b = 0..B-1, z_b = b / B) are at 2D box distance E_b
from the voxel (a separable min: first along v per node column, then along
u), and a voxel whose bottom is at z_lo is at least (z_lo - z_{b+1})_+
z_scale above every node of bucket b, so

    d >= min_b sqrt(E_b^2 + (z_scale (z_lo - z_{b+1})_+)^2).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .heightfield import HeightField
from .pyramids import cell_minmax, reduce_max


@dataclass(frozen=True)
class DistanceMap:
    data: np.ndarray  # (nz, ny, nx) float32, lower bound in texel units (see module docstring)
    size: tuple[int, int, int]  # (nx, ny, nz)
    z_scale: float  # texels per unit of z in the metric
    wrap: str
    texels: tuple[int, int]  # (W, H) of the field
    build_seconds: float
    nbytes: int


def _node_extents(n_texels: int, n_cells: int, level: int, wrap: str) -> tuple[np.ndarray, np.ndarray]:
    """Texel-space (x = u W - 0.5) extent [lo, hi] of every node along one axis."""
    size = 2**level
    first = np.arange(0, n_cells, size)
    last = np.minimum(first + size, n_cells) - 1
    if wrap == "REPEAT":
        return first.astype(np.float64), last + 1.0
    lo, hi = first - 1.0, last.astype(np.float64)
    lo[0] = -np.inf  # border cells hold everything outward
    hi[-1] = np.inf
    return lo, hi


def _box_gap(
    a_lo: np.ndarray, a_hi: np.ndarray, b_lo: np.ndarray, b_hi: np.ndarray, period: float | None
) -> np.ndarray:
    """Gap between intervals a (rows) and b (columns), periodic when ``period`` is set."""

    def gap(shift: float) -> np.ndarray:
        return np.maximum(
            0.0, np.maximum(b_lo[None, :] - (a_hi[:, None] + shift), (a_lo[:, None] + shift) - b_hi[None, :])
        )

    if period is None:
        return gap(0.0)
    return np.minimum(np.minimum(gap(0.0), gap(period)), gap(-period))


def build_distance_map(
    field: HeightField,
    size: tuple[int, int, int] = (64, 64, 16),
    z_scale: float | None = None,
    buckets: int | None = None,
    max_nodes: int = 128,
) -> DistanceMap:
    """Lower-bound distance map of ``size`` = (nx, ny, nz) voxels (see the module docstring)."""
    start = time.perf_counter()
    nx, ny, nz = (int(s) for s in size)
    W, H = field.width, field.height
    if z_scale is None:
        z_scale = (W / nx) * nz
    nb = buckets if buckets is not None else 2 * nz
    _, cmax = cell_minmax(field)
    nv, nu = cmax.shape
    level, m = 0, cmax
    while max(m.shape) > max_nodes:
        m = reduce_max(m)
        level += 1
    repeat = field.wrap == "REPEAT"
    nlo_x, nhi_x = _node_extents(W, nu, level, field.wrap)
    nlo_y, nhi_y = _node_extents(H, nv, level, field.wrap)
    # Voxel boxes in the same texel-space coordinates.
    vx = np.arange(nx + 1) / nx * W - 0.5
    vy = np.arange(ny + 1) / ny * H - 0.5
    gx = _box_gap(vx[:-1], vx[1:], nlo_x, nhi_x, float(W) if repeat else None) ** 2  # (nx, Nnu)
    gy = _box_gap(vy[:-1], vy[1:], nlo_y, nhi_y, float(H) if repeat else None) ** 2  # (ny, Nnv)

    z_lo = np.arange(nz) / nz
    best = np.full((nz, ny, nx), np.inf)
    for b in range(nb):
        zb, zb1 = b / nb, (b + 1) / nb
        present = m >= zb  # (Nnv, Nnu)
        if not present.any():
            break
        # Along v first: for each node column and voxel row, the nearest present node.
        col = np.where(present[None, :, :], gy[:, :, None], np.inf).min(axis=1)  # (ny, Nnu)
        e2 = (col[:, None, :] + gx[None, :, :]).min(axis=2)  # (ny, nx)
        vert = (z_scale * np.maximum(0.0, z_lo - zb1)) ** 2  # (nz,)
        np.minimum(best, np.sqrt(e2[None, :, :] + vert[:, None, None]), out=best)
    best = np.where(np.isfinite(best), best, np.sqrt(W * W + H * H) + z_scale)
    d32 = best.astype(np.float32)
    d32 = np.where(d32.astype(np.float64) > best, np.nextafter(d32, np.float32(0)), d32).astype(np.float32)
    return DistanceMap(
        data=d32,
        size=(nx, ny, nz),
        z_scale=float(z_scale),
        wrap=field.wrap,
        texels=(W, H),
        build_seconds=time.perf_counter() - start,
        nbytes=int(d32.nbytes),
    )
