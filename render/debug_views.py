# SPDX-License-Identifier: GPL-3.0-or-later
"""The viewport's debug views: a buffer of the full outputs as colour, at the hit's depth.

SHADED stays the fast path (render/viewport.py draws the lean passes).  For
the other views the passes run with full outputs into targets of the
region's size (offscreen.draw), and one full-screen triangle
(gpu_shaders/debug_view_*.glsl) turns the chosen buffer into colour through a
fixed ramp, writing gl_FragDepth from the hit's world position and nothing
where there is no hit, so other objects hide it and are hidden by it.  That
shader is one more permutation of render/shaders.py's cache (PASS_DEBUG_VIEW),
compiled on first use and freed with the others.

ERROR runs the exact reference (render.accuracy, numpy: slow), so its
per-pixel error image is kept and recomputed only when the view, the
surfaces or the settings change.

The colour logic is mirrored here in numpy (``ramp``), so tests compute the
colour a pixel must have.
"""

from __future__ import annotations

from dataclasses import dataclass

import gpu
import numpy as np
from gpu_extras.batch import batch_for_shader

from ..core import evaluate, method_choice
from ..core.records import MethodSettings, Surface, View
from ..gpu_shaders.interface import DEBUG_MODES
from . import accuracy, offscreen, passes, shaders

# Fixed legend scales (the top of the ramp), so colours compare across frames and objects.
STEPS_SCALE = 128.0  # height fetches per pixel
INTERVAL_SCALE = 1.0  # interval width in shell heights (the whole shell)
ERROR_SCALE = 1.0  # uv error in texels
# The ramp's stops, as in debug_view_frag.glsl.
RAMP = np.array([(0.0, 0.0, 1.0), (0.0, 1.0, 1.0), (0.0, 1.0, 0.0), (1.0, 1.0, 0.0), (1.0, 0.0, 0.0)])
FLAGGED = np.array((1.0, 0.0, 1.0))
GAVE_UP = np.array((1.0, 1.0, 1.0))  # the error view's pixels where a walk ran out of iterations (a miss)


def ramp(x: np.ndarray) -> np.ndarray:
    """(..., 3) colour of values in [0, 1] (clamped), as the shader's ramp()."""
    s = np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0) * 4.0
    i = np.minimum(s.astype(np.int64), 3)
    f = (s - i)[..., None]
    return RAMP[i] * (1.0 - f) + RAMP[i + 1] * f


def depth_range(corners: np.ndarray, view: View) -> tuple[float, float]:
    """View-depth range of the drawn surfaces from their (N, 8, 4) bounding-box corners: no read-back."""
    depth = -(corners.reshape(-1, 4) @ np.asarray(view.view_matrix, dtype=np.float64).T)[:, 2]
    lo, hi = float(max(depth.min(), 0.0)), float(max(depth.max(), 1e-6))
    return lo, max(hi, lo + 1e-6)


def error_image(ev: accuracy.Evaluation, surfaces: list[Surface]) -> np.ndarray:
    """(H, W) float32: uv error in texels where both hit, -1 where only the method hits, 0 elsewhere."""
    result, ref = ev.result, ev.reference
    out = np.zeros(result.mask.shape, dtype=np.float32)
    both = result.mask & ref.mask
    for index, s in enumerate(surfaces):
        sel = both & (ref.surface_index == index)
        out[sel] = evaluate.uv_error_texels(result.uv[sel], ref.uv[sel], s.field)
    out[result.mask & ~ref.mask] = -1.0
    return out


@dataclass
class ErrorCache:
    key: tuple
    texture: object
    metrics: dict


class DebugState:
    """What the debug views keep between frames: the shader, its triangle, placeholder textures, errors."""

    def __init__(self) -> None:
        self.shader = None
        self.batch = None
        self.blank = None  # 1 x 1 texture bound to the samplers a mode does not read
        self.errors: dict[object, ErrorCache] = {}  # per region key
        self.error_evaluations = 0  # exact-reference runs, for tests


_state = DebugState()


def free_all() -> None:
    _state.__init__()


def stats() -> dict:
    return {"error_evaluations": _state.error_evaluations, "error_caches": len(_state.errors)}


def _shader():
    # Compiled (once, failures remembered) through the same cache as the passes: render/shaders.py.
    shader = shaders.get(shaders.ShaderSpec(shaders.PASS_DEBUG_VIEW))
    if _state.shader is not shader:
        _state.shader = shader
        _state.batch = batch_for_shader(
            _state.shader, "TRIS", {"pos": ((-1.0, -1.0), (3.0, -1.0), (-1.0, 3.0))}
        )
        _state.blank = gpu.types.GPUTexture(
            (1, 1), format="RGBA32F", data=gpu.types.Buffer("FLOAT", 4, [0.0, 0.0, 0.0, 0.0])
        )
    return _state.shader


