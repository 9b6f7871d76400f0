# SPDX-License-Identifier: GPL-3.0-or-later
"""Cone maps: the conservative cone never contains the surface; relaxed cones keep the paper's rule."""

from __future__ import annotations

import zlib

import numpy as np
import pytest
from pixel_displacement.core.cone_maps import (
    build_cone_map,
    build_relaxed_cone_map,
    cell_centres,
    cell_gradient_bound,
)
from pixel_displacement.core.heightfield import HeightField, sample_bilinear
from pixel_displacement.core.pyramids import cell_of


def field(a, wrap: str = "REPEAT") -> HeightField:
    return HeightField(np.asarray(a, dtype=np.float32), wrap, 0.0, 1.0, False)


def smooth_random(rng, shape, waves=4):
    """Sum of a few random low-frequency waves plus a little noise, normalized to [0, 1]."""
    H, W = shape
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float64)
    a = 0.03 * rng.random(shape)
    for _ in range(waves):
        kx, ky = rng.uniform(-0.6, 0.6, 2)
        a += rng.uniform(0.3, 1.0) * np.sin(kx * xx + ky * yy + rng.uniform(0, 2 * np.pi))
    return (a - a.min()) / (a.max() - a.min())


def cell_rects(n: int, wrap: str) -> tuple[np.ndarray, np.ndarray]:
    k = np.arange(n if wrap == "REPEAT" else n + 1, dtype=np.float64)
    if wrap == "REPEAT":
        return k, k + 1
    lo, hi = k - 1, k.copy()
    lo[0], hi[-1] = -np.inf, np.inf
    return lo, hi


def gap(x, lo, hi, period=None):
    g = np.maximum(0, np.maximum(lo - x, x - hi))
    if period is not None:
        g = np.minimum(
            g,
            np.minimum(
                np.maximum(0, np.maximum(lo - x - period, x + period - hi)),
                np.maximum(0, np.maximum(lo - x + period, x - period - hi)),
            ),
        )
    return g


FIELDS = [("REPEAT", (16, 16)), ("EXTEND", (16, 16)), ("REPEAT", (12, 20)), ("CLIP", (9, 13))]


@pytest.mark.parametrize("kind", ["random", "smooth"])
@pytest.mark.parametrize("wrap,shape", FIELDS)
def test_cone_ratio_below_sampled_infimum(wrap, shape, kind):
    rng = np.random.default_rng(zlib.crc32(repr((wrap, shape, kind)).encode()))
    a = rng.random(shape) if kind == "random" else smooth_random(rng, shape)
    f = field(a, wrap)
    cm = build_cone_map(f)
    H, W = shape
    # Surface samples every 1/4 texel (texel space x = u W - 0.5), including outside the tile.
    xs = np.arange(-2.0, W + 1.0, 0.25)
    ys = np.arange(-2.0, H + 1.0, 0.25)
    X, Y = np.meshgrid(xs, ys)
    hq = sample_bilinear(f, (X + 0.5) / W, (Y + 0.5) / H).ravel()
    xlo, xhi = cell_rects(W, wrap)
    ylo, yhi = cell_rects(H, wrap)
    per_x = float(W) if wrap == "REPEAT" else None
    per_y = float(H) if wrap == "REPEAT" else None
    r = cm.ratio.astype(np.float64)
    apex = cm.apex.astype(np.float64)
    tight = np.full(r.shape, np.inf)
    for j in range(r.shape[0]):
        gy = gap(Y.ravel(), ylo[j], yhi[j], per_y)
        for i in range(r.shape[1]):
            gx = gap(X.ravel(), xlo[i], xhi[i], per_x)
            dist = np.hypot(gx, gy)
            above = hq - apex[j, i]
            # No surface point strictly inside the cone: r (h - a) <= dist.
            assert (r[j, i] * above <= dist + 1e-9).all(), (j, i)
            with np.errstate(divide="ignore", invalid="ignore"):
                tight[j, i] = np.min(np.where(above > 1e-9, dist / above, np.inf))
    # Meaningful cones: a fair share of the sampled optimum, and above the Lipschitz floor.
    capped = ~np.isfinite(tight)
    share = r[~capped] / tight[~capped]
    # Measured: about 0.25 on white noise, 0.5-0.65 on smooth fields.
    assert np.median(share) > (0.2 if kind == "random" else 0.4)
    assert (r >= 1.0 / cell_gradient_bound(f).max() * (1 - 1e-6)).all()


