# SPDX-License-Identifier: GPL-3.0-or-later
"""A bake sweep split into farm tasks, and their results merged back: pure logic, no Blender.

A sweep is files x cameras x frames (x method groups).  Each task is one ``bake`` command line that
writes only into its own folder, ``SWEEP/tasks/<task id>/``; its id is a function of the task alone (the
.blend's absolute path, camera, frame and group), so a plan made twice names the same folders, and a
farm may run, retry or re-order tasks freely.  A task folder holds the bake's files plus ``task.json``,
the claim: which task wrote it.  ``merge`` reads every planned folder and classifies it (done, missing,
failed, with the reason); a partial sweep merges, and nothing it cannot read is dropped silently.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import shlex
import statistics
from dataclasses import asdict, dataclass, field
from pathlib import Path

from .comparison import pareto_front
from .results import JSON_NAME, SCHEMA_VERSION, Results

PLAN_NAME = "plan.json"
TASKS_DIR = "tasks"
CLAIM_NAME = "task.json"
MERGED_DIR = "merged"
LOGS_DIR = "logs"  # a local run's output per task (a farm keeps its own)
PLAN_VERSION = 1
# How the add-on's command line is started on a farm worker (a farm may put its own Blender first).
FARM_PREFIX = ("blender", "-b", "-c", "pixel_displacement")


class SweepError(ValueError):
    """Bad sweep input: the message says what is wrong and what is allowed."""


@dataclass(frozen=True)
class Task:
    """One farm task: one bake of one camera at one frame of one file (optionally one method group)."""

    id: str
    blend: str  # absolute path of the .blend file
    camera: str  # object name; "" for the file's scene camera
    frame: int | None  # None: the frame the file was saved at
    methods: tuple[str, ...]  # the bake's --methods; () for its default plan
    group: str  # the method group's name ("" when the sweep is not split by method)
    bake_args: tuple[str, ...]  # every other bake option, the same for every task

    def folder(self, sweep: Path) -> Path:
        return Path(sweep) / TASKS_DIR / self.id

    def arguments(self, sweep: Path) -> list[str]:
        """The add-on's ``bake`` arguments for this task (after ``-c pixel_displacement``)."""
        args = ["bake", "--blend", self.blend, "--out", str(self.folder(sweep)), "--sweep-task", self.id]
        if self.camera:
            args += ["--camera", self.camera]
        if self.frame is not None:
            args += ["--frame", str(self.frame)]
        if self.methods:
            args += ["--methods", *self.methods]
        return args + list(self.bake_args)

    def command(self, sweep: Path, prefix: tuple[str, ...] = FARM_PREFIX) -> list[str]:
        return [*prefix, *self.arguments(sweep)]


def _slug(text: str) -> str:
    """A folder-safe form of a name (letters, digits, '-', '_', '.'); never empty."""
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("._") or "_"


def task_id(blend: str, camera: str, frame: int | None, group: str) -> str:
    """Deterministic and unique per task: readable parts plus a short hash of the exact values."""
    exact = json.dumps([blend, camera, frame, group])
    digest = hashlib.sha256(exact.encode()).hexdigest()[:8]
    parts = [Path(blend).stem, camera or "scene-camera", "saved-frame" if frame is None else f"f{frame:05d}"]
    if group:
        parts.append(group)
    return "__".join(_slug(p) for p in parts) + f"__{digest}"


def parse_frames(items: list[str]) -> list[int | None]:
    """``1 5 10-12`` -> [1, 5, 10, 11, 12]; () -> [None] (the file's own frame)."""
    frames: list[int | None] = []
    for item in items:
        match = re.fullmatch(r"(-?\d+)(?:-(-?\d+))?", item.strip())
        if not match:
            raise SweepError(f"frames are whole numbers or ranges such as 10-20, got {item!r}")
        start = int(match.group(1))
        end = int(match.group(2)) if match.group(2) is not None else start
        if end < start:
            raise SweepError(f"a frame range runs upwards (10-20), got {item!r}")
        frames.extend(range(start, end + 1))
    return frames or [None]


def parse_groups(items: list[str]) -> list[tuple[str, tuple[str, ...]]]:
    """``fast=POM:8,PARALLAX exact=INTERVAL`` -> named method groups; () -> one group, the default plan."""
    groups = []
    for item in items:
        name, sep, methods = item.partition("=")
        if not sep or not name or not methods:
            raise SweepError(
                f"a method group is NAME=METHOD[,METHOD...], such as exact=INTERVAL,MAXMIP; got {item!r}"
            )
        groups.append((name, tuple(m for m in methods.split(",") if m)))
    names = [n for n, _ in groups]
    if len(set(names)) != len(names):
        raise SweepError(f"method group names must differ, got {' '.join(names)}")
    return groups or [("", ())]


