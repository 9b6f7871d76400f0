# SPDX-License-Identifier: GPL-3.0-or-later
"""Bake Height to Image: the Displacement node's Height input, whatever feeds it, into a float image.

The bake is a Cycles EMIT bake of a temporary copy of the material in which
the Height socket's source drives an Emission shader (grey = height).  The
copy is assigned to the object's slot only for the bake; the slot, the
render engine and its settings, the selection and the active object are put
back and the copy is removed on every exit path.  The user's material is
unchanged, except that with ``use_baked`` the Pixel Displacement settings
(ours, not the node tree) switch their height source to the new image, with
the node's Midlevel and Scale.
"""

from __future__ import annotations

import bpy
from bpy.props import BoolProperty, IntProperty

from ..render import scene_reading


def height_source_socket(material: bpy.types.Material):
    """(Displacement node, the socket feeding its Height) or (None, message)."""
    chain = scene_reading.displacement_chain(material)
    if chain.tree is None:
        return None, "The material has no node tree."
    if chain.output is None:
        return None, "The material has no Material Output node."
    if not chain.from_displacement_node:
        return None, "The Material Output's Displacement does not come from a Displacement node."
    if chain.height_node is None:
        return None, "The Displacement node's Height is not connected."
    return (chain.displacement, chain.height_socket), ""


class _Restore:
    """Remembers what the bake changes on the scene and object, and puts it back."""

    def __init__(self, context, obj, slot_index: int) -> None:
        scene = context.scene
        self.scene, self.obj, self.slot_index = scene, obj, slot_index
        self.engine = scene.render.engine
        self.samples = scene.cycles.samples if hasattr(scene, "cycles") else None
        self.device = scene.cycles.device if hasattr(scene, "cycles") else None
        self.slot_material = obj.material_slots[slot_index].material
        self.selected = [o for o in context.view_layer.objects if o.select_get()]
        self.active = context.view_layer.objects.active
        self.view_layer = context.view_layer

    def restore(self) -> None:
        self.obj.material_slots[self.slot_index].material = self.slot_material
        self.scene.render.engine = self.engine
        if self.samples is not None:
            self.scene.cycles.samples = self.samples
            self.scene.cycles.device = self.device
        for o in self.view_layer.objects:
            o.select_set(o in self.selected)
        self.view_layer.objects.active = self.active


class PIXELDISP_OT_bake_height(bpy.types.Operator):
    """Bake the Displacement node's Height input (procedural textures, math nodes) into a new float image
    with a Cycles emission bake, so the per-pixel preview can use it"""

    bl_idname = "pixel_displacement.bake_height"
    bl_label = "Bake Height to Image"
    bl_options = {"REGISTER", "UNDO"}

    resolution: IntProperty(
        name="Resolution",
        description="Width and height of the new image. Bake time and memory grow with its square",
        default=1024,
        min=8,
        max=8192,
    )
    samples: IntProperty(
        name="Samples",
        description="Cycles samples per texel: more smooths the texel's average, at a linear cost",
        default=4,
        min=1,
        max=256,
    )
    use_baked: BoolProperty(
        name="Use in Preview",
        description="Switch this material's Pixel Displacement "
        "height source to the baked image (the node tree itself is not changed)",
        default=False,
    )

    @classmethod
    def poll(cls, context) -> bool:
        obj = getattr(context, "object", None)
        if obj is None or obj.type != "MESH":
            cls.poll_message_set("Select a mesh object")
            return False
        mat = obj.active_material
        if mat is None:
            cls.poll_message_set("The active object has no active material")
            return False
        if not obj.data.uv_layers:
            cls.poll_message_set("The mesh has no UV map to bake onto")
            return False
        found, message = height_source_socket(mat)
        if found is None:
            cls.poll_message_set(message)
            return False
        if not hasattr(context.scene, "cycles"):
            cls.poll_message_set("Cycles is not available in this Blender")
            return False
        return True

    def execute(self, context):
        obj = context.object
        mat = obj.active_material
        slot_index = obj.active_material_index
        found, message = height_source_socket(mat)
        if found is None:
            self.report({"ERROR"}, message)
            return {"CANCELLED"}
        disp, _ = found
        midlevel = float(disp.inputs["Midlevel"].default_value)
        scale = float(disp.inputs["Scale"].default_value)
        image = bpy.data.images.new(
            f"{mat.name} Height",
            self.resolution,
            self.resolution,
            alpha=False,
            float_buffer=True,
            is_data=True,
        )
        image.colorspace_settings.name = "Non-Color"
        temp = mat.copy()
        temp.name = f".{mat.name} height bake"
        restore = _Restore(context, obj, slot_index)
        try:
            self._prepare_copy(temp, image)
            obj.material_slots[slot_index].material = temp
            scene = context.scene
            scene.render.engine = "CYCLES"
            scene.cycles.samples = self.samples
            scene.cycles.device = "CPU"
            for o in context.view_layer.objects:
                o.select_set(o == obj)
            context.view_layer.objects.active = obj
            with context.temp_override(
                object=obj, active_object=obj, selected_objects=[obj], selected_editable_objects=[obj]
            ):
                result = bpy.ops.object.bake(type="EMIT", margin=4, use_clear=True, target="IMAGE_TEXTURES")
            if "FINISHED" not in result:
                raise RuntimeError(f"the Cycles bake returned {set(result)}")
        except Exception as error:
            restore.restore()
            bpy.data.materials.remove(temp)
            bpy.data.images.remove(image)
            self.report({"ERROR"}, f"Bake Height to Image failed: {error}")
            return {"CANCELLED"}
        restore.restore()
        bpy.data.materials.remove(temp)
        image.pack()  # float data survives saving the .blend (packed as OpenEXR)
        if self.use_baked:
            s = mat.pixel_displacement
            s.height_source = "IMAGE"
            s.height_image = image
            s.midlevel = midlevel
            s.scale = scale
            s.uv_map = obj.data.uv_layers.active.name if obj.data.uv_layers.active else ""
        self.report(
            {"INFO"},
            f"Baked the height of '{mat.name}' into image '{image.name}'"
            + (" and switched the preview to it" if self.use_baked else ""),
        )
        return {"FINISHED"}

    @staticmethod
    def _prepare_copy(temp: bpy.types.Material, image: bpy.types.Image) -> None:
        """In the copy only: Height source -> Emission -> Surface; an active Image Texture node as target."""
        tree = temp.node_tree
        (disp, socket), _ = height_source_socket(temp)
        out = scene_reading.displacement_chain(temp).output
        emission = tree.nodes.new("ShaderNodeEmission")
        emission.inputs["Strength"].default_value = 1.0
        tree.links.new(socket, emission.inputs["Color"])
        tree.links.new(emission.outputs["Emission"], out.inputs["Surface"])
        for link in list(out.inputs["Displacement"].links):
            tree.links.remove(link)  # bake the undisplaced surface: we want the height, not its effect
        target = tree.nodes.new("ShaderNodeTexImage")
        target.image = image
        for node in tree.nodes:
            node.select = node == target
        tree.nodes.active = target
