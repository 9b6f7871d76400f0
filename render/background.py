# SPDX-License-Identifier: GPL-3.0-or-later
"""Work the draw callback must not wait for, run on a worker thread: one ``Worker`` per kind of job.

The height maps' profiles (render/choice_profiles.py) and the shells of big meshes (render/scene_cache.py)
take from a fraction of a second to tens of seconds of numpy; in the draw callback that would freeze
Blender.  A job's ``work`` is pure numpy on arrays nothing else changes and touches no Blender data; its
``store`` runs under the worker's lock and only if the job is still wanted, so what a caller reads under
that lock is whole.

A job belongs to the *generation* it was started in.  ``cancel_all`` (a file load, unregister, exit) sets
every job's stop flag and starts a new generation: a job of an old generation that finishes anyway stores
nothing.  Submitting a job under a key that already has one stops the older (the latest wins: while an
artist drags vertices only the newest mesh is built).  Jobs whose ``work`` looks at ``should_stop`` leave
within one of their steps; the others run to their end and are dropped.  A persistent timer redraws the 3D
views and property editors once something finished.  The thread is a daemon, so the interpreter never
waits for it at exit.
"""

from __future__ import annotations

import atexit
import queue
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import bpy

WATCH_SECONDS = 0.25  # how often the timer looks for finished jobs
# At interpreter exit a worker is waited for until it leaves its step (a few ms; up to the pyramid build,
# about 0.6 s on a 2048^2 map, which has no step inside), so it returns before Python finalizes rather than
# being frozen inside numpy as a daemon thread (once, on Blender 4.5 / Python 3.11 under load, with a 0.2 s
# wait, the process hung after Blender's exit; the cause was not found, a worker still running at
# finalization is the likely one).  The bound only matters if it never returns.
EXIT_WAIT_SECONDS = 2.0
_STOP_WORKER = None  # queued to end a worker thread
_REDRAWN_AREAS = ("VIEW_3D", "PROPERTIES")  # the preview, and the material panel that says what is pending


class Cancelled(Exception):
    """Raised by a job's work when its stop flag is set (or before it starts, when it was stopped)."""


@dataclass(eq=False)
class Job:
    """One piece of work: its key, generation and stop flag, and what became of it."""

    key: str
    generation: int
    work: Callable[[Callable[[], bool]], object]  # work(should_stop) -> result; pure numpy, no bpy
    store: Callable[[object], None] | None = None  # called under the worker's lock when still wanted
    fail: Callable[[str], None] | None = None  # likewise, with the failure's message
    stop: threading.Event = field(default_factory=threading.Event)
    done: threading.Event = field(default_factory=threading.Event)
    started: float = 0.0  # time.perf_counter() when the worker took it (0: still queued)
    finished: float = 0.0
    outcome: str = ""  # "stored", "cancelled", "dropped" (finished for an old generation), "failed"
    result: object = None  # what work returned, when stored
    failure: str = ""


