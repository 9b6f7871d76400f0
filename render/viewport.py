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

import time
from dataclasses import dataclass

import bpy
import gpu
import numpy as np

from ..core import hooks, method_choice
from ..core.records import MethodSettings, Surface, View
from . import (
    background,
    choice_profiles,
    cost_calibration,
    debug_views,
    gpu_resources,
    passes,
    promise_check,
    scene_cache,
    shaders,
)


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
        self.picks: dict[tuple, _Pick] = {}  # (region key, pick group) -> the Automatic method's last pick
        self.pick_seconds = 0.0  # spent in the Automatic method's pick (the benchmark reads it)
        self.picks_made = 0  # picks computed (a redraw of an unchanged view computes none)
        self.last_cull: tuple | None = None  # (view key, corner arrays, inside): visible_entries' last test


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
        "pick_seconds": _state.pick_seconds,
        "picks": _state.picks_made,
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


def visible_entries(
    view: View, depsgraph, *, space=None, clip_planes=(), build_in_background: bool = False
) -> list[scene_cache._Entry]:
    """Sync the scene cache and return the entries to draw for this view (frustum-culled);
    ``build_in_background`` as scene_cache.current_entries takes it."""
    kept = scene_cache.current_entries(depsgraph, space=space, build_in_background=build_in_background)
    if not kept:
        return []
    # A still view of unchanged entries keeps its test: the key holds the corner arrays themselves (an
    # entry's corners are replaced, never changed in place, when it moves or is rebuilt).
    corners_list = [e.corners for e in kept]
    planes = tuple(tuple(np.asarray(p, dtype=np.float64).tolist()) for p in clip_planes)
    key = (view.view_matrix.tobytes(), view.projection.tobytes(), planes)
    last = _state.last_cull
    if (
        last is not None
        and last[0] == key
        and len(last[1]) == len(corners_list)
        and all(a is b for a, b in zip(last[1], corners_list))
    ):
        inside = last[2]
    else:
        # One batched frustum test: (N, 8, 4) corners against the view-projection and the clipping planes.
        inside = ~_outside_many(np.stack(corners_list), view.view_projection, clip_planes)
        _state.last_cull = (key, corners_list, inside)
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
    pick_interval: float = 0.0,
    build_in_background: bool = False,
    check_promise: bool = False,
) -> int:
    """Draw every visible enabled surface for one view; returns the number of surfaces drawn.

    ``target`` is a GPUOffScreen or GPUFrameBuffer to bind, or None for the
    framebuffer bound now (the viewport's, with its depth buffer, in POST_VIEW).
    ``clip_planes`` as region_view takes them; ``pick_interval``, ``build_in_background`` and
    ``check_promise`` as draw_region_view's (the draw callback's: NAVIGATION_PICK_INTERVAL, True, True).
    """
    view = region_view(region_size, view_matrix, projection_matrix, clip_planes)
    if view is None:
        return 0
    return draw_region_view(
        view,
        depsgraph,
        target,
        space=space,
        region_key=region_key,
        pick_interval=pick_interval,
        build_in_background=build_in_background,
        check_promise=check_promise,
    )


# While the view moves, the Automatic method re-picks at most this often (seconds); a one-shot timer
# redraws once the interval is over, so the view it stops at gets its own pick.  The draw callback uses
# it; draw_view (the offscreen API, tests) picks for every view unless asked otherwise.
NAVIGATION_PICK_INTERVAL = 0.1
_PICKS_KEPT = 64  # (region, group) picks kept: a few 3D views times a few materials


@dataclass
class _Pick:
    members: tuple  # the shells it was picked for, in order (a move, a new object or culling re-picks)
    view: tuple  # the view it was picked for
    settings: MethodSettings
    at: float  # perf_counter when it was picked


def _view_key(view: View) -> tuple:
    return (view.view_matrix.tobytes(), view.projection.tobytes(), view.width, view.height)


def _automatic_pick(
    group: tuple, members: list[scene_cache._Entry], view: View, region_key, pick_interval: float
) -> MethodSettings:
    """The Automatic method's setting for these entries (one fallback setting, one map, one debug view)
    in this view: the cheapest predicted to meet the target over all their pixels together, as
    core/method_choice judges a scene's surfaces (one set of pieces for all of them, so ten objects cost
    about what one does).

    Kept per region and group: a redraw of an unchanged view keeps its pick; while the view moves the
    pick is redone at most every ``pick_interval`` seconds (0: every view), and a timer redraws once it
    is over, so the view the artist stops at always gets its own pick.  Until the height map's profile
    is computed (a worker thread, seconds) the exact fallback is drawn and the panel says why."""
    settings = members[0].settings
    key = (region_key, group)
    shells = tuple(e.surface.shell_key for e in members)
    view_key = _view_key(view)
    kept = _state.picks.get(key)
    now = time.perf_counter()
    if kept is not None and kept.members == shells:
        if kept.view == view_key:
            return kept.settings
        if now - kept.at < pick_interval:
            _repick_later(pick_interval - (now - kept.at))
            return kept.settings
    start = time.perf_counter()
    try:
        cost_calibration.apply_saved()  # this GPU's calibrated weights, read once per session
        cost_calibration.calibrate_at_first_use()  # none kept: measured on a timer, a step per tick
        profile = choice_profiles.ready(members[0].surface)
        if profile is None:  # no pick kept: the next frame asks again
            return settings.with_(chosen_by=PROFILING_CHOSEN_BY)
        surfaces = [e.surface for e in members]
        picked = method_choice.settings_for_view(settings, surfaces, view, [profile] * len(surfaces))
    except Exception as error:  # keep the exact fallback, say why once
        for entry in members:
            scene_cache.record_error(entry, f"automatic method: {type(error).__name__}: {error}")
        picked = settings
    finally:
        _state.pick_seconds += time.perf_counter() - start
    _state.picks_made += 1
    _state.picks.pop(key, None)
    if len(_state.picks) >= _PICKS_KEPT:
        _state.picks.pop(next(iter(_state.picks)))
    _state.picks[key] = _Pick(shells, view_key, picked, now)
    return picked


