# SPDX-License-Identifier: GPL-3.0-or-later
"""Ground truth B: Cycles' own displacement of the same view, a per-pixel judge and a final-look image.

The user's objects and materials are never edited: each enabled object gets a
temporary copy (sharing its mesh) whose material slots are linked to the
object and filled with copies of the materials set to true displacement, with
a Subdivision Surface modifier (Simple; adaptive, micro-polygons of
ADAPTIVE_PIXEL_SIZE pixels, where the version has it).  The originals, and every other object the bake does not
compare, are hidden from the render for the duration, so Cycles covers exactly
the surfaces the methods draw.  Every scene setting touched is saved first and
restored in ``finally``; every temporary datablock (copies, the Render Result
image if it was new) is removed.

One render gives both: a box filter 0.01 px wide puts every sample's camera ray
through the pixel's centre (depth of field and motion blur off for the render),
so the Depth (planar Z), Normal, UV and Position passes and the transparent
film's alpha are the centre ray's first hit, as the methods' buffers are, while
the samples still average the lighting of the beauty image (aliased, as the
preview is; sRGB-encoded from the linear Combined pass, not through the scene's
view transform).  The passes come back in a
multi-layer EXR read with OpenImageIO.
"""

from __future__ import annotations

import signal
import tempfile
import threading
import time
from pathlib import Path

import bpy
import numpy as np

from ..core import images
from ..core.comparison import Buffers
from ..render import scene_reading

# Cycles' micro-polygon size for adaptive subdivision, in pixels.  Half a pixel (its default, and the curved
# proof's in tests/test_cycles_curved.py, on smooth maps) cuts the corners of a steep map's texel kinks: on
# the flat bake test's bricks (64^2 over a 2 m plane, 192x144, the exact cell walk against Cycles), depth p99
# was 4.0% of the range at 0.5 px, 0.92% at 0.25 px, 0.65% at 0.2 px and 0.20% at 0.1 px (Cycles 0.7, 3.2,
# 8.0 and 27 s on the shared machine); on the demo 1.15% at 0.25 px.  A fifth of a pixel is the judge's
# default: under the 1% target on both at a few times the cost of Cycles' default.
ADAPTIVE_PIXEL_SIZE = 0.2
# Micro-triangles Cycles may dice for the judge (about 2 per square of micro-polygon over the covered pixels):
# at some 100 bytes each with its BVH, 12 M is about 1.2 GiB.  A larger view of more covered pixels gets
# coarser micro-polygons (pixel_size_for), said in the report, rather than a render that runs out of memory.
MAX_MICRO_TRIANGLES = 12_000_000


def pixel_size_for(covered_pixels: int) -> float:
    """The judge's micro-polygon size in pixels: ADAPTIVE_PIXEL_SIZE, coarser where that would dice more than
    MAX_MICRO_TRIANGLES over `covered_pixels` (the surfaces' pixels in Cycles' image)."""
    return max(ADAPTIVE_PIXEL_SIZE, float(np.sqrt(2.0 * max(covered_pixels, 0) / MAX_MICRO_TRIANGLES)))


