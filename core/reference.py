# SPDX-License-Identifier: GPL-3.0-or-later
"""The exact reference intersector: first hit of rays with the bilinear height field.

Every method is judged against this oracle, so it solves the intersection
analytically instead of sampling it:

* Rays live in texture space (u, v, z).  Internally they are moved to texel
  space ``x = u * W - 0.5``, ``y = v * H - 0.5`` where texel centres sit on
  integers, so the bilinear *cells* (between four texel centres) are the unit
  squares ``[i, i+1] x [j, j+1]``.
* The ray walks those cells in order (Amanatides & Woo 1987).  Inside a cell
  the bilinear height along the ray is a quadratic in t, so ``h(t) - z(t)``
  is ``A + B s + C s^2`` and its first non-negative point is found in closed
  form (numerically stable roots plus an end-point check, so a root on a cell
  boundary is never lost).
* ``REPEAT`` wraps the corner texels; ``EXTEND``/``CLIP`` clamp them.  Past
  the outermost texel centres the clamped field is constant along that axis,
  so there the walk has no cell boundaries at all (one unbounded "cell").
* All rays advance one cell per numpy iteration; finished rays are compacted
  away.  The walk is bounded: a descending ray is certainly under the surface
  once z <= 0 (h >= 0), an ascending one is certainly above it once z > 1.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .heightfield import HeightField, bilinear_texels, sample_bilinear


@dataclass(frozen=True)
class RayHits:
    hit: np.ndarray  # (N,) bool
    t: np.ndarray  # (N,) float64, nan where missed
    uv: np.ndarray  # (N, 2) float64, the ray's (unwrapped) u, v at t; nan where missed
    z: np.ndarray  # (N,) float64, nan where missed


def _as_rays(origin, direction, t_max) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    o = np.atleast_2d(np.asarray(origin, dtype=np.float64))
    d = np.atleast_2d(np.asarray(direction, dtype=np.float64))
    o, d = np.broadcast_arrays(o, d)
    if o.shape[-1] != 3:
        raise ValueError(f"origin and direction must be (N, 3), got {o.shape}")
    tm = np.broadcast_to(np.asarray(t_max, dtype=np.float64), (o.shape[0],)).copy()
    return np.array(o), np.array(d), tm


def _domain_exit(o: np.ndarray, d: np.ndarray, uv_domain) -> np.ndarray:
    """t at which each ray last lies in the closed uv rectangle (-inf if never ahead)."""
    u0, v0, u1, v1 = (float(x) for x in uv_domain)
    t_far = np.full(o.shape[0], np.inf)
    for axis, lo, hi in ((0, min(u0, u1), max(u0, u1)), (1, min(v0, v1), max(v0, v1))):
        p, q = o[:, axis], d[:, axis]
        with np.errstate(divide="ignore", invalid="ignore"):
            ta, tb = (lo - p) / q, (hi - p) / q
        far = np.where(q != 0, np.maximum(ta, tb), np.where((p >= lo) & (p <= hi), np.inf, -np.inf))
        t_far = np.minimum(t_far, far)
    return t_far


def _inside_domain(uv: np.ndarray, uv_domain) -> np.ndarray:
    u0, v0, u1, v1 = (float(x) for x in uv_domain)
    # The hit point is computed from t, so allow round-off on the rectangle's edge.
    eps = 1e-9 * (1.0 + np.abs(uv))
    return (
        (uv[:, 0] >= min(u0, u1) - eps[:, 0])
        & (uv[:, 0] <= max(u0, u1) + eps[:, 0])
        & (uv[:, 1] >= min(v0, v1) - eps[:, 1])
        & (uv[:, 1] <= max(v0, v1) + eps[:, 1])
    )


def _first_nonneg(A: np.ndarray, B: np.ndarray, C: np.ndarray, L: np.ndarray) -> np.ndarray:
    """Smallest s in [0, L] with A + B s + C s^2 >= 0, given A < 0; inf where none."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        disc = B * B - 4.0 * A * C
        sq = np.sqrt(np.maximum(disc, 0.0))
        # q carries the sign of B so that neither root suffers cancellation.
        q = -0.5 * (B + np.where(B >= 0, sq, -sq))
        r1 = q / C
        r2 = A / q
        ok = disc >= 0
        best = np.full(A.shape, np.inf)
        for r in (r1, r2):
            good = ok & np.isfinite(r) & (r >= 0) & (r <= L)
            best = np.where(good & (r < best), r, best)
        # A root exactly at the cell's far boundary can be rounded away; the
        # end-point sign is the ground truth there.
        gL = A + L * (B + C * L)
        best = np.where(~np.isfinite(best) & np.isfinite(L) & (gL >= 0), L, best)
    return best


