# SPDX-License-Identifier: GPL-3.0-or-later
"""Per-pixel comparisons of a method's buffers against the reference's.

All functions take flat or image-shaped arrays; masks say where each side
found a hit.  Errors are only meaningful where both sides hit, so callers
pass ``common = mask_method & mask_ref`` (see ``coverage``).
"""

from __future__ import annotations

import numpy as np


def uv_error_texels(uv_a: np.ndarray, uv_b: np.ndarray, size: tuple[int, int], wrap: str) -> np.ndarray:
    """Distance between two uv buffers (..., 2) in texels of a (W, H) image.

    Under ``REPEAT`` positions one period apart are the same texel, so the
    difference is taken modulo the tile (the shortest way round).
    """
    w, h = size
    d = np.asarray(uv_a, dtype=np.float64) - np.asarray(uv_b, dtype=np.float64)
    d = d * np.array([w, h], dtype=np.float64)
    if wrap == "REPEAT":
        period = np.array([w, h], dtype=np.float64)
        d = d - np.round(d / period) * period
    return np.hypot(d[..., 0], d[..., 1])


def summarize(errors: np.ndarray) -> dict:
    """mean, p50, p95, p99, max and count of the finite errors (nan when empty)."""
    e = np.asarray(errors, dtype=np.float64).ravel()
    e = e[np.isfinite(e)]
    if e.size == 0:
        nan = float("nan")
        return {"mean": nan, "p50": nan, "p95": nan, "p99": nan, "max": nan, "count": 0}
    p50, p95, p99 = (float(v) for v in np.percentile(e, (50, 95, 99)))
    return {
        "mean": float(e.mean()),
        "p50": p50,
        "p95": p95,
        "p99": p99,
        "max": float(e.max()),
        "count": int(e.size),
    }


def coverage(mask_method: np.ndarray, mask_ref: np.ndarray) -> dict:
    """Holes (reference hits the method misses) and extras (method hits the reference misses)."""
    m = np.asarray(mask_method, dtype=bool)
    r = np.asarray(mask_ref, dtype=bool)
    holes = int(np.count_nonzero(r & ~m))
    extra = int(np.count_nonzero(m & ~r))
    ref_hits = int(np.count_nonzero(r))
    return {
        "holes": holes,
        "extra": extra,
        "common": int(np.count_nonzero(m & r)),
        "ref_hits": ref_hits,
        # Both per pixel the reference covers (core/evaluate.compare's meaning, which the accuracy rule
        # core/method_choice.within holds to its rates); with no reference hit, one extra pixel is 1.
        "hole_rate": holes / max(ref_hits, 1),
        "extra_rate": extra / max(ref_hits, 1),
        # Pixels covered by one side only, over the pixels the reference covers (the Cycles judge's figure).
        "mismatch_rate": (holes + extra) / ref_hits if ref_hits else 0.0,
    }


def wrong_hits(uv_err: np.ndarray, threshold_texels: float = 1.0) -> float:
    """Share of common hits whose uv is more than ``threshold_texels`` off (nan ignored)."""
    e = np.asarray(uv_err, dtype=np.float64).ravel()
    e = e[np.isfinite(e)]
    return float(np.count_nonzero(e > threshold_texels) / e.size) if e.size else 0.0


def depth_error(z_a: np.ndarray, z_b: np.ndarray) -> np.ndarray:
    """Absolute difference of texture-space depths (z in [0, 1] across the shell)."""
    return np.abs(np.asarray(z_a, dtype=np.float64) - np.asarray(z_b, dtype=np.float64))


def normal_angle_deg(n_a: np.ndarray, n_b: np.ndarray) -> np.ndarray:
    """Angle in degrees between normal buffers (..., 3); they need not be unit length."""
    a = np.asarray(n_a, dtype=np.float64)
    b = np.asarray(n_b, dtype=np.float64)
    # atan2 of |a x b| and a . b stays accurate for tiny and near-180 angles, unlike acos.
    cross = np.linalg.norm(np.cross(a, b), axis=-1)
    dot = np.sum(a * b, axis=-1)
    return np.degrees(np.arctan2(cross, dot))


def rmse(a: np.ndarray, b: np.ndarray, mask: np.ndarray | None = None) -> float:
    d = np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)
    if mask is not None:
        d = d[np.asarray(mask, dtype=bool)]
    return float(np.sqrt(np.mean(d * d))) if d.size else float("nan")


def psnr(a: np.ndarray, b: np.ndarray, peak: float = 1.0, mask: np.ndarray | None = None) -> float:
    """Peak signal-to-noise ratio in dB (inf for identical images)."""
    e = rmse(a, b, mask)
    if e == 0:
        return float("inf")
    return float(20.0 * np.log10(peak / e))