def _forget_picks() -> None:
    """New per-sample weights are in use (a calibration): every view picks again with them."""
    _state.picks.clear()


def _repick_later(seconds: float) -> None:
    """One redraw of the 3D views when a pick held back while the view moved may be redone."""
    if not bpy.app.timers.is_registered(_redraw_views):
        bpy.app.timers.register(_redraw_views, first_interval=max(seconds, 0.01))


def _redraw_views():
    """One-shot timer: the 3D views redrawn, so the pick held back while the view moved is redone."""
    background.redraw_views(("VIEW_3D",))
    return None


PROFILING = "exact interval grid"
PROFILING_REASON = "the height map is being profiled (a few seconds, once per map)"
PROFILING_CHOSEN_BY = f"{PROFILING}: {PROFILING_REASON}"  # what the exact fallback says while it is drawn


def draw_region_view(
    view: View,
    depsgraph,
    target=None,
    *,
    space=None,
    region_key="offscreen",
    pick_interval: float = 0.0,
    build_in_background: bool = False,
    check_promise: bool = False,
) -> int:
    """draw_view for a View made by region_view (``space``: the SpaceView3D whose local view applies;
    ``pick_interval``: while the view moves, the Automatic method re-picks at most this often, seconds;
    ``build_in_background``: big meshes' shells are built on a worker thread while the surface built last
    is drawn, scene_cache.INLINE_BUILD_TRIANGLES; otherwise, as offscreen draws want, built here;
    ``check_promise``: each Automatic pick drawn shaded is checked against the exact reference once the
    view has been still a moment, render/promise_check.py; the draw callback asks, offscreen draws do not)."""
    _state.frames += 1
    planes = [np.asarray(p, dtype=np.float64) for p in view.clip_planes]
    entries = visible_entries(
        view, depsgraph, space=space, clip_planes=planes, build_in_background=build_in_background
    )
    _state.legends.pop(region_key, None)
    if not entries:
        return 0
    # The Automatic method picks once per (fallback settings, map, debug view) for all its entries; then
    # surfaces drawn with the same settings and debug view are drawn together (chosen_by, only the
    # panel's, does not split them).  SHADED is the lean fast path.
    to_pick: dict[tuple, list[scene_cache._Entry]] = {}
    groups: dict[tuple[MethodSettings, str], tuple[MethodSettings, list[scene_cache._Entry]]] = {}
    for entry in entries:
        mode = entry.debug_view if entry.debug_view in debug_views.DEBUG_MODES else "SHADED"
        if entry.settings.automatic:
            to_pick.setdefault((entry.settings, entry.surface.height_key, mode), []).append(entry)
        else:
            groups.setdefault((entry.settings.unlabelled(), mode), (entry.settings, []))[1].append(entry)
    for group, members in to_pick.items():
        settings = _automatic_pick(group, members, view, region_key, pick_interval)
        for entry in members:
            entry.chosen = settings
        # The debug views judge their own pixels (ERROR); the exact fallback drawn while the map is
        # profiled is no pick to check.
        if check_promise and group[2] == "SHADED" and settings.chosen_by != PROFILING_CHOSEN_BY:
            promise_check.request(
                (region_key, group),
                [e.surface for e in members],
                view,
                settings,
                [(e.obj_name, e.mat_name) for e in members],
            )
        groups.setdefault((settings.unlabelled(), group[2]), (settings, []))[1].extend(members)
    drawn = 0
    legends: list[str] = []

    def run() -> int:
        count = 0
        for (_, mode), (settings, members) in groups.items():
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
    if bpy.app.timers.is_registered(_redraw_views):  # a redraw asked for picks now dropped
        bpy.app.timers.unregister(_redraw_views)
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
                pick_interval=NAVIGATION_PICK_INTERVAL,
                check_promise=True,
                build_in_background=True,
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
    hooks.add_once(bpy.app.handlers.load_pre, _load_pre_handler)
    choice_profiles.register()
    promise_check.register()
    hooks.add_once(cost_calibration.on_new_weights, _forget_picks)


def unregister() -> None:
    global _handle
    if _handle is not None:
        bpy.types.SpaceView3D.draw_handler_remove(_handle, "WINDOW")
        _handle = None
    hooks.remove_all(bpy.app.handlers.load_pre, _load_pre_handler)
    scene_cache.unregister()
    choice_profiles.unregister()
    promise_check.unregister()
    hooks.remove_all(cost_calibration.on_new_weights, _forget_picks)
    cost_calibration.forget()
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
