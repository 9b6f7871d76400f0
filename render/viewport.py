# SPDX-License-Identifier: GPL-3.0-or-later
"""The viewport preview: a POST_VIEW draw handler over the same passes as the offscreen API.

``draw_view`` is the whole frame, callable without a 3D view (tests, the
benchmark): view and projection matrices, region size and the evaluated
depsgraph in, pixels into the bound framebuffer (or ``target``) out.  The
handler only reads those from the region it is called for.

What each surface is built from, and when it is rebuilt, is render/scene_cache.py;
this module culls, groups and draws.  Kept between frames here: the interval
grid's low-resolution target per region and size (GPU batches, height textures
and shaders live in ``gpu_resources`` / ``shaders``, keyed by content).

Debug views (the material's debug_view): SHADED draws the lean passes; the
others go through render/debug_views.py (full outputs into region-sized
targets, one buffer as colour at the hit's depth); their legend
(``legend_lines``) is written in the region by ui/viewport_feedback.py.
"""

from __future__ import annotations

from dataclasses import dataclass

import bpy
import gpu
import numpy as np

from ..core import method_choice
from ..core.records import MethodSettings, Surface, View
from . import choice_profiles, debug_views, gpu_resources, passes, scene_cache, shaders


@dataclass
class _RegionTarget:
    size: tuple[int, int]
    colors: list
    depth: object
    framebuffer: object


class _State:
    def __init__(self) -> None:
        self.targets: dict[object, _RegionTarget] = {}
        self.frames = 0
        self.legends: dict[object, list[str]] = {}  # region key -> debug view legends of its last frame


_state = _State()


def stats() -> dict:
    """The scene cache's counts and this module's (targets, frames drawn), for tests and the benchmark."""
    cache = scene_cache.stats()
    return {
        "entries": cache["entries"],
        "targets": len(_state.targets),
        "rebuilds": cache["rebuilds"],
        "frames": _state.frames,
        "errors": cache["errors"],
    }


def _outside_many(corners: np.ndarray, view_proj: np.ndarray, clip_planes) -> np.ndarray:
    """(N,) True where a box (8 homogeneous corners) is entirely outside one frustum or clipping plane."""
    clip = corners @ view_proj.T
    x, y, z, w = clip[..., 0], clip[..., 1], clip[..., 2], clip[..., 3]
    out = np.zeros(corners.shape[0], dtype=bool)
    for side in (x < -w, x > w, y < -w, y > w, z < -w, z > w):
        out |= side.all(axis=1)
    for plane in clip_planes:
        out |= (corners @ plane < 0.0).all(axis=1)
    return out


# ---------------------------------------------------------------------------
# Drawing
# ---------------------------------------------------------------------------


def _region_target(key, size: tuple[int, int]) -> _RegionTarget:
    target = _state.targets.get(key)
    if target is None or target.size != size:
        colors = [gpu.types.GPUTexture(size, format="RGBA32F") for _ in shaders.INTERVAL_OUTPUTS]
        depth = gpu.types.GPUTexture(size, format="DEPTH_COMPONENT32F")
        framebuffer = gpu.types.GPUFrameBuffer(depth_slot=depth, color_slots=colors)
        target = _RegionTarget(size, colors, depth, framebuffer)
        _state.targets[key] = target
    return target


def _draw_group(surfaces: list[Surface], view: View, settings: MethodSettings, region_key) -> None:
    intervals = None
    if settings.uses_interval:
        size = passes.coarse_size(view, settings.block)
        target = _region_target((region_key, settings.block), size)
        with target.framebuffer.bind():
            target.framebuffer.clear(color=(0.0, 0.0, -1.0, 0.0), depth=1.0)
            with passes.GPUState():
                passes.draw_interval_pass(surfaces, view, settings)
        intervals = target.colors[0]
    with passes.GPUState():
        passes.draw_march_pass(surfaces, view, settings, full_outputs=False, intervals=intervals)


def visible_entries(view: View, depsgraph, *, space=None, clip_planes=()) -> list[scene_cache._Entry]:
    """Sync the scene cache and return the entries to draw for this view (frustum-culled)."""
    kept = scene_cache.current_entries(depsgraph, space=space)
    if not kept:
        return []
    # One batched frustum test: (N, 8, 4) corners against the view-projection and the clipping planes.
    corners = np.stack([e.corners for e in kept])
    inside = ~_outside_many(corners, view.view_projection, clip_planes)
    return [e for e, keep in zip(kept, inside) if keep]


def region_view(
    region_size: tuple[int, int], view_matrix, projection_matrix, clip_planes=None
) -> View | None:
    """The View of one 3D-view region from plain values (what the draw callback reads); None if empty.

    The matrices are anything numpy reads as 4x4 (mathutils.Matrix: RegionView3D.view_matrix and
    window_matrix); ``clip_planes`` are world-space planes (a, b, c, d), inside where
    a x + b y + c z + d >= 0 (RegionView3D.clip_planes when use_clip_planes), or None.
    """
    width, height = int(region_size[0]), int(region_size[1])
    if width < 1 or height < 1:
        return None
    planes = tuple(tuple(float(x) for x in plane) for plane in (clip_planes or ()))
    # The planes travel with the view: the march pass clips the shell and the hits against them.
    return View(
        np.array(view_matrix, dtype=np.float64),
        np.array(projection_matrix, dtype=np.float64),
        width,
        height,
        clip_planes=planes,
    )


