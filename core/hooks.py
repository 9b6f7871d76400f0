# SPDX-License-Identifier: GPL-3.0-or-later
"""Adding and removing callbacks on a list of them (Blender's ``bpy.app.handlers`` lists and the add-on's own
listener lists) so that registering twice adds once and unregistering leaves none."""

from __future__ import annotations

from collections.abc import Callable


def add_once(hooks: list, callback: Callable) -> None:
    """Append ``callback`` unless it is there already (a second register() must not call it twice)."""
    if callback not in hooks:
        hooks.append(callback)


def remove_all(hooks: list, callback: Callable) -> None:
    """Remove every copy of ``callback`` (an earlier reload may have left more than one)."""
    while callback in hooks:
        hooks.remove(callback)
