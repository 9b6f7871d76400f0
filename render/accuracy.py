# SPDX-License-Identifier: GPL-3.0-or-later
"""A rendered view judged against the exact reference: the one call tests, bake and benchmark share."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core import evaluate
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
            field=s.field, tri_tex_from_world=s.shell.map_tex_from_world, id_offset=s.shell.id_offset,
            uv_domain=s.shell.uv_domain if (settings.silhouettes and s.wrap_domain) else None,
        )
        for s in surfaces
    ]


def reference(surfaces: list[Surface], view: View, settings: MethodSettings,
              result: offscreen.RenderResult | None = None) -> evaluate.ReferenceView:
    """Exact hits per pixel, each traced in the map the method used (or the shell face it entered)."""
    ids = offscreen.render_shell_ids(surfaces, view, settings)
    traced = None
    if result is not None:
        ids = np.where(result.mask, result.map_id, ids)
        traced = evaluate.TracedRays(result.mask, result.ray_origin, result.ray_dir, result.ray_end)
    return evaluate.reference_view(surface_maps(surfaces, settings), view.view_matrix, view.projection,
                                   view.width, view.height, ids, flip_u=settings.flip_u, flip_v=settings.flip_v,
                                   traced=traced)


def evaluate_view(surfaces: list[Surface], view: View, settings: MethodSettings,
                  ref: evaluate.ReferenceView | None = None) -> Evaluation:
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
    metrics["iterations_per_pixel"] = float(result.iterations[result.mask].mean()) if result.mask.any() else 0.0
    return Evaluation(result, ref, metrics)
