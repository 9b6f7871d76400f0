# SPDX-License-Identifier: GPL-3.0-or-later
"""What the viewport preview tells the user outside its pixels: debug-view legends and status-bar errors.

* A POST_PIXEL handler writes the legend of the debug views drawn last in the
  region (render/viewport.py's ``legend_lines``), bottom left.
* A surface's new error (render/scene_cache.py's ``error_listeners``) is queued
  here and shown once in the status bar by a one-shot timer through an
  operator's report: a draw callback cannot report.
"""

from __future__ import annotations

import sys

import bpy

from ..core import hooks
from ..core.log import Entry, Log
from ..render import scene_cache, viewport

_pending = Log()  # new errors the status bar has not shown yet (flush_reports)


def _queue(entry: Entry) -> None:
    """scene_cache's listener: queue a new error and start the timer that reports it."""
    _pending.entries.append(entry)
    if not bpy.app.timers.is_registered(flush_reports):
        bpy.app.timers.register(flush_reports, first_interval=0.0)


def pending_reports() -> list[str]:
    """Errors waiting for the status bar (flush_reports shows them), as they will read."""
    return _pending.texts()


def clear() -> None:
    """Forget the queued reports (with render/viewport.py's free_all: a fresh start, as in the tests)."""
    _pending.entries.clear()


def flush_reports() -> None:
    """Timer: new errors to the status bar, once each, outside the draw callback (an operator's report;
    the status bar's own text is left alone, since a running tool may be showing it)."""
    messages = _pending.texts()
    clear()
    if not messages:
        return None
    text = (
        messages[0] if len(messages) == 1 else f"{messages[0]} (and {len(messages) - 1} more, see the panel)"
    )
    try:
        bpy.ops.pixel_displacement.report_viewport_errors(message=text)
    except Exception as error:  # a timer that raises is reported by Blender every time; never do that
        print(f"Pixel Displacement: status bar report failed: {error}", file=sys.stderr)
    return None  # one-shot


def _legend_callback() -> None:
    """POST_PIXEL: the debug views' legends of this region, bottom left, in the UI's text size."""
    context = bpy.context
    region = context.region
    if region is None:
        return
    lines = viewport.legend_lines(region.as_pointer())
    if not lines:
        return
    try:
        import blf

        scale = context.preferences.system.ui_scale
        font = 0
        blf.size(font, 11.0 * scale)
        blf.color(font, 1.0, 1.0, 1.0, 1.0)
        blf.enable(font, blf.SHADOW)
        blf.shadow(font, 3, 0.0, 0.0, 0.0, 0.8)
        step = 16.0 * scale
        for index, line in enumerate(reversed(lines)):
            # Right of the toolbar (it overlaps the region), above the navigation gizmos' bottom row.
            blf.position(font, 60.0 * scale, 12.0 * scale + index * step, 0.0)
            blf.draw(font, line)
        blf.disable(font, blf.SHADOW)
    except Exception as error:  # text is a nicety: never raise into the draw loop
        scene_cache.note_error("legend", f"{type(error).__name__}: {error}")


_legend_handle = None


def handler_installed() -> bool:
    return _legend_handle is not None and _queue in scene_cache.error_listeners


def register() -> None:
    global _legend_handle
    if _legend_handle is None:
        _legend_handle = bpy.types.SpaceView3D.draw_handler_add(_legend_callback, (), "WINDOW", "POST_PIXEL")
    hooks.add_once(scene_cache.error_listeners, _queue)


def unregister() -> None:
    global _legend_handle
    if _legend_handle is not None:
        bpy.types.SpaceView3D.draw_handler_remove(_legend_handle, "WINDOW")
        _legend_handle = None
    hooks.remove_all(scene_cache.error_listeners, _queue)
    if bpy.app.timers.is_registered(flush_reports):
        bpy.app.timers.unregister(flush_reports)
    clear()
