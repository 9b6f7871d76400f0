# SPDX-License-Identifier: GPL-3.0-or-later
"""The Automatic method's height-map profiles for the viewport, computed off the draw callback.

A new map's profile (core/method_choice.map_profile) takes seconds of numpy.  In the draw callback that
would freeze Blender, so ``ready`` hands the work to one worker thread and answers None until it is done
(the viewport draws the exact fallback meanwhile and says so); a timer then redraws the 3D views once.
The worker runs pure numpy on arrays nothing else changes and touches no Blender data.
"""

from __future__ import annotations

import sys
from concurrent.futures import Future, ThreadPoolExecutor

import bpy

from ..core import method_choice
from ..core.method_choice import MapProfile

WATCH_SECONDS = 0.25  # how often the timer looks for finished profiles

_executor: ThreadPoolExecutor | None = None
_pending: dict[str, Future] = {}


def ready(surface) -> MapProfile | None:
    """The surface's profile, or None while a worker computes it (started here on first asking)."""
    future = _pending.get(surface.height_key)
    profile = method_choice.cached_profile(surface)
    if profile is not None and (future is None or future.done()):
        _pending.pop(surface.height_key, None)
        return profile
    if future is None:
        global _executor
        if _executor is None:
            _executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="pixel_displacement_profile")
        _pending[surface.height_key] = _executor.submit(method_choice.profile_for, surface)
        if not bpy.app.timers.is_registered(_watch):
            bpy.app.timers.register(_watch, first_interval=WATCH_SECONDS)
        return None
    if not future.done():
        return None
    del _pending[surface.height_key]
    return future.result()  # a failure raises here, in the draw callback, which reports it once


def pending() -> int:
    """Profiles still being computed."""
    return sum(not f.done() for f in _pending.values())


def wait(timeout: float | None = None) -> None:
    """Block until every profile asked for is done (tests, and a bake that must not race the viewport)."""
    for future in list(_pending.values()):
        future.exception(timeout=timeout)


def _watch():
    """Timer: once a profile is done, redraw the 3D views so they take the pick; stop when none is left."""
    if any(f.done() for f in _pending.values()):
        try:
            for window in bpy.context.window_manager.windows:
                for area in window.screen.areas:
                    if area.type == "VIEW_3D":
                        area.tag_redraw()
        except Exception as error:  # a timer that raises is reported every time; never do that
            print(f"Pixel Displacement: redraw after profiling failed: {error}", file=sys.stderr)
    return WATCH_SECONDS if any(not f.done() for f in _pending.values()) else None


def shutdown() -> None:
    """Unregister: drop the queue and the worker (a profile still running finishes in the background)."""
    global _executor
    for future in _pending.values():
        future.cancel()
    _pending.clear()
    if bpy.app.timers.is_registered(_watch):
        bpy.app.timers.unregister(_watch)
    if _executor is not None:
        _executor.shutdown(wait=False, cancel_futures=True)
        _executor = None
