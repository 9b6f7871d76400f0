# SPDX-License-Identifier: GPL-3.0-or-later
"""The results.json schema (core/results.py): what the bake writes reads back the same, and the readers
take a file written by a stopped bake or before the schema had a version."""

from __future__ import annotations

import json

from pixel_displacement.core import report
from pixel_displacement.core.results import (
    METHOD_FILE_KINDS,
    SCHEMA_VERSION,
    GroundTruthResult,
    MethodResult,
    Results,
)


def _row(method: str, time_ms: float, p99: float) -> MethodResult:
    metrics = {
        "uv_error_texels": {"p99": p99},
        "coverage": {"hole_rate": 0.0, "holes": 0, "extra": 0},
        "depth_error_relative": {"p99": 0.01},
    }
    return MethodResult(
        method=method,
        method_id=method.upper(),
        setting="default",
        params={"steps": 8},
        label=method,
        time_ms=time_ms,
        times_ms=[time_ms],
        backend="OPENGL",
        fetches_per_pixel=3.0,
        iterations_per_pixel=2.0,
        vs_ground_truth=metrics,
        vs_reference=metrics,
        image_test={"passed": True, "fail_percent": 0.0},
        files={kind: f"{method}_{kind}.png" for kind in METHOD_FILE_KINDS},
    )


def _results() -> Results:
    return Results(
        scene="Scene",
        camera="Camera",
        width=64,
        height=48,
        backend="OPENGL",
        renderer="llvmpipe",
        blender="5.2",
        fail_threshold=0.016,
        fail_percent=1.0,
        surfaces=["Plane / Mat"],
        surface_models={"Plane / Mat": {"model": "flat", "faces": 2}},
        ground_truth=GroundTruthResult(
            triangles=8, time_ms=5.0, image="ground_truth.png", depth="ground_truth_depth.exr"
        ),
        methods=[_row("pom", 2.0, 0.3), _row("relief", 1.0, 2.0)],
        cycles={},
        warnings=["a warning"],
        seconds=1.5,
        complete=True,
    )


def test_results_read_back_as_written(tmp_path):
    results = _results()
    report.write_results(tmp_path, results)
    data = json.loads((tmp_path / "results.json").read_text())
    assert data["schema_version"] == SCHEMA_VERSION and data["complete"] is True
    assert data["methods"][0]["files"]["sheet"] == "pom_sheet.png"
    assert Results.from_dict(data) == results
    assert (tmp_path / "results.csv").read_text().count("\n") == 3  # header and one row per method


def test_a_stopped_bake_writes_only_what_it_reached_and_the_report_reads_it():
    stopped = Results(warnings=["w"], complete=False, stopped_after="nothing")
    assert stopped.to_dict() == {
        "warnings": ["w"],
        "complete": False,
        "stopped_after": "nothing",
        "schema_version": SCHEMA_VERSION,
    }
    assert report.incomplete_html(stopped.to_dict()) == report.incomplete_html(stopped)
    assert "stopped</b> after: nothing" in report.incomplete_html(stopped)


def test_the_report_reads_a_dict_and_the_object_alike():
    results = _results()
    assert report.report_html(results) == report.report_html(json.loads(json.dumps(results.to_dict())))
    assert report.recommend(results.rows).method == "pom"  # relief is faster but past half a texel
    unversioned = {k: v for k, v in results.to_dict().items() if k != "schema_version"}
    assert Results.from_dict(unversioned).schema_version == 0