CENTRE_RAY_FILTER_PX = 0.01  # box filter width: every sample's ray through the pixel centre
NO_HIT_DEPTH = 1e9  # Cycles' Z pass is 1e10 where the ray escapes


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
    view_layer=None,
    pixel_size: float = ADAPTIVE_PIXEL_SIZE,
) -> tuple[dict, Buffers]:
    """Render the scene's enabled objects with true displacement: the beauty to `path` (PNG), and the centre
    rays' passes as Buffers (rows bottom-up, as the GPU's; no texture height or map id); returns what was
    done and the passes."""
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
        view_layer = _set_centre_rays(saved, scene, camera, size, samples, view_layer)
        candidates = objects if objects is not None else [o for o in scene.objects if o.visible_get()]
        adaptive = _link_displaced_copies(
            saved, scene, candidates, pixel_size, temp_objects, temp_materials, changes
        )
        if not temp_objects:
            raise CyclesUnavailable("no enabled object to render")
        _hide_others(saved, scene, temp_objects, changes)
        channels = _render_channels(saved, scene)
        passes = centre_ray_passes(channels)
        combined = exr_pass(channels, "Combined", "RGBA")
        # The beauty over the film's grey: the transparent film was set for coverage only.
        rgb = combined[..., :3] + (1.0 - combined[..., 3:4]) * BACKGROUND
        images.write_png(Path(path), rgb)
    finally:
        for obj in temp_objects:
            bpy.data.objects.remove(obj, do_unlink=True)
        for mat in temp_materials:
            bpy.data.materials.remove(mat, do_unlink=True)
        for owner, attr, value in reversed(saved):
            setattr(owner, attr, value)
        if not had_render_result and "Render Result" in bpy.data.images:
            bpy.data.images.remove(bpy.data.images["Render Result"])
    info = {
        "image": Path(path).name,
        "samples": int(samples),
        "width": int(size[0]),
        "height": int(size[1]),
        "seconds": time.perf_counter() - start,
        "method": f"true displacement, {'adaptive' if adaptive else 'fixed'} subdivision",
        "changed_on_copies": changes,
        "scene_settings_restored": sorted(dict.fromkeys(f"{type(o).__name__}.{a}" for o, a, _ in saved)),
        "adaptive_pixel_size": pixel_size if adaptive else None,
        "filter": f"box {CENTRE_RAY_FILTER_PX} px (centre rays)",
        "covered_pixels": int(np.count_nonzero(passes.mask)),
    }
    return info, passes


def _set_centre_rays(saved: list, scene, camera, size, samples: int, view_layer):
    """Cycles set for centre rays (one instant, a 0.01 px box filter, no depth of field) at `size`, its
    passes on and a transparent film for coverage; returns the view layer rendered."""
    render_settings = scene.render
    _set(saved, render_settings, "engine", "CYCLES")
    _set(saved, render_settings, "resolution_x", int(size[0]))
    _set(saved, render_settings, "resolution_y", int(size[1]))
    _set(saved, render_settings, "resolution_percentage", 100)
    _set(saved, render_settings, "film_transparent", True)  # alpha: coverage
    _set(saved, render_settings, "use_persistent_data", False)
    _set(saved, scene, "camera", camera)
    _set(saved, scene.cycles, "samples", int(samples))
    _set(saved, scene.cycles, "use_denoising", False)
    _set(saved, scene.cycles, "device", "CPU")
    _set(saved, scene.cycles, "use_adaptive_sampling", False)
    _set(saved, scene.cycles, "pixel_filter_type", "BOX")
    _set(saved, scene.cycles, "filter_width", CENTRE_RAY_FILTER_PX)
    _set(saved, render_settings, "use_motion_blur", False)  # centre rays: one instant, one point per pixel
    if camera.type == "CAMERA" and hasattr(camera.data, "dof"):
        _set(saved, camera.data.dof, "use_dof", False)
    view_layer = scene.view_layers[0] if view_layer is None else view_layer
    for name in ("use_pass_z", "use_pass_normal", "use_pass_uv", "use_pass_position"):
        _set(saved, view_layer, name, True)
    _set(saved, view_layer, "use", True)
    return view_layer


def _link_displaced_copies(
    saved: list, scene, candidates, pixel_size: float, temp_objects, temp_materials, changes
) -> bool:
    """A temporary copy of each candidate mesh object with enabled materials, its materials copied and set
    to true displacement, an adaptive Simple subdivision added, the original hidden from the render;
    returns whether the subdivision is adaptive (it is where this Blender has it)."""
    adaptive = False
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
            mod.adaptive_space = "PIXEL"
            mod.adaptive_pixel_size = pixel_size
            _set(saved, scene.cycles, "dicing_rate", 1.0)  # 5.x: a multiplier of the modifier's size
            adaptive = True
        elif hasattr(copy, "cycles") and hasattr(copy.cycles, "use_adaptive_subdivision"):
            _set(saved, scene.cycles, "feature_set", "EXPERIMENTAL")  # 4.5: adaptive is experimental
            copy.cycles.use_adaptive_subdivision = True
            _set(saved, scene.cycles, "dicing_rate", pixel_size)  # 4.5: the pixel size itself
            adaptive = True
        else:
            mod.levels = mod.render_levels = 4
        changes.append(
            f"copy of object {obj.name!r}: Subdivision Surface (Simple, "
            f"{'adaptive' if adaptive else 'level 4'}) added; the original hidden from the render"
        )
        scene.collection.objects.link(copy)
        _set(saved, obj, "hide_render", True)
    return adaptive