class Worker:
    """One daemon thread running jobs in the order they were submitted (see the module)."""

    def __init__(self, name: str, cancelled: tuple[type[BaseException], ...] = ()) -> None:
        self.name = name
        self.cancelled = (Cancelled, *cancelled)  # exceptions by which a job's work says it stopped
        self.lock = threading.Lock()
        self.generation = 0
        self.jobs: dict[str, Job] = {}  # key -> the current generation's job
        self._queue: queue.SimpleQueue | None = None
        self._thread: threading.Thread | None = None
        self._finished_since_watch = False
        self.watch = self._watch  # one bound object: bpy.app.timers knows a timer by identity

    # ---- the worker thread ----

    def _loop(self, jobs: queue.SimpleQueue) -> None:
        while (job := jobs.get()) is not _STOP_WORKER:
            self._run(job)
        atexit.unregister(threading.current_thread().join)  # see stop()

    def _run(self, job: Job) -> None:
        job.started = time.perf_counter()
        try:
            if job.stop.is_set():
                raise Cancelled
            result = job.work(job.stop.is_set)
            self._finish(job, result=result, outcome="stored")
        except self.cancelled:
            self._finish(job, outcome="cancelled")
        except Exception as error:  # the caller reports it (job.fail, or job.failure when it collects)
            self._finish(job, failure=f"{type(error).__name__}: {error}", outcome="failed")

    def _finish(self, job: Job, *, result: object = None, failure: str = "", outcome: str) -> None:
        with self.lock:
            current = job.generation == self.generation and not job.stop.is_set()
            if outcome in ("stored", "failed") and not current:
                outcome = "dropped"
            if outcome == "stored":
                job.result = result
                if job.store is not None:
                    job.store(result)
            elif outcome == "failed":
                job.failure = failure
                if job.fail is not None:
                    job.fail(failure)
            if self.jobs.get(job.key) is job:
                del self.jobs[job.key]
            job.outcome, job.finished = outcome, time.perf_counter()
            self._finished_since_watch = True
        job.done.set()

    # ---- the caller's side (Blender's main thread) ----

    def submit(self, job: Job) -> Job:
        """Queue a job (the lock not held); an older job under its key is stopped.  Starts the worker
        thread if there is none and the redraw timer."""
        with self.lock:
            older = self.jobs.get(job.key)
            if older is not None:
                older.stop.set()
            self.jobs[job.key] = job
            if self._thread is None or not self._thread.is_alive():
                self._queue = queue.SimpleQueue()
                self._thread = threading.Thread(
                    target=self._loop, args=(self._queue,), name=self.name, daemon=True
                )
                self._thread.start()
            self._queue.put(job)
        if not bpy.app.timers.is_registered(self.watch):
            # Persistent: a job still running when a file loads must redraw the views it finishes for.
            bpy.app.timers.register(self.watch, first_interval=WATCH_SECONDS, persistent=True)
        return job

    def pending(self) -> int:
        """The current generation's jobs not finished yet."""
        with self.lock:
            return len(self.jobs)

    def current_jobs(self) -> list[Job]:
        with self.lock:
            return list(self.jobs.values())

    def wait(self, timeout: float | None = None) -> None:
        """Block until every job asked for is done (tests; a bake or offscreen render that needs them)."""
        for job in self.current_jobs():
            job.done.wait(timeout)

    def cancel_all(self) -> list[Job]:
        """Stop every job and start a new generation (returns at once).  Returns the jobs stopped."""
        with self.lock:
            self.generation += 1
            stopped = list(self.jobs.values())
            self.jobs.clear()
            for job in stopped:
                job.stop.set()
        return stopped

    def stop(self, wait_seconds: float = 0.0, exit_wait_seconds: float = EXIT_WAIT_SECONDS) -> None:
        """Cancel everything and end the thread, waiting at most ``wait_seconds`` for it; the timer goes."""
        self.cancel_all()
        with self.lock:
            thread, jobs = self._thread, self._queue
            self._thread = self._queue = None
        if thread is not None:
            jobs.put(_STOP_WORKER)
            if wait_seconds > 0.0:
                thread.join(wait_seconds)
            elif thread.is_alive():
                # Returns at once; should the interpreter exit before the worker has left its step, exit
                # waits for it (the worker drops this hook when it ends).
                atexit.register(thread.join, exit_wait_seconds)
        if bpy.app.timers.is_registered(self.watch):
            bpy.app.timers.unregister(self.watch)

    def stop_at_exit(self) -> None:
        """An interpreter exit without unregister stops this worker first (its owner's register())."""
        atexit.unregister(self._stop_for_exit)
        atexit.register(self._stop_for_exit)

    def close(self) -> None:
        """Unregister: the exit hook goes, every job is stopped and the thread ends (returns at once)."""
        atexit.unregister(self._stop_for_exit)
        self.stop()

    def _stop_for_exit(self) -> None:
        self.stop(EXIT_WAIT_SECONDS)

    def _watch(self):
        """Timer: once a job is done, redraw the views (they collect it); stop when none is left."""
        with self.lock:
            finished, self._finished_since_watch = self._finished_since_watch, False
            left = bool(self.jobs)
        if finished:
            redraw_views()
        return WATCH_SECONDS if left else None


def redraw_views(area_types: tuple[str, ...] = _REDRAWN_AREAS) -> None:
    """Tag every 3D view (and property editor) of every window for a redraw; never raises (timers)."""
    try:
        for window in bpy.context.window_manager.windows:
            for area in window.screen.areas:
                if area.type in area_types:
                    area.tag_redraw()
    except Exception as error:  # a timer that raises is reported every time; never do that
        print(f"Pixel Displacement: redraw after background work failed: {error}", file=sys.stderr)
