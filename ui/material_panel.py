# SPDX-License-Identifier: GPL-3.0-or-later
"""Properties > Material > Pixel Displacement.

draw() only lays out: what it says about the height source comes from
render.panel_messages.panel_state, which never raises.  Operators written
elsewhere (bake comparison, benchmark) are drawn only when registered.
"""

from __future__ import annotations

import textwrap

import bpy

from ..core import methods
from ..render import cost_calibration, panel_messages, promise_check, scene_cache

# Blender names an operator's class from its bl_idname: pixel_displacement.x -> PIXEL_DISPLACEMENT_OT_x.
_COMPARISON = "PIXEL_DISPLACEMENT_OT_bake_comparison"
_BENCHMARK = "PIXEL_DISPLACEMENT_OT_benchmark"


def _draw_chosen(layout, context, mat) -> None:
    """What the Automatic method drew the active object with at its last viewport frame, and why."""
    obj = getattr(context, "object", None)
    chosen = scene_cache.chosen_settings(obj.name, mat.name) if obj is not None else None
    box = layout.box()
    if chosen is None or not chosen.chosen_by:
        box.label(text="Chosen per view when the viewport draws it", icon="INFO")
        return
    label, _, reason = chosen.chosen_by.partition(": ")
    box.label(text=f"Drawn With: {label}", icon="CHECKMARK")
    for line in textwrap.wrap(reason, 56):
        box.label(text=line)
    for text, icon in check_lines(obj.name, mat.name, chosen):
        box.label(text=text, icon=icon)


def check_lines(obj_name: str, mat_name: str, chosen) -> list[tuple[str, str]]:
    """(text, icon) lines of the promise checked on the view's pixels once it was still
    (render/promise_check.py), for the pick ``chosen`` drawn last."""
    check = promise_check.result(obj_name, mat_name)
    if check is None or check.drawn_with != chosen.with_(chosen_by="").label():
        return [("Checked against the exact surface when the view stops", "TIME")]
    verdict = "Target Kept" if check.kept else "Target Missed"
    lines = [(f"Checked: {verdict}", "CHECKMARK" if check.kept else "ERROR")]
    detail = f"{check.summary} ({check.width}x{check.height} of the view)"
    return lines + [(line, "NONE") for line in textwrap.wrap(detail, 56)]


class PIXELDISP_PT_material(bpy.types.Panel):
    bl_label = "Pixel Displacement"
    bl_idname = "PIXELDISP_PT_material"
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "material"
    bl_options = {"DEFAULT_CLOSED"}

    @classmethod
    def poll(cls, context) -> bool:
        return getattr(context, "material", None) is not None

    def draw_header(self, context) -> None:
        self.layout.prop(context.material.pixel_displacement, "enabled", text="")

    def draw(self, context) -> None:
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        mat = context.material
        s = mat.pixel_displacement
        body = layout.column()
        body.active = s.enabled

        col = body.column()
        col.prop(s, "method")
        if s.method == "INTERVAL":
            col.prop(s, "interval_inner")
            col.prop(s, "interval_bounds")
            col.prop(s, "block_size")
        elif s.method == methods.AUTOMATIC:
            _draw_chosen(col, context, mat)

        self._draw_height_source(body, context, mat, s)

        row = body.row(align=True)
        if hasattr(bpy.types, _COMPARISON):  # a shortcut: the scene-wide bake lives in Properties > Render
            row.operator("pixel_displacement.bake_comparison", icon="RENDER_STILL")
            row.operator("pixel_displacement.open_report", text="", icon="URL")
        if hasattr(bpy.types, _BENCHMARK):
            row.operator("pixel_displacement.benchmark", icon="TIME")

    @staticmethod
    def _draw_height_source(layout, context, mat, s) -> None:
        box = layout.box()
        box.label(text="Height Source", icon="IMAGE_DATA")
        box.prop(s, "height_source")
        state = panel_messages.panel_state(mat, getattr(context, "object", None))
        if s.height_source == "IMAGE":
            box.prop(s, "height_image")
            obj = getattr(context, "object", None)
            if obj is not None and obj.type == "MESH":  # a search over the mesh's own UV maps
                box.prop_search(s, "uv_map", obj.data, "uv_layers", icon="GROUP_UVS")
            else:
                box.prop(s, "uv_map")
            box.prop(s, "midlevel")
            box.prop(s, "scale")
        else:
            col = box.column(align=True)
            col.label(text=f"Image: {state.image_name or '—'}")
            col.label(text=f"UV Map: {state.uv_map or 'active render UV map'}")
            col.label(text=f"Midlevel: {state.midlevel:.3f}   Scale: {state.scale:.3f}")
        col = box.column(align=True)
        owner = mat if hasattr(mat, "displacement_method") else getattr(mat, "cycles", None)
        if owner is not None and hasattr(
            owner, "displacement_method"
        ):  # Blender's own setting, editable here
            col.prop(owner, "displacement_method", text="Displacement Method", icon="MOD_DISPLACE")
        else:
            col.label(text=f"Displacement Method: {state.displacement_method}", icon="MOD_DISPLACE")
        col.label(text=state.final_render)
        if state.displacement_method == "Bump Only":
            col.prop(s, "preview_displacement")
        for text, icon in state.rows:  # the panel's replay of its log
            box.label(text=text, icon=icon)
        if state.offer_bake:
            box.label(text="Height comes from nodes the preview cannot evaluate per pixel.", icon="INFO")
            op = box.operator("pixel_displacement.bake_height", icon="RENDER_STILL")
            op.use_baked = True


