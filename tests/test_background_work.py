# SPDX-License-Identifier: GPL-3.0-or-later
"""Background work never holds Blender: quit, disable, reload and undo while the Automatic method's profile
runs (render/choice_profiles.py), and a clean exit of a bpy-module script that never unregisters.

Exit is tested in subprocesses (tests/background_exit_scenario.py) on a 2048^2 map.  No wall-clock speed
is asserted: each "it did not wait for the profile" check compares a stop or an exit against the profile's
own duration measured in the same run (a profile that ran to its end would take all of it; one stopped
between steps returns within milliseconds), and the times measured are printed for the README.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import bpy
import numpy as np
import pytest
from pixel_displacement.core import method_choice
from pixel_displacement.render import choice_profiles, gpu_resources, scene_cache, scene_reading, viewport
from test_viewport import H, W, make_camera, make_scene, offscreen_target, read_color

REPO = Path(__file__).resolve().parents[1]
SCENARIO = REPO / "tests" / "background_exit_scenario.py"
# A stop must come back within this share of the profile's own duration: a profile that ignores the flag
# takes all of it (the issue saw 8 s); one that checks between steps takes a few ms of it.
STOP_SHARE = 0.05
# An exit is judged against the profile's duration too, with room for Blender's own teardown of the
# scene (about 0.3-0.9 s on these machines with a 2048^2 image, with or without a profile running).
EXIT_SHARE = 0.25
# Every test here also runs on Blender 4.5 LTS (make test: -m compat).
pytestmark = pytest.mark.compat


@pytest.fixture
def scene(addon, gpu_info):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    viewport.free_all()
    gpu_resources.free_all()
    yield
    choice_profiles.wait(timeout=300)
    viewport.free_all()


def _draw(cam, target) -> int:
    depsgraph = bpy.context.evaluated_depsgraph_get()
    view = scene_reading.camera_view(depsgraph, cam, W, H)
    return viewport.draw_view(view.view_matrix, view.projection, (W, H), depsgraph, target=target)


def _running_job() -> choice_profiles.Job:
    """The one profile just asked for, once the worker is inside it."""
    (job,) = choice_profiles.current_jobs()
    while not job.started:
        time.sleep(0.01)
    time.sleep(0.2)
    assert not job.done.is_set(), "the profile ended before the test could interrupt it"
    return job


def _picked(obj_name: str, mat_name: str) -> str:
    return scene_cache.chosen_settings(obj_name, mat_name).chosen_by


# ---- Reload, disable and re-enable while a profile runs (in this process) ----------------------------------


def test_reload_while_profiling_applies_nothing_from_the_old_file(scene, tmp_path):
    obj, mat, image = make_scene(image_size=72)  # a size no other test profiles
    image.pack()
    cam = make_camera()
    names = obj.name, mat.name, cam.name  # the load replaces every datablock
    path = tmp_path / "relief.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    target = offscreen_target()
    assert _draw(cam, target) == 1
    old = _running_job()
    assert bpy.app.timers.is_registered(choice_profiles._watch)
    generation = choice_profiles.generation()

    asked = time.perf_counter()
    bpy.ops.wm.open_mainfile(filepath=str(path))  # the same file again: its map has the same content key
    assert old.stop.is_set() and choice_profiles.pending() == 0
    assert choice_profiles.generation() > generation
    # The redraw timer is persistent: a non-persistent one is dropped by the load, and a profile
    # finishing after it would never redraw the views.
    assert bpy.app.timers.is_registered(choice_profiles._watch)
    assert old.done.wait(60)
    stopped = old.finished - asked
    assert old.outcome in ("cancelled", "dropped")
    assert method_choice.cached_profile(scene_cache_surface()) is None  # nothing stored for the new file

    # The new file draws the exact fallback while its own profile runs, then its own pick.
    obj_name, mat_name, cam_name = names
    cam = bpy.data.objects[cam_name]
    assert _draw(cam, target) == 1
    assert viewport.PROFILING_REASON in _picked(obj_name, mat_name)
    (new,) = choice_profiles.current_jobs()
    assert new is not old and new.generation > old.generation
    assert new.done.wait(300) and new.outcome == "stored"
    assert _draw(cam, target) == 1
    assert viewport.PROFILING_REASON not in _picked(obj_name, mat_name)
    duration = new.finished - new.started
    print(
        f"reload: old profile stopped {1000 * stopped:.1f} ms after the load began; a profile takes {duration:.1f} s"
    )
    assert stopped < STOP_SHARE * duration, (stopped, duration)
    target.free()


def scene_cache_surface():
    """The first cached entry's surface (what the draw built from the current file)."""
    entries = list(scene_cache._state.entries.values())
    if entries and entries[0].surface is not None:
        return entries[0].surface
    read = scene_reading.read_surfaces(bpy.context.evaluated_depsgraph_get())
    return read.surfaces[0]


