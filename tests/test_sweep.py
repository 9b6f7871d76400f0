# SPDX-License-Identifier: GPL-3.0-or-later
"""A bake sweep as a farm runs it: planned into tasks, run as local processes, retried, killed, merged.

The tasks run as separate processes through the development launcher (tools/blender_cli.py), the same
command lines a farm's workers run with ``blender -b -c pixel_displacement``.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import bpy
import numpy as np
import pytest
from pixel_displacement import cli
from pixel_displacement.bake import demo_scenes
from pixel_displacement.core import sweep
from pixel_displacement.core.results import JSON_NAME, SCHEMA_VERSION

pytestmark = pytest.mark.compat

REPO = Path(__file__).resolve().parents[1]
LAUNCHER = [sys.executable, os.fspath(REPO / "tools" / "blender_cli.py")]
# Small and quick: two methods, no Cycles, one repeat (times are not compared, only the figures).
BAKE = ["--methods", "CELLS", "POM:8", "--resolution", "40x24", "--repeats", "1", "--no-cycles"]
TIME_FIELDS = {"time_ms", "times_ms", "seconds", "build_seconds"}


def _two_camera_file(path: Path, pattern: str, tilt: float) -> None:
    """A displaced quad seen by two cameras, saved as ``path``."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    image = demo_scenes.height_image(f"h_{pattern}", pattern, 32)
    image.pack()
    obj = demo_scenes._grid_object("plane", 1, 1, (2.0, 2.0), (1.0, 1.0))
    obj.data.materials.append(demo_scenes.displacement_material(f"m_{pattern}", image, 0.1))
    scene.collection.objects.link(obj)
    for name, x in (("CamA", 0.0), ("CamB", 0.6)):
        cam = bpy.data.objects.new(name, bpy.data.cameras.new(name))
        cam.location = (x, -3.0, 2.0)
        cam.rotation_euler = (np.radians(tilt), 0.0, 0.0)
        scene.collection.objects.link(cam)
        scene.camera = cam
    bpy.ops.wm.save_as_mainfile(filepath=str(path))


@pytest.fixture(scope="module")
def three_files(tmp_path_factory) -> list[Path]:
    folder = tmp_path_factory.mktemp("files")
    files = []
    for pattern, tilt in (("bricks", 55.0), ("spikes", 60.0), ("steps", 50.0)):
        path = folder / f"{pattern}.blend"
        _two_camera_file(path, pattern, tilt)
        files.append(path)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return files


def _without_times(value):
    if isinstance(value, dict):
        return {k: _without_times(v) for k, v in value.items() if k not in TIME_FIELDS}
    if isinstance(value, list):
        return [_without_times(v) for v in value]
    return value


def _plan(sweep_dir: Path, files: list[Path], *extra: str) -> int:
    return cli.main(
        [
            "bake",
            "--plan",
            "--out",
            str(sweep_dir),
            "--files",
            *map(str, files),
            "--cameras",
            "ALL",
            *BAKE,
            *extra,
        ]
    )


def test_a_sweep_of_three_files_and_two_cameras_runs_as_six_shards_and_merges_as_single_bakes(
    addon, gpu_info, three_files, tmp_path, capsys
):
    sweep_dir = tmp_path / "sweep"
    code = _plan(sweep_dir, three_files, "--jobs", "2")
    out = capsys.readouterr()
    assert code == 0, out.out + out.err
    tasks = sweep.read_plan(sweep_dir)
    assert len(tasks) == 6 and {t.camera for t in tasks} == {"CamA", "CamB"}
    assert "merged 6 of 6 shards" in out.out
    merged = json.loads((sweep_dir / "merged" / "sweep.json").read_text())
    assert merged["summary"]["shards_done"] == 6 and not merged["summary"]["not_done"]
    assert (sweep_dir / "merged" / "report.html").is_file()
    methods = {m["method_id"] for m in merged["summary"]["methods"]}
    assert methods == {"CELLS", "POM"}

    # Each shard's figures equal a single bake of the same file and camera, run on its own.
    task = tasks[3]
    single = tmp_path / "single"
    args = ["bake", "--blend", task.blend, "--out", str(single), "--camera", task.camera, *BAKE]
    result = subprocess.run([*LAUNCHER, *args], capture_output=True, text=True, timeout=600, check=False)
    assert result.returncode == 0, result.stdout + result.stderr
    alone = json.loads((single / JSON_NAME).read_text())
    shard = next(s for s in merged["shards"] if s["task"]["id"] == task.id)["results"]
    assert _without_times(shard["methods"]) == _without_times(alone["methods"])
    assert shard["camera"] == alone["camera"] == task.camera

    # A retry of a finished task is a no-op: its folder is left as it is.
    before = {p.name: p.stat().st_mtime_ns for p in task.folder(sweep_dir).iterdir()}
    assert cli.main(task.arguments(sweep_dir)) == 0
    assert "already done" in capsys.readouterr().out
    assert {p.name: p.stat().st_mtime_ns for p in task.folder(sweep_dir).iterdir()} == before


