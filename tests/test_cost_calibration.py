# SPDX-License-Identifier: GPL-3.0-or-later
"""Calibrating the Automatic method's costs on this GPU (render/cost_calibration.py, the Calibrate Automatic
Costs operator, the ``calibrate`` subcommand): measured, kept per GPU in the config folder, applied, and
left alone where it does not belong.

The other tests run with PIXEL_DISPLACEMENT_COSTS=built-in (conftest.py); these unset it, write to a
temporary config folder and go back to the built-in weights after."""

from __future__ import annotations

import json

import bpy
import gpu
import pytest
from pixel_displacement import cli
from pixel_displacement.core import method_choice
from pixel_displacement.render import cost_calibration

# On llvmpipe (the machine the built-in weights were measured on, by the quick sweep at 960x540 over its
# scenes) a calibration's weights land within this factor of them: the same balance of fetches and
# arithmetic, measured on smaller frames and two scenes.  On other renderers only their sanity is checked.
LLVMPIPE_FACTOR = 3.0


@pytest.fixture
def calibration(addon, gpu_info, tmp_path, monkeypatch):
    monkeypatch.delenv(cost_calibration.COSTS_ENV, raising=False)
    monkeypatch.setenv(cost_calibration.CONFIG_ENV, str(tmp_path / "config"))
    cost_calibration.forget()
    yield tmp_path / "config" / cost_calibration.FILE_NAME
    cost_calibration.forget()


def _check(costs: dict) -> None:
    assert set(costs) == set(method_choice.SAMPLE_COST)
    assert costs["POM"] == pytest.approx(1.0)
    assert all(0.0 < value < float("inf") for value in costs.values())
    if "llvmpipe" in gpu.platform.renderer_get():
        for key, value in costs.items():
            built_in = method_choice.SAMPLE_COST[key]
            assert built_in / LLVMPIPE_FACTOR <= value <= built_in * LLVMPIPE_FACTOR, (key, value, built_in)


def test_the_operator_measures_keeps_and_applies_this_gpus_weights(calibration, monkeypatch):
    assert method_choice.sample_costs_source() == method_choice.BUILT_IN_COSTS
    assert bpy.ops.pixel_displacement.calibrate_costs() == {"FINISHED"}
    doc = json.loads(calibration.read_text())
    entry = doc["gpus"][cost_calibration.gpu_key()]
    print("calibrated:", entry["costs"])
    _check(entry["costs"])
    assert len(entry["measurements"]) == len(cost_calibration.SEARCHES) * len(cost_calibration.SCENES)
    assert {m["family"] for m in entry["measurements"]} == {*method_choice.SAMPLE_COST, "FLOOR"}
    assert method_choice.sample_costs() == pytest.approx(entry["costs"])
    assert method_choice.sample_costs_source().startswith("calibrated on ")

    # A new session reads it back; another GPU or driver does not take it; the tests' switch ignores it.
    cost_calibration.forget()
    assert method_choice.sample_costs_source() == method_choice.BUILT_IN_COSTS
    assert cost_calibration.apply_saved().startswith("calibrated on ")
    assert method_choice.sample_costs() == pytest.approx(entry["costs"])
    key = cost_calibration.gpu_key()
    monkeypatch.setattr(
        cost_calibration, "gpu_key", lambda: key.replace(" | Pixel Displacement", " | next version")
    )
    assert cost_calibration.apply_saved(force=True) == method_choice.BUILT_IN_COSTS


def test_the_built_in_switch_and_the_subcommand(calibration, monkeypatch, capsys):
    assert cli.main(["calibrate"]) == 0
    out = capsys.readouterr().out
    assert "Automatic costs per sample (POM = 1)" in out and str(calibration) in out
    _check(method_choice.sample_costs())
    monkeypatch.setenv(cost_calibration.COSTS_ENV, "built-in")
    assert cost_calibration.apply_saved(force=True) == method_choice.BUILT_IN_COSTS
    assert method_choice.sample_costs() == method_choice.SAMPLE_COST


def _run_first_use() -> int:
    """Drive the first-use calibration's timer as Blender's event loop would (the wheel runs no timers)."""
    if bpy.app.timers.is_registered(cost_calibration.first_use_step):
        bpy.app.timers.unregister(cost_calibration.first_use_step)
    ticks = 1
    while cost_calibration.first_use_step() is not None:
        ticks += 1
        assert ticks <= cost_calibration.step_count() + 1
    return ticks


def test_a_gpu_with_nothing_kept_is_calibrated_at_first_use_a_step_per_tick(calibration):
    from pixel_displacement.render import viewport

    assert not calibration.exists()
    viewport._state.picks[("region", "group")] = None  # a pick made with the built-in weights
    cost_calibration.calibrate_at_first_use()
    assert bpy.app.timers.is_registered(cost_calibration.first_use_step)
    total = cost_calibration.step_count()
    assert cost_calibration.first_use_status() == f"calibrating this GPU: step 1 of {total}"
    assert method_choice.sample_costs_source() == method_choice.BUILT_IN_COSTS  # meanwhile
    # One tick per counting frame and per timed round, and one to finish: Blender draws between them.
    assert _run_first_use() == total + 1
    assert method_choice.sample_costs_source().startswith("calibrated on ") and calibration.exists()
    _check(method_choice.sample_costs())
    assert cost_calibration.first_use_status() == ""
    assert not viewport._state.picks  # the views pick again with the new weights
    cost_calibration.calibrate_at_first_use()  # once per session
    assert not bpy.app.timers.is_registered(cost_calibration.first_use_step)
    cost_calibration.forget()  # a new session: this GPU's weights are kept, nothing runs
    cost_calibration.calibrate_at_first_use()
    assert not bpy.app.timers.is_registered(cost_calibration.first_use_step)


def test_first_use_never_runs_with_the_built_in_switch_and_says_a_failure(calibration, monkeypatch):
    monkeypatch.setenv(cost_calibration.COSTS_ENV, "built-in")
    cost_calibration.calibrate_at_first_use()
    assert not bpy.app.timers.is_registered(cost_calibration.first_use_step)
    monkeypatch.delenv(cost_calibration.COSTS_ENV)

    def no_scenes():
        raise RuntimeError("a shader that does not compile here")

    monkeypatch.setattr(cost_calibration, "_cases", no_scenes)
    cost_calibration.calibrate_at_first_use()
    assert _run_first_use() == 1
    assert cost_calibration.first_use_status() == (
        "first-use calibration failed: RuntimeError: a shader that does not compile here"
    )
    assert method_choice.sample_costs_source() == method_choice.BUILT_IN_COSTS and not calibration.exists()
    cost_calibration.calibrate_at_first_use()  # not retried this session
    assert not bpy.app.timers.is_registered(cost_calibration.first_use_step)
