# SPDX-License-Identifier: GPL-3.0-or-later
"""Height maps the project makes itself: demo scenes, benchmarks and tests.

All are float32 in [0, 1], row 0 at the bottom, and tile seamlessly (so REPEAT
has no seam of its own making).  Each generator is deterministic for a seed.
"""

from __future__ import annotations

import numpy as np


def _tileable_value_noise(size: int, cells: int, rng: np.random.Generator) -> np.ndarray:
    """Smooth periodic value noise: a random lattice of `cells` per side, smoothstep-interpolated."""
    lattice = rng.random((cells, cells))
    x = np.arange(size) * cells / size
    i0 = np.floor(x).astype(int)
    f = x - i0
    f = f * f * (3.0 - 2.0 * f)
    i1 = (i0 + 1) % cells
    i0 = i0 % cells
    rows0 = lattice[i0][:, i0] * (1 - f)[None, :] + lattice[i0][:, i1] * f[None, :]
    rows1 = lattice[i1][:, i0] * (1 - f)[None, :] + lattice[i1][:, i1] * f[None, :]
    return rows0 * (1 - f)[:, None] + rows1 * f[:, None]


def _normalize(h: np.ndarray) -> np.ndarray:
    lo, hi = float(h.min()), float(h.max())
    return ((h - lo) / (hi - lo) if hi > lo else np.zeros_like(h)).astype(np.float32)


def smooth_noise(size: int = 256, seed: int = 0, octaves: int = 3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    h = sum(_tileable_value_noise(size, 4 * 2**k, rng) * 0.5**k for k in range(octaves))
    return _normalize(h)


def rock_noise(size: int = 256, seed: int = 1, octaves: int = 6) -> np.ndarray:
    """Ridged fBm: sharp crests and fine detail down to a few texels."""
    rng = np.random.default_rng(seed)
    h = np.zeros((size, size))
    for k in range(octaves):
        cells = 4 * 2**k
        if cells > size // 2:
            break
        n = _tileable_value_noise(size, cells, rng)
        h += (1.0 - np.abs(2.0 * n - 1.0)) ** 2 * 0.55**k
    return _normalize(h)


def bricks(
    size: int = 256, rows: int = 8, cols: int = 4, mortar: float = 0.06, bevel: float = 0.04, seed: int = 2
) -> np.ndarray:
    """Running-bond bricks: flat tops, bevelled edges, mortar grooves (height 0)."""
    rng = np.random.default_rng(seed)
    v = (np.arange(size) + 0.5) / size * rows
    u = (np.arange(size) + 0.5) / size * cols
    uu, vv = np.meshgrid(u, v)
    row = np.floor(vv).astype(int)
    uu = uu + 0.5 * (row % 2)
    fu, fv = uu - np.floor(uu), vv - np.floor(vv)
    # Distance to the brick's edge, in units of the brick's height.
    edge = np.minimum(np.minimum(fu, 1 - fu) * rows / cols, np.minimum(fv, 1 - fv))
    top = 0.8 + 0.2 * rng.random((rows, 2 * cols + 2))[row % rows, np.floor(uu).astype(int) % (2 * cols + 2)]
    h = np.clip((edge - mortar) / bevel, 0.0, 1.0) * top
    return _normalize(h)


def spikes(size: int = 256, count: int = 40, seed: int = 3) -> np.ndarray:
    """Sparse single-texel spikes on a flat floor: the case linear search misses."""
    rng = np.random.default_rng(seed)
    h = np.zeros((size, size))
    idx = rng.integers(0, size, size=(count, 2))
    h[idx[:, 0], idx[:, 1]] = rng.uniform(0.5, 1.0, count)
    h[idx[0, 0], idx[0, 1]] = 1.0
    return h.astype(np.float32)


def steps(size: int = 256, levels: int = 5, seed: int = 4) -> np.ndarray:
    """Terraces: large flat plateaus with vertical steps between them."""
    base = smooth_noise(size, seed, octaves=2)
    return _normalize(np.floor(base * levels * 0.999) / (levels - 1))


def checker(size: int = 64, squares: int = 8) -> np.ndarray:
    """Heights exactly 0 and 1 in a checkerboard: every cell edge a cliff."""
    i = np.arange(size) * squares // size
    return ((i[:, None] + i[None, :]) % 2).astype(np.float32)


def periodic_resample(lattice: np.ndarray, size: int, smooth: bool = True) -> np.ndarray:
    """A (c, c) periodic lattice interpolated to (size, size), separably (rows, then columns)."""
    c = lattice.shape[0]
    x = np.arange(size, dtype=np.float64) * c / size
    i0 = np.floor(x).astype(np.int64)
    f = (x - i0).astype(np.float32)
    if smooth:
        f = f * f * (3.0 - 2.0 * f)
    i1 = (i0 + 1) % c
    i0 = i0 % c
    lat = lattice.astype(np.float32)
    cols = lat[:, i0] * (1.0 - f)[None, :] + lat[:, i1] * f[None, :]  # (c, size)
    return cols[i0, :] * (1.0 - f)[:, None] + cols[i1, :] * f[:, None]


def fbm(size: int = 4096, seed: int = 11) -> np.ndarray:
    """fBm (value noise, gain 0.5) from 4 lattice cells down to 4 texels, plus texel-scale grain: a
    production-size map (4096^2-8192^2 in seconds; the exact-walk tests and bench/map_size_cost.py)."""
    rng = np.random.default_rng(seed)
    # Octaves of at most size / 32 cells are smooth at size / 8: summed there, then upsampled once.
    low_size = max(size // 8, 4)
    low = np.zeros((low_size, low_size), dtype=np.float32)
    cells, amp = 4, 1.0
    while cells <= size // 32:
        low += amp * periodic_resample(rng.random((cells, cells)), low_size)
        cells, amp = cells * 2, amp * 0.5
    h = periodic_resample(low, size, smooth=False)
    while cells <= size // 4:
        h += amp * periodic_resample(rng.random((cells, cells)), size)
        cells, amp = cells * 2, amp * 0.5
    h += amp * rng.random((size, size), dtype=np.float32)
    return _normalize(h)


GENERATORS = {
    "smooth_noise": smooth_noise,
    "rock_noise": rock_noise,
    "bricks": bricks,
    "spikes": spikes,
    "steps": steps,
    "checker": checker,
    "fbm": fbm,
}


def make(name: str, size: int = 256) -> np.ndarray:
    try:
        return GENERATORS[name](size)
    except KeyError:
        raise ValueError(f"unknown height map {name!r}; known: {', '.join(GENERATORS)}") from None
