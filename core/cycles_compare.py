# SPDX-License-Identifier: GPL-3.0-or-later
"""Per-pixel buffers against Cycles' own passes (no Blender): the figures of the curved-surface proof.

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

from . import metrics


@dataclass(frozen=True)
class PixelBuffers:
    mask: np.ndarray  # (H, W) bool
    depth: np.ndarray  # (H, W) planar view depth, world units
    normal: np.ndarray  # (H, W, 3) world space (need not be unit)
    uv: np.ndarray  # (H, W, 2)


def _percentiles(values: np.ndarray, qs=(50, 95, 99)) -> dict:
    v = np.asarray(values, dtype=np.float64).ravel()
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {f"p{q}": float("nan") for q in qs} | {"max": float("nan"), "count": 0}
    out = {f"p{q}": float(np.percentile(v, q)) for q in qs}
    out["max"] = float(v.max())
    out["count"] = int(v.size)
    return out


def compare(
    ours: PixelBuffers,
    cycles: PixelBuffers,
    *,
    displacement_range: float,
    image_size: tuple[int, int],
    wrap: str = "REPEAT",
    exclude: np.ndarray | None = None,
) -> dict:
    """Figures of ``ours`` against ``cycles``.  ``exclude`` (H, W) bool drops pixels from the error statistics
    (not from coverage); callers state why."""
    m, c = np.asarray(ours.mask, bool), np.asarray(cycles.mask, bool)
    if m.shape != c.shape:
        raise ValueError(f"buffers differ in size: {m.shape} vs {c.shape}")
    covered = int(np.count_nonzero(c))
    only_ours = int(np.count_nonzero(m & ~c))
    only_cycles = int(np.count_nonzero(c & ~m))
    both = m & c
    if exclude is not None:
        both = both & ~np.asarray(exclude, bool)
    rng = float(displacement_range)
    depth_rel = np.abs(np.asarray(ours.depth, np.float64) - np.asarray(cycles.depth, np.float64))[both] / rng
    angle = metrics.normal_angle_deg(np.asarray(ours.normal)[both], np.asarray(cycles.normal)[both])
    uv_err = metrics.uv_error_texels(np.asarray(ours.uv)[both], np.asarray(cycles.uv)[both], image_size, wrap)
    return {
        "covered": covered,
        "only_ours": only_ours,
        "only_cycles": only_cycles,
        "coverage_mismatch": (only_ours + only_cycles) / covered if covered else float("nan"),
        "compared": int(np.count_nonzero(both)),
        "depth": _percentiles(depth_rel),
        "normal_deg": _percentiles(angle, (50, 95)),
        "uv_texels": _percentiles(uv_err, (50, 99)),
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


def format_row(name: str, figures: dict) -> str:
    d, n, u = figures["depth"], figures["normal_deg"], figures["uv_texels"]
    return (
        f"{name:<22} covered {figures['covered']:6d}  mismatch {100 * figures['coverage_mismatch']:6.3f}% "
        f"(ours {figures['only_ours']}, cycles {figures['only_cycles']})  depth/range p50 {100 * d['p50']:.3f}% "
        f"p95 {100 * d['p95']:.3f}% p99 {100 * d['p99']:.3f}% max {100 * d['max']:.1f}%  "
        f"normal p95 {n['p95']:.2f} deg  uv p99 {u['p99']:.3f} texels"
    )
