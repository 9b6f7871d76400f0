# SPDX-License-Identifier: GPL-3.0-or-later
"""The Automatic method's promise checked while it draws (issue 22): the view's pixels, a few thousand of
them, traced against the exact reference once the view has been still a moment.

The draw callback asks (``request``) for every group of objects it drew with an Automatic pick.  Once the
view has stayed as it is for CHECK_IDLE_SECONDS, a one-shot timer renders the group at a small size
(``check_view``: the same camera, at most CHECK_PIXELS pixels) with the picked settings, the GPU part, a few
milliseconds on the main thread; a worker thread then traces the exact reference of those pixels along the
rays the shader searched (numpy, tenths of a second) and judges them as the benchmark judges a record
(core/method_choice.promise_kept: p99 within the target, wrong hits, holes and extra pixels under its
accuracy class's rates).  The material panel shows the last verdict for the active object's material.  A
newer view of the same group replaces a check not done yet (the latest wins); a file load or unregister
drops them all.  ``run`` does the whole check at once (tests, scripts).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import bpy
import numpy as np

from ..core import evaluate, hooks, method_choice
from ..core.records import MethodSettings, Surface, View
from . import accuracy, background, offscreen

CHECK_PIXELS = 6144  # the check's view: the region scaled to at most this many pixels (96 x 64 at 3:2)
CHECK_IDLE_SECONDS = 0.5  # the view must stay this long before it is checked: no work while it moves
_RESULTS_KEPT = 256  # (object, material) verdicts kept


@dataclass(frozen=True)
class Check:
    """One verdict: the pick checked, its target, whether the promise was kept and on what figures."""

    drawn_with: str  # the pick's label
    target: float
    kept: bool
    summary: str  # core/method_choice.promise_summary
    metrics: dict
    width: int
    height: int
    seconds: float  # the check's own time (render and reference)


def check_view(view: View, max_pixels: int = CHECK_PIXELS) -> View:
    """The same camera at most ``max_pixels`` pixels large (the region's aspect kept, at least 8 x 8)."""
    scale = min(1.0, math.sqrt(max_pixels / max(view.width * view.height, 1)))
    width, height = max(int(view.width * scale), 8), max(int(view.height * scale), 8)
    return View(view.view_matrix, view.projection, width, height, view.clip_planes)


def _judge(surfaces: list[Surface], view: View, settings: MethodSettings, rendered, started: float) -> Check:
    """The exact reference along the rays the render searched, and the verdict (no bpy, no GPU).
    ``rendered``: (offscreen.render's result, offscreen.render_shell_ids) of ``view``."""
    result, ids = rendered
    ref = accuracy.reference(surfaces, view, settings, result, ids)
    metrics = evaluate.compare(
        result.mask, result.uv, result.height, ref, accuracy.surface_maps(surfaces, settings)
    )
    target = float(settings.error_target)
    return Check(
        drawn_with=settings.with_(chosen_by="").label(),
        target=target,
        kept=method_choice.promise_kept(metrics, target),
        summary=method_choice.promise_summary(metrics, target),
        metrics=metrics,
        width=view.width,
        height=view.height,
        seconds=time.perf_counter() - started,
    )


def run(
    surfaces: list[Surface], view: View, settings: MethodSettings, max_pixels: int = CHECK_PIXELS
) -> Check:
    """Check a pick on ``view`` at once: render at most ``max_pixels`` of it, trace, judge."""
    started = time.perf_counter()
    small = check_view(view, max_pixels)
    return _judge(surfaces, small, settings, _render(surfaces, small, settings), started)


def _render(surfaces: list[Surface], view: View, settings: MethodSettings) -> tuple:
    """What the check needs of the GPU: the pick's buffers and the shell faces each pixel entered."""
    return offscreen.render(surfaces, view, settings), offscreen.render_shell_ids(surfaces, view, settings)


@dataclass
class _Request:
    view: View
    view_key: tuple  # the view and the surfaces' content keys: an edit, a move or another map checks again
    surfaces: list[Surface]
    settings: MethodSettings
    owners: tuple[tuple[str, str], ...]  # (object, material) of every surface of the group
    at: float  # when it was asked for (time.perf_counter)


class _State:
    def __init__(self) -> None:
        self.requests: dict[tuple, _Request] = {}  # group key -> the latest view asked for
        self.checked: dict[tuple, tuple] = {}  # group key -> (view key, settings) checked or being checked
        self.results: dict[tuple[str, str], Check] = {}  # (object, material) -> the last verdict
        self.runs = 0  # checks started (tests)


_state = _State()
_worker = background.Worker("pixel_displacement_promise")


def _view_key(view: View, surfaces: list[Surface]) -> tuple:
    return (
        np.asarray(view.view_matrix).tobytes(),
        np.asarray(view.projection).tobytes(),
        view.width,
        view.height,
        tuple((s.shell_key, s.curved_key, s.height_key) for s in surfaces),
    )


def request(group_key: tuple, surfaces: list[Surface], view: View, settings: MethodSettings, owners) -> None:
    """Ask for a check of a group drawn with an Automatic pick (``settings``) in ``view``; nothing happens
    until the view has been still for CHECK_IDLE_SECONDS, and nothing for a view, pick and surfaces checked
    already (an edit or a move of one of them checks again)."""
    if not settings.automatic or not settings.chosen_by or not surfaces:
        return
    key = _view_key(view, surfaces)
    if _state.checked.get(group_key) == (key, settings):
        return
    asked = _state.requests.get(group_key)
    if asked is not None and asked.view_key == key and asked.settings == settings:
        return  # the same view again (a redraw): its clock keeps running
    _state.requests[group_key] = _Request(
        view, key, list(surfaces), settings, tuple(owners), time.perf_counter()
    )
    if not bpy.app.timers.is_registered(_on_idle):
        bpy.app.timers.register(_on_idle, first_interval=CHECK_IDLE_SECONDS)


def _on_idle():
    """Timer: start the checks whose view has been still long enough; come back for the others."""
    now = time.perf_counter()
    wait = None
    for group_key, asked in list(_state.requests.items()):
        left = CHECK_IDLE_SECONDS - (now - asked.at)
        if left > 0.0:
            wait = left if wait is None else min(wait, left)
            continue
        del _state.requests[group_key]
        _start(group_key, asked)
    return None if wait is None else max(wait, 0.01)


def _start(group_key: tuple, asked: _Request) -> None:
    """The GPU part here (main thread), the reference and the verdict on the worker."""
    _state.checked.pop(group_key, None)
    _state.checked[group_key] = (asked.view_key, asked.settings)
    while len(_state.checked) > _RESULTS_KEPT:  # regions and groups come and go
        _state.checked.pop(next(iter(_state.checked)))
    _state.runs += 1
    started = time.perf_counter()
    small = check_view(asked.view)
    try:
        rendered = _render(asked.surfaces, small, asked.settings)
    except Exception:  # a permutation that does not compile here: the draw callback reports it
        return
    surfaces, settings, owners = asked.surfaces, asked.settings, asked.owners

    def work(should_stop):
        return _judge(surfaces, small, settings, rendered, started)

    def store(check: Check) -> None:
        for owner in owners:
            _state.results.pop(owner, None)
            _state.results[owner] = check
        while len(_state.results) > _RESULTS_KEPT:
            _state.results.pop(next(iter(_state.results)))

    _worker.submit(background.Job(repr(group_key), _worker.generation, work, store=store))


def result(obj_name: str, mat_name: str) -> Check | None:
    """The last verdict on what an object's material was drawn with (None: none yet)."""
    with _worker.lock:
        return _state.results.get((obj_name, mat_name))


def pending() -> int:
    """Checks asked for whose view has not been still long enough yet, and checks being traced."""
    return len(_state.requests) + _worker.pending()


def wait(timeout: float | None = None) -> None:
    """Start every check asked for now, whatever the idle time, and wait for them (tests)."""
    for group_key, asked in list(_state.requests.items()):
        del _state.requests[group_key]
        _start(group_key, asked)
    _worker.wait(timeout)


def stats() -> dict:
    return {"runs": _state.runs, "requests": len(_state.requests), "results": len(_state.results)}


def free_all() -> None:
    """Drop every request and verdict, and any check still being traced (file load, unregister)."""
    if bpy.app.timers.is_registered(_on_idle):
        bpy.app.timers.unregister(_on_idle)
    _worker.cancel_all()
    with _worker.lock:
        _state.__init__()


@bpy.app.handlers.persistent
def _load_pre_handler(*_args) -> None:
    free_all()


def register() -> None:
    hooks.add_once(bpy.app.handlers.load_pre, _load_pre_handler)
    _worker.stop_at_exit()


def unregister() -> None:
    hooks.remove_all(bpy.app.handlers.load_pre, _load_pre_handler)
    free_all()
    _worker.close()
