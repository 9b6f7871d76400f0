# SPDX-License-Identifier: GPL-3.0-or-later
"""A bake sweep on Blender's side: the cameras of each file, a task's claim on its folder, a local farm.

The pure half (task ids, plan.json, merging) is core/sweep.py.  Here: opening each .blend to list its
cameras, claiming a task's folder before its bake writes anything, and running a plan's tasks as N
local processes with the same command lines a farm runs (``--jobs N``).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import bpy

from ..core import sweep
from ..core.sweep import SweepError, Task

ALL_CAMERAS = "ALL"


def open_blend(path: str | Path) -> None:
    """Open a .blend as the current file (a task's, or one listed for a plan); a clear message if not."""
    path = Path(path)
    if path.suffix.lower() != ".blend" or not path.is_file():
        raise SweepError(f"{path} is not a .blend file")
    try:
        bpy.ops.wm.open_mainfile(filepath=str(path), load_ui=False)
    except RuntimeError as error:
        raise SweepError(f"{path} could not be opened: {error}") from None


def cameras_of(path: str | Path, asked: list[str]) -> list[str]:
    """The cameras a file's tasks bake: the asked names (each checked), every camera (ALL), or ''."""
    open_blend(path)
    cameras = sorted(o.name for o in bpy.data.objects if o.type == "CAMERA")
    if not asked:
        if bpy.context.scene.camera is None:
            raise SweepError(f"{path}: its scene has no camera; pass --cameras NAME ... or ALL")
        return [""]
    if asked == [ALL_CAMERAS]:
        if not cameras:
            raise SweepError(f"{path} has no camera object")
        return cameras
    missing = [name for name in asked if name not in cameras]
    if missing:
        raise SweepError(
            f"{path} has no camera named {', '.join(missing)}; cameras: {', '.join(cameras) or 'none'}"
        )
    return list(asked)


def make_plan(
    sweep_dir: Path,
    files: list[str],
    cameras: list[str],
    frames: list[int | None],
    groups: list[tuple[str, tuple[str, ...]]],
    methods: tuple[str, ...],
    bake_args: tuple[str, ...],
) -> list[Task]:
    """Open each file once for its cameras, then plan; writes only SWEEP/plan.json."""
    if not files:
        raise SweepError("a plan needs .blend files: --files A.blend B.blend ...")
    absolute = [str(Path(f).resolve()) for f in files]
    per_file = {path: cameras_of(path, cameras) for path in absolute}
    tasks = sweep.plan_tasks(per_file, frames, groups, methods, bake_args)
    sweep_dir.mkdir(parents=True, exist_ok=True)
    (sweep_dir / sweep.PLAN_NAME).write_text(json.dumps(sweep.plan_dict(tasks, sweep_dir), indent=1))
    return tasks


def begin_task(folder: Path, task_id: str) -> bool:
    """Claim ``folder`` for the task before anything is written.  False: already done (a retry is a
    no-op).  Raises SweepError when the folder holds another task's files (nothing is overwritten)."""
    problem = sweep.claim_problem(folder, task_id)
    if problem is not None:
        raise SweepError(problem)
    if sweep.finished(folder, task_id):
        return False
    held = sweep.claim(folder) or {}
    folder.mkdir(parents=True, exist_ok=True)
    claim = {
        "id": task_id,
        "attempt": int(held.get("attempt", 0)) + 1,
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "host": os.uname().nodename if hasattr(os, "uname") else "",
        "blender": bpy.app.version_string,
    }
    (folder / sweep.CLAIM_NAME).write_text(json.dumps(claim, indent=1))
    return True


def local_prefix() -> list[str]:
    """How this process's own add-on command line is started again: Blender's binary, or (the bpy
    wheel, which has none) the development launcher tools/blender_cli.py with this Python."""
    binary = getattr(bpy.app, "binary_path", "")
    if binary and Path(binary).name.lower().startswith("blender"):
        return [binary, "-b", "--factory-startup", "-c", "pixel_displacement"]
    launcher = Path(__file__).resolve().parent.parent / "tools" / "blender_cli.py"
    return [sys.executable, str(launcher)]


def run_local(tasks: list[Task], sweep_dir: Path, jobs: int, progress=print) -> dict[str, int]:
    """Run the plan's tasks as ``jobs`` local processes (a farm of one machine); each task's output goes
    to SWEEP/logs/<task id>.log.  Returns each task's exit code."""
    prefix = local_prefix()

    logs = sweep_dir / sweep.LOGS_DIR
    logs.mkdir(parents=True, exist_ok=True)

    def one(task: Task) -> tuple[str, int]:
        with open(logs / f"{task.id}.log", "w") as log:
            code = subprocess.call(
                [*prefix, *task.arguments(sweep_dir)], stdout=log, stderr=subprocess.STDOUT
            )
        progress(f"task {task.id}: {'done' if code == 0 else f'exit {code}'}")
        return task.id, code

    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        return dict(pool.map(one, tasks))