def test_disable_and_enable_during_a_profile(scene, addon):
    obj, mat, _ = make_scene(image_size=76)
    cam = make_camera()
    target = offscreen_target()
    assert _draw(cam, target) == 1
    surface = scene_cache_surface()
    old = _running_job()

    asked = time.perf_counter()
    addon.unregister()
    returned = time.perf_counter() - asked
    try:
        assert old.stop.is_set() and choice_profiles.pending() == 0
        assert not bpy.app.timers.is_registered(choice_profiles._watch)
        assert choice_profiles._load_pre_handler not in bpy.app.handlers.load_pre
        assert old.done.wait(60)
        stopped = old.finished - asked
        assert old.outcome in ("cancelled", "dropped")
        assert method_choice.cached_profile(surface) is None
    finally:
        addon.register()
    assert _draw(cam, target) == 1
    assert viewport.PROFILING_REASON in _picked(obj.name, mat.name)  # profiled again, not the old result
    (new,) = choice_profiles.current_jobs()
    assert new.done.wait(300) and new.outcome == "stored"
    assert _draw(cam, target) == 1
    assert viewport.PROFILING_REASON not in _picked(obj.name, mat.name)
    duration = new.finished - new.started
    print(
        f"disable: unregister returned in {1000 * returned:.1f} ms, the profile stopped {1000 * stopped:.1f} ms "
        f"after it was asked; a profile takes {duration:.1f} s"
    )
    assert returned < STOP_SHARE * duration and stopped < STOP_SHARE * duration, (returned, stopped, duration)
    target.free()


def test_a_failed_profile_is_reported_once_and_not_recomputed(scene, monkeypatch, capfd):
    calls = []

    def failing(field, **_):
        calls.append(field.width)
        raise MemoryError("profile arrays do not fit")

    monkeypatch.setattr(method_choice, "map_profile", failing)
    obj, mat, _ = make_scene(image_size=84)
    cam = make_camera()
    target = offscreen_target()
    assert _draw(cam, target) == 1
    choice_profiles.wait(60)
    capfd.readouterr()
    for step in range(4):  # four view changes: each asks for the profile again
        cam.location.x += 0.05 * (step + 1)
        bpy.context.view_layer.update()
        assert _draw(cam, target) == 1  # the exact fallback still draws
        entry = scene_cache._state.entries[(obj.name, 0)]
        assert scene_cache.chosen_settings(obj.name, mat.name) == entry.settings
    assert calls == [84]  # computed once
    err = capfd.readouterr().err
    assert err.count("profile arrays do not fit") == 1, err  # and said once
    assert any("profile arrays do not fit" in e.message for e in scene_cache.errors().entries)
    target.free()


# ---- Undo and redo -------------------------------------------------------------------------------------------


def test_undo_and_redo_of_a_mesh_edit_redraw_what_the_mesh_holds(scene):
    """bpy.ops.ed.undo works in background mode once undo steps are pushed (ed.undo_push): memfile undo
    replaces the mesh datablock, and the next frame draws the mesh as it now is."""
    obj, mat, _ = make_scene(image_size=64)
    mat.pixel_displacement.method = "INTERVAL"  # no profile needed: the test is about the scene cache
    mat.pixel_displacement.quality_mode = "FIXED"
    cam = make_camera()
    obj_name, cam_name = obj.name, cam.name  # undo replaces every datablock: look them up again after it
    target = offscreen_target()

    def frame():
        with target.bind():
            import gpu

            gpu.state.active_framebuffer_get().clear(color=(0.0, 0.0, 0.0, 0.0), depth=1.0)
        assert _draw(cam, target) == 1
        # The shell's corners (its key also holds the triangle ids, which every rebuild allocates anew).
        return read_color(target).copy(), scene_cache_surface().shell.position.copy()

    flat_pixels, flat_shell = frame()
    assert "FINISHED" in bpy.ops.ed.undo_push(message="flat")
    obj.data.vertices[0].co.z = 0.6
    obj.data.update()
    bpy.context.view_layer.update()
    assert "FINISHED" in bpy.ops.ed.undo_push(message="raised")
    raised_pixels, raised_shell = frame()
    assert not np.array_equal(raised_shell, flat_shell) and np.abs(raised_pixels - flat_pixels).max() > 0.05

    assert bpy.ops.ed.undo.poll(), "ed.undo cannot run in background mode here"
    assert "FINISHED" in bpy.ops.ed.undo()
    assert bpy.data.objects[obj_name].data.vertices[0].co.z == 0.0
    cam = bpy.data.objects[cam_name]
    undone_pixels, undone_shell = frame()
    assert np.array_equal(undone_shell, flat_shell)
    assert np.abs(undone_pixels - flat_pixels).max() < 1e-6

    assert "FINISHED" in bpy.ops.ed.redo()
    cam = bpy.data.objects[cam_name]
    redone_pixels, redone_shell = frame()
    assert np.array_equal(redone_shell, raised_shell)
    assert np.abs(redone_pixels - raised_pixels).max() < 1e-6
    target.free()


