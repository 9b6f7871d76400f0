# SPDX-License-Identifier: GPL-3.0-or-later
"""User interface: the material panel, the render panel's bake, the viewport draw handler and its feedback."""

from __future__ import annotations

import bpy

from ..render import viewport
from . import material_panel, render_panel, viewport_feedback

classes = material_panel.classes + render_panel.classes

_register_classes, _unregister_classes = bpy.utils.register_classes_factory(classes)


def register() -> None:
    _register_classes()
    viewport.register()
    viewport_feedback.register()


def unregister() -> None:
    viewport_feedback.unregister()
    viewport.unregister()
    _unregister_classes()
