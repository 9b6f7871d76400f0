# SPDX-License-Identifier: GPL-3.0-or-later
"""The height field every method, the reference and the ground truth share.

Conventions (the GLSL in ``gpu_shaders/lib_height.glsl`` follows them exactly):

* ``normalized[row, col]`` is float32 in [0, 1]; row 0 is the bottom of the
  image (v near 0), as Blender stores pixels.
* Texel (col i, row j) has its centre at ((i + 0.5) / W, (j + 0.5) / H).
  Filtering is bilinear between texel centres; ``wrap`` picks what lies past
  the border: ``REPEAT`` wraps, ``EXTEND`` and ``CLIP`` clamp to the edge
  texel (``CLIP`` additionally ends the surface at the UV domain, which the
  renderer handles as a silhouette, not as a filter change).
* Texture space is (u, v, z): u, v in UV units, z in [0, 1] across the shell,
  z = 0 the lowest displacement the image can produce and z = 1 the highest.
  The displaced surface is z = h(u, v).
* Displacement in object space is ``(raw - midlevel) * scale`` along the
  normal, as Blender's Displace modifier and Displacement node do.  With a
  negative scale (or ``invert``) the lowest displacement comes from the
  brightest texel, so ``normalized`` is flipped and z keeps meaning "up".
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

WRAP_MODES = ("REPEAT", "EXTEND", "CLIP")


@dataclass(frozen=True)
class HeightField:
    normalized: np.ndarray  # (H, W) float32 in [0, 1]
    wrap: str
    raw_min: float  # raw image value at the low end of the image's range
    raw_max: float
    flipped: bool  # True when z = 1 comes from raw_min (negative scale or invert)
    warnings: tuple[str, ...] = field(default=())

    @property
    def width(self) -> int:
        return int(self.normalized.shape[1])

    @property
    def height(self) -> int:
        return int(self.normalized.shape[0])

    @property
    def flat(self) -> bool:
        """True when the image has a single value: the shell has no thickness."""
        return not self.raw_max > self.raw_min

    def displacement_range(self, midlevel: float, scale: float) -> tuple[float, float]:
        """Object-space displacement at z = 0 and at z = 1 (low <= high)."""
        a = (self.raw_min - midlevel) * scale
        b = (self.raw_max - midlevel) * scale
        return (min(a, b), max(a, b))

    def z_of_displacement(self, displacement: float, midlevel: float, scale: float) -> float:
        """Texture-space z of an object-space displacement (used for the base surface)."""
        lo, hi = self.displacement_range(midlevel, scale)
        if hi <= lo:
            return 1.0
        return float((displacement - lo) / (hi - lo))


def from_raw(raw: np.ndarray, wrap: str = "REPEAT", scale: float = 1.0, invert: bool = False) -> HeightField:
    """Build a HeightField from raw image values (H, W) or (H, W, C).

    Multi-channel images are reduced the way Blender converts a colour socket
    plugged into a float input (the Displacement node's Height): Rec. 709
    luminance of R, G, B.  Grey images give the same value either way.
    Non-finite texels are replaced (NaN by the mean of the finite texels,
    +Inf/-Inf by the finite max/min) and counted in ``warnings``.
    """
    if wrap not in WRAP_MODES:
        raise ValueError(f"unknown wrap mode {wrap!r}; expected one of {WRAP_MODES}")
    values = np.asarray(raw, dtype=np.float64)
    if values.ndim == 3:
        if values.shape[2] >= 3:
            values = values[..., :3] @ np.array([0.2126, 0.7152, 0.0722])
        else:
            values = values[..., 0]
    if values.ndim != 2 or values.size == 0:
        raise ValueError(f"height image must be 2D and non-empty, got shape {np.shape(raw)}")
    warnings: list[str] = []
    finite = np.isfinite(values)
    if not finite.all():
        bad = int((~finite).sum())
        if not finite.any():
            values = np.zeros_like(values)
            warnings.append(f"all {bad} texels are NaN or Inf; treated as a flat image")
        else:
            fmin, fmax = values[finite].min(), values[finite].max()
            values = np.where(np.isposinf(values), fmax, values)
            values = np.where(np.isneginf(values), fmin, values)
            values = np.where(np.isnan(values), values[finite].mean(), values)
            warnings.append(f"{bad} texels were NaN or Inf and were replaced by finite values")
    raw_min = float(values.min())
    raw_max = float(values.max())
    flipped = (scale < 0) != bool(invert)
    if raw_max > raw_min:
        normalized = (values - raw_min) / (raw_max - raw_min)
        if flipped:
            normalized = 1.0 - normalized
    else:
        normalized = np.ones_like(values)
    return HeightField(
        normalized=np.ascontiguousarray(normalized, dtype=np.float32),
        wrap=wrap,
        raw_min=raw_min,
        raw_max=raw_max,
        flipped=flipped,
        warnings=tuple(warnings),
    )


def texel_quad(h: np.ndarray, x: np.ndarray, y: np.ndarray, repeat: bool) -> tuple[np.ndarray, ...]:
    """The four texels around texel-space points (x, y) = (u W - 0.5, v H - 0.5) and the points' fractions
    between them: (h00, h10, h01, h11, fx, fy), wrapped (``repeat``) or clamped like the GPU's fetches."""
    rows, cols = h.shape
    i0, j0 = np.floor(x), np.floor(y)
    fx, fy = x - i0, y - j0
    i0, j0 = i0.astype(np.int64), j0.astype(np.int64)
    i1, j1 = i0 + 1, j0 + 1
    if repeat:
        i0, i1, j0, j1 = i0 % cols, i1 % cols, j0 % rows, j1 % rows
    else:
        i0, i1 = np.clip(i0, 0, cols - 1), np.clip(i1, 0, cols - 1)
        j0, j1 = np.clip(j0, 0, rows - 1), np.clip(j1, 0, rows - 1)
    return h[j0, i0], h[j0, i1], h[j1, i0], h[j1, i1], fx, fy


def bilinear_texels(h: np.ndarray, x: np.ndarray, y: np.ndarray, repeat: bool) -> np.ndarray:
    """The bilinear height at texel-space points, mixed as lib_height.glsl mixes it (along u, then v):
    the one bilinear sampler of the CPU side (the reference, the curved reference, the Automatic's
    replays)."""
    h00, h10, h01, h11, fx, fy = texel_quad(h, x, y, repeat)
    return (h00 * (1 - fx) + h10 * fx) * (1 - fy) + (h01 * (1 - fx) + h11 * fx) * fy


def sample_bilinear(field_: HeightField, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Bilinear height at (u, v), float64, with the field's wrap mode."""
    h = field_.normalized.astype(np.float64)
    rows, cols = h.shape
    x = np.asarray(u, dtype=np.float64) * cols - 0.5
    y = np.asarray(v, dtype=np.float64) * rows - 0.5
    return bilinear_texels(h, x, y, field_.wrap == "REPEAT")


def height_and_gradient(field_: HeightField, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bilinear h and (dh/du, dh/dv) at uv, float64, with the field's wrap (one side at cell boundaries)."""
    h = field_.normalized.astype(np.float64)
    rows, cols = h.shape
    h00, h10, h01, h11, fx, fy = texel_quad(h, u * cols - 0.5, v * rows - 0.5, field_.wrap == "REPEAT")
    value = (h00 * (1 - fx) + h10 * fx) * (1 - fy) + (h01 * (1 - fx) + h11 * fx) * fy
    dx = (h10 - h00) * (1 - fy) + (h11 - h01) * fy
    dy = (h01 - h00) * (1 - fx) + (h11 - h10) * fx
    return value, np.column_stack([dx * cols, dy * rows])
