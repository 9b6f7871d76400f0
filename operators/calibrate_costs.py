# SPDX-License-Identifier: GPL-3.0-or-later
"""Operator ``Calibrate Automatic Costs`` and the ``calibrate`` subcommand: time each search the Automatic
method weighs on this GPU (render/cost_calibration.py) and weigh its choices by those times from now on."""

from __future__ import annotations

import argparse
import sys

import bpy

from ..render import background, cost_calibration


def _summary(entry: dict) -> str:
    costs = ", ".join(f"{key} {value:.2f}" for key, value in entry["costs"].items())
    return f"Automatic costs per sample (POM = 1): {costs}"


class PIXELDISP_OT_calibrate_costs(bpy.types.Operator):
    """Time each search the Automatic method weighs on this GPU (a few seconds) and weigh its choices by
    those times; kept in the user's config folder for this GPU and driver"""

    bl_idname = "pixel_displacement.calibrate_costs"
    bl_label = "Calibrate Automatic Costs"
    bl_options = {"REGISTER"}

    def execute(self, context):
        wm = context.window_manager
        wm.progress_begin(0, cost_calibration.step_count())
        try:
            entry = cost_calibration.calibrate(progress=lambda done, _total, _label: wm.progress_update(done))
        except Exception as error:  # no GPU, a shader that does not compile, an unwritable config folder
            self.report({"ERROR"}, f"Calibration failed: {type(error).__name__}: {error}")
            return {"CANCELLED"}
        finally:
            wm.progress_end()
        background.redraw_views()  # the panel's Costs line and the views' picks
        self.report({"INFO"}, f"{_summary(entry)} (kept in {cost_calibration.config_file()})")
        return {"FINISHED"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    del parser  # nothing to choose: the scenes and searches are fixed so calibrations compare


def run(args: argparse.Namespace) -> int:
    """Calibrate the Automatic method's costs on this GPU and keep them in the user's config folder."""
    del args
    from ..render.gpu_context import ensure_gpu_context

    print(f"Calibrating on {ensure_gpu_context()}", flush=True)

    def progress(done: int, total: int, label: str) -> None:
        print(f"  [{done + 1}/{total}] {label}", flush=True)

    try:
        entry = cost_calibration.calibrate(progress=progress)
    except Exception as error:
        print(f"calibration failed: {type(error).__name__}: {error}", file=sys.stderr)
        return 1
    print(_summary(entry))
    print(f"kept in {cost_calibration.config_file()}")
    return 0
