# SPDX-License-Identifier: GPL-3.0-or-later
"""The Automatic method's promise checked while it draws (issue 22, render/promise_check.py): once the view
is still, a small render of the pick traced against the exact reference, judged as the benchmark judges a
record, and said in the material panel; the Error debug view says the same of its whole view."""

from __future__ import annotations

import bpy
import pytest
from conftest import reset_factory_settings
from pixel_displacement.core import camera, method_choice
from pixel_displacement.core.records import MethodSettings, View
from pixel_displacement.render import (
    accuracy,
    choice_profiles,
    debug_views,
    gpu_resources,
    promise_check,
    scene_cache,
    synthetic,
    viewport,
)
from pixel_displacement.ui import material_panel
from test_viewport import H, W, make_camera, make_scene, offscreen_target, view_for

pytestmark = pytest.mark.compat


def _grazing(width: int = 240, height: int = 135) -> View:
    eye = camera.orbit_eye((0.0, 0.0, 0.0), 2.4, 12.0, -70.0)
    return View(
        camera.look_at(eye, (0.0, 0.0, 0.0)),
        camera.perspective(40.0, width / height, 0.05, 100.0),
        width,
        height,
    )


def _picked(method_id: str, **params) -> MethodSettings:
    """A setting as the Automatic method hands it to the draw: automatic, with its target and reason."""
    return MethodSettings(
        method_id=method_id, automatic=True, error_target=0.05, chosen_by="test: a pick", **params
    )


def test_the_check_keeps_an_exact_pick_and_flags_a_pick_that_misses(gpu_info):
    surface = synthetic.plane("bricks", 128)
    view = _grazing()
    exact = promise_check.run([surface], view, _picked("CELLS"))
    coarse_settings = _picked("POM", steps=2)
    coarse = promise_check.run([surface], view, coarse_settings)
    assert exact.kept and "kept" in exact.summary, exact.summary
    assert not coarse.kept and "missed" in coarse.summary, coarse.summary
    # The check's view: the same camera, at most CHECK_PIXELS pixels, the aspect kept.
    small = promise_check.check_view(view)
    assert (coarse.width, coarse.height) == (small.width, small.height)
    assert small.width * small.height <= promise_check.CHECK_PIXELS < 4 * small.width * small.height
    assert abs(small.width / small.height - view.width / view.height) < 0.05
    assert exact.metrics["reference_hits"] > 1000
    # Its figures are the offscreen API's own evaluation of that view, and its verdict the benchmark's rule.
    ev = accuracy.evaluate_view([surface], small, coarse_settings)
    assert coarse.metrics["uv_error_texels"]["p99"] == pytest.approx(ev.metrics["uv_error_texels"]["p99"])
    assert coarse.metrics["holes"] == ev.metrics["holes"] and coarse.metrics["extra"] == ev.metrics["extra"]
    assert coarse.kept == method_choice.promise_kept(ev.metrics, 0.05)


def test_the_promise_is_the_benchmarks_accuracy_class():
    from pixel_displacement.bench import analysis

    assert analysis.TARGETS is method_choice.ACCURACY_CLASSES
    metrics = {
        "uv_error_texels": {"p99": 0.04},
        "wrong_hit_rate": 0.0,
        "hole_rate": 0.0,
        "extra_rate": 0.0,
        "reference_hits": 5000,
    }
    assert method_choice.promise_kept(metrics, 0.05)
    assert not method_choice.promise_kept({**metrics, "uv_error_texels": {"p99": 0.06}}, 0.05)
    # Wrong hits, holes and extra pixels: under 0.1% at a strict target, under 1% at a loose one.
    for rate in ("wrong_hit_rate", "hole_rate", "extra_rate"):
        assert not method_choice.promise_kept({**metrics, rate: 0.002}, 0.05)
        assert method_choice.promise_kept({**metrics, rate: 0.002}, 0.5)
        assert not method_choice.promise_kept({**metrics, rate: 0.02}, 0.5)


def test_the_error_view_says_whether_the_pick_keeps_its_promise(gpu_info):
    surface = synthetic.plane("bricks", 128)
    metrics = accuracy.evaluate_view(
        [surface], promise_check.check_view(_grazing()), _picked("POM", steps=2)
    ).metrics
    line = debug_views.legend("ERROR", _picked("POM", steps=2), metrics=metrics)
    assert "Automatic's target 0.05 texel missed" in line, line
    fixed = debug_views.legend("ERROR", MethodSettings(method_id="POM", steps=2), metrics=metrics)
    assert "Automatic" not in fixed  # a fixed method promises nothing


@pytest.fixture
def still_scene(addon, gpu_info):
    reset_factory_settings()
    viewport.free_all()
    gpu_resources.free_all()
    promise_check.free_all()
    obj, mat, _ = make_scene()
    view, depsgraph = view_for(make_camera())
    target = offscreen_target()

    def draw(view_matrix=None, *, check_promise: bool = True) -> int:
        matrix = view.view_matrix if view_matrix is None else view_matrix
        return viewport.draw_view(
            matrix, view.projection, (W, H), depsgraph, target=target, check_promise=check_promise
        )

    yield obj, mat, draw
    target.free()
    promise_check.free_all()
    viewport.free_all()


def test_the_viewport_checks_its_pick_once_the_view_is_still_and_the_panel_says_so(still_scene):
    obj, mat, draw = still_scene
    draw()  # the exact fallback while the map is profiled: no pick to check yet
    assert promise_check.pending() == 0
    choice_profiles.wait(timeout=120)
    draw()
    chosen = scene_cache.chosen_settings(obj.name, mat.name)
    assert chosen.chosen_by and promise_check.pending() == 1
    assert bpy.app.timers.is_registered(promise_check._on_idle)  # the check waits for the view to stay
    assert material_panel.check_lines(obj.name, mat.name, chosen)[0][1] == "TIME"
    draw()  # the same view again: one request, its clock running on
    assert promise_check.stats()["requests"] == 1 and promise_check.stats()["runs"] == 0
    promise_check.wait(timeout=120)
    check = promise_check.result(obj.name, mat.name)
    assert check is not None and check.drawn_with == chosen.with_(chosen_by="").label()
    assert check.target == pytest.approx(mat.pixel_displacement.error_target)
    assert check.kept, check.summary  # Automatic keeps its promise here (as tests/test_auto_method.py asks)
    lines = material_panel.check_lines(obj.name, mat.name, chosen)
    assert lines[0] == ("Checked: Target Kept", "CHECKMARK") and "kept" in " ".join(t for t, _ in lines)
    runs = promise_check.stats()["runs"]
    draw()  # the view, pick and surface checked already: not asked again
    assert promise_check.pending() == 0 and promise_check.stats()["runs"] == runs
    obj.location.x += 0.05  # the surface moves (an edit would do the same): checked again
    bpy.context.view_layer.update()
    draw()
    assert promise_check.pending() == 1
    promise_check.wait(timeout=120)
    assert promise_check.stats()["runs"] == runs + 1 and promise_check.result(obj.name, mat.name).kept
    # A new view asks again; offscreen draws (the bake, benchmarks) never ask.
    moved = camera.look_at(camera.orbit_eye((0.0, 0.0, 0.0), 3.0, 25.0, -60.0), (0.0, 0.0, 0.0))
    draw(moved, check_promise=False)
    assert promise_check.pending() == 0
    draw(moved)
    assert promise_check.pending() == 1
    promise_check.free_all()  # a file load or unregister: requests and verdicts go
    assert promise_check.pending() == 0 and promise_check.result(obj.name, mat.name) is None
    assert not bpy.app.timers.is_registered(promise_check._on_idle)