def plan_tasks(
    cameras_per_file: dict[str, list[str]],
    frames: list[int | None],
    groups: list[tuple[str, tuple[str, ...]]],
    methods: tuple[str, ...] = (),
    bake_args: tuple[str, ...] = (),
) -> list[Task]:
    """Every task of the sweep, in a stable order (file, camera, frame, group)."""
    tasks = []
    for blend, cameras in cameras_per_file.items():
        for camera in cameras:
            for frame in frames:
                for group, group_methods in groups:
                    tasks.append(
                        Task(
                            id=task_id(blend, camera, frame, group),
                            blend=blend,
                            camera=camera,
                            frame=frame,
                            methods=group_methods or methods,
                            group=group,
                            bake_args=bake_args,
                        )
                    )
    ids = [t.id for t in tasks]
    if len(set(ids)) != len(ids):
        raise SweepError("two tasks of the plan are the same (a file, camera or frame given twice)")
    return tasks


def plan_dict(tasks: list[Task], sweep: Path, prefix: tuple[str, ...] = FARM_PREFIX) -> dict:
    """plan.json: the tasks, each with its folder and its farm command line."""
    return {
        "plan_version": PLAN_VERSION,
        "results_schema_version": SCHEMA_VERSION,
        "sweep": str(sweep),
        "tasks": [
            {
                **asdict(t),
                "folder": str(t.folder(sweep)),
                "arguments": t.arguments(sweep),
                "command": shlex.join(t.command(sweep, prefix)),
            }
            for t in tasks
        ],
    }


def tasks_from_plan(plan: dict) -> list[Task]:
    if plan.get("plan_version") != PLAN_VERSION:
        raise SweepError(
            f"{PLAN_NAME} is version {plan.get('plan_version')!r}; this extension reads version {PLAN_VERSION}: "
            "make the plan again with this version"
        )
    names = {f for f in Task.__dataclass_fields__}
    out = []
    for item in plan.get("tasks", []):
        values = {k: v for k, v in item.items() if k in names}
        values["methods"] = tuple(values.get("methods", ()))
        values["bake_args"] = tuple(values.get("bake_args", ()))
        out.append(Task(**values))
    return out


def read_plan(sweep: Path) -> list[Task]:
    path = Path(sweep) / PLAN_NAME
    try:
        plan = json.loads(path.read_text())
    except FileNotFoundError:
        raise SweepError(f"{path} not found: is {sweep} a sweep folder (made by bake --plan)?") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise SweepError(f"{path} cannot be read as JSON ({error})") from None
    return tasks_from_plan(plan)


# ---- a task's claim on its folder ------------------------------------------------------------------


def claim(folder: Path) -> dict | None:
    """The folder's task.json, or None when there is none (an unreadable one reads as {})."""
    path = Path(folder) / CLAIM_NAME
    if not path.is_file():
        return None
    try:
        value = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError):
        return {}
    return value if isinstance(value, dict) else {}


def claim_problem(folder: Path, wanted_id: str) -> str | None:
    """Why this task may not write into ``folder`` (it holds another task's files), or None."""
    held = claim(folder)
    if held is None:
        if Path(folder).is_dir() and any(Path(folder).iterdir()):
            return f"{folder} already holds files that no sweep task claims; choose an empty folder"
        return None
    if held.get("id") != wanted_id:
        return f"{folder} holds task {held.get('id')!r}, not {wanted_id!r}; nothing was written"
    return None


def finished(folder: Path, wanted_id: str) -> bool:
    """True when the folder holds this task's complete results of this schema (a retry is a no-op)."""
    if claim_problem(folder, wanted_id) is not None or claim(folder) is None:
        return False
    status, _ = read_shard(folder)
    return status == "done"


# ---- merging ----------------------------------------------------------------------------------------


def read_shard(folder: Path) -> tuple[str, dict | str]:
    """("done", the results.json as read) or (status, why) with status "missing" or "failed"."""
    path = Path(folder) / JSON_NAME
    if not Path(folder).is_dir():
        return "missing", "its folder does not exist (never run, or not copied back from the farm)"
    if not path.is_file():
        return "missing", f"no {JSON_NAME} (killed, or still running)"
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        return "failed", f"{JSON_NAME} is cut short or not JSON ({error.__class__.__name__}: {error})"
    if not isinstance(data, dict):
        return "failed", f"{JSON_NAME} holds no results object"
    version = data.get("schema_version", 0)
    if version != SCHEMA_VERSION:
        return "failed", (
            f"{JSON_NAME} has schema version {version}; this extension reads version {SCHEMA_VERSION} "
            "(bake it again with this version)"
        )
    if not data.get("complete"):
        after = f" after {data['stopped_after']}" if data.get("stopped_after") else ""
        return "failed", f"the bake stopped{after} (incomplete results)"
    return "done", data


