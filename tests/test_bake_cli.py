# SPDX-License-Identifier: GPL-3.0-or-later
"""The bake as a batch user and an artist meet it: paths, arguments, missing pieces, cancelling."""

from __future__ import annotations

import json
import sys

import bpy
import numpy as np
import pytest
from pixel_displacement import cli
from pixel_displacement.bake import demo_scenes, result_images
from pixel_displacement.bake import job as bake_job
from pixel_displacement.core import bake_plan, report

pytestmark = pytest.mark.compat

FAST = ["--methods", "BUMP", "--resolution", "48x32", "--repeats", "1", "--no-cycles"]


def tiny_scene(map_size: int = 32) -> bpy.types.Scene:
    """One displaced quad and a camera looking down at it, in an empty file."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    image = demo_scenes.height_image("tiny", "bricks", map_size)
    obj = demo_scenes._grid_object("tiny_plane", 1, 1, (2.0, 2.0), (1.0, 1.0))
    obj.name = "Plane"
    obj.data.materials.append(demo_scenes.displacement_material("tiny", image, 0.1))
    scene.collection.objects.link(obj)
    cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    cam.location = (0.0, -3.0, 2.0)
    cam.rotation_euler = (np.radians(55.0), 0.0, 0.0)
    scene.collection.objects.link(cam)
    scene.camera = cam
    return scene


def test_a_double_slash_folder_is_next_to_the_blend_file_and_nothing_else_is_written(
    addon, gpu_info, tmp_path, capsys
):
    tiny_scene()
    blend = tmp_path / "shot.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    code = cli.main(["bake", "--out", "//pdrep", *FAST])
    assert code == 0, capsys.readouterr().err
    assert (tmp_path / "pdrep" / "report.html").is_file()
    assert {p.name for p in tmp_path.iterdir()} == {"shot.blend", "pdrep"}


def test_a_double_slash_folder_in_an_unsaved_file_is_refused(addon, gpu_info, tmp_path, capsys):
    tiny_scene()
    assert cli.main(["bake", "--out", "//pdrep", *FAST]) == 2
    assert "not saved" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("args", "allowed"),
    [
        (["--texels-per-segment", "0"], "above 0"),
        (["--texels-per-segment", "-1"], "above 0"),
        (["--methods", "POM:0"], f"1 to {bake_plan.MAX_STEPS}"),
        (["--methods", "POM:100000"], f"1 to {bake_plan.MAX_STEPS}"),
        (["--methods", "POM:2.5"], "whole number"),
        (["--cycles-samples", "-1"], "0 (skip Cycles) or more"),
        (["--repeats", "0"], "at least 1"),
    ],
)
def test_bad_arguments_are_refused_saying_what_is_allowed(addon, tmp_path, capsys, args, allowed):
    base = ["bake", "--out", str(tmp_path / "r"), "--methods", "BUMP"]
    assert cli.main(base + args) == 2
    assert allowed in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_the_step_cap_is_stated_and_applies_to_the_operator_too():
    options = bake_job.BakeOptions(
        out_dir="x", plan=[bake_plan.PlanEntry("POM", "huge", {"steps": 100000})], texels_per_segment=0.0
    )
    problems = options.problems()
    assert any("texels per segment" in p for p in problems)
    assert any(str(bake_plan.MAX_STEPS) in p and "second" in p for p in problems)
    assert bake_plan.parse_methods([f"POM:{bake_plan.MAX_STEPS}"])[0].params["steps"] == bake_plan.MAX_STEPS


def test_a_camera_name_that_is_not_a_camera_says_what_it_is(addon, gpu_info, tmp_path, capsys):
    tiny_scene()
    assert cli.main(["bake", "--out", str(tmp_path), "--camera", "Plane", *FAST]) == 1
    err = capsys.readouterr().err
    assert "'Plane' is a Mesh object, not a camera" in err and "cameras: cam" in err
    assert not (
        tmp_path / "report.html"
    ).exists()  # refused before any work: no report, not even an incomplete one


def test_zero_cycles_samples_skips_cycles_as_the_operator_does(addon, gpu_info, tmp_path, capsys):
    tiny_scene()
    fast = [a for a in FAST if a != "--no-cycles"]
    assert cli.main(["bake", "--out", str(tmp_path), *fast, "--cycles-samples", "0"]) == 0, (
        capsys.readouterr().err
    )
    assert not (tmp_path / "cycles.png").exists()
    assert (tmp_path / "report.html").is_file()


def test_missing_openimageio_is_found_before_the_ground_truth_is_built(
    addon, gpu_info, tmp_path, monkeypatch
):
    scene = tiny_scene()
    monkeypatch.setitem(sys.modules, "OpenImageIO", None)  # `import OpenImageIO` now raises ImportError
    job = bake_job.BakeJob(
        scene,
        bake_job.BakeOptions(
            out_dir=tmp_path / "r", plan=bake_plan.parse_methods(["BUMP"]), resolution=(48, 32), cycles=False
        ),
    )
    with pytest.raises(bake_job.BakeError, match="OpenImageIO"):
        next(job.steps())
    assert not hasattr(job, "gt")
    assert not (tmp_path / "r").exists()


def _recipe(target: str) -> list[str]:
    from pathlib import Path

    lines = (Path(__file__).resolve().parents[1] / "Makefile").read_text().splitlines()
    start = lines.index(next(line for line in lines if line.startswith(f"{target}:")))
    body = []
    for line in lines[start + 1 :]:
        if not line.startswith("\t"):
            break
        body += line.split()
    return body


def test_make_demo_writes_only_under_out_and_make_docs_regenerates_the_readme_images():
    demo, docs = _recipe("demo"), _recipe("docs")
    assert "--docs" not in demo
    assert demo[demo.index("--out") + 1].startswith("out/")
    assert docs[docs.index("--docs") + 1] == "docs" and docs[docs.index("--out") + 1].startswith("out/")


def _job(scene, out, **options) -> bake_job.BakeJob:
    return bake_job.BakeJob(
        scene,
        bake_job.BakeOptions(
            out_dir=out,
            plan=bake_plan.parse_methods(["BUMP"]),
            resolution=(48, 32),
            cycles=False,
            repeats=1,
            **options,
        ),
    )


def test_a_ground_truth_capped_below_the_map_is_stated_and_its_figures_marked(
    addon, gpu_info, tmp_path, capsys
):
    """1024 texels on one quad ask level 1449 (the diagonal), 4.2M triangles; within a budget of 100,000 the
    mesh is diced coarser, and the CLI and report say by how much."""
    tiny_scene(1024)
    assert cli.main(["bake", "--out", str(tmp_path), *FAST, "--max-triangles", "100000"]) == 0
    err = capsys.readouterr().err
    assert "coarser than asked: level" in err and "where 1449 would give" in err and "100,000" in err
    results = json.loads((tmp_path / "results.json").read_text())
    capped = results["ground_truth"]["coarser_than_asked"]
    (c,) = capped.values()
    assert c["level"] < 1449 == c["needed_level"] and c["needed_triangles"] > 100_000
    assert results["complete"] is True and results["ground_truth"]["triangles"] <= 100_000
    html = (tmp_path / "report.html").read_text()
    assert "coarser than asked" in html and f"{report.LIMITED_MARK}</td>" in html


def test_a_ground_truth_at_full_resolution_is_not_marked(addon, gpu_info, tmp_path):
    tiny_scene(32)
    assert cli.main(["bake", "--out", str(tmp_path), *FAST]) == 0
    assert json.loads((tmp_path / "results.json").read_text())["ground_truth"]["coarser_than_asked"] == {}
    assert report.LIMITED_MARK not in (tmp_path / "report.html").read_text()


def test_the_ground_truth_built_in_chunks_is_the_same_mesh(gpu_info):
    from pixel_displacement.core import height_maps, heightfield
    from pixel_displacement.render import ground_truth
    from test_bake import VIEW, _plane

    _, src = _plane(heightfield.from_raw(height_maps.make("rock_noise", 16), "REPEAT"))
    src = ground_truth.GroundTruthSource(src.surface, src.mesh, np.eye(4), src.displacement_range)
    whole = ground_truth.build_ground_truth([src], VIEW, level=16)
    steps = ground_truth.build_ground_truth_steps([src], VIEW, level=16, chunk_triangles=256)
    fractions = []
    while True:
        try:
            fractions.append(next(steps))
        except StopIteration as done:
            chunked = done.value
            break
    assert len(fractions) == 2 and fractions[-1] == 1.0  # two base triangles of 256 micro-triangles each
    a, b = whole.meshes[0][1], chunked.meshes[0][1]
    assert np.array_equal(a.position, b.position) and np.array_equal(a.indices, b.indices)
    assert np.abs(a.normal - b.normal).max() < 1e-6  # seams welded across chunks as in one build


def test_a_bake_stopped_part_way_never_reads_as_complete(addon, gpu_info, tmp_path):
    scene = tiny_scene()
    out = tmp_path / "r"
    bake_job.run_all(scene, _job(scene, out).options, progress=lambda text: None)
    assert json.loads((out / "results.json").read_text())["complete"] is True
    steps = _job(scene, out).steps()
    next(steps)  # inside the ground-truth build
    steps.close()  # what Esc does
    assert json.loads((out / "results.json").read_text())["complete"] is False
    assert "Incomplete bake" in (out / "report.html").read_text()


def test_the_report_links_every_file_it_wrote(addon, gpu_info, tmp_path):
    scene = tiny_scene()
    results = bake_job.run_all(scene, _job(scene, tmp_path).options, progress=lambda text: None)
    html = (tmp_path / "report.html").read_text()
    written = {p.name for p in tmp_path.iterdir()} - {"report.html"}
    assert {name for _, name in report.written_files(results)} == written
    for name in written:
        assert f"href='{name}'" in html


def test_the_cycles_reference_states_what_it_changed_on_its_copies(addon, gpu_info, tmp_path, capsys):
    from test_bake import _snapshot

    tiny_scene()
    mat = bpy.data.materials[0]
    mat.displacement_method = "BUMP"
    before = _snapshot()
    handlers = (len(bpy.app.handlers.render_cancel), len(bpy.app.handlers.render_complete))
    fast = [a for a in FAST if a != "--no-cycles"]
    assert cli.main(["bake", "--out", str(tmp_path), *fast, "--cycles-samples", "1"]) == 0, (
        capsys.readouterr().err
    )
    assert _snapshot() == before and mat.displacement_method == "BUMP"
    # The handlers that tell a finished render from a cancelled one are gone again.
    assert (len(bpy.app.handlers.render_cancel), len(bpy.app.handlers.render_complete)) == handlers
    cycles = json.loads((tmp_path / "results.json").read_text())["cycles"]
    assert (
        f"copy of material {mat.name!r}: Displacement method Bump Only -> Displacement Only"
        in cycles["changed_on_copies"]
    )
    assert "RenderSettings.engine" in cycles["scene_settings_restored"]
    html = (tmp_path / "report.html").read_text()
    assert "on temporary copies only" in html and "Bump Only -&gt; Displacement Only" in html


def test_the_bake_size_follows_the_scene_render_resolution_and_percentage(addon, gpu_info, tmp_path):
    scene = tiny_scene()
    scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = 96, 64, 50
    args = [a for a in FAST if a not in ("--resolution", "48x32")]
    assert cli.main(["bake", "--out", str(tmp_path), *args]) == 0
    results = json.loads((tmp_path / "results.json").read_text())
    assert (results["width"], results["height"]) == (48, 32)


def _second_plane(scene, enabled: bool) -> bpy.types.Material:
    image = demo_scenes.height_image("second", "spikes", 16)
    obj = demo_scenes._grid_object("second_plane", 1, 1, (1.0, 1.0), (1.0, 1.0))
    obj.name = "Second"
    obj.location = (0.5, 0.0, 0.05)
    mat = demo_scenes.displacement_material("second", image, 0.1)
    mat.pixel_displacement.enabled = enabled
    obj.data.materials.append(mat)
    scene.collection.objects.link(obj)
    return mat


def test_materials_can_be_chosen_and_previewed_for_one_run_without_changing_the_file(
    addon, gpu_info, tmp_path, capsys
):
    from test_bake import _snapshot

    scene = tiny_scene()
    second = _second_plane(scene, enabled=False)
    before = _snapshot()
    code = cli.main(["bake", "--out", str(tmp_path), *FAST, "--materials", second.name, "--enable-preview"])
    assert code == 0, capsys.readouterr().err
    assert json.loads((tmp_path / "results.json").read_text())["surfaces"] == [f"Second / {second.name}"]
    assert _snapshot() == before and not second.pixel_displacement.enabled


def test_objects_can_be_chosen_and_unknown_names_list_what_there_is(addon, gpu_info, tmp_path, capsys):
    scene = tiny_scene()
    _second_plane(scene, enabled=True)
    assert cli.main(["bake", "--out", str(tmp_path), *FAST, "--objects", "Second"]) == 0
    surfaces = json.loads((tmp_path / "results.json").read_text())["surfaces"]
    assert [s.split(" / ")[0] for s in surfaces] == ["Second"]
    assert cli.main(["bake", "--out", str(tmp_path), *FAST, "--objects", "Nope"]) == 1
    assert "visible meshes: Plane, Second" in capsys.readouterr().err
    assert cli.main(["bake", "--out", str(tmp_path), *FAST, "--materials", "Nope"]) == 1
    assert "no material named 'Nope'" in capsys.readouterr().err


def test_the_operator_loads_its_images_as_new_datablocks_and_prints_each_step(
    addon, gpu_info, tmp_path, capsys
):
    from pixel_displacement.operators import open_report

    tiny_scene()
    mine = bpy.data.images.new(
        "PD ground truth", 4, 4
    )  # the user's own image, with the name a bake would use
    mine.pixels.foreach_set(np.full(64, 0.25, np.float32))
    theirs = np.empty(64, np.float32)
    mine.pixels.foreach_get(theirs)
    open_report.last_report = None
    assert not bpy.ops.pixel_displacement.open_report.poll()
    result = bpy.ops.pixel_displacement.bake_comparison(
        directory=str(tmp_path),
        methods={"BUMP"},
        cycles_samples=0,
        use_scene_resolution=False,
        width=48,
        height=32,
    )
    assert result == {"FINISHED"}
    out = capsys.readouterr().out
    assert "Bake Comparison: [100.0%] report written" in out and out.count("Bake Comparison: [") >= 4
    loaded = [im for im in bpy.data.images if im.get(result_images.IMAGE_OWNER)]
    assert {im.name for im in loaded} == {
        "PD ground truth.001",
        "PD Bump / normal only (no search)",
        "PD Bump / normal only (no search) error",
    }
    assert all(im.size[0] > 0 for im in loaded)
    px = np.empty(64, np.float32)
    mine.pixels.foreach_get(px)
    assert np.array_equal(px, theirs) and not mine.get(result_images.IMAGE_OWNER)
    assert (
        open_report.last_report == tmp_path / "report.html" and bpy.ops.pixel_displacement.open_report.poll()
    )
    with pytest.raises(RuntimeError, match="No report at"):  # an ERROR report raises in background mode
        bpy.ops.pixel_displacement.open_report(filepath=str(tmp_path / "nope.html"))
    # A second bake reloads its own images rather than adding more.
    bpy.ops.pixel_displacement.bake_comparison(
        directory=str(tmp_path),
        methods={"BUMP"},
        cycles_samples=0,
        use_scene_resolution=False,
        width=48,
        height=32,
    )
    assert len([im for im in bpy.data.images if im.get(result_images.IMAGE_OWNER)]) == 3


def test_the_render_properties_hold_the_scene_wide_bake(addon):
    from pixel_displacement.ui import render_panel

    assert render_panel.PIXELDISP_PT_render.bl_context == "render"
    from pixel_displacement.ui import material_panel

    assert render_panel.PIXELDISP_PT_render.is_registered
    assert hasattr(bpy.types, "PIXEL_DISPLACEMENT_OT_open_report")
    assert hasattr(bpy.types, material_panel._COMPARISON)  # the material panel's shortcut is drawn


def test_ctrl_c_stops_a_command_line_bake_and_its_report_says_incomplete(tmp_path):
    """A real SIGINT to a real bake (the demo), sent while the Cycles reference renders.

    In the bpy wheel the KeyboardInterrupt would land in the Cycles engine's own Python code, which
    swallows it: the bake went on and reported complete.  8 samples of the demo at 320x180 keep Cycles
    busy for seconds (its dicing and 8 samples: about 10 s here), so a signal sent a second after the
    render starts arrives inside it; the small frame and triangle budget keep the bake's steps before it
    short.
    """
    import os
    import signal
    import subprocess
    import time
    from pathlib import Path

    repo = Path(__file__).resolve().parents[1]
    out = tmp_path / "r"
    proc = subprocess.Popen(
        [
            sys.executable,
            os.fspath(repo / "tools" / "blender_cli.py"),
            "bake",
            "--demo",
            "--methods",
            "BUMP",
            "--cycles-samples",
            "8",
            "--resolution",
            "320x180",
            "--max-triangles",
            "1000000",
            "--out",
            os.fspath(out),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=tmp_path,
        # A shell that starts the suite in the background ignores SIGINT, and a child
        # inherits that: restore Ctrl-C's default, as a terminal's foreground job has it.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        lines = []
        for line in proc.stdout:
            lines.append(line)
            if "Cycles reference: rendering" in line:
                time.sleep(1.0)  # past the copies' set-up, into the render
                proc.send_signal(signal.SIGINT)
                break
        rest, err = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, "".join(lines) + rest + err
    assert "interrupted" in err and "Traceback" not in err
    assert not (out / "cycles.png").exists()  # the interrupted render is not kept as the reference
    assert json.loads((out / "results.json").read_text())["complete"] is False
    assert "Incomplete bake" in (out / "report.html").read_text()


def test_the_automatic_method_is_baked_with_what_it_picked_and_why(addon, gpu_info, tmp_path, capsys):
    """AUTO:N bakes the Automatic method at an error target of N texels: its row names the pick and the
    reason, the report says it, and its error against the exact reference meets the target."""
    import json

    tiny_scene()
    args = ["bake", "--out", str(tmp_path), "--methods", "AUTO:0.5", "AUTO:0.05", *FAST[2:]]
    assert cli.main(args) == 0, capsys.readouterr().err
    results = json.loads((tmp_path / "results.json").read_text())
    rows = results["methods"]
    assert [r["setting"] for r in rows] == ["target 0.5 texel", "target 0.05 texel"]
    for row, target in zip(rows, (0.5, 0.05)):
        assert row["method"] == "Automatic" and row["label"].startswith("Automatic: ")
        assert "because" not in row["chosen_by"] and ": " in row["chosen_by"]
        assert row["vs_reference"]["uv_error_texels"]["p99"] <= target
    html = (tmp_path / "report.html").read_text()
    # "Which method to pick" per target: Automatic's pick, and the table's fastest fixed row meeting it (none
    # here: the only rows are Automatic's).
    assert "<b>Automatic</b> method (the panel's default) picked" in html
    for row, target in zip(rows, ("0.5", "0.05")):
        assert f"target {target} texel: <b>{row['chosen_by'].partition(': ')[0]}</b>" in html
        assert f"No fixed row of the table meets {target} texel" in html
    with pytest.raises(ValueError, match="error target"):
        bake_plan.parse_methods(["AUTO:0"])
