# SPDX-License-Identifier: GPL-3.0-or-later
"""The material panel's messages for each bad setup, through panel_state (what draw() shows),
and the Bake Height to Image operator on a procedural height (a real Cycles bake)."""

from __future__ import annotations

import bpy
import numpy as np
import pytest
from conftest import reset_factory_settings
from pixel_displacement.render import panel_messages


def plane(name="Plane", uv=True):
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata([(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0)], [], [(0, 1, 2, 3)])
    if uv:
        layer = mesh.uv_layers.new(name="UVMap")
        for loop, coord in zip(mesh.loops, [(0, 0), (1, 0), (1, 1), (0, 1)]):
            layer.data[loop.index].uv = coord
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def material(height="image", *, image=True, vector=None, midlevel_linked=False):
    mat = bpy.data.materials.new("Mat")
    if mat.node_tree is None:
        mat.use_nodes = True
    tree = mat.node_tree
    out = next(n for n in tree.nodes if n.type == "OUTPUT_MATERIAL")
    disp = tree.nodes.new("ShaderNodeDisplacement")
    tree.links.new(disp.outputs["Displacement"], out.inputs["Displacement"])
    if height == "image":
        tex = tree.nodes.new("ShaderNodeTexImage")
        if image:
            tex.image = bpy.data.images.new("H", 8, 8, float_buffer=True)
        tree.links.new(tex.outputs["Color"], disp.inputs["Height"])
        if vector == "object":
            coords = tree.nodes.new("ShaderNodeTexCoord")
            tree.links.new(coords.outputs["Object"], tex.inputs["Vector"])
    elif height == "noise":
        noise = tree.nodes.new("ShaderNodeTexNoise")
        math_node = tree.nodes.new("ShaderNodeMath")
        tree.links.new(noise.outputs["Fac"], math_node.inputs[0])
        tree.links.new(math_node.outputs[0], disp.inputs["Height"])
    if midlevel_linked:
        value = tree.nodes.new("ShaderNodeValue")
        tree.links.new(value.outputs[0], disp.inputs["Midlevel"])
    disp.inputs["Scale"].default_value = 0.25
    disp.inputs["Midlevel"].default_value = 0.4
    mat.pixel_displacement.enabled = True
    mat.displacement_method = "DISPLACEMENT"  # relief in the render too: the preview draws it
    return mat


@pytest.fixture
def scene(addon):
    reset_factory_settings()


def texts(state, severity=None):
    return [m.text for m in state.messages if severity is None or m.severity == severity]


def test_good_setup_reads_image_uv_midlevel_scale(scene):
    obj = plane()
    state = panel_messages.panel_state(material(), obj)
    assert state.ok and not state.offer_bake, texts(state)
    assert (state.image_name, state.midlevel, state.scale) == ("H", pytest.approx(0.4), pytest.approx(0.25))


def test_no_image(scene):
    state = panel_messages.panel_state(material(image=False), plane())
    assert any("has no image" in t for t in texts(state, "ERROR"))
    assert panel_messages.icon(state.messages[0]) == "ERROR"
    assert state.rows[0] == (state.messages[0].text, "ERROR")  # what the panel draws


def test_image_with_missing_file(scene, tmp_path):
    mat = material()
    image = mat.node_tree.nodes["Image Texture"].image
    image.source = "FILE"
    image.filepath = str(tmp_path / "gone.exr")
    state = panel_messages.panel_state(mat, plane())
    assert any("file not found" in t and "gone.exr" in t for t in texts(state, "ERROR")), texts(state)


def test_packed_image_is_an_info_line(scene, tmp_path):
    mat = material()
    image = mat.node_tree.nodes["Image Texture"].image
    image.filepath_raw = str(tmp_path / "h.exr")
    image.file_format = "OPEN_EXR"
    image.save()
    image.pack()
    assert image.packed_file is not None
    state = panel_messages.panel_state(mat, plane())
    assert any("packed" in m.text and panel_messages.icon(m) == "INFO" for m in state.messages), texts(state)
    assert state.ok


