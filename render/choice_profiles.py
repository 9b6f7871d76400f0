# SPDX-License-Identifier: GPL-3.0-or-later
"""The Automatic method's height-map profiles for the viewport, computed off the draw callback.

A new map's profile (core/method_choice.map_profile) takes seconds of numpy.  In the draw callback that
would freeze Blender, so ``ready`` hands the work to one worker thread and answers None until it is done
(the viewport draws the exact fallback meanwhile and says so); a timer then redraws the 3D views once.
The worker (render/background.py) runs pure numpy on arrays nothing else changes and touches no Blender
data.

Background work never holds Blender: each job has a stop flag that the profile checks between its steps
(a few ms apart), and a job belongs to the *generation* it was started in.  A file load (``load_pre``),
unregister and interpreter exit stop every job and start a new generation; a job of an old generation
that finishes anyway stores nothing, so no profile computed for the old file (or before a disable)
reaches the new one.  Profiles already stored are kept across a file load: they are keyed by the map's
content and say nothing about the file (a reverted file draws its pick at once).  The worker is a
daemon thread, so the interpreter never waits for it at exit.
"""

from __future__ import annotations

import bpy

from ..core import hooks, method_choice
from ..core.method_choice import MapProfile, ProfileCancelled, ProfileFailed
from .background import Job, Worker

_worker = Worker("pixel_displacement_profile", cancelled=(ProfileCancelled,))
_watch = _worker.watch  # the redraw timer (tests look for it)

__all__ = ["Job", "cancel_all", "current_jobs", "generation", "pending", "ready", "wait"]


def _profile_job(key: str, field) -> Job:
    def store(profile: MapProfile) -> None:
        method_choice.store_profile(key, profile)

    def fail(message: str) -> None:  # remembered per map and reported once by the draw callback
        method_choice.remember_failure(key, message)

    def work(should_stop):
        return method_choice.map_profile(field, should_stop=should_stop)

    return Job(key, _worker.generation, work, store=store, fail=fail)


def ready(surface) -> MapProfile | None:
    """The surface's profile, or None while a worker computes it (started here on first asking).

    Raises ProfileFailed with the first failure's message for a map whose profile failed: it is not
    recomputed at every view change (the draw callback reports it once)."""
    with _worker.lock:  # the worker stores under this lock: a profile finished just now is seen here
        profile = method_choice.cached_profile(surface)
        if profile is not None:
            return profile
        failure = method_choice.profile_failure(surface)
        if failure is not None:
            raise ProfileFailed(failure)
        asked = surface.height_key in _worker.jobs
    if not asked:
        _worker.submit(_profile_job(surface.height_key, surface.field))
    return None


def pending() -> int:
    """Profiles of the current generation still being computed."""
    return _worker.pending()


def current_jobs() -> list[Job]:
    """The current generation's jobs (tests: their stop flags, timings and outcomes)."""
    return _worker.current_jobs()


def wait(timeout: float | None = None) -> None:
    """Block until every profile asked for is done (tests, and a bake that must not race the viewport)."""
    _worker.wait(timeout)


def generation() -> int:
    """The current generation: raised by every file load, unregister and exit."""
    return _worker.generation


def cancel_all() -> list[Job]:
    """Stop every job and start a new generation (returns at once; the worker leaves its step within a
    few ms, and what it finishes anyway is dropped).  Returns the jobs stopped."""
    return _worker.cancel_all()


@bpy.app.handlers.persistent
def _load_pre_handler(*_args) -> None:
    """A file is loading: nothing started for the old file may land in the new one."""
    cancel_all()
    method_choice.forget_profiles(failures_only=True)  # the new file may retry a map that failed


def register() -> None:
    hooks.add_once(bpy.app.handlers.load_pre, _load_pre_handler)
    _worker.stop_at_exit()


def unregister() -> None:
    """Returns at once: the running profile is stopped and dropped, the stored ones forgotten."""
    hooks.remove_all(bpy.app.handlers.load_pre, _load_pre_handler)
    _worker.close()
    method_choice.forget_profiles()
