# SPDX-License-Identifier: GPL-3.0-or-later
"""The offscreen API: render a view of displaced surfaces into numpy arrays.

    result = offscreen.render(surfaces, view, MethodSettings(method_id="INTERVAL"))
    result.color, result.mask, result.uv, result.fetches, ...

The bake, the benchmark and the tests call this; the viewport calls the same
passes (render/passes.py) into its own targets.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, fields

import gpu
import numpy as np

from ..core.records import MethodSettings, Surface, View
from ..gpu_shaders import interface
from . import gpu_resources, passes, shaders

OUTPUT_FORMAT = "RGBA32F"
# The lean passes draw colour only, as into the viewport's colour buffer (half float): a quarter of the
# full outputs' bandwidth per pixel, and what the timings should pay.
LEAN_FORMAT = "RGBA16F"
# displace_frag.glsl writes its pixel marks in stats.z (gpu_shaders/interface.PIXEL_MARKS; the curved march
# writes 0): pixels marked FLAT_ORIGIN carry their ray origin's x, y in normal.w, stats.w.


def pixel_marks(stats_z: np.ndarray, name: str) -> np.ndarray:
    """Where the march's stats.z carries the mark ``name`` (interface.PIXEL_MARKS)."""
    return (np.rint(np.maximum(stats_z, 0.0)).astype(np.int64) & interface.MARK[name]) != 0


@dataclass
class RenderResult:
    """Per-pixel buffers, (H, W, ...) with row 0 at the bottom (OpenGL and Blender image order)."""

    color: np.ndarray  # (H, W, 3) shaded colour
    mask: np.ndarray  # (H, W) bool: the pixel shows a displaced surface
    uv: np.ndarray  # (H, W, 2) texture coordinate of the hit
    height: np.ndarray  # (H, W) texture-space height z of the hit, in [0, 1]
    t: np.ndarray  # (H, W) ray parameter of the hit (texture space, d.z = -1)
    position: np.ndarray  # (H, W, 3) world position of the hit
    view_depth: np.ndarray  # (H, W) distance in front of the camera along its axis
    normal: np.ndarray  # (H, W, 3) world shading normal
    map_id: np.ndarray  # (H, W) int: texture-space map (triangle group) the pixel marched in; -1 for none
    fetches: np.ndarray  # (H, W) height fetches of pass 2
    iterations: np.ndarray  # (H, W) loop iterations of pass 2
    used_interval: np.ndarray  # (H, W) bool: pass 2 searched inside its block's interval
    t_lo: (
        np.ndarray
    )  # (H, W) curved march: chords traced (0 on the flat march, whose buffer holds the ray origin)
    t_hi: np.ndarray  # (H, W) curved march: end of the pixel's search (0 on the flat march)
    ray_origin: np.ndarray  # (H, W, 3) texture-space ray origin at the shell entry
    ray_dir: np.ndarray  # (H, W, 3) texture-space ray direction (d.z = -1 when descending)
    ray_end: np.ndarray  # (H, W) end of the full search (shell floor or UV domain exit)
    # (H, W) bool: a walk ran out of iterations there (a miss, never a hit: interface.PIXEL_MARKS)
    budget_end: np.ndarray | None = None
    intervals: np.ndarray | None = None  # (h, w, 4) pass 1: z_near, z_far, map id, valid
    block_fetches: np.ndarray | None = None  # (h, w) pass 1 fetches per block
    settings: MethodSettings | None = None
    info: dict = field(default_factory=dict)

    def float_buffers(self) -> dict[str, np.ndarray]:
        """Every float buffer this render has, by field name (the masks and ids left out): what a check
        for NaN or infinity walks."""
        out = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, np.ndarray) and np.issubdtype(value.dtype, np.floating):
                out[f.name] = value
        return out

    def fetches_per_pixel(self) -> float:
        """Mean height fetches per displaced pixel, pass 1 amortised over its block's pixels."""
        n = max(int(self.mask.sum()), 1)
        total = float(self.fetches[self.mask].sum())
        if self.block_fetches is not None:
            total += float(self.block_fetches.sum())
        return total / n


def _targets(size: tuple[int, int], count: int, fmt: str = OUTPUT_FORMAT):
    colors = [gpu.types.GPUTexture(size, format=fmt) for _ in range(count)]
    depth = gpu.types.GPUTexture(size, format="DEPTH_COMPONENT32F")
    return colors, depth, gpu.types.GPUFrameBuffer(depth_slot=depth, color_slots=colors)


def read_texture(tex: gpu.types.GPUTexture) -> np.ndarray:
    """A texture's texels as (H, W, channels) float32 (or (H, W) for one channel).

    Blender 4.5's gpu.types.Buffer exports its buffer with reversed strides, so
    np.asarray of a multi-dimensional Buffer scrambles the channels there; a
    flat Buffer reads the same on 4.5 and 5.x.
    """
    buf = tex.read()
    shape = tuple(buf.dimensions)
    buf.dimensions = int(np.prod(shape))
    return np.array(buf, dtype=np.float32).reshape(shape)


_read = read_texture


def _run_interval_pass(surfaces: list[Surface], view: View, settings: MethodSettings):
    size = passes.coarse_size(view, settings.block)
    colors, depth, fb = _targets(size, len(shaders.INTERVAL_OUTPUTS))
    with fb.bind():
        fb.clear(color=(0.0, 0.0, -1.0, 0.0), depth=1.0)
        with passes.GPUState():
            passes.draw_interval_pass(surfaces, view, settings)
    return colors


