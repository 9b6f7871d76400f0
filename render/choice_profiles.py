# SPDX-License-Identifier: GPL-3.0-or-later
"""The Automatic method's height-map profiles for the viewport, computed off the draw callback.

A new map's profile (core/method_choice.map_profile) takes seconds of numpy.  In the draw callback that
would freeze Blender, so ``ready`` hands the work to one worker thread and answers None until it is done
(the viewport draws the exact fallback meanwhile and says so); a timer then redraws the 3D views once.
The worker runs pure numpy on arrays nothing else changes and touches no Blender data.

Background work never holds Blender: each job has a stop flag that the profile checks between its steps
(a few ms apart), and a job belongs to the *generation* it was started in.  A file load (``load_pre``),
unregister and interpreter exit stop every job and start a new generation; a job of an old generation
that finishes anyway stores nothing, so no profile computed for the old file (or before a disable)
reaches the new one.  Profiles already stored are kept across a file load: they are keyed by the map's
content and say nothing about the file (a reverted file draws its pick at once).  The worker is a
daemon thread, so the interpreter never waits for it at exit.
"""

from __future__ import annotations

import atexit
import queue
import sys
import threading
import time
from dataclasses import dataclass, field

import bpy

from ..core import method_choice
from ..core.heightfield import HeightField
from ..core.method_choice import MapProfile, ProfileCancelled, ProfileFailed

WATCH_SECONDS = 0.25  # how often the timer looks for finished profiles
# At interpreter exit the worker is waited for until it leaves its step (a few ms; up to the pyramid build,
# about 0.6 s on a 2048^2 map, which has no step inside), so it returns before Python finalizes rather than
# being frozen inside numpy as a daemon thread (once, on Blender 4.5 / Python 3.11 under load, with a 0.2 s
# wait, the process hung after Blender's exit; the cause was not found, a worker still running at
# finalization is the likely one).  The bound only matters if it never returns.
EXIT_WAIT_SECONDS = 2.0


@dataclass(eq=False)
class Job:
    """One profile to compute: the map's content key, the field, its generation and its stop flag."""

    key: str
    field: HeightField
    generation: int
    stop: threading.Event = field(default_factory=threading.Event)
    done: threading.Event = field(default_factory=threading.Event)
    started: float = 0.0  # time.perf_counter() when the worker took it (0: still queued)
    finished: float = 0.0
    outcome: str = ""  # "stored", "cancelled", "dropped" (finished for an old generation), "failed"


class _State:
    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.generation = 0
        self.jobs: dict[str, Job] = {}  # height key -> the current generation's job
        self.queue: queue.SimpleQueue | None = None
        self.thread: threading.Thread | None = None
        self.finished_since_watch = False


_state = _State()
_STOP_WORKER = None  # queued to end a worker thread


def _worker(jobs: queue.SimpleQueue) -> None:
    while (job := jobs.get()) is not _STOP_WORKER:
        _run(job)
    atexit.unregister(threading.current_thread().join)  # see _stop_worker


def _run(job: Job) -> None:
    job.started = time.perf_counter()
    try:
        if job.stop.is_set():
            raise ProfileCancelled
        profile = method_choice.map_profile(job.field, should_stop=job.stop.is_set)
        _finish(job, profile=profile)
    except ProfileCancelled:
        _finish(job, outcome="cancelled")
    except Exception as error:  # remembered per map and reported once by the draw callback
        _finish(job, failure=f"{type(error).__name__}: {error}")


def _finish(job: Job, *, profile: MapProfile | None = None, failure: str = "", outcome: str = "") -> None:
    with _state.lock:
        current = job.generation == _state.generation and not job.stop.is_set()
        if current and profile is not None:
            method_choice.store_profile(job.key, profile)
            outcome = "stored"
        elif current and failure:
            method_choice.remember_failure(job.key, failure)
            outcome = "failed"
        elif not outcome:
            outcome = "dropped"
        if _state.jobs.get(job.key) is job:
            del _state.jobs[job.key]
        job.outcome, job.finished = outcome, time.perf_counter()
        _state.finished_since_watch = True
    job.done.set()


def _submit(job: Job) -> None:
    """Queue a job (the lock held), starting the worker thread if there is none."""
    if _state.thread is None or not _state.thread.is_alive():
        _state.queue = queue.SimpleQueue()
        _state.thread = threading.Thread(
            target=_worker, args=(_state.queue,), name="pixel_displacement_profile", daemon=True
        )
        _state.thread.start()
    _state.queue.put(job)


