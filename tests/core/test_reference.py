# SPDX-License-Identifier: GPL-3.0-or-later
"""The exact oracle against closed forms and against brute force."""

from __future__ import annotations

import zlib

import numpy as np
import pytest
from pixel_displacement.core.heightfield import HeightField, sample_bilinear
from pixel_displacement.core.reference import first_hit, first_hit_dense


def field(a, wrap: str = "REPEAT") -> HeightField:
    return HeightField(np.asarray(a, dtype=np.float32), wrap, 0.0, 1.0, False)


def random_rays(rng, n: int, elev_deg=(5.0, 85.0), speed: float = 0.3, z0: float = 1.0):
    ang = rng.uniform(0, 2 * np.pi, n)
    el = np.radians(rng.uniform(*elev_deg, n))
    o = np.column_stack([rng.uniform(-0.2, 1.2, n), rng.uniform(-0.2, 1.2, n), np.full(n, z0)])
    d = np.column_stack([np.cos(ang) * np.cos(el) * speed, np.sin(ang) * np.cos(el) * speed, -np.sin(el)])
    return o, d


def gap_at(f: HeightField, o, d, t) -> np.ndarray:
    p = o + t[:, None] * d
    return sample_bilinear(f, p[:, 0], p[:, 1]) - p[:, 2]


@pytest.mark.parametrize("wrap", ["REPEAT", "EXTEND", "CLIP"])
def test_flat_field_closed_form(wrap):
    rng = np.random.default_rng(1)
    c = 0.375
    f = field(np.full((7, 5), c), wrap)
    o, d = random_rays(rng, 500)
    r = first_hit(f, o, d, np.inf)
    assert r.hit.all()
    np.testing.assert_allclose(r.t, (o[:, 2] - c) / -d[:, 2], rtol=1e-12)
    np.testing.assert_allclose(r.z, c, atol=1e-12)


def test_linear_ramp_closed_form():
    # h = x / (W - 1) over the texel-centre range, with x = u W - 0.5: bilinear reproduces it exactly.
    W, H = 9, 4
    a = np.tile(np.arange(W) / (W - 1), (H, 1))
    f = field(a, "EXTEND")
    rng = np.random.default_rng(2)
    n = 400
    o = np.column_stack([rng.uniform(0.3, 0.7, n), rng.uniform(0.2, 0.8, n), np.full(n, 1.0)])
    d = np.column_stack([rng.uniform(-0.01, 0.01, n), rng.uniform(-0.01, 0.01, n), np.full(n, -1.0)])
    r = first_hit(f, o, d, np.inf)
    # z0 + t dz = ((ou + t du) W - 0.5) / (W - 1), solved for t; valid while x stays in [0, W-1].
    k = W / (W - 1)
    t = (o[:, 2] - (o[:, 0] * W - 0.5) / (W - 1)) / (d[:, 0] * k - d[:, 2])
    x = (o[:, 0] + t * d[:, 0]) * W - 0.5
    assert ((x > 0) & (x < W - 1)).all()
    np.testing.assert_allclose(r.t, t, rtol=1e-11)


def test_single_raised_texel_pyramid():
    # One texel at 1 in a zero field: the bilinear surface is the tent (1-|x|)(1-|y|) around it.
    W = H = 8
    a = np.zeros((H, W))
    a[3, 4] = 1.0
    f = field(a, "REPEAT")
    cu, cv = 4.5 / W, 3.5 / H
    # Vertical rays at known offsets from the centre.
    fx = np.array([0.0, 0.25, 0.5, 0.9, 0.3, 1.5])
    fy = np.array([0.0, 0.0, 0.5, 0.1, -0.6, 0.0])
    n = fx.size
    o = np.column_stack([cu + fx / W, cv + fy / H, np.ones(n)])
    d = np.tile([0.0, 0.0, -1.0], (n, 1))
    r = first_hit(f, o, d, np.inf)
    tent = np.clip(1 - np.abs(fx), 0, None) * np.clip(1 - np.abs(fy), 0, None)
    np.testing.assert_allclose(r.z, tent, atol=1e-12)
    # A slanted ray aimed at the apex along the x axis at slope 2: hits the face z = 1 - x.
    o = np.array([[cu - 1.0 / W, cv, 1.0]])
    d = np.array([[1.0 / W, 0.0, -0.5]])  # x grows 1 per unit t, z drops 0.5: z = 1 - t/2, h = t
    r = first_hit(f, o, d, np.inf)
    np.testing.assert_allclose(r.t, [2.0 / 3.0], rtol=1e-12)


