# SPDX-License-Identifier: GPL-3.0-or-later
"""Texture-space rays exactly as the shaders set them up (``make_tex_ray`` in
lib_common.glsl), in float64, so the reference can trace every pixel the GPU
traced, hit or miss, and the evaluation can count holes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import reference
from .heightfield import HeightField, sample_bilinear


@dataclass(frozen=True)
class TexRays:
    o: np.ndarray  # (N, 3) origin at the start of the search
    d: np.ndarray  # (N, 3) direction, d.z = -1 when descending
    t_end: np.ndarray  # (N,) end of the search
    valid: np.ndarray  # (N,) the ray reaches the shell inside the domain
    descending: np.ndarray  # (N,)


def apply_affine(rows: np.ndarray, points: np.ndarray, *, vector: bool = False) -> np.ndarray:
    """Apply 3x4 affine rows (N, 3, 4) or (3, 4) to points/vectors (N, 3)."""
    rows = np.asarray(rows, dtype=np.float64)
    lin = rows[..., :3]
    out = np.einsum("...ij,...j->...i", lin, points)
    return out if vector else out + rows[..., 3]


def texture_rays(
    origin_w: np.ndarray,
    dir_w: np.ndarray,
    tex_from_world: np.ndarray,
    *,
    uv_domain=None,
    flip_u: bool = False,
    flip_v: bool = False,
) -> TexRays:
    """World rays -> texture-space search rays (see make_tex_ray)."""
    o = apply_affine(tex_from_world, np.asarray(origin_w, dtype=np.float64))
    d = apply_affine(tex_from_world, np.asarray(dir_w, dtype=np.float64), vector=True)
    horizontal = np.linalg.norm(d[:, :2], axis=1)
    descending = d[:, 2] < -1e-6 * horizontal
    # Descending: d.z = -1, origin moved to the shell top, search down to the floor.
    dd = np.where(descending[:, None], d / np.where(descending, -d[:, 2], 1.0)[:, None], d)
    t_top = np.where(descending, np.maximum(o[:, 2] - 1.0, 0.0), 0.0)
    o = o + t_top[:, None] * dd
    # Not descending: unit direction, up to the top or 4 units.
    norm = np.maximum(np.linalg.norm(d, axis=1), 1e-30)
    dn = np.where(descending[:, None], dd, d / norm[:, None])
    up_end = np.where(dn[:, 2] > 0, (1.0 - o[:, 2]) / np.where(dn[:, 2] > 0, dn[:, 2], 1.0), 4.0)
    t_end = np.where(descending, np.maximum(o[:, 2], 0.0), up_end)
    valid = descending | (o[:, 2] <= 1.0)
    # Flips mirror the motion about the shell entry (flip_direction in lib_common.glsl).
    dn = dn * np.array([-1.0 if flip_u else 1.0, -1.0 if flip_v else 1.0, 1.0])
    if uv_domain is not None:
        lo = np.array(uv_domain[:2], dtype=np.float64)
        hi = np.array(uv_domain[2:], dtype=np.float64)
        safe = np.where(np.abs(dn[:, :2]) > 1e-30, dn[:, :2], 1e-30)
        t0, t1 = (lo - o[:, :2]) / safe, (hi - o[:, :2]) / safe
        t_in = np.minimum(t0, t1).max(axis=1)
        t_out = np.maximum(t0, t1).min(axis=1)
        valid &= t_out >= np.maximum(t_in, 0.0)
        shift = np.where(t_in > 0, t_in, 0.0)
        o = o + shift[:, None] * dn
        t_end = t_end - shift
        t_out = t_out - shift
        t_end = np.minimum(t_end, t_out)
    valid &= t_end >= 0
    return TexRays(o=o, d=dn, t_end=t_end, valid=valid, descending=descending)


def reference_hits(field_: HeightField, rays: TexRays) -> reference.RayHits:
    """Exact first hits of search rays, with the shaders' rule for rays that begin under the sheet."""
    hits = reference.first_hit(field_, rays.o, rays.d, np.maximum(rays.t_end, 0.0))
    starts_under = (rays.o[:, 2] < 1.0) & (rays.o[:, 2] < sample_bilinear(field_, rays.o[:, 0], rays.o[:, 1]))
    keep = hits.hit & rays.valid & ~starts_under
    nan = np.full(keep.shape, np.nan)
    return reference.RayHits(
        hit=keep,
        t=np.where(keep, hits.t, nan),
        uv=np.where(keep[:, None], hits.uv, np.nan),
        z=np.where(keep, hits.z, nan),
    )
