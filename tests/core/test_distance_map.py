# SPDX-License-Identifier: GPL-3.0-or-later
"""Distance map: a lower bound of the distance to the solid everywhere in each voxel."""

from __future__ import annotations

import zlib

import numpy as np
import pytest
from pixel_displacement.core.distance_map import build_distance_map
from pixel_displacement.core.heightfield import HeightField, sample_bilinear


def field(a, wrap: str = "REPEAT") -> HeightField:
    return HeightField(np.asarray(a, dtype=np.float32), wrap, 0.0, 1.0, False)


def smooth(rng, shape):
    H, W = shape
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float64)
    a = 0.03 * rng.random(shape)
    for _ in range(4):
        kx, ky = rng.uniform(-0.6, 0.6, 2)
        a += rng.uniform(0.3, 1.0) * np.sin(kx * xx + ky * yy + rng.uniform(0, 2 * np.pi))
    return (a - a.min()) / (a.max() - a.min())


CASES = [
    ("REPEAT", (16, 16), (8, 8, 8)),
    ("EXTEND", (16, 16), (8, 8, 8)),
    ("REPEAT", (12, 20), (5, 6, 4)),
    ("CLIP", (9, 13), (7, 3, 5)),
]


def surface_samples(f: HeightField, z_scale: float, step: float = 0.25):
    """Surface points (texel-space x, y, scaled z), with periodic copies or the outward extension."""
    H, W = f.height, f.width
    pad = 3.0
    xs = np.arange(-pad, W + pad, step) - 0.5
    ys = np.arange(-pad, H + pad, step) - 0.5
    X, Y = np.meshgrid(xs, ys)
    Z = sample_bilinear(f, (X + 0.5) / W, (Y + 0.5) / H)
    return np.column_stack([X.ravel(), Y.ravel(), Z.ravel() * z_scale])


@pytest.mark.parametrize("kind", ["random", "smooth"])
@pytest.mark.parametrize("wrap,shape,size", CASES)
def test_lower_bound_everywhere_in_voxel(wrap, shape, size, kind):
    rng = np.random.default_rng(zlib.crc32(repr((wrap, shape, kind)).encode()))
    a = rng.random(shape) ** 3 if kind == "random" else smooth(rng, shape)
    f = field(a, wrap)
    dm = build_distance_map(f, size=size)
    nx, ny, nz = size
    H, W = shape
    assert dm.data.shape == (nz, ny, nx) and dm.nbytes == dm.data.nbytes
    surf = surface_samples(f, dm.z_scale)
    worst_slack = np.inf
    for k in range(nz):
        for j in range(ny):
            for i in range(nx):
                m = 12
                u = (i + rng.random(m)) / nx
                v = (j + rng.random(m)) / ny
                z = (k + rng.random(m)) / nz
                h = sample_bilinear(f, u, v)
                d = float(dm.data[k, j, i])
                if (z <= h).any():
                    assert d == 0.0  # the voxel reaches into the solid
                    continue
                p = np.column_stack([u * W - 0.5, v * H - 0.5, z * dm.z_scale])
                diff = p[:, None, :] - surf[None, :, :]
                dist = np.sqrt((diff**2).sum(axis=2)).min(axis=1)
                # The solid's nearest point from above is on the surface; samples overestimate
                # that distance by at most half the sample spacing's diagonal.
                assert (d <= dist + 0.25 * np.sqrt(2) / 2 + 1e-9).all(), (k, j, i)
                worst_slack = min(worst_slack, float((dist - d).min()))
    assert np.isfinite(worst_slack)


@pytest.mark.parametrize("wrap,shape,size", CASES)
def test_sphere_step_never_passes_the_surface(wrap, shape, size):
    rng = np.random.default_rng(zlib.crc32(repr((wrap, shape)).encode()))
    f = field(0.5 * smooth(rng, shape), wrap)
    dm = build_distance_map(f, size=size)
    nx, ny, nz = size
    H, W = shape
    n = 4000
    u, v, z = rng.uniform(-0.3, 1.3, n), rng.uniform(-0.3, 1.3, n), rng.uniform(0, 1.3, n)
    # Voxel lookup: wrap under REPEAT, clamp otherwise (z always clamps).
    if wrap == "REPEAT":
        i, j = np.floor(u * nx).astype(int) % nx, np.floor(v * ny).astype(int) % ny
    else:
        i = np.clip(np.floor(u * nx).astype(int), 0, nx - 1)
        j = np.clip(np.floor(v * ny).astype(int), 0, ny - 1)
    k = np.clip(np.floor(z * nz).astype(int), 0, nz - 1)
    d = dm.data[k, j, i].astype(np.float64)
    ang = rng.uniform(0, 2 * np.pi, n)
    el = np.radians(rng.uniform(-89, 89, n))
    du, dv, dz = np.cos(ang) * np.cos(el) * 0.1, np.sin(ang) * np.cos(el) * 0.1, np.sin(el)
    dt = d / np.sqrt((du * W) ** 2 + (dv * H) ** 2 + (dz * dm.z_scale) ** 2)
    s = np.linspace(0, 1, 200)[None, :] * dt[:, None]
    pu, pv, pz = u[:, None] + s * du[:, None], v[:, None] + s * dv[:, None], z[:, None] + s * dz[:, None]
    outside = d > 0
    depth = sample_bilinear(f, pu[outside], pv[outside]) - pz[outside]
    assert depth.max() < 0  # strictly above the surface along the whole step
    # Not vacuous: a voxel wholly above the highest surface point (by a voxel) gets a positive bound.
    high = k / nz >= float(f.normalized.max()) + 1.0 / nz
    assert high.any() and (d[high] > 0).all()
    assert np.median(dt[outside] * np.hypot(du * W, dv * H)[outside]) > 0.05


def test_flat_field_distances():
    f = field(np.full((16, 16), 0.25), "REPEAT")
    dm = build_distance_map(f, size=(4, 4, 8), z_scale=10.0, buckets=4)
    # Voxel k spans z in [k/8, (k+1)/8]; the bound is z_scale * (z_lo - bucket top) with buckets of 1/4.
    expect = np.maximum(0.0, np.arange(8) / 8 - 0.5) * 10.0
    np.testing.assert_allclose(dm.data[:, 0, 0], expect, atol=1e-6)
    assert (dm.data[:, 0, 0] <= np.maximum(0, np.arange(8) / 8 - 0.25) * 10.0 + 1e-6).all()
