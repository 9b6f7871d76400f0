# SPDX-License-Identifier: GPL-3.0-or-later
"""Operator ``Open Report``: the last Bake Comparison's report.html in the web browser."""

from __future__ import annotations

from pathlib import Path

import bpy
from bpy.props import StringProperty

# Set by Bake Comparison when a report is written (this session only: nothing is saved in the file).
last_report: Path | None = None


def report_path(filepath: str = "") -> Path | None:
    """The report to open: `filepath` if given, else the last bake's; None when there is none on disk."""
    path = Path(bpy.path.abspath(filepath)) if filepath else last_report
    return path if path is not None and path.is_file() else None


class PIXELDISP_OT_open_report(bpy.types.Operator):
    """Open the last Bake Comparison's report in the web browser"""

    bl_idname = "pixel_displacement.open_report"
    bl_label = "Open Report"
    bl_options = {"REGISTER"}

    filepath: StringProperty(
        name="Report",
        subtype="FILE_PATH",
        options={"SKIP_SAVE"},
        description="report.html to open; empty opens the last bake's",
    )

    @classmethod
    def poll(cls, context):
        if report_path() is None:
            cls.poll_message_set("No report yet: run Bake Comparison first")
            return False
        return True

    def execute(self, context):
        path = report_path(self.filepath)
        if path is None:
            self.report({"ERROR"}, f"No report at {self.filepath or last_report}")
            return {"CANCELLED"}
        bpy.ops.wm.url_open(url=path.as_uri())
        return {"FINISHED"}
