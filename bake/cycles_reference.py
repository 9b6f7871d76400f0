# SPDX-License-Identifier: GPL-3.0-or-later
"""Ground truth B: Cycles' own displacement of the same view, as a final-look image.

The user's objects and materials are never edited: each enabled object gets a
temporary copy (sharing its mesh) whose material slots are linked to the
object and filled with copies of the materials set to true displacement, with
a Subdivision Surface modifier (adaptive where the version has it).  The
originals are hidden from the render for the duration.  Every scene setting
touched is saved first and restored in ``finally``; every temporary datablock
(copies, the Render Result image if it was new) is removed.
"""

from __future__ import annotations

import signal
import tempfile
import threading
import time
from pathlib import Path

import bpy

from ..render import scene_reading


class CyclesUnavailable(RuntimeError):
    pass


class CyclesCancelled(KeyboardInterrupt):
    """Cycles stopped early (Esc, Ctrl-C): its partial image is dropped, never reported as the reference."""


def _set(saved: list, owner, attr: str, value) -> None:
    """Set owner.attr and remember the old value, once per (owner, attr)."""
    if not hasattr(owner, attr):
        return
    saved.append((owner, attr, getattr(owner, attr)))
    setattr(owner, attr, value)


def _set_displacement_method(mat: bpy.types.Material) -> str:
    """True displacement on a copy; returns what was changed, as the report states it."""
    owner = mat if hasattr(mat, "displacement_method") else mat.cycles  # 4.5 and 5.x: on the material
    old = scene_reading.DISPLACEMENT_METHOD_LABELS.get(owner.displacement_method, owner.displacement_method)
    owner.displacement_method = "DISPLACEMENT"
    if old == scene_reading.DISPLACEMENT_METHOD_LABELS["DISPLACEMENT"]:
        return ""
    return f"Displacement method {old} -> Displacement Only"


def _note_sigint(events: list[str]):
    """Where Python owns Ctrl-C (the bpy wheel), note it during the render instead of raising.

    Raised inside the render, KeyboardInterrupt lands in the Cycles engine's Python code, which
    swallows it and finishes the render.  Blender itself (its own SIGINT handler) stops Cycles and
    sends render_cancel, so there the handler is left alone.  Returns the function that restores it.
    """
    if (
        threading.current_thread() is not threading.main_thread()
        or signal.getsignal(signal.SIGINT) is not signal.default_int_handler
    ):
        return lambda: None

    def on_sigint(_signum, _frame) -> None:
        events.append("sigint")

    signal.signal(signal.SIGINT, on_sigint)
    return lambda: signal.signal(signal.SIGINT, signal.default_int_handler)