@dataclass
class Shard:
    task: Task
    status: str  # done, missing, failed
    why: str = ""
    data: dict | None = None  # the shard's results.json exactly as read (done shards only)

    @property
    def results(self) -> Results | None:
        return Results.from_dict(self.data) if self.data is not None else None


@dataclass
class Merged:
    shards: list[Shard]
    problems: list[str] = field(default_factory=list)  # duplicate claims, stray folders

    @property
    def done(self) -> list[Shard]:
        return [s for s in self.shards if s.status == "done"]

    @property
    def not_done(self) -> list[Shard]:
        return [s for s in self.shards if s.status != "done"]


def merge(sweep: Path) -> Merged:
    """Read every planned task's folder; list folders that claim a task twice or that the plan lacks."""
    sweep = Path(sweep)
    tasks = read_plan(sweep)
    planned = {t.id for t in tasks}
    problems = []
    claims: dict[str, list[Path]] = {}
    tasks_dir = sweep / TASKS_DIR
    for folder in sorted(tasks_dir.iterdir()) if tasks_dir.is_dir() else []:
        held = claim(folder)
        if held is None:
            continue
        claims.setdefault(str(held.get("id")), []).append(folder)
        if held.get("id") not in planned:
            problems.append(
                f"{folder.name}: claims task {held.get('id')!r}, which the plan does not hold; left out"
            )
    shards = []
    for task in tasks:
        folder = task.folder(sweep)
        others = [f for f in claims.get(task.id, []) if f != folder]
        if others:
            problems.append(
                f"task {task.id} is claimed by {len(others) + 1} folders ({', '.join(f.name for f in others)} "
                f"besides its own): only its own folder, {folder.name}, is merged"
            )
        held = claim(folder)
        if held is not None and held.get("id") != task.id:
            shards.append(Shard(task, "failed", f"its folder holds task {held.get('id')!r}, not this one"))
            continue
        status, value = read_shard(folder)
        if status == "done":
            shards.append(Shard(task, status, data=value))
        else:
            shards.append(Shard(task, status, str(value)))
    return Merged(shards, problems)


def _quantiles(values: list[float]) -> dict:
    finite = sorted(v for v in values if v is not None and math.isfinite(v))
    if not finite:
        return {"n": 0}
    return {"n": len(finite), "min": finite[0], "median": statistics.median(finite), "max": finite[-1]}


def summary(merged: Merged) -> dict:
    """Across the sweep: each method setting's time and error over the shards, their Pareto front, and
    what the Automatic method picked in each shard."""
    by_label: dict[str, dict] = {}
    picks = []
    for shard in merged.done:
        for row in shard.results.rows:
            key = f"{row.method} ({row.setting})"
            entry = by_label.setdefault(
                key,
                {"method": row.method, "method_id": row.method_id, "setting": row.setting, "t": [], "e": []},
            )
            entry["t"].append(row.time_ms)
            entry["e"].append(row.p99_vs_reference)
            if row.chosen_by:
                picks.append({"task": shard.task.id, "method": key, "chosen": row.chosen_by})
    methods = []
    for label, entry in by_label.items():
        time, error = _quantiles(entry["t"]), _quantiles(entry["e"])
        methods.append(
            {
                "label": label,
                "method": entry["method"],
                "method_id": entry["method_id"],
                "setting": entry["setting"],
                "shards": len(entry["t"]),
                "time_ms": time,
                "p99_uv_error_texels": error,
            }
        )
    points = [
        {"time_ms": m["time_ms"]["median"], "error": m["p99_uv_error_texels"]["median"]}
        for m in methods
        if m["time_ms"].get("n") and m["p99_uv_error_texels"].get("n")
    ]
    scored = [m for m in methods if m["time_ms"].get("n") and m["p99_uv_error_texels"].get("n")]
    front = {scored[i]["label"] for i in pareto_front(points)}
    for m in methods:
        m["on_front"] = m["label"] in front
    return {
        "shards_planned": len(merged.shards),
        "shards_done": len(merged.done),
        "not_done": [{"task": s.task.id, "status": s.status, "why": s.why} for s in merged.not_done],
        "problems": list(merged.problems),
        "methods": methods,
        "automatic_picks": picks,
    }


def merged_dict(merged: Merged) -> dict:
    """merged/sweep.json: the summary, then every shard's task and, when done, its results verbatim."""
    return {
        "plan_version": PLAN_VERSION,
        "results_schema_version": SCHEMA_VERSION,
        "summary": summary(merged),
        "shards": [
            {
                "task": asdict(s.task),
                "status": s.status,
                "why": s.why,
                "results": s.data,
            }
            for s in merged.shards
        ],
    }