def _ray_span(ox, oy, oz, dx, dy, dz, t_max, texels: tuple[int, int], repeat: bool, o, d, uv_domain):
    """(t_lo, t_hi, t_ground, grounded) of each ray in cell space: where it may first meet the surface (it
    enters the slab 0 <= z <= 1), where it must have (it leaves the slab, the domain or t_max), where a
    descending ray reaches z = 0, and whether it does so before t_hi."""
    W, H = texels
    n = ox.shape[0]
    t_lo = np.zeros(n)
    t_hi = np.where(t_max >= 0, t_max, -np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        down, up = dz < 0, dz > 0
        # Above z = 1 nothing can be hit: start where a descending ray enters the slab.
        t_lo = np.where(down & (oz > 1), (oz - 1) / -dz, t_lo)
        # An ascending (or level) ray above z = 1 can never come back down.
        t_hi = np.where(up, np.minimum(t_hi, (1 - oz) / dz), t_hi)
        t_hi = np.where(~down & (oz > 1), -np.inf, t_hi)
        # A descending ray is under the surface at z = 0 at the latest.
        t_ground = np.where(down, np.maximum(oz, 0.0) / -dz, np.inf)
    if uv_domain is not None:
        t_hi = np.minimum(t_hi, _domain_exit(o, d, uv_domain))
    # Reached z = 0 with nothing before: that is the hit (h >= 0 there), even
    # where h = 0 exactly and round-off leaves the last cell's end point above.
    grounded = down & (t_ground <= t_hi)
    t_hi = np.minimum(t_hi, t_ground)

    level = (dz == 0) & ~np.isfinite(t_hi) & (t_hi > 0)
    if level.any():
        moving = (dx != 0) | (dy != 0)
        if repeat and (level & moving).any():
            raise ValueError("horizontal rays under REPEAT need a finite t_max or a uv_domain")
        # Clamped field: once every moving coordinate is past the texel-centre
        # range the height along a level ray is constant, so nothing new happens.
        with np.errstate(divide="ignore", invalid="ignore"):
            t_bound = np.zeros(n)
            for p, q, size in ((ox, dx, W), (oy, dy, H)):
                ta, tb = (-1.0 - p) / q, (size - p) / q
                t_bound = np.where(q != 0, np.maximum(t_bound, np.maximum(ta, tb)), t_bound)
        t_hi = np.where(level, t_bound, t_hi)

    return t_lo, t_hi, t_ground, grounded


def _walk_cells(h, repeat: bool, ox, oy, oz, dx, dy, dz, t_lo, t_hi, active, out_t, check) -> None:
    """Walk the `active` rays cell by cell from t_lo to t_hi, writing each one's first root into out_t."""
    H, W = h.shape
    ox_a, oy_a, oz_a = ox[active], oy[active], oz[active]
    dx_a, dy_a, dz_a = dx[active], dy[active], dz[active]
    thi_a = t_hi[active]
    t = t_lo[active].copy()
    x0, y0 = ox_a + t * dx_a, oy_a + t * dy_a
    # Cell the ray is in (for a ray leaving a boundary backwards, the cell behind it).
    ix = np.where(dx_a < 0, np.ceil(x0) - 1, np.floor(x0)).astype(np.int64)
    iy = np.where(dy_a < 0, np.ceil(y0) - 1, np.floor(y0)).astype(np.int64)
    if not repeat:
        ix, iy = np.clip(ix, -1, W - 1), np.clip(iy, -1, H - 1)

    while active.size:
        if check is not None:
            check()
        with np.errstate(divide="ignore", invalid="ignore"):
            bx = np.where(dx_a > 0, ix + 1, ix)
            by = np.where(dy_a > 0, iy + 1, iy)
            has_x, has_y = dx_a != 0, dy_a != 0
            if not repeat:
                # Past the outermost texel centres there are no more boundaries.
                has_x &= (bx >= 0) & (bx <= W - 1)
                has_y &= (by >= 0) & (by <= H - 1)
            tx = np.where(has_x, (bx - ox_a) / dx_a, np.inf)
            ty = np.where(has_y, (by - oy_a) / dy_a, np.inf)
        t_end = np.minimum(np.minimum(tx, ty), thi_a)

        if repeat:
            i0, i1, j0, j1 = ix % W, (ix + 1) % W, iy % H, (iy + 1) % H
        else:
            i0, i1 = np.clip(ix, 0, W - 1), np.clip(ix + 1, 0, W - 1)
            j0, j1 = np.clip(iy, 0, H - 1), np.clip(iy + 1, 0, H - 1)
        h00, h10, h01, h11 = h[j0, i0], h[j0, i1], h[j1, i0], h[j1, i1]
        X0 = ox_a + t * dx_a - ix
        Y0 = oy_a + t * dy_a - iy
        b, c = h10 - h00, h01 - h00
        e = h11 - h10 - h01 + h00
        A = h00 + b * X0 + c * Y0 + e * X0 * Y0 - (oz_a + t * dz_a)
        B = b * dx_a + c * dy_a + e * (X0 * dy_a + Y0 * dx_a) - dz_a
        C = e * dx_a * dy_a
        L = np.maximum(t_end - t, 0.0)
        s = np.where(A >= 0, 0.0, _first_nonneg(A, B, C, L))

        hit = np.isfinite(s)
        out_t[active[hit]] = t[hit] + s[hit]
        keep = ~hit & (t_end < thi_a)
        step_x = keep & (tx <= t_end)
        step_y = keep & (ty <= t_end)
        ix = ix + np.where(step_x, np.where(dx_a > 0, 1, -1), 0)
        iy = iy + np.where(step_y, np.where(dy_a > 0, 1, -1), 0)
        t = np.where(keep, t_end, t)

        active, t, ix, iy = active[keep], t[keep], ix[keep], iy[keep]
        ox_a, oy_a, oz_a = ox_a[keep], oy_a[keep], oz_a[keep]
        dx_a, dy_a, dz_a, thi_a = dx_a[keep], dy_a[keep], dz_a[keep], thi_a[keep]


def first_hit(
    field: HeightField,
    origin: np.ndarray,
    direction: np.ndarray,
    t_max,
    uv_domain: tuple[float, float, float, float] | None = None,
    check: Callable[[], None] | None = None,
) -> RayHits:
    """Exact first intersection of N rays with the bilinear surface z = h(u, v).

    ``origin``, ``direction``: (N, 3) in texture space (u, v, z); ``direction``
    need not be normalised (t is in its units).  ``t_max``: (N,) or scalar.
    The result is the smallest t in [0, t_max] with z(t) <= h(u(t), v(t)); an
    origin at or below the surface gives t = 0.  With ``uv_domain`` =
    (u0, v0, u1, v1) a hit outside that closed rectangle is a miss (the search
    also stops where the ray leaves it).  Horizontal rays (dz == 0) under
    ``REPEAT`` need a finite ``t_max`` or a ``uv_domain``.  ``check``, when given, is called once per
    cell step and may raise to abandon the walk (a background profile asked to stop).
    """
    h = np.asarray(field.normalized, dtype=np.float64)
    H, W = h.shape
    repeat = field.wrap == "REPEAT"
    o, d, t_max = _as_rays(origin, direction, t_max)
    n = o.shape[0]

    ox, oy, oz = o[:, 0] * W - 0.5, o[:, 1] * H - 0.5, o[:, 2]
    dx, dy, dz = d[:, 0] * W, d[:, 1] * H, d[:, 2]

    t_lo, t_hi, t_ground, grounded = _ray_span(ox, oy, oz, dx, dy, dz, t_max, (W, H), repeat, o, d, uv_domain)

    out_t = np.full(n, np.nan)
    # Origin at or below the surface: t = 0.
    h0 = bilinear_texels(h, ox, oy, repeat)
    under = (oz <= h0) & (t_hi >= 0)
    out_t[under] = 0.0

    _walk_cells(
        h, repeat, ox, oy, oz, dx, dy, dz, t_lo, t_hi, np.nonzero(~under & (t_lo <= t_hi))[0], out_t, check
    )

    late = grounded & np.isnan(out_t) & (t_lo <= t_ground)
    out_t[late] = t_ground[late]
    return _finish(o, d, out_t, uv_domain)


def _finish(o: np.ndarray, d: np.ndarray, t: np.ndarray, uv_domain) -> RayHits:
    hit = np.isfinite(t)
    tt = np.where(hit, t, 0.0)
    uv = o[:, :2] + tt[:, None] * d[:, :2]
    if uv_domain is not None:
        hit &= _inside_domain(uv, uv_domain)
    t = np.where(hit, t, np.nan)
    uv = np.where(hit[:, None], uv, np.nan)
    z = np.where(hit, o[:, 2] + tt * d[:, 2], np.nan)
    return RayHits(hit=hit, t=t, uv=uv, z=z)


def first_hit_dense(
    field: HeightField,
    origin: np.ndarray,
    direction: np.ndarray,
    t_max,
    samples: int,
    uv_domain: tuple[float, float, float, float] | None = None,
    bisections: int = 60,
) -> RayHits:
    """Brute force for tests: ``samples`` uniform samples on [0, t_max], then bisection.

    Finds the first *sample* under the surface, so it misses crossings that
    enter and leave the solid between two samples; use it only where the
    sampling is fine compared to the features.  ``t_max`` must be finite.
    """
    o, d, t_max = _as_rays(origin, direction, t_max)
    if not np.all(np.isfinite(t_max)):
        raise ValueError("first_hit_dense needs a finite t_max")
    n = o.shape[0]
    out_t = np.full(n, np.nan)

    def g(ts: np.ndarray, rows: np.ndarray) -> np.ndarray:
        p = (
            o[rows][:, None, :] + ts[..., None] * d[rows][:, None, :]
            if ts.ndim == 2
            else o[rows] + ts[:, None] * d[rows]
        )
        return sample_bilinear(field, p[..., 0], p[..., 1]) - p[..., 2]

    chunk = max(1, 4_000_000 // max(samples, 1))
    for start in range(0, n, chunk):
        rows = np.arange(start, min(n, start + chunk))
        ts = np.linspace(0.0, 1.0, samples)[None, :] * np.maximum(t_max[rows], 0.0)[:, None]
        under = g(ts, rows) >= 0
        first = np.argmax(under, axis=1)
        found = under[np.arange(rows.size), first] & (t_max[rows] >= 0)
        at_zero = found & (first == 0)
        out_t[rows[at_zero]] = 0.0
        ref = found & (first > 0)
        r = rows[ref]
        lo = ts[ref, first[ref] - 1]
        hi = ts[ref, first[ref]]
        for _ in range(bisections):
            mid = 0.5 * (lo + hi)
            below = g(mid, r) >= 0
            hi = np.where(below, mid, hi)
            lo = np.where(below, lo, mid)
        out_t[r] = hi
    if uv_domain is not None:
        # A hit past the domain exit is a miss, exactly as in first_hit.
        t_far = _domain_exit(o, d, uv_domain)
        out_t = np.where(out_t <= t_far * (1 + 1e-12) + 1e-12, out_t, np.nan)
    return _finish(o, d, out_t, uv_domain)
