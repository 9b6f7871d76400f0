# SPDX-License-Identifier: GPL-3.0-or-later
"""A rendered view judged against the exact reference: the one call tests, bake and benchmark share."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core import curved_reference, evaluate
from ..core.records import MethodSettings, Surface, View
from . import offscreen


@dataclass
class Evaluation:
    result: offscreen.RenderResult
    reference: evaluate.ReferenceView
    metrics: dict


def surface_maps(surfaces: list[Surface], settings: MethodSettings) -> list[evaluate.SurfaceMaps]:
    return [
        evaluate.SurfaceMaps(
            field=s.field,
            tri_tex_from_world=s.shell.map_tex_from_world,
            id_offset=s.shell.id_offset,
            uv_domain=s.shell.uv_domain if (settings.silhouettes and s.wrap_domain) else None,
        )
        for s in surfaces
    ]


def on_curved(surfaces: list[Surface], map_id: np.ndarray) -> np.ndarray:
    """Pixels whose map id names a curved surface (the curved march writes the surface's first id)."""
    out = np.zeros(map_id.shape, dtype=bool)
    for s in surfaces:
        if s.curved is not None:
            out |= (map_id >= s.shell.id_offset) & (map_id < s.shell.id_offset + s.shell.map_count)
    return out


def _flat_depth(
    surfaces: list[Surface], ref: evaluate.ReferenceView, ids: np.ndarray, view: View
) -> np.ndarray:
    """View depth of the flat reference's hits, from the map each was traced in."""
    depth = np.full(ref.mask.shape, np.inf)
    vm = np.asarray(view.view_matrix, dtype=np.float64)
    for index, s in enumerate(surfaces):
        sel = ref.mask & (ref.surface_index == index)
        if not sel.any():
            continue
        rows = s.shell.map_world_from_tex[ids[sel] - s.shell.id_offset]
        p = np.concatenate([ref.uv[sel], ref.z[sel][:, None]], axis=1)
        world = np.einsum("nij,nj->ni", rows[:, :, :3], p) + rows[:, :, 3]
        depth[sel] = -(world @ vm[2, :3] + vm[2, 3])
    return depth


def curved_view(surfaces: list[Surface], view: View) -> tuple[curved_reference.CurvedView, np.ndarray] | None:
    """The curved reference of a view's curved surfaces (None without any), and each pixel's index into
    ``surfaces`` (-1 where it hits none)."""
    curved = [(i, s) for i, s in enumerate(surfaces) if s.curved is not None]
    if not curved:
        return None
    cv = curved_reference.reference_view(
        [curved_reference.CurvedSurface(s.curved.patches, s.field, *s.curved.d_range) for _, s in curved],
        view.view_matrix,
        view.projection,
        view.width,
        view.height,
    )
    index = np.where(cv.mask, np.array([i for i, _ in curved])[np.maximum(cv.surface_index, 0)], -1)
    return cv, index


def curved_is_nearer(
    cv: curved_reference.CurvedView, flat_mask: np.ndarray, flat_depth: np.ndarray
) -> np.ndarray:
    """Pixels whose reference is the curved one: it hits, and the flat reference misses or hits farther.

    The one merge rule of the two references (this module's ``reference`` and the bake's buffers)."""
    return cv.mask & (~flat_mask | (np.nan_to_num(cv.depth, nan=np.inf) < flat_depth))


def reference(
    surfaces: list[Surface],
    view: View,
    settings: MethodSettings,
    result: offscreen.RenderResult | None = None,
    ids: np.ndarray | None = None,
) -> evaluate.ReferenceView:
    """Exact hits per pixel, each traced in the map the method used (or the shell face it entered).

    Curved surfaces (Surface.curved) are traced by the curved reference (core/curved_reference.py)
    along the camera's float64 rays, face by face as Blender displaces them; per pixel the nearer of the
    two references' hits is the reference.  ``ids``: offscreen.render_shell_ids of this view, when the
    caller rendered them (the GPU part; with it given, the rest is numpy and may run on a worker)."""
    if ids is None:
        ids = offscreen.render_shell_ids(surfaces, view, settings)
    traced = None
    if result is not None:
        flat_hit = result.mask & ~on_curved(surfaces, result.map_id)
        ids = np.where(flat_hit, result.map_id, ids)
        traced = evaluate.TracedRays(flat_hit, result.ray_origin, result.ray_dir, result.ray_end)
    ref = evaluate.reference_view(
        surface_maps(surfaces, settings),
        view.view_matrix,
        view.projection,
        view.width,
        view.height,
        ids,
        flip_u=settings.flip_u,
        flip_v=settings.flip_v,
        traced=traced,
    )
    curved = curved_view(surfaces, view)
    if curved is None:
        return ref
    cv, index = curved
    take = curved_is_nearer(cv, ref.mask, _flat_depth(surfaces, ref, ids, view))
    return evaluate.ReferenceView(
        mask=ref.mask | take,
        uv=np.where(take[..., None], cv.uv, ref.uv),
        z=np.where(take, cv.z, ref.z),
        surface_index=np.where(take, index, ref.surface_index),
    )


def evaluate_view(
    surfaces: list[Surface], view: View, settings: MethodSettings, ref: evaluate.ReferenceView | None = None
) -> Evaluation:
    """Render every buffer and compare each pixel with the exact hit along the ray the shader traced.

    A `ref` given by the caller (one camera-ray reference shared by several
    methods of a view) is used instead; it also charges the float32 ray set-up
    to the method, which the default does not.
    """
    result = offscreen.render(surfaces, view, settings)
    if ref is None:
        ref = reference(surfaces, view, settings, result)
    metrics = evaluate.compare(result.mask, result.uv, result.height, ref, surface_maps(surfaces, settings))
    metrics["fetches_per_pixel"] = result.fetches_per_pixel()
    metrics["iterations_per_pixel"] = (
        float(result.iterations[result.mask].mean()) if result.mask.any() else 0.0
    )
    # Pixels where a walk ran out of iterations (counted as misses above; never a hit).
    metrics["budget_ends"] = int(result.budget_end.sum()) if result.budget_end is not None else 0
    return Evaluation(result, ref, metrics)