@pytest.mark.parametrize("wrap", ["REPEAT", "EXTEND"])
@pytest.mark.parametrize("shape", [(16, 16), (5, 11), (1, 1), (37, 1000)])
def test_against_dense_brute_force(wrap, shape):
    rng = np.random.default_rng(zlib.crc32(repr((wrap, shape)).encode()))
    f = field(rng.random(shape), wrap)
    o, d = random_rays(rng, 300, speed=0.2)
    r = first_hit(f, o, d, np.inf)
    assert r.hit.all()  # every descending ray is under the surface by z = 0
    # Exactness of the oracle: on the surface at t, and above it just before.
    np.testing.assert_allclose(gap_at(f, o, d, r.t), 0.0, atol=1e-9)
    samples = int(64 * max(shape) * 0.2 * 12) + 200
    rd = first_hit_dense(f, o, d, r.t + 0.05, samples)
    agree = rd.hit
    assert agree.mean() > 0.99
    # Dense sampling can only find a later crossing (it misses thin ones), never an earlier one.
    assert (rd.t[agree] >= r.t[agree] - 1e-9).all()
    close = np.abs(rd.t[agree] - r.t[agree]) < 1e-7
    assert close.mean() > 0.97


def test_no_earlier_crossing_on_fine_grid():
    # Independent check that nothing before t is under the surface (not just the bisected sample).
    rng = np.random.default_rng(3)
    f = field(rng.random((12, 12)), "REPEAT")
    o, d = random_rays(rng, 200, speed=0.5)
    r = first_hit(f, o, d, np.inf)
    s = np.linspace(0, 1, 4001)[None, :-1] * r.t[:, None]
    p = o[:, None, :] + s[..., None] * d[:, None, :]
    g = sample_bilinear(f, p[..., 0], p[..., 1]) - p[..., 2]
    assert (g < 1e-12).all()