def ready(surface) -> MapProfile | None:
    """The surface's profile, or None while a worker computes it (started here on first asking).

    Raises ProfileFailed with the first failure's message for a map whose profile failed: it is not
    recomputed at every view change (the draw callback reports it once)."""
    with _state.lock:  # the worker stores under this lock: a profile finished just now is seen here
        profile = method_choice.cached_profile(surface)
        if profile is not None:
            return profile
        failure = method_choice.profile_failure(surface)
        if failure is not None:
            raise ProfileFailed(failure)
        if surface.height_key not in _state.jobs:
            job = Job(surface.height_key, surface.field, _state.generation)
            _state.jobs[job.key] = job
            _submit(job)
    if not bpy.app.timers.is_registered(_watch):
        # Persistent: a profile still running when a file loads must redraw the views it finishes for.
        bpy.app.timers.register(_watch, first_interval=WATCH_SECONDS, persistent=True)
    return None


def pending() -> int:
    """Profiles of the current generation still being computed."""
    with _state.lock:
        return len(_state.jobs)


def current_jobs() -> list[Job]:
    """The current generation's jobs (tests: their stop flags, timings and outcomes)."""
    with _state.lock:
        return list(_state.jobs.values())


def wait(timeout: float | None = None) -> None:
    """Block until every profile asked for is done (tests, and a bake that must not race the viewport)."""
    for job in current_jobs():
        job.done.wait(timeout)


def generation() -> int:
    """The current generation: raised by every file load, unregister and exit."""
    return _state.generation


def cancel_all() -> list[Job]:
    """Stop every job and start a new generation (returns at once; the worker leaves its step within a
    few ms, and what it finishes anyway is dropped).  Returns the jobs stopped."""
    with _state.lock:
        _state.generation += 1
        stopped = list(_state.jobs.values())
        _state.jobs.clear()
        for job in stopped:
            job.stop.set()
    return stopped


def _watch():
    """Timer: once a profile is done, redraw the 3D views so they take the pick; stop when none is left."""
    with _state.lock:
        finished, _state.finished_since_watch = _state.finished_since_watch, False
        left = bool(_state.jobs)
    if finished:
        try:
            for window in bpy.context.window_manager.windows:
                for area in window.screen.areas:
                    if area.type == "VIEW_3D":
                        area.tag_redraw()
        except Exception as error:  # a timer that raises is reported every time; never do that
            print(f"Pixel Displacement: redraw after profiling failed: {error}", file=sys.stderr)
    return WATCH_SECONDS if left else None


@bpy.app.handlers.persistent
def _load_pre_handler(*_args) -> None:
    """A file is loading: nothing started for the old file may land in the new one."""
    cancel_all()
    method_choice.forget_profiles(failures_only=True)  # the new file may retry a map that failed


def _stop_worker(wait_seconds: float = 0.0) -> None:
    """Cancel everything and end the worker thread, waiting at most ``wait_seconds`` for it."""
    cancel_all()
    with _state.lock:
        thread, jobs = _state.thread, _state.queue
        _state.thread = _state.queue = None
    if thread is not None:
        jobs.put(_STOP_WORKER)
        if wait_seconds > 0.0:
            thread.join(wait_seconds)
        elif thread.is_alive():
            # Unregister returns at once; should the interpreter exit before the worker has left its step,
            # exit waits for it (the worker drops this hook when it ends).
            atexit.register(thread.join, EXIT_WAIT_SECONDS)


def _at_exit() -> None:
    """Interpreter exit without unregister: stop the worker before Python finalizes."""
    _stop_worker(EXIT_WAIT_SECONDS)


def register() -> None:
    if _load_pre_handler not in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.append(_load_pre_handler)
    atexit.unregister(_at_exit)
    atexit.register(_at_exit)


def unregister() -> None:
    """Returns at once: the running profile is stopped and dropped, the stored ones forgotten."""
    while _load_pre_handler in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.remove(_load_pre_handler)
    atexit.unregister(_at_exit)
    _stop_worker()
    if bpy.app.timers.is_registered(_watch):
        bpy.app.timers.unregister(_watch)
    method_choice.forget_profiles()