def _hide_others(saved: list, scene, temp_objects, changes) -> None:
    """Only the compared surfaces: anything else would cover pixels no method draws."""
    others = [
        o
        for o in scene.objects
        if o not in temp_objects and o.type not in {"CAMERA", "LIGHT"} and not o.hide_render
    ]
    for obj in others:
        _set(saved, obj, "hide_render", True)
    if others:
        changes.append(
            f"{len(others)} other object{'s' if len(others) != 1 else ''} hidden from the render "
            "(only the compared surfaces are judged)"
        )


def _render_channels(saved: list, scene) -> dict:
    """Render the scene to a multi-layer EXR in a temporary folder and read its channels; raises where the
    render was interrupted or did not finish."""
    render_settings = scene.render
    with tempfile.TemporaryDirectory(prefix="pd_cycles_") as tmp:
        _set(saved, render_settings, "filepath", str(Path(tmp) / "frame"))
        settings = render_settings.image_settings
        if hasattr(settings, "media_type"):  # 5.x: multi-layer is a media type
            _set(saved, settings, "media_type", "MULTI_LAYER_IMAGE")
        _set(saved, settings, "file_format", "OPEN_EXR_MULTILAYER")
        _set(saved, settings, "color_depth", "32")
        _set(saved, settings, "exr_codec", "ZIP")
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
        written = sorted(Path(tmp).glob("*.exr"))
        if not written:
            raise CyclesUnavailable("Cycles wrote no image")
        channels = read_exr_channels(written[0])
    return channels


BACKGROUND = 0.05  # linear grey under the beauty image's transparent film


def read_exr_channels(path: Path) -> dict[str, np.ndarray]:
    """Every channel of every subimage (part) of a multi-layer EXR, by its full name, rows top-down."""
    oiio = images.oiio
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise CyclesUnavailable(f"cannot read Cycles' EXR: {oiio.geterror()}")
    channels: dict[str, np.ndarray] = {}
    try:
        sub = 0
        while inp.seek_subimage(sub, 0):
            spec = inp.spec()
            pixels = inp.read_image(sub, 0, 0, spec.nchannels, oiio.FLOAT)
            if pixels is None:
                raise CyclesUnavailable(f"cannot read Cycles' EXR: {inp.geterror()}")
            pixels = np.asarray(pixels).reshape(spec.height, spec.width, spec.nchannels)
            for k, name in enumerate(spec.channelnames):
                channels[name] = pixels[..., k]
            sub += 1
    finally:
        inp.close()
    return channels


def exr_pass(channels: dict, layer: str, names: str) -> np.ndarray:
    """Channels ``<layer>.<X>`` (any view-layer prefix) stacked, rows flipped to bottom-up (the GPU's order)."""
    out = []
    for ch in names:
        key = next((k for k in channels if k.endswith(f"{layer}.{ch}")), None)
        if key is None:
            raise CyclesUnavailable(f"Cycles wrote no {layer}.{ch} pass (has: {', '.join(sorted(channels))})")
        out.append(channels[key][::-1])
    return np.stack(out, axis=-1)


def centre_ray_passes(channels: dict) -> Buffers:
    """The judge's buffers from Cycles' passes: coverage from alpha, planar depth, world normal and UV."""
    z = exr_pass(channels, "Depth", "Z")[..., 0].astype(np.float64)
    alpha = exr_pass(channels, "Combined", "A")[..., 0]
    mask = (alpha > 0.5) & (z < NO_HIT_DEPTH)
    return Buffers(
        mask=mask,
        uv=exr_pass(channels, "UV", "UV").astype(np.float64),
        height=None,
        view_depth=np.where(mask, z, 0.0),
        normal=exr_pass(channels, "Normal", "XYZ").astype(np.float64),
        color=None,
        map_id=None,
    )
