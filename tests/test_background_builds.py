# SPDX-License-Identifier: GPL-3.0-or-later
"""The 3D view builds big meshes' shells on a worker thread (render/scene_cache.py, render/background.py).

In the draw callback (``build_in_background``) a mesh of more than INLINE_BUILD_TRIANGLES triangles is
built off the draw: the first time nothing is drawn until its faceted shell is ready, then the faceted
model until the curved shell is; after an edit or a move the surface built last is drawn until the new one
lands; the panel says so meanwhile.  What lands is what a build in place draws.  No wall-clock limit: the
draw call is compared with the build's own duration measured in the same run.
"""

from __future__ import annotations

import threading
import time

import bpy
import pytest
from pixel_displacement.render import (
    background,
    panel_messages,
    scene_cache,
    viewport,
)
from test_viewport import H, W, assert_drawn_as_rendered, make_camera, make_scene, offscreen_target, view_for

# The draw that hands a build to the worker does the mesh read and the hand-over only: under this share of
# the build's own duration (the build it no longer waits for is all of it).
DRAW_SHARE = 0.25
pytestmark = pytest.mark.compat


@pytest.fixture
def scene(addon, gpu_info):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    viewport.free_all()
    yield
    scene_cache.wait_for_builds(timeout=300)
    viewport.free_all()