# ---- Exit, in subprocesses -----------------------------------------------------------------------------------


def _run_scenario(mode: str, tmp_path: Path, *extra: str) -> dict:
    env = {**os.environ, "BLENDER_USER_RESOURCES": os.fspath(tmp_path / f"user_{mode}")}
    env.pop("PD_PURE_PYTHON", None)
    proc = subprocess.Popen(
        [sys.executable, os.fspath(SCENARIO), "--mode", mode, "--size", "2048", *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=tmp_path,
    )
    try:
        out, err = proc.communicate(timeout=300)  # minutes more than a profile: a hang at exit
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        pytest.fail(f"{mode}: the process did not end within 300 s\n{out[-3000:]}\n{err[-3000:]}")
    ended = time.time()
    lines = [line for line in out.splitlines() if line.startswith("{")]
    assert proc.returncode == 0, f"{mode}: exit status {proc.returncode}\n{out[-3000:]}\n{err[-3000:]}"
    assert lines, f"{mode}: no result line\n{out[-3000:]}\n{err[-3000:]}"
    result = json.loads(lines[-1])
    result["exit_seconds"] = ended - result["exit_asked"]
    return result


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """A 2048^2 map profiled to its end, drawn with its pick and rendered through the offscreen API; then
    the script exits without unregistering (issue 21's SIGSEGV at exit)."""
    return _run_scenario("finish", tmp_path_factory.mktemp("finish"))


def test_exit_without_unregister_after_rendering_is_clean(finished_run):
    assert finished_run["drawn"] == 1 and finished_run["rendered_pixels"] > 0
    assert finished_run["outcome"] == "stored"
    assert viewport.PROFILING_REASON in finished_run["first_pick"]
    assert viewport.PROFILING_REASON not in finished_run["pick"]
    print(
        f"finish: profile {finished_run['profile_seconds']:.1f} s, exit {finished_run['exit_seconds']:.2f} s "
        "after the script ended (nothing running)"
    )


def test_exit_without_unregister_after_a_bake_is_clean(tmp_path):
    """The bake's GPU work (ground truth, passes, shaders) also leaves nothing to free after Blender's exit:
    without the atexit hook this script ends with SIGSEGV (139)."""
    result = _run_scenario("bake", tmp_path, "--out", os.fspath(tmp_path / "report"))
    assert result["code"] == 0 and (tmp_path / "report" / "report.html").is_file()


@pytest.mark.parametrize("mode", ["unregister", "exit"])
def test_exit_while_a_profile_runs_does_not_wait_for_it(finished_run, mode, tmp_path):
    result = _run_scenario(mode, tmp_path)
    profile = finished_run["profile_seconds"]
    if mode == "unregister":
        # The stop itself is timed in test_disable_and_enable_during_a_profile; here the script exits
        # at once after unregister(), as a pipeline would, the worker perhaps still leaving its step.
        assert result["stop_asked"]
        assert result["unregister_seconds"] < STOP_SHARE * profile, (result, profile)
    else:
        assert result["busy_at_exit"]  # the profile was still running when the script ended
    print(
        f"{mode}: exit {result['exit_seconds']:.2f} s after the script ended, "
        f"{result['running_for']:.1f} s into a profile of {profile:.1f} s "
        f"(with nothing running: {finished_run['exit_seconds']:.2f} s)"
    )
    assert result["exit_seconds"] < EXIT_SHARE * profile, (result, profile)
