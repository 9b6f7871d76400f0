# SPDX-License-Identifier: GPL-3.0-or-later
"""Pixel Displacement: per-pixel displacement preview, checked against true geometry.

This root module only delegates.  It does not import ``bpy`` at module level,
so ``pixel_displacement.core`` stays importable in plain Python (tests, tools).
Every submodule in ``_MODULES`` exposes ``register()`` / ``unregister()``;
they are registered in order and unregistered in reverse.  Adding a submodule
is one entry in that tuple.

A script on the ``bpy`` module that registers the add-on and exits without
``unregister()`` would otherwise leave GPU textures, batches and shaders in
module caches that Python frees during finalization, after Blender's own exit
hook (``bpy``'s atexit) destroyed the GPU context: a segfault (status 139).
``register()`` therefore adds an atexit hook that unregisters first; atexit
runs hooks last-in first-out, so it runs before Blender's, while the context
still exists.  Blender's binary disables add-ons before it quits, so there the
hook is already gone.
"""

from __future__ import annotations

import atexit
import importlib
import importlib.util
import sys
from types import ModuleType

# Registration order.  Later entries may rely on earlier ones (the UI on the
# operators, everything on the Material settings), never the other way round.
_MODULES: tuple[str, ...] = (
    "properties",
    "cli",
    "operators",
    "ui",
)

# Optional hook that frees GPU textures, batches and shaders made on first use;
# the module belongs to the renderer and may not exist yet.
_GPU_RESOURCES = "render.gpu_resources"

_registered: list[ModuleType] = []


def _import(name: str) -> ModuleType:
    return importlib.import_module(f"{__package__}.{name}")


def _unregister_at_exit() -> None:
    """Interpreter exit while registered: free the GPU resources while Blender's context still exists."""
    try:
        unregister()
    except Exception as error:  # exit must go on; say what went wrong
        print(
            f"Pixel Displacement: unregister at exit failed: {type(error).__name__}: {error}", file=sys.stderr
        )


def register() -> None:
    if _registered:
        # A second register() without unregister() would register classes twice.
        unregister()
    atexit.register(_unregister_at_exit)
    try:
        for name in _MODULES:
            module = _import(name)
            module.register()
            _registered.append(module)
    except Exception:
        # Leave Blender as it was: undo what already registered, then report.
        unregister()
        raise


def unregister() -> None:
    atexit.unregister(_unregister_at_exit)
    if importlib.util.find_spec(f"{__package__}.{_GPU_RESOURCES}") is not None:
        _import(_GPU_RESOURCES).free_all()
    while _registered:
        _registered.pop().unregister()
