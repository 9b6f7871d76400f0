# SPDX-License-Identifier: GPL-3.0-or-later
"""The sweep's pure half (core/sweep.py): task ids, the plan file, claims, and merging shards, on folders
made by hand (the real bakes are tests/test_sweep.py; a basename of its own, as pytest needs)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from pixel_displacement.core import sweep, sweep_report
from pixel_displacement.core.results import JSON_NAME, SCHEMA_VERSION, MethodResult, Results


def _row(method_id: str, setting: str, time_ms: float, p99: float, chosen_by: str = "") -> dict:
    return MethodResult(
        method=method_id.title(),
        method_id=method_id,
        setting=setting,
        params={},
        label=method_id,
        time_ms=time_ms,
        times_ms=[time_ms],
        backend="OPENGL",
        fetches_per_pixel=1.0,
        iterations_per_pixel=1.0,
        vs_ground_truth={"uv_error_texels": {"p99": p99}},
        vs_reference={"uv_error_texels": {"p99": p99}, "coverage": {"hole_rate": 0.0}},
        chosen_by=chosen_by,
    ).to_dict()


def _plan(tmp_path: Path, files=("/a/x.blend", "/a/y.blend"), cameras=("C1", "C2")) -> list[sweep.Task]:
    tasks = sweep.plan_tasks(
        {f: list(cameras) for f in files}, [None], [("", ())], ("POM:8",), ("--no-cycles",)
    )
    (tmp_path / sweep.PLAN_NAME).write_text(json.dumps(sweep.plan_dict(tasks, tmp_path)))
    return tasks


def _finish(tmp_path: Path, task: sweep.Task, rows: list[dict], **fields) -> None:
    folder = task.folder(tmp_path)
    folder.mkdir(parents=True)
    (folder / sweep.CLAIM_NAME).write_text(json.dumps({"id": task.id}))
    data = Results(scene="S", camera=task.camera, complete=True, methods=[]).to_dict()
    data["methods"] = rows
    data.update(fields)
    (folder / JSON_NAME).write_text(json.dumps(data))


def test_task_ids_are_deterministic_distinct_and_folder_safe():
    a = sweep.task_id("/p/shot 1.blend", "Cam/Main", 12, "")
    assert a == sweep.task_id("/p/shot 1.blend", "Cam/Main", 12, "")
    assert a.startswith("shot_1__Cam_Main__f00012__") and "/" not in a and " " not in a
    others = {
        sweep.task_id("/q/shot 1.blend", "Cam/Main", 12, ""),  # same name, other folder
        sweep.task_id("/p/shot 1.blend", "Cam_Main", 12, ""),  # same slug, other camera
        sweep.task_id("/p/shot 1.blend", "Cam/Main", 13, ""),
        sweep.task_id("/p/shot 1.blend", "Cam/Main", 12, "fast"),
    }
    assert a not in others and len(others) == 4


def test_frames_and_groups_parse_or_say_what_is_allowed():
    assert sweep.parse_frames(["1", "5", "10-12"]) == [1, 5, 10, 11, 12]
    assert sweep.parse_frames([]) == [None]
    with pytest.raises(sweep.SweepError, match="runs upwards"):
        sweep.parse_frames(["12-10"])
    with pytest.raises(sweep.SweepError, match="whole numbers"):
        sweep.parse_frames(["one"])
    assert sweep.parse_groups(["fast=POM:8,PARALLAX", "exact=INTERVAL"]) == [
        ("fast", ("POM:8", "PARALLAX")),
        ("exact", ("INTERVAL",)),
    ]
    with pytest.raises(sweep.SweepError, match="NAME=METHOD"):
        sweep.parse_groups(["POM:8"])
    with pytest.raises(sweep.SweepError, match="must differ"):
        sweep.parse_groups(["a=POM", "a=CELLS"])


def test_the_plan_file_reads_back_the_same_tasks_and_commands(tmp_path):
    tasks = _plan(tmp_path)
    assert len(tasks) == 4
    assert sweep.read_plan(tmp_path) == tasks
    plan = json.loads((tmp_path / sweep.PLAN_NAME).read_text())
    first = plan["tasks"][0]
    assert first["command"].startswith("blender -b -c pixel_displacement bake --blend /a/x.blend --out ")
    folder = str(tmp_path / sweep.TASKS_DIR / tasks[0].id)
    assert first["folder"] == folder
    assert first["arguments"] == [
        "bake", "--blend", "/a/x.blend", "--out", folder, "--sweep-task", tasks[0].id,
        "--camera", "C1", "--methods", "POM:8", "--no-cycles",
    ]  # fmt: skip
    plan["plan_version"] = 99
    (tmp_path / sweep.PLAN_NAME).write_text(json.dumps(plan))
    with pytest.raises(sweep.SweepError, match="version 99"):
        sweep.read_plan(tmp_path)


def test_a_repeated_file_or_camera_is_refused():
    with pytest.raises(sweep.SweepError, match="same"):
        sweep.plan_tasks({"/a/x.blend": ["C", "C"]}, [None], [("", ())])


def test_merge_classifies_every_planned_shard_and_summarises_the_done_ones(tmp_path):
    tasks = _plan(tmp_path)
    _finish(tmp_path, tasks[0], [_row("POM", "8 steps", 2.0, 0.3), _row("CELLS", "exact", 3.0, 0.001)])
    _finish(
        tmp_path,
        tasks[1],
        [
            _row("POM", "8 steps", 4.0, 0.5),
            _row("CELLS", "exact", 5.0, 0.002),
            _row("AUTO", "0.5", 9.0, 0.4, "POM: x"),
        ],
    )
    _finish(tmp_path, tasks[2], [], complete=False, stopped_after="ground truth")
    merged = sweep.merge(tmp_path)
    assert [s.status for s in merged.shards] == ["done", "done", "failed", "missing"]
    assert "stopped after ground truth" in merged.shards[2].why
    assert "never run" in merged.shards[3].why
    summary = sweep.summary(merged)
    by = {m["method_id"]: m for m in summary["methods"]}
    assert by["POM"]["time_ms"]["median"] == 3.0 and by["POM"]["shards"] == 2
    assert by["CELLS"]["p99_uv_error_texels"]["max"] == 0.002
    # POM (3 ms, 0.4) and CELLS (4 ms, 0.0015) are both on the front; AUTO (9 ms, 0.4) is beaten by both.
    assert by["POM"]["on_front"] and by["CELLS"]["on_front"] and not by["AUTO"]["on_front"]
    assert summary["automatic_picks"] == [{"task": tasks[1].id, "method": "Auto (0.5)", "chosen": "POM: x"}]
    # The merged file carries each done shard's results.json exactly as read.
    written = json.loads((tasks[0].folder(tmp_path) / JSON_NAME).read_text())
    assert sweep.merged_dict(merged)["shards"][0]["results"] == written
    page = sweep_report.write(merged, tmp_path).read_text()
    assert tasks[3].id in page and "missing" in page


def test_a_folder_holding_another_tasks_files_is_never_claimed(tmp_path):
    tasks = _plan(tmp_path)
    _finish(tmp_path, tasks[0], [])
    folder = tasks[0].folder(tmp_path)
    assert (
        sweep.claim_problem(folder, tasks[1].id)
        == f"{folder} holds task {tasks[0].id!r}, not {tasks[1].id!r}; nothing was written"
    )
    assert sweep.claim_problem(folder, tasks[0].id) is None and sweep.finished(folder, tasks[0].id)
    stray = tmp_path / "stray"
    stray.mkdir()
    (stray / "render.png").write_text("x")
    assert "no sweep task claims" in sweep.claim_problem(stray, tasks[0].id)
    assert sweep.claim_problem(tmp_path / "new", tasks[0].id) is None


def test_a_schema_from_another_version_and_a_cut_file_are_failed_with_why(tmp_path):
    tasks = _plan(tmp_path)
    _finish(tmp_path, tasks[0], [], schema_version=SCHEMA_VERSION + 1)
    _finish(tmp_path, tasks[1], [])
    path = tasks[1].folder(tmp_path) / JSON_NAME
    path.write_text(path.read_text()[:15])
    merged = sweep.merge(tmp_path)
    assert f"schema version {SCHEMA_VERSION + 1}" in merged.shards[0].why
    assert "cut short" in merged.shards[1].why