def test_ascending_and_level_rays():
    a = np.zeros((8, 8))
    a[:, 5] = 0.75  # a wall along v at column 5
    f = field(a, "EXTEND")
    # Level ray at z = 0.5 going +u meets the wall's rising face between columns 4 and 5.
    o = np.array([[0.2, 0.5, 0.5], [0.2, 0.5, 0.5], [0.2, 0.5, 0.9], [0.2, 0.5, 0.3]])
    d = np.array([[1.0, 0.0, 0.0], [1.0, 0.0, 0.1], [1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
    r = first_hit(f, o, d, np.inf)
    # h rises from 0 at x=4 to 0.75 at x=5: h = 0.75 (x - 4); x = u*8 - 0.5.
    x_hit = 4 + 0.5 / 0.75
    np.testing.assert_allclose(r.uv[0, 0], (x_hit + 0.5) / 8, rtol=1e-12)
    assert r.hit[1] and r.uv[1, 0] > r.uv[0, 0]  # rising ray hits higher up the face
    assert not r.hit[2]  # above the wall, level: never
    assert not r.hit[3]  # going away from the wall at z > 0: never (flat 0 field there)


def test_horizontal_repeat_needs_a_bound():
    f = field(np.zeros((4, 4)), "REPEAT")
    with pytest.raises(ValueError):
        first_hit(f, [[0.5, 0.5, 0.5]], [[1.0, 0.0, 0.0]], np.inf)
    r = first_hit(f, [[0.5, 0.5, 0.5]], [[1.0, 0.0, 0.0]], 10.0)
    assert not r.hit[0]


def test_repeat_wraps_and_extend_clamps():
    a = np.zeros((4, 4))
    a[1, 0] = 1.0
    rng = np.random.default_rng(4)
    o, d = random_rays(rng, 200)
    rep = first_hit(field(a, "REPEAT"), o, d, np.inf)
    shifted = first_hit(field(a, "REPEAT"), o + [1.0, -2.0, 0.0], d, np.inf)
    np.testing.assert_allclose(rep.t, shifted.t, rtol=1e-9, atol=1e-12)
    ext = first_hit(field(a, "EXTEND"), o, d, np.inf)
    # Past u < 0 EXTEND continues column 0 (the raised texel's column), REPEAT shows column 3.
    p = np.array([[-0.3, 1.5 / 4, 1.0]])
    down = np.array([[0.0, 0.0, -1.0]])
    assert first_hit(field(a, "EXTEND"), p, down, np.inf).z[0] == pytest.approx(1.0)
    assert first_hit(field(a, "REPEAT"), p, down, np.inf).z[0] == pytest.approx(0.0, abs=1e-12)
    assert not np.allclose(rep.t, ext.t)
    np.testing.assert_allclose(gap_at(field(a, "EXTEND"), o, d, ext.t), 0.0, atol=1e-9)


def test_uv_domain_misses():
    f = field(np.full((4, 4), 0.5), "CLIP")
    o = np.array([[0.5, 0.5, 1.0], [0.9, 0.5, 1.0], [1.3, 0.5, 0.4], [1.3, 0.5, 1.0]])
    d = np.array([[0.1, 0.0, -1.0], [1.0, 0.0, -1.0], [0.0, 0.0, -1.0], [-1.0, 0.0, -1.0]])
    dom = (0.0, 0.0, 1.0, 1.0)
    r = first_hit(f, o, d, np.inf, uv_domain=dom)
    np.testing.assert_allclose(r.t[0], 0.5)
    assert not r.hit[1]  # leaves through u = 1 at t = 0.1, before reaching z = 0.5 at t = 0.5
    assert not r.hit[2]  # origin under the surface but outside the domain
    assert r.hit[3]  # enters the domain at t = 0.3 (z = 0.7), hits at t = 0.5 (u = 0.8)
    np.testing.assert_allclose(r.uv[3], [0.8, 0.5])
    rd = first_hit_dense(f, o, d, 2.0, 2001, uv_domain=dom)
    np.testing.assert_array_equal(rd.hit, r.hit)


def test_origin_under_surface_is_t0():
    f = field(np.full((3, 3), 0.6), "REPEAT")
    r = first_hit(
        f,
        [[0.3, 0.3, 0.6], [0.3, 0.3, 0.2], [0.3, 0.3, -0.5]],
        [[1.0, 0.0, 1.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]],
        5.0,
    )
    assert r.hit.all() and (r.t == 0).all()


def test_t_max_limits():
    f = field(np.full((3, 3), 0.5), "REPEAT")
    o = np.tile([0.5, 0.5, 1.0], (3, 1))
    d = np.tile([0.0, 0.0, -1.0], (3, 1))
    r = first_hit(f, o, d, np.array([0.49, 0.5, 0.51]))
    np.testing.assert_array_equal(r.hit, [False, True, True])


def test_grazing_rays_one_degree():
    rng = np.random.default_rng(5)
    f = field(rng.random((16, 16)) * 0.5 + 0.25, "REPEAT")
    o, d = random_rays(rng, 200, elev_deg=(1.0, 1.0), speed=1.0, z0=0.95)
    r = first_hit(f, o, d, np.inf)
    assert r.hit.all()
    np.testing.assert_allclose(gap_at(f, o, d, r.t), 0.0, atol=1e-9)
    s = np.linspace(0, 1, 20001)[None, :-1] * r.t[:, None]
    p = o[:, None, :] + s[..., None] * d[:, None, :]
    assert (sample_bilinear(f, p[..., 0], p[..., 1]) - p[..., 2] < 1e-12).all()


def test_rays_on_cell_boundaries_and_through_texel_centres():
    rng = np.random.default_rng(6)
    W = H = 8
    a = rng.random((H, W))
    f = field(a, "REPEAT")
    n = 64
    # Along the boundary line u = (i + 0.5) / W (texel centres), diagonally through texel centres.
    i = rng.integers(0, W, n)
    o = np.column_stack([(i + 0.5) / W, rng.uniform(0, 1, n), np.ones(n)])
    d = np.column_stack([np.zeros(n), rng.uniform(-0.3, 0.3, n), -np.ones(n)])
    o2 = np.column_stack([(i + 0.5) / W, (i + 0.5) / H, np.ones(n)])
    d2 = np.column_stack([np.full(n, 0.2 / W), np.full(n, 0.2 / H), np.full(n, -0.05)])
    for oo, dd in ((o, d), (o2, d2)):
        r = first_hit(f, oo, dd, np.inf)
        assert r.hit.all()
        np.testing.assert_allclose(gap_at(f, oo, dd, r.t), 0.0, atol=1e-9)
        rd = first_hit_dense(f, oo, dd, r.t + 0.01, 20000)
        np.testing.assert_allclose(rd.t, r.t, atol=1e-7)
    # Vertical rays exactly on texel centres hit the texel's value.
    o3 = np.column_stack([(i + 0.5) / W, (i + 0.5) / H, np.ones(n)])
    r = first_hit(f, o3, np.tile([0.0, 0.0, -1.0], (n, 1)), np.inf)
    np.testing.assert_allclose(r.z, a[i, i].astype(np.float32), atol=1e-12)


def test_performance_256():
    import time

    rng = np.random.default_rng(7)
    f = field(rng.random((256, 256)), "REPEAT")
    o, d = random_rays(rng, 256 * 256, speed=0.05)
    start = time.perf_counter()
    r = first_hit(f, o, d, np.inf)
    assert r.hit.all()
    assert time.perf_counter() - start < 10.0
