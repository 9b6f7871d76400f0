# SPDX-License-Identifier: GPL-3.0-or-later
"""Per-pixel buffers against Cycles' own passes (no Blender): the figures of the curved-surface proof.

The figures are comparison.compare_buffers' (the bake's one judge, whose truths are the exact reference,
the ground-truth mesh and Cycles), in the shape the curved-surface tests print.

Both sides give, per pixel of the same camera: a coverage mask, the planar
view depth (distance along the camera's axis: Cycles' Z pass is this), a
world-space normal and the UV.  Rows are in the same order (the caller flips
an EXR read top-down into the GPU's bottom-up rows).

* **coverage mismatch**: pixels covered by one side only, as a fraction of
  the pixels Cycles covers;
* **depth error**: |depth - Cycles Z| on pixels both cover, divided by the
  displacement range in world units (Scale x height range, times the
  object's scale along the displacement): p50, p95, p99, max;
* **normal angle**: degrees between the two normals, p95;
* **uv error**: texels of the height image, the shortest way round under
  REPEAT, p99.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .comparison import Buffers, SurfaceInfo, compare_buffers


@dataclass(frozen=True)
class PixelBuffers:
    mask: np.ndarray  # (H, W) bool
    depth: np.ndarray  # (H, W) planar view depth, world units
    normal: np.ndarray  # (H, W, 3) world space (need not be unit)
    uv: np.ndarray  # (H, W, 2)


def as_buffers(b: PixelBuffers) -> Buffers:
    """The same pixels as the bake's judge reads them (comparison.Buffers: no texture height, no map id)."""
    return Buffers(mask=np.asarray(b.mask, bool), uv=b.uv, height=None, view_depth=b.depth, normal=b.normal)


def compare(
    ours: PixelBuffers,
    cycles: PixelBuffers,
    *,
    displacement_range: float,
    image_size: tuple[int, int],
    wrap: str = "REPEAT",
    exclude: np.ndarray | None = None,
) -> dict:
    """Figures of ``ours`` against ``cycles``, by the bake's one judge (comparison.compare_buffers) on a single
    surface.  ``exclude`` (H, W) bool drops pixels from the error statistics (not from coverage); callers
    state why."""
    m, c = np.asarray(ours.mask, bool), np.asarray(cycles.mask, bool)
    if m.shape != c.shape:
        raise ValueError(f"buffers differ in size: {m.shape} vs {c.shape}")
    surface = SurfaceInfo(
        int(image_size[0]), int(image_size[1]), wrap, 0, 0, float(displacement_range)
    )  # thickness: the world displacement range, so relative depth is a fraction of it
    fig, _ = compare_buffers(as_buffers(ours), as_buffers(cycles), [surface], exclude=exclude)
    cov = fig["coverage"]
    return {
        "covered": cov["ref_hits"],
        "only_ours": cov["extra"],
        "only_cycles": cov["holes"],
        "coverage_mismatch": cov["mismatch_rate"] if cov["ref_hits"] else float("nan"),
        "compared": fig["depth_error_relative"]["count"],
        "depth": fig["depth_error_relative"],
        "normal_deg": fig["normal_error_deg"],
        "uv_texels": fig["uv_error_texels"],
    }


def depth_edges(depth: np.ndarray, mask: np.ndarray, jump: float) -> np.ndarray:
    """(H, W) bool: pixels of ``mask`` next to (8-neighbourhood) a pixel outside it or whose depth differs by
    more than ``jump``: silhouettes and occlusion edges, where one pixel's ray grazes the surface."""
    m = np.asarray(mask, bool)
    z = np.where(m, np.asarray(depth, np.float64), np.inf)
    h, w = m.shape
    zp = np.pad(z, 1, constant_values=np.inf)
    mp = np.pad(m, 1, constant_values=False)
    edge = np.zeros_like(m)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            if dy == 0 and dx == 0:
                continue
            zn = zp[1 + dy : 1 + dy + h, 1 + dx : 1 + dx + w]
            mn = mp[1 + dy : 1 + dy + h, 1 + dx : 1 + dx + w]
            with np.errstate(invalid="ignore"):
                edge |= ~mn | (np.abs(zn - z) > jump)
    return edge & m


def occlusion_edges(depth: np.ndarray, mask: np.ndarray, jump: float | np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels of ``mask`` at a silhouette (a neighbour outside it) or an occlusion edge, where the
    depth breaks off by more than ``jump`` from the straight line through the two opposite neighbours (in any
    of the four directions).  Unlike a plain neighbour difference, a smooth surface seen at a grazing angle,
    whose depth climbs steeply but evenly from pixel to pixel, is not an edge.

    At such a pixel the centre ray passes within a fraction of a pixel of the edge: which side it hits
    flips under any sub-pixel change of the surface, so the judge leaves these pixels out of its error
    statistics (and says how many)."""
    m = np.asarray(mask, bool)
    z = np.where(m, np.asarray(depth, np.float64), np.nan)
    h, w = m.shape
    zp = np.pad(z, 1, constant_values=np.nan)
    centre = zp[1 : 1 + h, 1 : 1 + w]
    edge = np.zeros_like(m)
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        a = zp[1 + dy : 1 + dy + h, 1 + dx : 1 + dx + w]
        b = zp[1 - dy : 1 - dy + h, 1 - dx : 1 - dx + w]
        with np.errstate(invalid="ignore"):
            edge |= np.isnan(a) | np.isnan(b) | (np.abs(a + b - 2.0 * centre) > 2.0 * jump)
    return edge & m


def format_row(name: str, figures: dict) -> str:
    d, n, u = figures["depth"], figures["normal_deg"], figures["uv_texels"]
    return (
        f"{name:<22} covered {figures['covered']:6d}  mismatch {100 * figures['coverage_mismatch']:6.3f}% "
        f"(ours {figures['only_ours']}, cycles {figures['only_cycles']})  depth/range p50 {100 * d['p50']:.3f}% "
        f"p95 {100 * d['p95']:.3f}% p99 {100 * d['p99']:.3f}% max {100 * d['max']:.1f}%  "
        f"normal p95 {n['p95']:.2f} deg  uv p99 {u['p99']:.3f} texels"
    )
