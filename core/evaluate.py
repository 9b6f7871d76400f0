# SPDX-License-Identifier: GPL-3.0-or-later
"""Judge a rendered view against the exact reference, pixel by pixel (no Blender).

For every pixel the reference traces the ray the shader traced, in the same
texture-space map (the map the method hit in, or for pixels the method
missed, the map of the shell face the ray entered), exactly (core/reference).
The comparison therefore isolates the *search*: geometry set-up is checked
separately by the renderer tests.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import camera, metrics, rays
from .heightfield import HeightField

WRONG_HIT_TEXELS = 1.0  # a hit further than this from the exact one is a wrong hit, not an inaccuracy


@dataclass(frozen=True)
class SurfaceMaps:
    """What the evaluation needs of one drawn surface."""

    field: HeightField
    tri_tex_from_world: np.ndarray  # (M, 3, 4) the shell's texture-space maps, indexed by map id - id_offset
    id_offset: int
    uv_domain: tuple[float, float, float, float] | None  # None: rays never leave the domain


@dataclass
class ReferenceView:
    mask: np.ndarray  # (H, W) bool
    uv: np.ndarray  # (H, W, 2)
    z: np.ndarray  # (H, W)
    surface_index: np.ndarray  # (H, W) int, -1 where no surface


@dataclass(frozen=True)
class TracedRays:
    """The texture-space rays a shader reported for the pixels it hit (RenderResult ray buffers)."""

    mask: np.ndarray  # (H, W) pixels whose rays are given
    origin: np.ndarray  # (H, W, 3)
    direction: np.ndarray  # (H, W, 3)
    end: np.ndarray  # (H, W)


def reference_view(
    surfaces: list[SurfaceMaps],
    view_matrix,
    projection,
    width: int,
    height: int,
    map_ids: np.ndarray,
    *,
    flip_u: bool = False,
    flip_v: bool = False,
    traced: TracedRays | None = None,
    camera_rays: tuple[np.ndarray, np.ndarray] | None = None,
) -> ReferenceView:
    """Exact first hits of every pixel whose `map_ids` entry names a triangle map (-1: none).

    With `traced`, pixels the method hit are traced along the very rays the
    shader searched (so the comparison measures the search alone, not the
    float32 ray set-up, which the renderer tests bound separately); the other
    pixels along rays rebuilt in float64 from the camera, or along `camera_rays`
    (world origins and directions, (H, W, 3) each) when given.
    """
    if camera_rays is None:
        camera_rays = camera.pixel_rays(np.asarray(view_matrix), np.asarray(projection), width, height)
    origin, direction = (np.asarray(a, dtype=np.float64) for a in camera_rays)
    origin, direction = origin.reshape(-1, 3), direction.reshape(-1, 3)
    ids = np.asarray(map_ids).reshape(-1)
    mask = np.zeros(ids.shape, dtype=bool)
    uv = np.full((ids.shape[0], 2), np.nan)
    z = np.full(ids.shape, np.nan)
    which = np.full(ids.shape, -1, dtype=np.int64)
    for index, s in enumerate(surfaces):
        local = ids - s.id_offset
        sel = np.nonzero((ids >= 0) & (local >= 0) & (local < s.tri_tex_from_world.shape[0]))[0]
        if sel.size == 0:
            continue
        tr = rays.texture_rays(
            origin[sel],
            direction[sel],
            s.tri_tex_from_world[local[sel]],
            uv_domain=s.uv_domain,
            flip_u=flip_u,
            flip_v=flip_v,
        )
        if traced is not None:
            given = traced.mask.reshape(-1)[sel]
            o = np.where(given[:, None], traced.origin.reshape(-1, 3)[sel], tr.o)
            d = np.where(given[:, None], traced.direction.reshape(-1, 3)[sel], tr.d)
            tr = rays.TexRays(
                o=o,
                d=d,
                t_end=np.where(given, traced.end.reshape(-1)[sel], tr.t_end),
                valid=tr.valid | given,
                descending=d[:, 2] < 0,
            )
        hits = rays.reference_hits(s.field, tr)
        mask[sel] = hits.hit
        uv[sel] = hits.uv
        z[sel] = hits.z
        which[sel] = index
    shape = (height, width)
    return ReferenceView(
        mask.reshape(shape), uv.reshape(shape + (2,)), z.reshape(shape), which.reshape(shape)
    )


def _summary(values: np.ndarray) -> dict:
    """metrics.summarize, with zeros rather than nan when nothing was hit (bounds compare cleanly)."""
    if values.size == 0:
        return {"mean": 0.0, "p50": 0.0, "p99": 0.0, "max": 0.0, "count": 0}
    return metrics.summarize(values)


def uv_error_texels(uv: np.ndarray, ref_uv: np.ndarray, field: HeightField) -> np.ndarray:
    """Distance in texels of the field's image, a whole tile apart being the same texel under REPEAT."""
    return metrics.uv_error_texels(uv, ref_uv, (field.width, field.height), field.wrap)


def compare(
    method_mask: np.ndarray,
    method_uv: np.ndarray,
    method_z: np.ndarray,
    ref: ReferenceView,
    surfaces: list[SurfaceMaps],
) -> dict:
    """Error statistics of a method's hits against the reference (texels, shell heights, rates)."""
    both = method_mask & ref.mask
    errors = np.zeros(method_mask.shape)
    for index, s in enumerate(surfaces):
        sel = both & (ref.surface_index == index)
        errors[sel] = uv_error_texels(method_uv[sel], ref.uv[sel], s.field)
    uv_err = errors[both]
    z_err = np.abs(method_z - ref.z)[both]
    cov = metrics.coverage(method_mask, ref.mask)
    wrong = int((uv_err > WRONG_HIT_TEXELS).sum())
    finite = bool(np.isfinite(method_uv[method_mask]).all() and np.isfinite(method_z[method_mask]).all())
    return {
        "uv_error_texels": _summary(uv_err),
        "height_error": _summary(z_err),
        "reference_hits": cov["ref_hits"],
        "common_hits": cov["common"],
        "holes": cov["holes"],
        "extra": cov["extra"],
        "hole_rate": cov["hole_rate"],
        "extra_rate": cov["extra_rate"],
        "wrong_hits": wrong,
        "wrong_hit_rate": wrong / max(cov["common"], 1),
        "finite": finite,
    }