class _SubPanel:
    """A sub-panel of the material panel, as Blender's own panels nest theirs."""

    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "material"
    bl_parent_id = "PIXELDISP_PT_material"
    bl_options = {"DEFAULT_CLOSED"}

    @classmethod
    def poll(cls, context) -> bool:
        return getattr(context, "material", None) is not None

    def _body(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        s = context.material.pixel_displacement
        col = layout.column()
        col.active = s.enabled
        return col, s


class PIXELDISP_PT_material_quality(_SubPanel, bpy.types.Panel):
    bl_label = "Quality"
    bl_idname = "PIXELDISP_PT_material_quality"
    bl_options = set()  # open: the setting most often changed

    def draw(self, context) -> None:
        col, s = self._body(context)
        if s.method == methods.AUTOMATIC:  # the choice is made for the target
            col.prop(s, "error_target")
            costs = col.column(align=True)
            # apply_saved: this GPU's kept calibration, read once per session (here before any pick, too).
            costs.label(text=f"Costs: {cost_calibration.apply_saved()}", icon="TIME")
            first_use = cost_calibration.first_use_status()
            if first_use:
                costs.label(text=first_use[0].upper() + first_use[1:], icon="SORTTIME")
            costs.operator("pixel_displacement.calibrate_costs", icon="PREFERENCES")
            return
        col.prop(s, "quality_mode")
        if s.quality_mode == "AUTO":
            col.prop(s, "error_target")
        else:
            col.prop(s, "steps")
            col.prop(s, "refine_steps")


class PIXELDISP_PT_material_shading(_SubPanel, bpy.types.Panel):
    bl_label = "Shading"
    bl_idname = "PIXELDISP_PT_material_shading"

    def draw(self, context) -> None:
        col, s = self._body(context)
        col.prop(s, "self_shadow")
        col.prop(s, "silhouettes")
        col.prop(s, "fade_distance")
        col = col.column(heading="Texture Space")
        col.prop(s, "flip_tangent")
        col.prop(s, "flip_bitangent")
        col.prop(s, "invert_height")
        col.prop(s, "lock_to_object_scale")


class PIXELDISP_PT_material_debug(_SubPanel, bpy.types.Panel):
    bl_label = "Debug"
    bl_idname = "PIXELDISP_PT_material_debug"

    def draw(self, context) -> None:
        col, s = self._body(context)
        col.prop(s, "debug_view")


classes = (
    PIXELDISP_PT_material,
    PIXELDISP_PT_material_quality,
    PIXELDISP_PT_material_shading,
    PIXELDISP_PT_material_debug,
)