def big_sphere(segments: int = 64):
    """A smooth UV sphere of segments x segments / 2 faces (4k triangles at 64: past the inline limit)."""
    plane, mat, _ = make_scene()
    bpy.data.objects.remove(plane)
    bpy.ops.mesh.primitive_uv_sphere_add(segments=segments, ring_count=segments // 2, radius=0.8)
    sphere = bpy.context.object
    bpy.ops.object.shade_smooth()
    sphere.data.materials.append(mat)
    assert 2 * len(sphere.data.polygons) > scene_cache.INLINE_BUILD_TRIANGLES
    return sphere, mat


def _draw(view, depsgraph, target, *, in_background: bool = True) -> int:
    return viewport.draw_view(
        view.view_matrix, view.projection, (W, H), depsgraph, target=target, build_in_background=in_background
    )


def _entry() -> scene_cache._Entry:
    (entry,) = scene_cache._state.entries.values()
    return entry


def _panel_says_building(obj, mat) -> bool:
    rows = panel_messages.panel_state(mat, obj).rows
    return any("Building the displacement shell" in text for text, _ in rows)


def _assert_drawn_as_built_in_place(target, view, depsgraph, mat) -> None:
    assert_drawn_as_rendered(target, view, depsgraph, mat, min_cover=0.05)


def _built(view, depsgraph, target) -> None:
    """Draw until the surface is built and drawn (the first draw hands it to the worker)."""
    _draw(view, depsgraph, target)
    scene_cache.wait_for_builds(300)
    assert _draw(view, depsgraph, target) == 1


class _Gate:
    """Holds the worker inside the curved shell build until opened (the faceted stage is over by then)."""

    def __init__(self, monkeypatch) -> None:
        self.open, self.entered = threading.Event(), threading.Event()
        cache = scene_cache._state.curved_shells
        build = cache.keyed_shell_for

        def held(*args, **kwargs):
            self.entered.set()
            assert self.open.wait(120), "the test never opened the gate"
            return build(*args, **kwargs)

        monkeypatch.setattr(cache, "keyed_shell_for", held)

    def __enter__(self):
        return self

    def __exit__(self, *_exc) -> None:
        self.open.set()  # never leave the worker waiting


def test_a_big_mesh_is_built_off_the_draw_and_drawn_when_ready(scene):
    sphere, mat = big_sphere(128)  # 16k triangles: a build of about a second here
    view, depsgraph = view_for(make_camera())
    target = offscreen_target()
    started = time.perf_counter()
    assert _draw(view, depsgraph, target) == 0, "nothing built yet: nothing drawn"
    draw_seconds = time.perf_counter() - started
    entry = _entry()
    assert entry.building is not None and scene_cache.pending_builds() == 1
    assert _panel_says_building(sphere, mat)
    job = entry.building.job
    assert job.done.wait(300) and job.outcome == "stored"
    build_seconds = job.finished - job.started
    print(
        f"draw handing over a 16k-triangle build: {1000 * draw_seconds:.1f} ms; the build {build_seconds:.2f} s"
    )
    assert draw_seconds < DRAW_SHARE * build_seconds, (draw_seconds, build_seconds)
    assert _draw(view, depsgraph, target) == 1
    assert entry.building is None and entry.surface.curved is not None
    assert not _panel_says_building(sphere, mat)
    _assert_drawn_as_built_in_place(target, view, depsgraph, mat)
    target.free()


def test_small_meshes_and_offscreen_draws_build_in_place(scene):
    make_scene()  # one quad
    view, depsgraph = view_for(make_camera())
    target = offscreen_target()
    assert _draw(view, depsgraph, target) == 1 and scene_cache.pending_builds() == 0
    bpy.ops.wm.read_factory_settings(use_empty=True)
    viewport.free_all()
    sphere, mat = big_sphere()
    view, depsgraph = view_for(make_camera())
    assert _draw(view, depsgraph, target, in_background=False) == 1, "an offscreen draw waits for its build"
    assert scene_cache.stats()["background_builds"] == 0
    target.free()


def test_an_edit_draws_the_last_surface_until_its_update_lands(scene):
    sphere, mat = big_sphere()
    view, depsgraph = view_for(make_camera())
    target = offscreen_target()
    _built(view, depsgraph, target)
    entry = _entry()
    before = entry.surface
    for v in sphere.data.vertices[40:44]:
        v.co = (v.co[0] * 1.1, v.co[1] * 1.1, v.co[2] * 1.1)
    sphere.data.update()
    depsgraph = bpy.context.evaluated_depsgraph_get()
    depsgraph.update()
    assert _draw(view, depsgraph, target) == 1, "the last surface is drawn while the edit builds"
    assert entry.surface is before and entry.building is not None
    assert _panel_says_building(sphere, mat)
    scene_cache.wait_for_builds(300)
    target.free()
    target = offscreen_target()
    assert _draw(view, depsgraph, target) == 1
    assert entry.surface is not before
    stats = scene_cache.stats()
    assert (stats["curved_builds"], stats["curved_updates"]) == (1, 1), "the edit updated, not rebuilt"
    _assert_drawn_as_built_in_place(target, view, depsgraph, mat)
    target.free()


def test_the_latest_edit_wins(scene, monkeypatch):
    sphere, mat = big_sphere()
    view, depsgraph = view_for(make_camera())
    target = offscreen_target()
    _built(view, depsgraph, target)
    jobs = []
    with _Gate(monkeypatch) as gate:
        for scale in (1.05, 1.1):
            for v in sphere.data.vertices[40:44]:
                v.co = (v.co[0] * scale, v.co[1] * scale, v.co[2] * scale)
            sphere.data.update()
            depsgraph = bpy.context.evaluated_depsgraph_get()
            depsgraph.update()
            assert _draw(view, depsgraph, target) == 1
            jobs.append(_entry().building.job)
        assert gate.entered.wait(60)
        assert jobs[0].stop.is_set() and not jobs[1].stop.is_set()
    for job in jobs:
        assert job.done.wait(300)
    assert jobs[0].outcome in ("cancelled", "dropped") and jobs[1].outcome == "stored"
    target.free()
    target = offscreen_target()
    assert _draw(view, depsgraph, target) == 1
    _assert_drawn_as_built_in_place(target, view, depsgraph, mat)  # the second edit's mesh, not the first's
    target.free()


def test_a_superseded_build_stops_at_its_next_step(scene, monkeypatch):
    """An edit during a build stops it at its next step (curved_shell.stoppable: between blocks of faces
    and phases; tests/core/test_curved_shell_build.py stops one midway), so it gives the worker up to the
    newest mesh's build at once; before, it ran to its end and was dropped."""
    sphere, mat = big_sphere(segments=128)  # 16k triangles: a build of about half a second here
    view, depsgraph = view_for(make_camera())
    target = offscreen_target()
    with _Gate(monkeypatch) as gate:
        assert _draw(view, depsgraph, target) == 0
        first = _entry().building
        assert gate.entered.wait(60)  # held at its curved shell
        for v in sphere.data.vertices[40:44]:
            v.co = (v.co[0] * 1.05, v.co[1] * 1.05, v.co[2] * 1.05)
        sphere.data.update()
        depsgraph = bpy.context.evaluated_depsgraph_get()
        depsgraph.update()
        _draw(view, depsgraph, target)
        second = _entry().building
        assert second is not first and first.job.stop.is_set()
        opened = time.perf_counter()
    assert first.job.done.wait(300) and second.job.done.wait(300)
    assert first.job.outcome == "cancelled" and second.job.outcome == "stored", first.job.failure
    # It left at its first step, far sooner than a whole build (the second's) takes.
    assert first.job.finished - opened < DRAW_SHARE * (second.job.finished - second.job.started)
    target.free()
    target = offscreen_target()
    assert _draw(view, depsgraph, target) == 1
    _assert_drawn_as_built_in_place(target, view, depsgraph, mat)
    target.free()


def test_the_faceted_model_stands_in_while_the_curved_shell_builds(scene, monkeypatch):
    sphere, mat = big_sphere()
    view, depsgraph = view_for(make_camera())
    target = offscreen_target()
    with _Gate(monkeypatch) as gate:
        assert _draw(view, depsgraph, target) == 0
        assert gate.entered.wait(60)  # the faceted surface is ready, the curved shell held
        assert _draw(view, depsgraph, target) == 1
        entry = _entry()
        assert entry.surface.curved is None and entry.building is not None
        assert _panel_says_building(sphere, mat)
    scene_cache.wait_for_builds(300)
    assert _draw(view, depsgraph, target) == 1
    assert entry.surface.curved is not None and entry.building is None
    target.free()


def test_a_file_load_and_unregister_drop_a_running_build(scene, addon, monkeypatch):
    big_sphere()
    view, depsgraph = view_for(make_camera())
    target = offscreen_target()
    with _Gate(monkeypatch) as gate:
        _draw(view, depsgraph, target)
        job = _entry().building.job
        assert gate.entered.wait(60)
        bpy.ops.wm.read_factory_settings(use_empty=True)  # load_pre: every cache dropped
        assert job.stop.is_set() and scene_cache.pending_builds() == 0
    # Stopped at its next step once the gate opens (curved_shell.stoppable), never installed.
    assert job.done.wait(300) and job.outcome == "cancelled"
    assert not scene_cache._state.entries

    big_sphere()
    view, depsgraph = view_for(make_camera())
    with _Gate(monkeypatch) as gate:
        _draw(view, depsgraph, target)
        job = _entry().building.job
        assert bpy.app.timers.is_registered(scene_cache._builds.watch)
        assert gate.entered.wait(60)
        addon.unregister()
        try:
            assert job.stop.is_set()
            assert not bpy.app.timers.is_registered(scene_cache._builds.watch)
        finally:
            gate.open.set()
            addon.register()
    assert job.done.wait(300) and job.outcome == "cancelled"
    assert isinstance(job, background.Job)
    target.free()


def test_a_move_is_drawn_at_once_from_the_moved_shells(scene):
    sphere, mat = big_sphere()
    view, depsgraph = view_for(make_camera())
    target = offscreen_target()
    _built(view, depsgraph, target)
    before = scene_cache.stats()
    sphere.location.x += 0.2
    sphere.rotation_euler.z += 0.3
    depsgraph = bpy.context.evaluated_depsgraph_get()
    depsgraph.update()
    target.free()
    target = offscreen_target()
    assert _draw(view, depsgraph, target) == 1
    entry = _entry()
    assert entry.building is None, "a move is not handed to the worker"
    after = scene_cache.stats()
    assert after["faceted_moves"] == before["faceted_moves"] + 1
    assert (after["faceted_builds"], after["curved_builds"]) == (
        before["faceted_builds"],
        before["curved_builds"],
    )
    _assert_drawn_as_built_in_place(target, view, depsgraph, mat)
    target.free()