def draw(surfaces: list[Surface], view: View, settings: MethodSettings, *, full_outputs: bool):
    """Run the passes into fresh targets; returns (march colour textures, depth, interval textures)."""
    intervals = _run_interval_pass(surfaces, view, settings) if settings.uses_interval else None
    names = shaders.MARCH_OUTPUTS_FULL if full_outputs else shaders.MARCH_OUTPUTS_LEAN
    fmt = OUTPUT_FORMAT if full_outputs else LEAN_FORMAT
    colors, depth, fb = _targets((view.width, view.height), len(names), fmt)
    with fb.bind():
        fb.clear(color=(0.0, 0.0, 0.0, 0.0), depth=1.0)
        with passes.GPUState():
            passes.draw_march_pass(
                surfaces,
                view,
                settings,
                full_outputs=full_outputs,
                intervals=intervals[0] if intervals else None,
            )
    return colors, depth, intervals


def render(surfaces: list[Surface], view: View, settings: MethodSettings) -> RenderResult:
    """Render every buffer of one view with one method (see RenderResult)."""
    colors, depth, intervals = draw(surfaces, view, settings, full_outputs=True)
    out = dict(zip(shaders.MARCH_OUTPUTS_FULL, (_read(c) for c in colors)))
    color, surface, position = out["color"], out["surface"], out["position"]
    normal, stats, ray_d = out["normal"], out["stats"], out["ray_dir"]
    mask = color[..., 3] > 0.0
    map_id = np.where(mask, np.rint(position[..., 3]), -1).astype(np.int64)
    t = surface[..., 3]
    # The flat march stores its ray origin's x, y exactly (displace_frag.glsl: stats.z >= 2); the curved
    # march stores chords and the search's end there, and its origin is rebuilt from the hit.
    flat = pixel_marks(stats[..., 2], "FLAT_ORIGIN")
    rebuilt = surface[..., :3].astype(np.float64) - t[..., None].astype(np.float64) * ray_d[..., :3]
    stored = np.stack([normal[..., 3], stats[..., 3], rebuilt[..., 2]], axis=-1)
    ray_origin = np.where(flat[..., None], stored, rebuilt)
    result = RenderResult(
        color=color[..., :3],
        mask=mask,
        uv=surface[..., :2],
        height=surface[..., 2],
        t=t,
        position=position[..., :3],
        view_depth=color[..., 3],
        normal=normal[..., :3],
        map_id=map_id,
        fetches=stats[..., 0],
        iterations=stats[..., 1],
        used_interval=flat & pixel_marks(stats[..., 2], "USED_INTERVAL"),
        t_lo=np.where(flat, 0.0, normal[..., 3]),
        t_hi=np.where(flat, 0.0, stats[..., 3]),
        ray_origin=ray_origin,
        ray_dir=ray_d[..., :3],
        ray_end=ray_d[..., 3],
        budget_end=flat & pixel_marks(stats[..., 2], "BUDGET_END"),
        settings=settings,
    )
    if intervals is not None:
        block = _read(intervals[0])
        result.intervals = block
        result.block_fetches = np.where(block[..., 3] > 0.5, _read(intervals[1])[..., 0], 0.0)
    result.info = {
        "backend": gpu.platform.backend_type_get(),
        "renderer": gpu.platform.renderer_get(),
        "gpu_resources": gpu_resources.stats(),
    }
    return result


def render_shell_ids(
    surfaces: list[Surface], view: View, settings: MethodSettings | None = None
) -> np.ndarray:
    """(H, W) int map id of the shell face each pixel's ray enters first; -1 where none."""
    colors, depth, fb = _targets((view.width, view.height), 1)
    with fb.bind():
        fb.clear(color=(-1.0, 0.0, 0.0, 0.0), depth=1.0)
        with passes.GPUState():
            passes.draw_ids_pass(surfaces, view, settings or MethodSettings())
    ids = _read(colors[0])
    return np.where(ids[..., 1] > 0.5, np.rint(ids[..., 0]), -1).astype(np.int64)


def _sync_read(tex: gpu.types.GPUTexture) -> None:
    """Read one texel back: it waits for the queued draws like a whole read-back, without copying a frame."""
    fb = gpu.types.GPUFrameBuffer(color_slots=[tex])
    with fb.bind():
        fb.read_color(0, 0, 1, 1, 4, 0, "FLOAT")


def curved_fragment_counts(surfaces: list[Surface], view: View, settings: MethodSettings) -> np.ndarray:
    """(H, W, 4) per pixel, summed over the curved polytopes' fragments drawn there: fragments run,
    fragments that traced their face, fragments with a hit, chords walked (passes.draw_curved_fragment_counts)."""
    colors, _depth, fb = _targets((view.width, view.height), 1, OUTPUT_FORMAT)
    with fb.bind():
        fb.clear(color=(0.0, 0.0, 0.0, 0.0), depth=1.0)
        with passes.GPUState():
            passes.draw_curved_fragment_counts(surfaces, view, settings)
    return _read(colors[0])


def time_frames(
    surfaces: list[Surface], view: View, settings: MethodSettings, *, repeats: int = 5, warmup: int = 1
) -> list[float]:
    """Seconds per frame of the lean passes (colour + depth, as the viewport draws), one per repeat.

    Each frame is synchronised by reading one pixel back, so queued GPU work is
    inside the measurement.
    """
    times = []
    for i in range(warmup + repeats):
        start = time.perf_counter()
        colors, _depth, _intervals = draw(surfaces, view, settings, full_outputs=False)
        _sync_read(colors[0])
        elapsed = time.perf_counter() - start
        if i >= warmup:
            times.append(elapsed)
    return times
