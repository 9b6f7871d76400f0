# SPDX-License-Identifier: GPL-3.0-or-later
"""Operators, one per file; one ``classes`` tuple registered in order, unregistered in reverse."""

from __future__ import annotations

import bpy

from .bake_comparison import PIXELDISP_OT_bake_comparison
from .bake_height import PIXELDISP_OT_bake_height
from .calibrate_costs import PIXELDISP_OT_calibrate_costs
from .open_report import PIXELDISP_OT_open_report
from .report_errors import PIXELDISP_OT_report_viewport_errors

classes = (
    PIXELDISP_OT_bake_height,
    PIXELDISP_OT_bake_comparison,
    PIXELDISP_OT_open_report,
    PIXELDISP_OT_report_viewport_errors,
    PIXELDISP_OT_calibrate_costs,
)

_register_classes, _unregister_classes = bpy.utils.register_classes_factory(classes)


def register() -> None:
    _register_classes()
    from .. import cli
    from . import bake_cli, calibrate_costs, sweep_cli

    cli.SUBCOMMANDS["bake"] = (bake_cli.add_arguments, bake_cli.run)
    cli.SUBCOMMANDS["bake-merge"] = (sweep_cli.add_merge_arguments, sweep_cli.run_merge)
    cli.SUBCOMMANDS["calibrate"] = (calibrate_costs.add_arguments, calibrate_costs.run)


def unregister() -> None:
    from .. import cli

    cli.SUBCOMMANDS.pop("calibrate", None)
    cli.SUBCOMMANDS.pop("bake-merge", None)
    cli.SUBCOMMANDS.pop("bake", None)
    _unregister_classes()
    from . import open_report

    open_report.last_report = None