def test_no_uv_map(scene):
    state = panel_messages.panel_state(material(), plane(uv=False))
    assert any("no UV map" in t for t in texts(state, "ERROR")), texts(state)
    mat = material()
    mat.pixel_displacement.height_source = "IMAGE"
    mat.pixel_displacement.height_image = bpy.data.images["H"]
    mat.pixel_displacement.uv_map = "Missing"
    state = panel_messages.panel_state(mat, plane("P2"))
    assert any("no UV map 'Missing'" in t for t in texts(state, "ERROR")), texts(state)


def test_procedural_height_offers_the_bake(scene):
    state = panel_messages.panel_state(material("noise"), plane())
    assert state.offer_bake
    assert any("Bake Height to Image" in t for t in texts(state, "ERROR"))


def _reroute_before(tree, socket):
    """Put a Reroute node on the link into ``socket``."""
    link = socket.links[0]
    reroute = tree.nodes.new("NodeReroute")
    from_socket = link.from_socket
    tree.links.remove(link)
    tree.links.new(from_socket, reroute.inputs[0])
    tree.links.new(reroute.outputs[0], socket)


def test_the_displacement_chain_is_one_walk_through_reroutes_for_reading_the_panel_and_the_bake(scene):
    from pixel_displacement.operators import bake_height
    from pixel_displacement.render import scene_reading

    mat = material("noise")
    tree = mat.node_tree
    out = next(n for n in tree.nodes if n.type == "OUTPUT_MATERIAL")
    disp = next(n for n in tree.nodes if n.type == "DISPLACEMENT")
    _reroute_before(tree, out.inputs["Displacement"])
    _reroute_before(tree, disp.inputs["Height"])
    chain = scene_reading.displacement_chain(mat)
    assert (chain.output, chain.displacement) == (out, disp) and chain.from_displacement_node
    assert chain.height_node.type == "MATH" and chain.height_socket.node == chain.height_node
    assert bake_height.height_source_socket(mat) == ((disp, chain.height_socket), "")
    assert panel_messages.panel_state(mat, plane()).offer_bake
    tree.links.remove(disp.inputs["Height"].links[0].from_node.inputs[0].links[0])  # the reroute's input
    assert scene_reading.displacement_chain(mat).height_node is None
    assert bake_height.height_source_socket(mat) == (None, "The Displacement node's Height is not connected.")
    assert not panel_messages.panel_state(mat, plane()).offer_bake


def test_unsupported_vector_input(scene):
    state = panel_messages.panel_state(material(vector="object"), plane())
    assert any("Vector input" in t for t in texts(state, "ERROR")), texts(state)
    assert not state.offer_bake


def test_no_nodes(scene):
    mat = bpy.data.materials.new("Empty")
    if mat.node_tree is not None:
        mat.node_tree.nodes.clear()
    state = panel_messages.panel_state(mat, plane())
    assert not state.ok and texts(state, "ERROR"), texts(state)
    assert panel_messages.panel_state(None, None).messages[0].text == "No material."


def test_nothing_connected_to_displacement(scene):
    mat = bpy.data.materials.new("Flat")
    if mat.node_tree is None:
        mat.use_nodes = True
    state = panel_messages.panel_state(mat, plane())
    assert any("Nothing is connected" in t for t in texts(state, "ERROR"))


def test_midlevel_linked(scene):
    state = panel_messages.panel_state(material(midlevel_linked=True), plane())
    assert any("Midlevel is connected" in t for t in texts(state, "ERROR")), texts(state)


def test_panel_registered_in_material_properties(scene):
    """Registered with the add-on, in Properties > Material."""
    from pixel_displacement.ui.material_panel import PIXELDISP_PT_material

    assert PIXELDISP_PT_material.is_registered
    assert PIXELDISP_PT_material.bl_context == "material"


