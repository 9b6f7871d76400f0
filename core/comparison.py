# SPDX-License-Identifier: GPL-3.0-or-later
"""The bake's judge (no Blender): one render's buffers against any truth, pixel by pixel.

``compare_buffers`` measures coverage, uv, depth, normal and colour against the exact per-pixel
reference (core/evaluate.py's traced hits, as Buffers: ``reference_buffers``), the subdivided ground
truth mesh (rasterised into the same buffers) or Cycles' own passes (core/cycles_compare.py); Blender's
render-test thresholds for the image test (run by core/images.py); ``pareto_front`` ranks renders by time
and error.  Which
renders a bake makes is core/bake_plan.py's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import metrics

# Blender's render tests (tests/python/modules/render_report.py): a pixel fails above
# 0.016 and an image fails when more than 1% of its pixels fail.
FAIL_THRESHOLD = 0.016
FAIL_PERCENT = 1.0
DIFF_SCALE = 16.0  # idiff -scale 16, as those tests magnify the difference image


@dataclass
class Buffers:
    """The buffers a comparison reads (a RenderResult has them all)."""

    mask: np.ndarray  # (H, W) bool
    uv: np.ndarray  # (H, W, 2)
    height: np.ndarray | None  # (H, W) texture-space z (None: Cycles' passes have none)
    view_depth: np.ndarray  # (H, W) planar: distance along the camera's axis
    normal: np.ndarray | None = None  # (H, W, 3)
    color: np.ndarray | None = None  # (H, W, 3)
    map_id: np.ndarray | None = None  # (H, W) global base-triangle id


@dataclass(frozen=True)
class SurfaceInfo:
    """Per drawn surface: its texel size, wrap and the world thickness of its shell."""

    width: int
    height: int
    wrap: str
    id_offset: int
    triangles: int
    thickness: float  # world distance between z = 0 and z = 1


def surface_of(map_id: np.ndarray, surfaces: list[SurfaceInfo]) -> np.ndarray:
    out = np.full(map_id.shape, -1, dtype=np.int64)
    for index, s in enumerate(surfaces):
        out[(map_id >= s.id_offset) & (map_id < s.id_offset + s.triangles)] = index
    return out


def uv_error_map(a: Buffers, b: Buffers, surfaces: list[SurfaceInfo], which: np.ndarray) -> np.ndarray:
    """(H, W) uv distance in texels of the surface at each pixel; nan where either side misses."""
    out = np.full(a.mask.shape, np.nan)
    both = a.mask & b.mask
    for index, s in enumerate(surfaces):
        sel = both & (which == index)
        out[sel] = metrics.uv_error_texels(a.uv[sel], b.uv[sel], (s.width, s.height), s.wrap)
    return out


def _thickness_map(which: np.ndarray, surfaces: list[SurfaceInfo]) -> np.ndarray:
    values = np.array([s.thickness for s in surfaces] + [np.nan])
    return values[np.where(which >= 0, which, len(surfaces))]


def compare_buffers(
    method: Buffers,
    truth: Buffers,
    surfaces: list[SurfaceInfo],
    *,
    exclude: np.ndarray | None = None,
    error_map: str = "uv",
) -> tuple[dict, np.ndarray]:
    """Every figure of `method` against `truth`, and one per-pixel error map (nan off-surface).

    The one judge of the bake: the truth is the exact reference, the ground-truth mesh or Cycles' passes
    (core/cycles_compare.py).  Pixels are told to their surface by the truth's map id, else the method's;
    with neither (Cycles' passes against a bare buffer) there must be one surface.  ``exclude`` (H, W) drops
    pixels from the error statistics, not from coverage.  ``error_map``: "uv" (texels) or "depth" (fraction
    of the displacement range).
    """
    ids = truth.map_id if truth.map_id is not None else method.map_id
    if ids is None:
        if len(surfaces) != 1:
            raise ValueError("buffers without map ids can only be compared on one surface")
        which = np.where(method.mask | truth.mask, 0, -1)
    else:
        which = surface_of(
            np.where(truth.mask, ids, method.map_id if method.map_id is not None else ids), surfaces
        )
    both = method.mask & truth.mask
    if exclude is not None:
        both = both & ~np.asarray(exclude, bool)
    uv_err = uv_error_map(method, truth, surfaces, which)
    depth = np.abs(method.view_depth.astype(np.float64) - truth.view_depth)
    rel = depth / _thickness_map(which, surfaces)
    out = {
        "coverage": metrics.coverage(method.mask, truth.mask),
        "uv_error_texels": metrics.summarize(uv_err[both]),
        "wrong_hit_rate": metrics.wrong_hits(uv_err[both]),
        "depth_error_world": metrics.summarize(depth[both]),
        "depth_error_relative": metrics.summarize(rel[both]),
    }
    if method.height is not None and truth.height is not None:  # Cycles has no texture-space height
        out["height_error"] = metrics.summarize(metrics.depth_error(method.height, truth.height)[both])
    if method.normal is not None and truth.normal is not None:
        out["normal_error_deg"] = metrics.summarize(
            metrics.normal_angle_deg(method.normal, truth.normal)[both]
        )
    if method.color is not None and truth.color is not None:
        out["color_rmse"] = metrics.rmse(method.color, truth.color)
        out["color_psnr"] = metrics.psnr(method.color, truth.color)
    if error_map == "depth":
        return out, np.where(both, rel, np.nan)
    return out, uv_err


def cycles_row(figures: dict, every_pixel: dict | None = None, edge_pixels: int = 0) -> dict:
    """The headline figures against Cycles (results.json's ``vs_cycles``), from compare_buffers' dict with
    Cycles' occlusion edges excluded (``edge_pixels`` of them) and, when given, the same comparison on every
    pixel both cover (``every_pixel``): percentages of the pixels Cycles covers and of the displacement
    range."""
    cov, depth = figures["coverage"], figures["depth_error_relative"]
    extra = {}
    if every_pixel is not None:
        extra = {
            "depth_p99_all_pct": 100.0 * every_pixel["depth_error_relative"]["p99"],
            "uv_p99_all_texels": every_pixel["uv_error_texels"]["p99"],
        }
    return {
        "coverage_mismatch_pct": 100.0 * cov["mismatch_rate"],
        "depth_p50_pct": 100.0 * depth["p50"],
        "depth_p95_pct": 100.0 * depth["p95"],
        "depth_p99_pct": 100.0 * depth["p99"],
        "normal_p95_deg": figures.get("normal_error_deg", {}).get("p95", float("nan")),
        "uv_p99_texels": figures["uv_error_texels"]["p99"],
        "covered": cov["ref_hits"],
        "only_method": cov["extra"],
        "only_cycles": cov["holes"],
        "compared": depth["count"],
        "edge_pixels": int(edge_pixels),
        "edge_pct": 100.0 * edge_pixels / cov["ref_hits"] if cov["ref_hits"] else 0.0,
        **extra,
    }


def reference_buffers(
    ref_mask: np.ndarray,
    ref_uv: np.ndarray,
    ref_z: np.ndarray,
    ref_ids: np.ndarray,
    tri_world_from_tex: np.ndarray,
    view_matrix: np.ndarray,
) -> Buffers:
    """The exact reference as Buffers: its world hit from the map it was traced in, then view depth."""
    mask = ref_mask & (ref_ids >= 0)
    depth = np.zeros(mask.shape)
    if mask.any():
        rows = tri_world_from_tex[ref_ids[mask]]  # (N, 3, 4)
        p = np.concatenate([ref_uv[mask], ref_z[mask][:, None]], axis=1)
        world = np.einsum("nij,nj->ni", rows[:, :, :3], p) + rows[:, :, 3]
        vm = np.asarray(view_matrix, dtype=np.float64)
        depth[mask] = -(world @ vm[2, :3] + vm[2, 3])
    return Buffers(
        mask=mask,
        uv=np.nan_to_num(ref_uv),
        height=np.nan_to_num(ref_z),
        view_depth=depth,
        map_id=np.where(mask, ref_ids, -1),
    )


def pareto_front(points: list[dict], x: str = "time_ms", y: str = "error") -> list[int]:
    """Indices of the points no other point beats on both `x` and `y` (lower is better), by increasing x."""
    order = sorted(range(len(points)), key=lambda i: (points[i][x], points[i][y]))
    front, best = [], float("inf")
    for i in order:
        if points[i][y] < best:
            front.append(i)
            best = points[i][y]
    return front
