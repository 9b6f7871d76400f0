# SPDX-License-Identifier: GPL-3.0-or-later
"""What the material panel says about a material's height source: computed here, drawn by ui/.

``panel_state(material, obj)`` never raises: whatever the node tree holds,
it returns a log (core/log.py) whose entries the panel draws as rows (text,
icon: ``PanelState.rows``), the height source as read, and whether the Bake
Height to Image operator applies.  The panel's draw() only lays these out, so
every message is tested through this function.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import bpy

from ..core.log import Entry, Log
from . import scene_reading

ICONS = {"ERROR": "ERROR", "WARNING": "INFO", "INFO": "INFO"}


def icon(entry: Entry) -> str:
    """The panel row's icon of a log entry (ERROR: not drawn; WARNING: drawn, differs; INFO: for the artist)."""
    return ICONS.get(entry.severity, "INFO")


@dataclass
class PanelState:
    log: Log = field(default_factory=Log)
    image_name: str = ""
    uv_map: str = ""
    midlevel: float = 0.5
    scale: float = 0.1
    offer_bake: bool = False  # the Displacement node's Height is something the preview cannot evaluate
    displacement_method: str = "BUMP"  # the material's own (Material > Settings > Displacement)
    final_render: str = ""  # what the final render shows with that method
    previews_as_bump: bool = False  # Bump Only, and no displacement preview asked for

    @property
    def messages(self) -> list[Entry]:
        return self.log.entries

    @property
    def rows(self) -> list[tuple[str, str]]:
        """(text, icon) per entry: what the panel draws, in order."""
        return [(e.text, icon(e)) for e in self.log]

    @property
    def ok(self) -> bool:
        return not self.log.has_errors


def _height_is_procedural(material: bpy.types.Material) -> bool:
    """A Displacement node whose Height comes from anything but an Image Texture."""
    chain = scene_reading.displacement_chain(material)
    return chain.height_node is not None and chain.height_node.type != "TEX_IMAGE"


def _image_messages(image: bpy.types.Image) -> list[Entry]:
    out: list[Entry] = []
    try:
        packed = image.packed_file is not None
        path = image.filepath
        source = image.source
        has_data = image.has_data or (image.size[0] > 0 and image.size[1] > 0)
    except ReferenceError:
        return [Entry("ERROR", "The height image was removed.")]
    if packed:
        out.append(Entry("INFO", f"Image '{image.name}' is packed in the .blend."))
    elif source == "FILE" and path and not os.path.exists(bpy.path.abspath(path, library=image.library)):
        if has_data:  # removed after it was loaded: Blender keeps the pixels, so the preview still draws
            out.append(
                Entry(
                    "WARNING",
                    f"Image '{image.name}': file not found ({path}); the preview uses the "
                    "pixels loaded before, until the image is reloaded.",
                )
            )
        else:
            out.append(Entry("ERROR", f"Image '{image.name}': file not found ({path})."))
        return out
    if source in {"SEQUENCE", "MOVIE", "TILED"}:
        out.append(
            Entry("ERROR", f"Image '{image.name}' is a {source.lower()}; only single images are previewed.")
        )
    elif not has_data:
        out.append(
            Entry(
                "ERROR",
                f"Image '{image.name}' has no pixels: its file is missing or unreadable "
                f"({path or 'no file path'}).",
            )
        )
    return out


def _uv_messages(obj, uv_map: str) -> list[Entry]:
    if obj is None or obj.type != "MESH":
        return []
    if len(obj.data.polygons) == 0:  # scene reading refuses it before looking at UVs
        return [Entry("ERROR", f"Mesh '{obj.data.name}' has no faces.")]
    layers = obj.data.uv_layers
    if uv_map:
        if layers.get(uv_map) is None:
            return [Entry("ERROR", f"Mesh '{obj.data.name}' has no UV map '{uv_map}'.")]
    elif len(layers) == 0:
        return [Entry("ERROR", f"Mesh '{obj.data.name}' has no UV map; per-pixel displacement needs UVs.")]
    return []


def panel_state(material: bpy.types.Material | None, obj: bpy.types.Object | None = None) -> PanelState:
    """The panel's lines for a material on an object (either may be None); never raises."""
    state = PanelState()
    if material is None:
        state.log.entries.append(Entry("INFO", "No material."))
        return state
    try:
        src = scene_reading.read_height_source(material)
        state.log.extend(src.problems)
        state.uv_map, state.midlevel, state.scale = src.uv_map, src.midlevel, src.scale
        if src.image is not None:
            state.image_name = src.image.name
            state.log.extend(_image_messages(src.image))
        if src.image is not None or material.pixel_displacement.height_source == "IMAGE":
            state.log.extend(_uv_messages(obj, src.uv_map))
        method = scene_reading.displacement_method(material)
        state.displacement_method = scene_reading.DISPLACEMENT_METHOD_LABELS.get(method, method.title())
        state.final_render = scene_reading.FINAL_RENDER.get(method, "")
        state.previews_as_bump = scene_reading.previews_as_bump(material)
        if state.previews_as_bump:
            state.log.entries.append(
                Entry(
                    "INFO",
                    "Previewing as bump, as the render will look (Bump Only). "
                    "Turn on Preview Displacement to see the relief.",
                )
            )
        elif method == "BUMP":
            state.log.entries.append(
                Entry(
                    "WARNING",
                    "Previewing relief the final render will not have: the "
                    "material's Displacement method is Bump Only.",
                )
            )
        node_source = material.pixel_displacement.height_source == "NODE"
        state.offer_bake = node_source and _height_is_procedural(material)
        from . import scene_cache  # the viewport's own findings: errors met while drawing

        if obj is not None:
            where = f"{obj.name} / {material.name}"
            for error in scene_cache.errors().at(where):  # the panel names the place: "Viewport: ..."
                state.log.add(error.severity, error.message, "Viewport")
            building = scene_cache.entry_building(obj.name, material.name)
            if building:
                state.log.add("INFO", building, "Viewport")
            known = {m.text for m in state.messages}
            for p in scene_cache.entry_problems(obj.name, material.name):
                if p.message not in known:
                    state.log.entries.append(p)
                    known.add(p.message)
    except Exception as error:  # the panel must draw whatever the data holds
        state.log.entries.append(
            Entry("ERROR", f"Could not read the material: {type(error).__name__}: {error}")
        )
    return state