def test_a_shard_killed_half_way_is_listed_missing_and_the_rest_merge(
    addon, gpu_info, three_files, tmp_path, capsys
):
    sweep_dir = tmp_path / "sweep"
    assert _plan(sweep_dir, three_files[:1]) == 0
    capsys.readouterr()
    first, second = sweep.read_plan(sweep_dir)
    done = subprocess.run(
        [*LAUNCHER, *first.arguments(sweep_dir)], capture_output=True, timeout=600, check=False
    )
    assert done.returncode == 0, done.stdout + done.stderr
    # The second task is killed as soon as it has claimed its folder, long before its bake can finish.
    proc = subprocess.Popen([*LAUNCHER, *second.arguments(sweep_dir)], stdout=subprocess.DEVNULL)
    claim = second.folder(sweep_dir) / sweep.CLAIM_NAME
    deadline = time.monotonic() + 300
    while not claim.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert claim.exists() and not (second.folder(sweep_dir) / JSON_NAME).exists()

    assert cli.main(["bake-merge", str(sweep_dir)]) == 1  # partial: merged, and the exit code says so
    captured = capsys.readouterr()
    assert "merged 1 of 2 shards" in captured.out
    assert second.id in captured.err and "missing" in captured.err
    merged = json.loads((sweep_dir / "merged" / "sweep.json").read_text())
    assert [s["status"] for s in merged["shards"]] == ["done", "missing"]
    assert second.id in (sweep_dir / "merged" / "report.html").read_text()

    # Run again, the killed task completes in its own folder and the sweep merges whole.
    again = subprocess.run(
        [*LAUNCHER, *second.arguments(sweep_dir)], capture_output=True, timeout=600, check=False
    )
    assert again.returncode == 0, again.stdout + again.stderr
    assert cli.main(["bake-merge", str(sweep_dir)]) == 0
    assert json.loads(claim.read_text())["attempt"] == 2


def test_bad_shards_are_named_with_why_and_nothing_outside_the_sweep_is_written(
    addon, gpu_info, three_files, tmp_path, capsys
):
    sweep_dir = tmp_path / "sweep"
    assert _plan(sweep_dir, three_files) == 0
    capsys.readouterr()
    tasks = sweep.read_plan(sweep_dir)
    good = {"schema_version": SCHEMA_VERSION, "complete": True, "methods": []}
    shapes = {
        0: {**good, "schema_version": SCHEMA_VERSION + 1},  # another schema version
        1: None,  # results.json cut short
        2: good,  # fine, and claimed again by a copy below
    }
    for index, data in shapes.items():
        folder = tasks[index].folder(sweep_dir)
        folder.mkdir(parents=True)
        (folder / sweep.CLAIM_NAME).write_text(json.dumps({"id": tasks[index].id}))
        text = json.dumps(data) if data is not None else json.dumps(good)[:20]
        (folder / JSON_NAME).write_text(text)
    copy = sweep_dir / sweep.TASKS_DIR / "copy_of_task_2"
    copy.mkdir()
    (copy / sweep.CLAIM_NAME).write_text(json.dumps({"id": tasks[2].id}))
    listing = {p for p in tmp_path.rglob("*")}

    assert cli.main(["bake-merge", str(sweep_dir)]) == 1
    err = capsys.readouterr().err
    assert f"schema version {SCHEMA_VERSION + 1}" in err
    assert "cut short" in err
    assert f"task {tasks[2].id} is claimed by 2 folders" in err
    written = {p for p in tmp_path.rglob("*")} - listing
    assert written and all(sweep.MERGED_DIR in p.relative_to(sweep_dir).parts for p in written)

    # A task never writes into a folder that another task's claim holds.
    wrong = [
        "bake",
        "--blend",
        tasks[3].blend,
        "--out",
        str(tasks[0].folder(sweep_dir)),
        "--sweep-task",
        tasks[3].id,
    ]
    assert cli.main([*wrong, *BAKE]) == 2
    assert f"holds task {tasks[0].id!r}" in capsys.readouterr().err
    assert (
        json.loads((tasks[0].folder(sweep_dir) / JSON_NAME).read_text())["schema_version"]
        == SCHEMA_VERSION + 1
    )


def test_a_plan_refuses_a_camera_the_file_lacks_and_a_file_that_is_not_a_blend(
    addon, three_files, tmp_path, capsys
):
    assert (
        cli.main(
            [
                "bake",
                "--plan",
                "--out",
                str(tmp_path / "s"),
                "--files",
                str(three_files[0]),
                "--cameras",
                "Nope",
            ]
        )
        == 2
    )
    assert "no camera named Nope; cameras: CamA, CamB" in capsys.readouterr().err
    text = tmp_path / "notes.txt"
    text.write_text("x")
    assert cli.main(["bake", "--plan", "--out", str(tmp_path / "s"), "--files", str(text)]) == 2
    assert "is not a .blend file" in capsys.readouterr().err
    assert not (tmp_path / "s" / sweep.PLAN_NAME).exists()