def render(
    scene: bpy.types.Scene,
    camera: bpy.types.Object,
    path: Path,
    size: tuple[int, int],
    samples: int = 16,
    objects=None,
) -> dict:
    """Render the scene's enabled objects with true displacement to `path` (PNG); returns what was done."""
    if not hasattr(scene, "cycles"):
        raise CyclesUnavailable("Cycles is not available in this Blender")
    saved: list = []
    temp_objects: list[bpy.types.Object] = []
    temp_materials: list[bpy.types.Material] = []
    had_render_result = "Render Result" in bpy.data.images
    adaptive = False
    start = time.perf_counter()
    changes: list[str] = []  # what the temporary copies differ in from the user's data
    try:
        render_settings = scene.render
        _set(saved, render_settings, "engine", "CYCLES")
        _set(saved, render_settings, "resolution_x", int(size[0]))
        _set(saved, render_settings, "resolution_y", int(size[1]))
        _set(saved, render_settings, "resolution_percentage", 100)
        _set(saved, render_settings, "film_transparent", False)
        _set(saved, render_settings, "use_persistent_data", False)
        _set(saved, scene, "camera", camera)
        _set(saved, scene.cycles, "samples", int(samples))
        _set(saved, scene.cycles, "use_denoising", False)
        _set(saved, scene.cycles, "device", "CPU")
        _set(
            saved, scene.cycles, "dicing_rate", 2.0
        )  # pixels per micro-polygon edge: coarse enough to be quick
        _set(saved, scene.cycles, "use_adaptive_sampling", False)
        candidates = objects if objects is not None else [o for o in scene.objects if o.visible_get()]
        for obj in [o for o in candidates if o.type == "MESH"]:
            slots = list(scene_reading.enabled_material_slots(obj))
            if not slots:
                continue
            copy = obj.copy()  # shares the mesh: slots are re-linked to the object below
            copy.name = f"PD_cycles_{obj.name}"
            temp_objects.append(copy)
            for index, mat in slots:
                mat_copy = mat.copy()
                mat_copy.name = f"PD_cycles_{mat.name}"
                temp_materials.append(mat_copy)
                changed = _set_displacement_method(mat_copy)
                if changed:
                    changes.append(f"copy of material {mat.name!r}: {changed}")
                copy.material_slots[index].link = "OBJECT"
                copy.material_slots[index].material = mat_copy
            mod = copy.modifiers.new("PD_cycles_subdivision", "SUBSURF")
            mod.subdivision_type = "SIMPLE"
            if hasattr(mod, "use_adaptive_subdivision"):  # 5.x: adaptive subdivision on the modifier
                mod.use_adaptive_subdivision = True
                adaptive = True
            elif hasattr(copy, "cycles") and hasattr(copy.cycles, "use_adaptive_subdivision"):
                _set(saved, scene.cycles, "feature_set", "EXPERIMENTAL")  # 4.5: adaptive is experimental
                copy.cycles.use_adaptive_subdivision = True
                adaptive = True
            else:
                mod.levels = mod.render_levels = 4
            changes.append(
                f"copy of object {obj.name!r}: Subdivision Surface (Simple, "
                f"{'adaptive' if adaptive else 'level 4'}) added; the original hidden from the render"
            )
            scene.collection.objects.link(copy)
            _set(saved, obj, "hide_render", True)
        if not temp_objects:
            raise CyclesUnavailable("no enabled object to render")
        with tempfile.TemporaryDirectory(prefix="pd_cycles_") as tmp:
            _set(saved, render_settings, "filepath", str(Path(tmp) / "frame"))
            _set(saved, render_settings.image_settings, "file_format", "PNG")
            # Cycles catches Ctrl-C / Esc itself and returns a partial image as if it had finished;
            # render_cancel is how it says so.
            # render_complete is how it says it finished (4.5 and 5.2 both send it).
            events: list[str] = []

            def on_cancel(*_args) -> None:
                events.append("cancel")

            def on_complete(*_args) -> None:
                events.append("complete")

            bpy.app.handlers.render_cancel.append(on_cancel)
            bpy.app.handlers.render_complete.append(on_complete)
            restore_sigint = _note_sigint(events)
            try:
                bpy.ops.render.render(write_still=True, scene=scene.name)
            finally:
                restore_sigint()
                bpy.app.handlers.render_cancel.remove(on_cancel)
                bpy.app.handlers.render_complete.remove(on_complete)
            if "cancel" in events or "sigint" in events:
                raise CyclesCancelled("the Cycles render was interrupted")
            if "complete" not in events:
                raise CyclesUnavailable("Cycles did not finish the render")
            written = Path(tmp) / "frame.png"
            if not written.exists():
                candidates = sorted(Path(tmp).glob("*.png"))
                if not candidates:
                    raise CyclesUnavailable("Cycles wrote no image")
                written = candidates[0]
            Path(path).write_bytes(written.read_bytes())
    finally:
        for obj in temp_objects:
            bpy.data.objects.remove(obj, do_unlink=True)
        for mat in temp_materials:
            bpy.data.materials.remove(mat, do_unlink=True)
        for owner, attr, value in reversed(saved):
            setattr(owner, attr, value)
        if not had_render_result and "Render Result" in bpy.data.images:
            bpy.data.images.remove(bpy.data.images["Render Result"])
    return {
        "image": Path(path).name,
        "samples": int(samples),
        "width": int(size[0]),
        "height": int(size[1]),
        "seconds": time.perf_counter() - start,
        "method": f"true displacement, {'adaptive' if adaptive else 'fixed'} subdivision",
        "changed_on_copies": changes,
        "scene_settings_restored": sorted(dict.fromkeys(f"{type(o).__name__}.{a}" for o, a, _ in saved)),
    }