def test_bake_height_to_image(scene):
    obj = plane()
    mat = material("noise")
    obj.data.materials.append(mat)
    bpy.context.view_layer.objects.active = obj
    links_before = sorted((lk.from_node.name, lk.to_node.name) for lk in mat.node_tree.links)
    nodes_before = sorted(n.name for n in mat.node_tree.nodes)
    materials_before = set(bpy.data.materials)
    engine = bpy.context.scene.render.engine
    with bpy.context.temp_override(object=obj, active_object=obj):
        assert bpy.ops.pixel_displacement.bake_height.poll()
        result = bpy.ops.pixel_displacement.bake_height(resolution=16, samples=1, use_baked=True)
    assert result == {"FINISHED"}
    # The user's material and the scene are as they were; the temporary copy is gone.
    assert sorted((lk.from_node.name, lk.to_node.name) for lk in mat.node_tree.links) == links_before
    assert sorted(n.name for n in mat.node_tree.nodes) == nodes_before
    assert set(bpy.data.materials) == materials_before and obj.material_slots[0].material == mat
    assert bpy.context.scene.render.engine == engine
    image = mat.pixel_displacement.height_image
    assert mat.pixel_displacement.height_source == "IMAGE" and image is not None
    pixels = np.empty(16 * 16 * 4, dtype=np.float32)
    image.pixels.foreach_get(pixels)
    grey = pixels.reshape(16, 16, 4)[..., 0]
    # Noise (mean about 0.5) plus the Math node's default Add of 0.5: float, not clamped to 1, not constant.
    assert 0.7 < grey.mean() < 1.3 and grey.max() > 1.0 and grey.std() > 1e-2
    assert mat.pixel_displacement.midlevel == pytest.approx(0.4)
    state = panel_messages.panel_state(mat, obj)
    assert state.ok and state.image_name == image.name, texts(state)


def test_bump_only_previews_as_bump_and_says_so(scene):
    from pixel_displacement.render import scene_cache

    mat = material()
    mat.displacement_method = "BUMP"  # Blender's default
    state = panel_messages.panel_state(mat)
    assert state.displacement_method == "Bump Only" and state.previews_as_bump
    assert "no relief" in state.final_render
    assert any("Previewing as bump" in t for t in texts(state))
    assert scene_cache.material_settings(mat)["method"] == "BUMP"
    mat.pixel_displacement.preview_displacement = True
    state = panel_messages.panel_state(mat)
    assert not state.previews_as_bump and scene_cache.material_settings(mat)["method"] == "AUTO"
    assert any("the final render will not have" in t for t in texts(state, "WARNING"))


@pytest.mark.parametrize(
    ("method", "label"), [("DISPLACEMENT", "Displacement Only"), ("BOTH", "Displacement and Bump")]
)
def test_a_displacing_material_previews_its_relief(scene, method, label):
    from pixel_displacement.render import scene_cache

    mat = material()
    mat.displacement_method = method
    state = panel_messages.panel_state(mat)
    assert state.displacement_method == label and "true displacement" in state.final_render
    assert not state.previews_as_bump and scene_cache.material_settings(mat)["method"] == "AUTO"


def test_enum_labels_are_title_case_as_in_blender(scene):
    from pixel_displacement.properties import _SMALL_WORDS, PixelDisplacementSettings

    for prop in PixelDisplacementSettings.bl_rna.properties:
        if prop.type != "ENUM":
            continue
        for item in prop.enum_items:
            words = item.name.replace("/", " ").replace("(", "").split()
            lower = [w for i, w in enumerate(words) if w[:1].islower() and (i == 0 or w not in _SMALL_WORDS)]
            assert not lower, f"{prop.identifier}: {item.name!r}"


def test_quality_shading_and_debug_are_sub_panels_of_the_material_panel(scene):
    from pixel_displacement.ui import material_panel

    subs = [c for c in material_panel.classes if getattr(c, "bl_parent_id", "") == "PIXELDISP_PT_material"]
    assert [c.bl_label for c in subs] == ["Quality", "Shading", "Debug"]
    assert all(c.is_registered for c in subs)


def test_bake_sheets_and_the_operator_name_methods_as_the_readme_does(scene):
    from pixel_displacement.bake import job as bake_job
    from pixel_displacement.core import bake_plan
    from pixel_displacement.operators import bake_comparison

    titles = [bake_job.sheet_title(e) for e in bake_plan.parse_methods(["POM:8", "CELLS"])]
    assert titles == ["Parallax occlusion mapping (8 steps)", "Exact cell walk (exact)"]
    labels = {identifier: label for identifier, label, _ in bake_comparison._METHOD_ITEMS}
    assert labels["POM"] == "Parallax Occlusion Mapping" and labels["CELLS"] == "Exact Cell Walk"
