# SPDX-License-Identifier: GPL-3.0-or-later
"""Properties > Render > Pixel Displacement: the scene-wide Bake Comparison and its report.

The bake renders the scene's camera over every enabled material, so it lives with the render
settings; the material panel keeps a shortcut to the same operator.
"""

from __future__ import annotations

import bpy


class PIXELDISP_PT_render(bpy.types.Panel):
    bl_label = "Pixel Displacement"
    bl_idname = "PIXELDISP_PT_render"
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "render"
    bl_options = {"DEFAULT_CLOSED"}

    @classmethod
    def poll(cls, context) -> bool:
        return context.scene is not None

    def draw(self, context) -> None:
        layout = self.layout
        enabled = sorted(
            {
                s.material.name
                for o in context.scene.objects
                if o.type == "MESH"
                for s in o.material_slots
                if s.material is not None and s.material.pixel_displacement.enabled
            }
        )
        col = layout.column(align=True)
        col.label(text=f"Previewed Materials: {len(enabled)}", icon="MATERIAL")
        row = layout.row(align=True)
        row.operator("pixel_displacement.bake_comparison", icon="RENDER_STILL")
        row.operator("pixel_displacement.open_report", icon="URL")


classes = (PIXELDISP_PT_render,)