def _error_texture(surfaces: list[Surface], view: View, settings: MethodSettings, region_key) -> ErrorCache:
    key = (
        np.asarray(view.view_matrix).tobytes(),
        np.asarray(view.projection).tobytes(),
        view.width,
        view.height,
        view.clip_planes,
        tuple((s.shell_key, s.height_key) for s in surfaces),
        settings,
    )
    cached = _state.errors.get(region_key)
    if cached is not None and cached.key == key:
        return cached
    ev = accuracy.evaluate_view(surfaces, view, settings)
    _state.error_evaluations += 1
    image = error_image(ev, surfaces)
    data = gpu.types.Buffer("FLOAT", image.size, image.reshape(-1).tolist())
    texture = gpu.types.GPUTexture((view.width, view.height), format="R32F", data=data)
    metrics = ev.metrics
    cached = ErrorCache(key, texture, metrics)
    _state.errors[region_key] = cached
    return cached


def legend(
    mode: str,
    settings: MethodSettings,
    *,
    depth: tuple[float, float] = (0.0, 1.0),
    metrics: dict | None = None,
) -> str:
    """One line saying what the colours of a debug view mean (blue -> cyan -> green -> yellow -> red)."""
    if mode == "STEPS":
        return f"Steps: height fetches per pixel, blue 0 -> red {STEPS_SCALE:.0f}"
    if mode == "INTERVALS":
        if not settings.uses_interval:
            return "Interval grid: not used by this method (grey)"
        return (
            f"Interval grid: {settings.block}x{settings.block} blocks, interval width blue 0 -> red "
            f"{INTERVAL_SCALE:g} shell height; magenta: not bounded (full search)"
        )
    if mode == "DEPTH":
        return f"Depth: view distance blue {depth[0]:.3g} -> red {depth[1]:.3g}"
    uv = (metrics or {}).get("uv_error_texels", {})
    holes = (metrics or {}).get("holes", 0)
    gave_up = (metrics or {}).get("budget_ends", 0)
    line = (
        f"Error vs exact: uv error blue 0 -> red {ERROR_SCALE:g} texel; magenta: no exact hit; "
        f"white: search ran out of steps (a miss); "
        f"p99 {uv.get('p99', 0.0):.3f}, max {uv.get('max', 0.0):.3f} texels, {holes} holes, "
        f"{gave_up} out of steps"
    )
    if settings.automatic and metrics:  # the pick's promise, judged on this view's every pixel
        line += f"; Automatic's target {method_choice.promise_summary(metrics, settings.error_target)}"
    return line


def draw(
    surfaces: list[Surface],
    view: View,
    settings: MethodSettings,
    mode: str,
    *,
    region_key="offscreen",
    corners: np.ndarray | None = None,
) -> str:
    """Draw one debug view of ``surfaces`` into the bound framebuffer (with its depth); returns its legend."""
    code = DEBUG_MODES[mode]
    shader = _shader()
    colors, _depth, intervals = offscreen.draw(surfaces, view, settings, full_outputs=True)
    out = dict(zip(shaders.MARCH_OUTPUTS_FULL, colors))
    metrics = None
    error = _state.blank
    if mode == "ERROR":
        cache = _error_texture(surfaces, view, settings, region_key)
        error, metrics = cache.texture, cache.metrics
    depth = depth_range(corners, view) if corners is not None else (0.0, 1.0)
    scale = {"STEPS": STEPS_SCALE, "INTERVALS": INTERVAL_SCALE, "ERROR": ERROR_SCALE}.get(mode, 1.0)
    block = int(max(settings.block, 1)) if intervals is not None else 0
    with passes.GPUState(culling="NONE"):
        shader.bind()
        shader.uniform_sampler("u_color", out["color"])
        shader.uniform_sampler("u_position", out["position"])
        shader.uniform_sampler("u_stats", out["stats"])
        shader.uniform_sampler("u_intervals", intervals[0] if intervals else _state.blank)
        shader.uniform_sampler("u_block_stats", intervals[1] if intervals else _state.blank)
        shader.uniform_sampler("u_error", error)
        shader.uniform_float(
            "u_view_proj", np.asarray(view.view_projection, dtype=np.float32).T.reshape(-1).tolist()
        )
        shader.uniform_float("u_depth_range", depth)
        shader.uniform_float("u_scale", scale)
        shader.uniform_int("u_mode", code)
        shader.uniform_int("u_block", block)
        _state.batch.draw(shader)
    return legend(mode, settings, depth=depth, metrics=metrics)


__all__ = ["DEBUG_MODES", "ramp", "depth_range", "error_image", "legend", "draw", "free_all", "stats"]