@pytest.mark.parametrize("wrap,shape", FIELDS)
def test_cone_step_never_passes_the_surface(wrap, shape):
    rng = np.random.default_rng(zlib.crc32(repr((wrap, shape)).encode()))
    f = field(smooth_random(rng, shape), wrap)
    cm = build_cone_map(f)
    H, W = shape
    n = 3000
    u = rng.uniform(-0.3, 1.3, n)
    v = rng.uniform(-0.3, 1.3, n)
    k = cell_of(u, W, wrap)
    j = cell_of(v, H, wrap)
    r = cm.ratio[j, k].astype(np.float64)
    a = cm.apex[j, k].astype(np.float64)
    z = a + rng.random(n) * (1 - a)
    ang = rng.uniform(0, 2 * np.pi, n)
    el = np.radians(rng.uniform(1, 89, n))
    du, dv, dz = np.cos(ang) * np.cos(el) / W, np.sin(ang) * np.cos(el) / H, -np.sin(el)
    sxy = np.hypot(du * W, dv * H)
    dt = r * (z - a) / (sxy - r * dz)
    s = np.linspace(0, 1, 400)[None, :] * dt[:, None]
    pu, pv, pz = u[:, None] + s * du[:, None], v[:, None] + s * dv[:, None], z[:, None] + s * dz[:, None]
    depth = sample_bilinear(f, pu, pv) - pz
    assert depth.max() <= 1e-7
    # The steps are not vacuous.
    assert np.median(dt * sxy) > 0.03


@pytest.mark.parametrize("wrap,shape", [("REPEAT", (16, 16)), ("EXTEND", (16, 16))])
def test_relaxed_cones(wrap, shape):
    rng = np.random.default_rng(11)
    f = field(smooth_random(rng, shape), wrap)
    cons = build_cone_map(f)
    rel = build_relaxed_cone_map(f, window=6)
    assert rel.relaxed and not cons.relaxed
    assert (rel.ratio >= cons.ratio).all()
    assert (rel.ratio > cons.ratio * 1.01).mean() > 0.2  # relaxing actually widens cones
    np.testing.assert_array_equal(rel.apex, cons.apex)
    # Paper's rule: from the top of the cell's column through any destination surface
    # point, the solid interval holding it ends at or outside the cone (checked at 1/64 texel).
    H, W = shape
    cx, cy = cell_centres(W, wrap), cell_centres(H, wrap)
    R = rel.ratio.astype(np.float64)
    A = rel.apex.astype(np.float64)
    checked = 0
    for _ in range(3000):
        j, i = rng.integers(0, R.shape[0]), rng.integers(0, R.shape[1])
        ox, oy = rng.integers(-6, 7, 2)
        length = np.hypot(ox, oy)
        if length == 0 or length > 6:
            continue
        hd = sample_bilinear(f, (cx[i] + ox + 0.5) / W, (cy[j] + oy + 0.5) / H)
        if hd <= A[j, i]:
            continue
        slope = (1 - hd) / length
        dist = length + np.arange(0, 6 - length + 1e-9, 1 / 64)
        x = cx[i] + dist / length * ox
        y = cy[j] + dist / length * oy
        z = 1 - dist * slope
        under = sample_bilinear(f, (x + 0.5) / W, (y + 0.5) / H) >= z
        end = np.argmin(under) if not under.all() else dist.size  # first sample out of the solid
        below = np.nonzero(z <= A[j, i])[0]
        if below.size and below[0] < end:
            continue  # the interval reaches below the apex plane: no cone holds it
        # The last point of the solid interval is on or outside the cone (1/4-texel walk: tolerance).
        d_last, z_last = dist[end - 1], z[end - 1]
        assert d_last >= R[j, i] * (z_last - A[j, i]) - 0.25 * (1 + R[j, i] * slope)
        checked += 1
    assert checked > 100


def test_flat_field_cone_is_capped():
    f = field(np.full((8, 8), 0.5), "REPEAT")
    cm = build_cone_map(f)
    assert np.isfinite(cm.ratio).all() and (cm.ratio == 4 * 8).all()
    assert cm.nbytes == cm.data.nbytes and cm.build_seconds >= 0