def draw_view(
    view_matrix,
    projection_matrix,
    region_size: tuple[int, int],
    depsgraph,
    target=None,
    *,
    space=None,
    region_key="offscreen",
    clip_planes=(),
) -> int:
    """Draw every visible enabled surface for one view; returns the number of surfaces drawn.

    ``target`` is a GPUOffScreen or GPUFrameBuffer to bind, or None for the
    framebuffer bound now (the viewport's, with its depth buffer, in POST_VIEW).
    ``clip_planes`` as region_view takes them.
    """
    view = region_view(region_size, view_matrix, projection_matrix, clip_planes)
    if view is None:
        return 0
    return draw_region_view(view, depsgraph, target, space=space, region_key=region_key)


def _automatic_pick(entry: scene_cache._Entry, view: View) -> MethodSettings:
    """The Automatic method's setting for this entry and view: the cheapest predicted to meet its target.

    A redraw of an unchanged view keeps its pick (about 10 ms each); until the height map's profile is
    computed (a worker thread, seconds) the exact fallback is drawn and the panel says why."""
    settings = entry.settings
    key = (
        settings,
        entry.surface.shell_key,
        entry.surface.height_key,
        view.view_matrix.tobytes(),
        view.projection.tobytes(),
        view.width,
        view.height,
    )
    if key == entry.chosen_key:
        return entry.chosen
    try:
        profile = choice_profiles.ready(entry.surface)
        if profile is None:
            entry.chosen = settings.with_(chosen_by=f"{PROFILING}: {PROFILING_REASON}")
            return entry.chosen  # no key kept: the next frame asks again
        entry.chosen = method_choice.settings_for_view(settings, [entry.surface], view, [profile])
    except Exception as error:  # keep the exact fallback, say why once
        scene_cache.record_error(entry, f"automatic method: {type(error).__name__}: {error}")
        entry.chosen = settings
    entry.chosen_key = key
    return entry.chosen


PROFILING = "exact interval grid"
PROFILING_REASON = "the height map is being profiled (a few seconds, once per map)"


def draw_region_view(view: View, depsgraph, target=None, *, space=None, region_key="offscreen") -> int:
    """draw_view for a View made by region_view (``space``: the SpaceView3D whose local view applies)."""
    _state.frames += 1
    planes = [np.asarray(p, dtype=np.float64) for p in view.clip_planes]
    entries = visible_entries(view, depsgraph, space=space, clip_planes=planes)
    _state.legends.pop(region_key, None)
    if not entries:
        return 0
    # Surfaces with the same settings and debug view are drawn together; SHADED is the lean fast path.
    groups: dict[tuple[MethodSettings, str], list[scene_cache._Entry]] = {}
    for entry in entries:
        mode = entry.debug_view if entry.debug_view in debug_views.DEBUG_MODES else "SHADED"
        settings = entry.settings
        if settings.automatic:
            settings = _automatic_pick(entry, view)
        groups.setdefault((settings, mode), []).append(entry)
    drawn = 0
    legends: list[str] = []

    def run() -> int:
        count = 0
        for (settings, mode), members in groups.items():
            try:
                surfaces = [e.surface for e in members]
                if mode == "SHADED":
                    _draw_group(surfaces, view, settings, region_key)
                else:
                    corners = np.stack([e.corners for e in members])
                    line = debug_views.draw(
                        surfaces,
                        view,
                        settings,
                        mode,
                        region_key=(region_key, mode, settings),
                        corners=corners,
                    )
                    if line not in legends:
                        legends.append(line)
                count += len(members)
            except Exception as error:  # a permutation that does not compile here, a bad upload
                for entry in members:
                    scene_cache.record_error(entry, f"{type(error).__name__}: {error}")
        return count

    if target is None:
        drawn = run()
    else:
        with target.bind():
            drawn = run()
    if legends:
        _state.legends[region_key] = legends
    return drawn


def legend_lines(region_key="offscreen") -> list[str]:
    """What the debug views drawn last in a region mean (the POST_PIXEL handler writes these)."""
    return list(_state.legends.get(region_key, ()))


def free_all() -> None:
    """Drop every cached entry and target (unregister, file load); GPU caches are freed by gpu_resources."""
    _state.__init__()
    scene_cache.free_all()
    debug_views.free_all()


# ---------------------------------------------------------------------------
# Handlers
# ---------------------------------------------------------------------------

_handle = None


def _draw_callback() -> None:
    context = bpy.context
    region, rv3d = context.region, context.region_data
    if region is None or rv3d is None:
        return
    try:
        view = region_view(
            (region.width, region.height),
            rv3d.view_matrix,
            rv3d.window_matrix,
            rv3d.clip_planes if rv3d.use_clip_planes else None,
        )
        if view is not None:
            draw_region_view(
                view,
                context.evaluated_depsgraph_get(),
                space=context.space_data,
                region_key=region.as_pointer(),
            )
    except Exception as error:  # the handler must never raise into Blender's draw loop
        scene_cache.note_error("viewport", f"{type(error).__name__}: {error}")


@bpy.app.handlers.persistent
def _load_pre_handler(*_args) -> None:
    free_all()
    gpu_resources.free_all()


def handler_installed() -> bool:
    return _handle is not None


def register() -> None:
    global _handle
    if _handle is None:
        _handle = bpy.types.SpaceView3D.draw_handler_add(_draw_callback, (), "WINDOW", "POST_VIEW")
    scene_cache.register()
    if _load_pre_handler not in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.append(_load_pre_handler)
    choice_profiles.register()


def unregister() -> None:
    global _handle
    if _handle is not None:
        bpy.types.SpaceView3D.draw_handler_remove(_handle, "WINDOW")
        _handle = None
    while _load_pre_handler in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.remove(_load_pre_handler)
    scene_cache.unregister()
    choice_profiles.unregister()
    free_all()
    gpu_resources.free_all()


__all__ = [
    "draw_view",
    "region_view",
    "draw_region_view",
    "free_all",
    "stats",
    "register",
    "unregister",
    "visible_entries",
    "legend_lines",
]
