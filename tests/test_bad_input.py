# SPDX-License-Identifier: GPL-3.0-or-later
"""Bad input gets a clear message, the other objects still draw, and nothing of the user's is changed.

Real Blender data throughout: images written with OpenImageIO and loaded with
``bpy.data.images.load``, Image Texture -> Displacement materials, plane
meshes with a UV layer.  Every case reads through the same functions the
viewport, the panel and the bake use (``scene_reading.read_surfaces``,
``panel_messages.panel_state``, ``viewport.draw_view``) and compares the
user's meshes, materials and images before and after.  Every datablock a test
creates is removed, and the fixture checks that bpy.data has the counts it had.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import bpy
import gpu
import numpy as np
import OpenImageIO as oiio
import pytest
from conftest import reset_factory_settings
from pixel_displacement import cli
from pixel_displacement.core import camera, methods
from pixel_displacement.core.records import MethodSettings, View
from pixel_displacement.render import (
    accuracy,
    gpu_resources,
    offscreen,
    panel_messages,
    scene_cache,
    scene_reading,
    shaders,
    viewport,
)
from pixel_displacement.ui import viewport_feedback

W, H = 64, 48
COLLECTIONS = ("objects", "meshes", "materials", "images", "node_groups", "cameras", "textures")
MAXMIP = MethodSettings(method_id="MAXMIP", steps=methods.method("MAXMIP").steps, refine=0)


# ---- Blender data ---------------------------------------------------------------------------------------


def write_height(path: Path, values: np.ndarray, fmt: str) -> Path:
    """One-channel image file, row 0 at the top (as files store it)."""
    h, w = values.shape
    out = oiio.ImageOutput.create(str(path))
    assert out is not None, oiio.geterror()
    assert out.open(str(path), oiio.ImageSpec(w, h, 1, fmt)), out.geterror()
    assert out.write_image(np.ascontiguousarray(values[..., None])), out.geterror()
    out.close()
    return path


def load_image(path: Path) -> bpy.types.Image:
    image = bpy.data.images.load(str(path))
    image.colorspace_settings.name = "Non-Color"
    return image


def plane(
    name: str,
    *,
    uv: bool = True,
    faces: bool = True,
    grid: int = 1,
    x: float = 0.0,
    degenerate_uv_faces: int = 0,
) -> bpy.types.Object:
    """A 2 x 2 plane of grid x grid quads centred at (x, 0, 0), UV [0, 1]^2; the first
    ``degenerate_uv_faces`` quads get all their UVs at one point (no UV area)."""
    n = grid + 1
    verts = [(x - 1 + 2 * i / grid, -1 + 2 * j / grid, 0.0) for j in range(n) for i in range(n)]
    quads = [
        (j * n + i, j * n + i + 1, (j + 1) * n + i + 1, (j + 1) * n + i)
        for j in range(grid)
        for i in range(grid)
    ]
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(verts, [], quads if faces else [])
    if uv:
        layer = mesh.uv_layers.new(name="UVMap")
        for poly in mesh.polygons:
            for loop_index in poly.loop_indices:
                vx, vy, _ = verts[mesh.loops[loop_index].vertex_index]
                coord = ((vx - x + 1) / 2, (vy + 1) / 2)
                layer.data[loop_index].uv = (0.5, 0.5) if poly.index < degenerate_uv_faces else coord
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def material(
    name: str,
    image: bpy.types.Image | None = None,
    *,
    height: str = "image",
    vector: str = "",
    linked: tuple[str, ...] = (),
    scale: float = 0.2,
    midlevel: float = 0.5,
) -> bpy.types.Material:
    """Image Texture (or a procedural setup) -> Displacement -> Material Output, preview enabled."""
    mat = bpy.data.materials.new(name)
    if mat.node_tree is None:
        mat.use_nodes = True
    tree = mat.node_tree
    out = next(n for n in tree.nodes if n.type == "OUTPUT_MATERIAL")
    if height != "none":
        disp = tree.nodes.new("ShaderNodeDisplacement")
        disp.inputs["Scale"].default_value = scale
        disp.inputs["Midlevel"].default_value = midlevel
        tree.links.new(disp.outputs["Displacement"], out.inputs["Displacement"])
        if height == "image":
            tex = tree.nodes.new("ShaderNodeTexImage")
            tex.image = image
            tex.interpolation = "Linear"
            tree.links.new(tex.outputs["Color"], disp.inputs["Height"])
            if vector == "mapping":
                coords = tree.nodes.new("ShaderNodeTexCoord")
                mapping = tree.nodes.new("ShaderNodeMapping")
                tree.links.new(coords.outputs["UV"], mapping.inputs["Vector"])
                tree.links.new(mapping.outputs["Vector"], tex.inputs["Vector"])
        elif height == "noise":
            noise = tree.nodes.new("ShaderNodeTexNoise")
            tree.links.new(noise.outputs["Fac"], disp.inputs["Height"])
        elif height == "noise_math":
            noise = tree.nodes.new("ShaderNodeTexNoise")
            math_node = tree.nodes.new("ShaderNodeMath")
            tree.links.new(noise.outputs["Fac"], math_node.inputs[0])
            tree.links.new(math_node.outputs[0], disp.inputs["Height"])
        for socket in linked:
            value = tree.nodes.new("ShaderNodeValue")
            tree.links.new(value.outputs[0], disp.inputs[socket])
    mat.pixel_displacement.enabled = True
    mat.displacement_method = "DISPLACEMENT"  # relief in the render too: the preview draws it
    return mat


def textured(
    name: str, image: bpy.types.Image | None, **kwargs
) -> tuple[bpy.types.Object, bpy.types.Material]:
    obj = plane(
        name, **{k: kwargs.pop(k) for k in ("uv", "faces", "grid", "x", "degenerate_uv_faces") if k in kwargs}
    )
    mat = material(f"{name}_mat", image, **kwargs)
    obj.data.materials.append(mat)
    return obj, mat


def good_image(tmp_path: Path, name: str = "good.exr") -> bpy.types.Image:
    rng = np.random.default_rng(1)
    return load_image(write_height(tmp_path / name, rng.random((16, 16)).astype(np.float32), "float"))


# ---- what "unchanged" means -----------------------------------------------------------------------------


def _digest(values) -> str:
    return hashlib.sha1(np.ascontiguousarray(values).tobytes()).hexdigest()


def _socket_value(socket):
    value = getattr(socket, "default_value", None)
    if value is None:
        return None
    try:
        return tuple(float(v) for v in value)
    except TypeError:
        return value if isinstance(value, (str, bool)) else float(value)


def snapshot() -> dict:
    """The user's data as the scene reading could have touched it: geometry, UVs, node trees, images."""
    snap: dict = {}
    for me in bpy.data.meshes:
        co = np.empty(len(me.vertices) * 3, np.float32)
        me.vertices.foreach_get("co", co)
        loops = np.empty(len(me.loops), np.int64)
        me.loops.foreach_get("vertex_index", loops)
        uvs = []
        for layer in me.uv_layers:
            uv = np.empty(len(me.loops) * 2, np.float32)
            layer.data.foreach_get("uv", uv)
            uvs.append((layer.name, layer.active_render, _digest(uv)))
        snap[f"mesh:{me.name}"] = (
            _digest(co),
            _digest(loops),
            len(me.polygons),
            uvs,
            [m.name if m else None for m in me.materials],
        )
    for mat in bpy.data.materials:
        tree = mat.node_tree
        nodes = []
        for node in tree.nodes if tree is not None else ():
            props = tuple(
                str(getattr(node, p, ""))
                for p in ("image", "extension", "interpolation", "space", "operation", "uv_map")
            )
            nodes.append(
                (
                    node.name,
                    node.bl_idname,
                    props,
                    tuple((s.identifier, _socket_value(s)) for s in node.inputs),
                )
            )
        links = sorted(
            (lk.from_node.name, lk.from_socket.identifier, lk.to_node.name, lk.to_socket.identifier)
            for lk in (tree.links if tree is not None else ())
        )
        pg = mat.pixel_displacement
        settings = {
            name: str(getattr(pg, name)) for name in pg.bl_rna.properties.keys() if name != "rna_type"
        }
        snap[f"mat:{mat.name}"] = (sorted(nodes), links, tree is not None, settings)
    for img in bpy.data.images:
        entry = [
            img.filepath,
            img.filepath_raw,
            img.source,
            img.packed_file is not None,
            img.colorspace_settings.name,
            tuple(img.size),
            img.is_dirty,
        ]
        if img.has_data:
            px = np.empty(len(img.pixels), np.float32)
            img.pixels.foreach_get(px)
            entry.append(_digest(px))
        snap[f"img:{img.name}"] = entry
    return snap


def counts() -> dict[str, int]:
    return {name: len(getattr(bpy.data, name)) for name in COLLECTIONS}


@pytest.fixture
def data(addon, gpu_info):
    """Starts from factory settings (what earlier test files left would draw too); removes every datablock
    the test made; checks the counts."""
    reset_factory_settings()
    viewport.free_all()
    viewport_feedback.clear()
    before = counts()
    names = {name: {b.name for b in getattr(bpy.data, name)} for name in COLLECTIONS}
    yield
    viewport.free_all()
    gpu_resources.free_all()
    for name in COLLECTIONS:  # objects first, so meshes are unused when removed
        collection = getattr(bpy.data, name)
        for block in [b for b in collection if b.name not in names[name]]:
            collection.remove(block)
    assert counts() == before


def read(*objects) -> scene_reading.SceneRead:
    return scene_reading.read_surfaces(bpy.context.evaluated_depsgraph_get(), list(objects))


def problems_of(result: scene_reading.SceneRead, obj, mat, severity: str | None = None) -> list[str]:
    return [
        p.message
        for p in result.problems.get(f"{obj.name} / {mat.name}", [])
        if severity is None or p.severity == severity
    ]


def texts(state, severity: str | None = None) -> list[str]:
    return [m.text for m in state.messages if severity is None or m.severity == severity]


def check_bad_case(bad_obj, bad_mat, good_obj, good_mat, expected: str, *, panel: str | None = None) -> dict:
    """The bad object's ERROR says ``expected``; the good one still gives its surface; the data is unchanged."""
    before = snapshot()
    result = read(good_obj, bad_obj)
    after = snapshot()
    assert after == before, "the scene reading changed the user's data"
    errors = problems_of(result, bad_obj, bad_mat, "ERROR")
    assert any(expected in e for e in errors), (expected, result.messages())
    assert [s.name for s in result.surfaces] == [f"{good_obj.name} / {good_mat.name}"], result.messages()
    state = panel_messages.panel_state(bad_mat, bad_obj)
    assert not state.ok and any((panel or expected) in t for t in texts(state, "ERROR")), texts(state)
    assert panel_messages.panel_state(good_mat, good_obj).ok
    assert snapshot() == before, "the panel changed the user's data"
    return {"errors": errors, "panel": texts(state)}


def orbit(
    distance: float = 3.0, elevation: float = 50.0, azimuth: float = -70.0, *, target=(0.0, 0.0, 0.0)
) -> View:
    eye = camera.orbit_eye(target, distance, elevation, azimuth)
    return View(camera.look_at(eye, target), camera.perspective(45.0, W / H, 0.05, 100.0), W, H)


def offscreen_target() -> gpu.types.GPUOffScreen:
    target = gpu.types.GPUOffScreen(W, H, format="RGBA32F")
    with target.bind():  # a fresh offscreen's depth is not the far plane
        gpu.state.active_framebuffer_get().clear(color=(0.0, 0.0, 0.0, 0.0), depth=1.0)
    return target


def assert_finite(result: offscreen.RenderResult, where: str) -> None:
    buffers = result.float_buffers()
    assert {"color", "uv", "t", "view_depth", "ray_origin"} <= set(buffers), f"{where}: buffers missing"
    for name, buf in buffers.items():
        assert np.isfinite(buf).all(), f"{where}: NaN/Inf in {name}"


# ---- images ---------------------------------------------------------------------------------------------


def test_missing_image_file(data, tmp_path):
    good_obj, good_mat = textured("Good", good_image(tmp_path), x=-2.5)
    image = good_image(tmp_path, "moved.exr")
    image.filepath = str(tmp_path / "not_there.exr")  # a .blend opened where its textures are not
    bad_obj, bad_mat = textured("Bad", image, x=2.5)
    out = check_bad_case(bad_obj, bad_mat, good_obj, good_mat, "has no pixels", panel="file not found")
    assert any("not_there.exr" in e for e in out["errors"]) and any(
        "not_there.exr" in t for t in out["panel"]
    )


def test_unreadable_image_file(data, tmp_path):
    good_obj, good_mat = textured("Good", good_image(tmp_path), x=-2.5)
    garbage = tmp_path / "garbage.png"
    garbage.write_bytes(b"\x89PNG but not really" * 20)
    image = bpy.data.images.load(str(garbage))  # Blender accepts the datablock; its pixels never load
    bad_obj, bad_mat = textured("Bad", image, x=2.5)
    out = check_bad_case(
        bad_obj, bad_mat, good_obj, good_mat, "has no pixels: its file is missing or unreadable"
    )
    assert any("garbage.png" in e for e in out["errors"])


def test_image_file_removed_after_load(data, tmp_path):
    path = write_height(
        tmp_path / "soon_gone.exr", np.random.default_rng(2).random((8, 8)).astype(np.float32), "float"
    )
    image = load_image(path)
    obj, mat = textured("Plane", image)
    assert (
        len(read(obj).surfaces) == 1 and image.has_data
    )  # read once (as the viewport does): pixels in memory
    os.remove(path)
    before = snapshot()
    result = read(obj)
    state = panel_messages.panel_state(mat, obj)
    # Blender keeps the loaded pixels: the preview draws them, and the panel warns that the file is gone.
    assert len(result.surfaces) == 1, result.messages()
    assert state.ok and any(
        "file not found" in t and "soon_gone.exr" in t for t in texts(state, "WARNING")
    ), texts(state)
    assert snapshot() == before
    # After a reload (what reopening the file does) the pixels are gone too: an error, no surface.
    image.reload()
    result = read(obj)
    assert not result.surfaces
    assert any("has no pixels" in e for e in problems_of(result, obj, mat, "ERROR")), result.messages()
    state = panel_messages.panel_state(mat, obj)
    assert any("file not found" in t for t in texts(state, "ERROR")), texts(state)


def test_packed_image_works_without_its_file(data, tmp_path):
    path = write_height(tmp_path / "packed.png", (np.arange(64).reshape(8, 8) * 4).astype(np.uint8), "uint8")
    image = load_image(path)
    image.pack()
    os.remove(path)
    image.reload()  # from the packed bytes, not the (deleted) file
    obj, mat = textured("Plane", image)
    before = snapshot()
    result = read(obj)
    assert len(result.surfaces) == 1 and not problems_of(result, obj, mat, "ERROR"), result.messages()
    state = panel_messages.panel_state(mat, obj)
    assert state.ok and any("packed" in m.text and m.severity == "INFO" for m in state.messages), texts(state)
    assert snapshot() == before and image.packed_file is not None


# ---- meshes ---------------------------------------------------------------------------------------------


def test_no_uv_map(data, tmp_path):
    image = good_image(tmp_path)
    good_obj, good_mat = textured("Good", image, x=-2.5)
    bad_obj, bad_mat = textured("Bad", image, x=2.5, uv=False)
    out = check_bad_case(bad_obj, bad_mat, good_obj, good_mat, "per-pixel displacement needs UVs")
    assert any("Mesh 'Bad'" in e and "has no UV map" in e for e in out["errors"]), out


def test_mesh_without_faces(data, tmp_path):
    image = good_image(tmp_path)
    good_obj, good_mat = textured("Good", image, x=-2.5)
    bad_obj, bad_mat = textured("Bad", image, x=2.5, faces=False)
    check_bad_case(bad_obj, bad_mat, good_obj, good_mat, "Mesh 'Bad' has no faces.")


def test_zero_area_uv_triangles_dropped_and_counted(data, tmp_path):
    image = good_image(tmp_path)
    obj, mat = textured("Plane", image, grid=2, degenerate_uv_faces=1)  # 1 of 4 quads: 2 of 8 triangles
    all_bad, all_bad_mat = textured("AllBad", image, x=3.0, grid=1, degenerate_uv_faces=1)
    before = snapshot()
    result = read(obj, all_bad)
    assert snapshot() == before
    assert len(result.surfaces) == 1 and result.surfaces[0].shell.triangle_count == 6, result.messages()
    assert problems_of(result, obj, mat) == ["2 triangles with no area or no UV area are not displaced."]
    assert "No triangle has both area and UV area." in problems_of(result, all_bad, all_bad_mat, "ERROR")
    # The kept triangles draw: three quarters of the plane, exactly (max-mip).
    ev = accuracy.evaluate_view(result.surfaces, orbit(3.2, 70.0), MAXMIP)
    assert_finite(ev.result, "zero-area UVs")
    assert ev.result.mask.sum() > 200 and ev.metrics["hole_rate"] == 0.0, ev.metrics
    # The viewport says the same and keeps drawing the good triangles.
    target = offscreen_target()
    view = orbit(3.2, 70.0)
    try:
        viewport.draw_view(
            view.view_matrix, view.projection, (W, H), bpy.context.evaluated_depsgraph_get(), target=target
        )
    finally:
        target.free()
    state = panel_messages.panel_state(mat, obj)
    assert state.ok and "2 triangles with no area or no UV area are not displaced." in texts(state, "WARNING")


# ---- node setups ----------------------------------------------------------------------------------------


def test_material_without_displacement_node(data, tmp_path):
    good_obj, good_mat = textured("Good", good_image(tmp_path), x=-2.5)
    bad_obj, bad_mat = textured("Bad", None, x=2.5, height="none")
    check_bad_case(
        bad_obj, bad_mat, good_obj, good_mat, "Nothing is connected to the Material Output's Displacement"
    )
    # Bake Height to Image refuses it with its poll message (the operator's report in the UI).
    bpy.context.view_layer.objects.active = bad_obj
    with bpy.context.temp_override(object=bad_obj, active_object=bad_obj):
        assert not bpy.ops.pixel_displacement.bake_height.poll()
        with pytest.raises(RuntimeError, match="does not come from a Displacement node"):
            bpy.ops.pixel_displacement.bake_height(resolution=8, samples=1)


@pytest.mark.parametrize("setup", ["noise", "noise_math"])
def test_procedural_height_is_refused_and_offers_the_bake(data, tmp_path, setup):
    good_obj, good_mat = textured("Good", good_image(tmp_path), x=-2.5)
    bad_obj, bad_mat = textured("Bad", None, x=2.5, height=setup)
    node = "Math" if setup == "noise_math" else "Noise Texture"
    check_bad_case(bad_obj, bad_mat, good_obj, good_mat, f"Height comes from '{node}'")
    state = panel_messages.panel_state(bad_mat, bad_obj)
    assert state.offer_bake and any("Bake Height to Image" in t for t in texts(state, "ERROR"))


@pytest.mark.parametrize("socket", ["Midlevel", "Scale"])
def test_linked_midlevel_or_scale(data, tmp_path, socket):
    image = good_image(tmp_path)
    good_obj, good_mat = textured("Good", image, x=-2.5)
    bad_obj, bad_mat = textured("Bad", image, x=2.5, linked=(socket,))
    check_bad_case(
        bad_obj,
        bad_mat,
        good_obj,
        good_mat,
        f"The Displacement node's {socket} is connected; only a constant can be previewed.",
    )


def test_vector_from_a_mapping_node(data, tmp_path):
    image = good_image(tmp_path)
    good_obj, good_mat = textured("Good", image, x=-2.5)
    bad_obj, bad_mat = textured("Bad", image, x=2.5, vector="mapping")
    check_bad_case(
        bad_obj, bad_mat, good_obj, good_mat, "The height image's Vector input comes from 'Mapping'"
    )


# ---- settings -------------------------------------------------------------------------------------------


def test_absurd_panel_values_are_clamped_or_refused(data):
    mat = bpy.data.materials.new("Absurd")
    pg = mat.pixel_displacement
    for name, value, expected in (
        ("steps", -5, 1),
        ("steps", 10**6, 1024),
        ("refine_steps", -1, 0),
        ("fade_distance", -1.0, 0.0),
    ):
        setattr(pg, name, value)
        assert getattr(pg, name) == expected, name
    pg.error_target = 0.0
    assert pg.error_target == pytest.approx(0.001)
    for bad_block in ("0", "-4", "3"):
        with pytest.raises(TypeError, match="not found"):
            pg.block_size = bad_block
    assert pg.block_size == str(methods.DEFAULT_BLOCK_SIZE)
    # Whatever was typed, the settings the viewport derives are drawable.
    pg.quality_mode = "FIXED"
    settings = scene_cache.settings_from_material(mat)
    assert settings.steps >= 1 and settings.refine >= 0 and settings.block >= 1


@pytest.mark.parametrize(
    "method_id,inner",
    [("INTERVAL", "SECANT"), ("INTERVAL", "MAXMIP"), ("POM", "SECANT"), ("MAXMIP", "SECANT")],
)
def test_absurd_method_settings_render_without_crashing(data, tmp_path, method_id, inner):
    obj, _mat = textured("Plane", good_image(tmp_path))
    surfaces = read(obj).surfaces
    settings = MethodSettings(
        method_id=method_id,
        inner=inner,
        steps=0,
        refine=-1,
        block=0,
        max_slabs=0,
        shadow_steps=0,
        step_density=0.0,
    )
    result = offscreen.render(surfaces, orbit(), settings)
    assert_finite(result, settings.label())
    assert result.mask.any()


# ---- a shader that does not compile ---------------------------------------------------------------------


def broken_info() -> gpu.types.GPUShaderCreateInfo:
    info = gpu.types.GPUShaderCreateInfo()
    info.vertex_in(0, "VEC3", "pos")
    info.fragment_out(0, "VEC4", "out_color")
    info.vertex_source("void main() { gl_Position = vec4(pos, 1.0) }")  # the missing ';' is the point
    info.fragment_source("void main() { out_color = undefined_symbol; }")
    return info


def test_shader_compile_error_names_the_permutation(data):
    try:
        with pytest.raises(shaders.ShaderCompileError, match="shader deliberately_invalid failed to compile"):
            shaders.compile_info(broken_info(), "deliberately_invalid")
        assert "deliberately_invalid" in shaders.failed_keys()
    finally:
        shaders.free_all()
    assert not shaders.failed_keys()


def test_viewport_reports_a_failing_shader_and_draws_the_others(data, tmp_path):
    image = good_image(tmp_path)
    good_obj, good_mat = textured("Good", image, x=-1.2)
    bad_obj, bad_mat = textured("Bad", image, x=1.2)
    bad_mat.pixel_displacement.method = "POM"  # its own permutation: the good one's still compiles
    # A fixed method for the good one: Automatic could pick POM too for this view once its map is profiled.
    good_mat.pixel_displacement.method = "INTERVAL"
    failing = shaders.ShaderSpec(shaders.PASS_MARCH, method_id="POM", full_outputs=False)
    view = orbit(4.0, 60.0, -90.0)
    target = offscreen_target()
    before = snapshot()
    try:
        # This backend "fails" to compile the bad object's permutation: compile an invalid shader in its name.
        for spec in (failing, failing.__class__(shaders.PASS_MARCH, method_id="POM", full_outputs=True)):
            with pytest.raises(shaders.ShaderCompileError):
                shaders.compile_info(broken_info(), spec.key)
        drawn = viewport.draw_view(
            view.view_matrix, view.projection, (W, H), bpy.context.evaluated_depsgraph_get(), target=target
        )
        pixels = np.asarray(target.texture_color.read(), dtype=np.float32).reshape(H, W, 4)
        # The offscreen API raises the same error (a message naming the permutation, no crash).
        with pytest.raises(shaders.ShaderCompileError, match="march_POM_full"):
            offscreen.render(read(bad_obj).surfaces, view, MethodSettings(method_id="POM"))
    finally:
        target.free()
        shaders.free_all()
    assert drawn == 1
    assert pixels[..., 3].any(), "the good object was not drawn"
    (error,) = scene_cache.errors().at(f"Bad / {bad_mat.name}")
    assert error.severity == "ERROR", error
    assert "ShaderCompileError" in error.message and failing.key in error.message, scene_cache.errors()
    assert f"Good / {good_mat.name}" not in scene_cache.errors().wheres()
    # Once in the status bar too: queued by the draw callback, reported by a one-shot timer through an operator.
    queued = viewport_feedback.pending_reports()
    assert len(queued) == 1 and failing.key in queued[0], queued
    assert bpy.app.timers.is_registered(viewport_feedback.flush_reports)
    assert viewport_feedback.flush_reports() is None and viewport_feedback.pending_reports() == []
    again = offscreen_target()
    try:
        viewport.draw_view(
            view.view_matrix, view.projection, (W, H), bpy.context.evaluated_depsgraph_get(), target=again
        )
    finally:
        again.free()
    assert viewport_feedback.pending_reports() == [], "an error already reported is not reported again"
    state = panel_messages.panel_state(bad_mat, bad_obj)
    assert any(
        t.startswith("Viewport: ShaderCompileError") and failing.key in t for t in texts(state, "ERROR")
    )
    assert panel_messages.panel_state(good_mat, good_obj).ok
    assert snapshot() == before


# ---- image formats through real Blender images -----------------------------------------------------------


def _levels(shape, top: int, rng) -> np.ndarray:
    """Integer levels with both ends present (so the field's range is the format's whole range)."""
    k = rng.integers(0, top + 1, size=shape)
    k.flat[0], k.flat[-1] = 0, top
    return k


FORMATS = {
    # name: (file, OIIO format, shape, values(rng) -> (file array, expected float64 heights), tolerance)
    "png8": (
        "h.png",
        "uint8",
        (24, 20),
        lambda rng: _quantized(_levels((24, 20), 255, rng), 255, np.uint8),
        1e-7,
    ),
    "png16": (
        "h.png",
        "uint16",
        (20, 24),
        lambda rng: _quantized(_levels((20, 24), 65535, rng), 65535, np.uint16),
        1e-6,
    ),
    "exr": ("h.exr", "float", (16, 16), lambda rng: _floats(rng.normal(0.3, 0.8, (16, 16))), 0.0),
    "exr_1x1": ("h.exr", "float", (1, 1), lambda rng: _floats(np.array([[0.7]])), 0.0),
    "png16_1000x37": (
        "h.png",
        "uint16",
        (37, 1000),
        lambda rng: _quantized(_levels((37, 1000), 65535, rng), 65535, np.uint16),
        1e-6,
    ),
}


def _quantized(k: np.ndarray, top: int, dtype):
    return k.astype(dtype), k.astype(np.float64) / top


def _floats(values: np.ndarray):
    f = values.astype(np.float32)
    return f, f.astype(np.float64)


@pytest.mark.parametrize("fmt", list(FORMATS))
def test_height_image_formats(data, tmp_path, fmt):
    filename, oiio_format, shape, make, tolerance = FORMATS[fmt]
    file_values, expected = make(np.random.default_rng(7))
    image = load_image(write_height(tmp_path / filename, file_values, oiio_format))
    assert tuple(image.size) == (shape[1], shape[0])
    obj, mat = textured("Plane", image, scale=0.15)
    before = snapshot()
    result = read(obj)
    assert snapshot() == before
    assert len(result.surfaces) == 1, result.messages()
    field_ = result.surfaces[0].field
    # Files store the top row first; Blender (and the field) the bottom row first.
    expected = expected[::-1]
    pixels, _ = scene_reading.image_pixels(image)  # what the field is built from
    grey = pixels[..., 0].astype(np.float64)
    assert np.array_equal(grey, pixels[..., 1]) and np.array_equal(grey, pixels[..., 2])
    if oiio_format == "uint8":  # Blender decodes k as k * (1/255) in float32: k/255 to the last bit it can
        assert np.array_equal(pixels[..., 0], file_values[::-1].astype(np.float32) * np.float32(1 / 255))
    elif oiio_format == "float":  # bit for bit
        assert np.array_equal(pixels[..., 0], file_values[::-1])
    else:
        assert np.abs(grey - expected).max() <= 1e-6
    # The field keeps them up to the float32 rounding of its [0, 1] normalisation.
    heights = field_.raw_min + field_.normalized.astype(np.float64) * (field_.raw_max - field_.raw_min)
    if field_.flat:
        heights = np.full(shape, field_.raw_min)
    assert field_.raw_min == pytest.approx(expected.min(), abs=tolerance)
    assert field_.raw_max == pytest.approx(expected.max(), abs=tolerance)
    assert np.abs(heights - expected).max() <= max(tolerance, 2e-7 * (np.ptp(expected) + 1)), fmt
    if oiio_format == "uint8":
        # Every level decodes to its own k/255: no sRGB curve, no dithering, no level merged.
        assert np.array_equal(np.rint(heights * 255), np.rint(expected * 255))
    assert np.isfinite(field_.normalized).all() and not field_.warnings
    ev = accuracy.evaluate_view(result.surfaces, orbit(2.8, 45.0), MAXMIP)
    assert_finite(ev.result, fmt)
    m = ev.metrics
    assert m["finite"] and ev.result.mask.sum() > 200, m
    assert m["hole_rate"] == 0.0 and m["uv_error_texels"]["p99"] < 1e-3, (fmt, m)


def test_nan_and_inf_texels_are_replaced_and_shown(data, tmp_path):
    values = np.random.default_rng(3).random((16, 16)).astype(np.float32)
    values[2, 3], values[7, 9], values[12, 1] = np.nan, np.inf, -np.inf
    image = load_image(write_height(tmp_path / "nan.exr", values, "float"))
    obj, mat = textured("Plane", image)
    before = snapshot()
    result = read(obj)
    assert len(result.surfaces) == 1
    field_ = result.surfaces[0].field
    assert field_.warnings == ("3 texels were NaN or Inf and were replaced by finite values",)
    assert np.isfinite(field_.normalized).all()
    finite = values[np.isfinite(values)]
    assert (field_.raw_min, field_.raw_max) == (pytest.approx(finite.min()), pytest.approx(finite.max()))
    assert problems_of(result, obj, mat, "WARNING") == list(field_.warnings)
    # The viewport reads it the same way, and the panel shows what the viewport found.
    view = orbit()
    target = offscreen_target()
    try:
        assert (
            viewport.draw_view(
                view.view_matrix,
                view.projection,
                (W, H),
                bpy.context.evaluated_depsgraph_get(),
                target=target,
            )
            == 1
        )
    finally:
        target.free()
    state = panel_messages.panel_state(mat, obj)
    assert state.ok and field_.warnings[0] in texts(state, "WARNING"), texts(state)
    assert any(panel_messages.icon(m) == "INFO" for m in state.messages if m.text == field_.warnings[0])
    ev = accuracy.evaluate_view(result.surfaces, view, MAXMIP)
    assert_finite(ev.result, "NaN/Inf image")
    assert ev.metrics["hole_rate"] == 0.0 and ev.metrics["uv_error_texels"]["p99"] < 1e-3, ev.metrics
    assert snapshot() == before


# ---- the command line and the operator ------------------------------------------------------------------


def scene_camera() -> bpy.types.Object:
    cam = bpy.data.objects.new("BadInputCam", bpy.data.cameras.new("BadInputCam"))
    bpy.context.scene.collection.objects.link(cam)
    eye = camera.orbit_eye((0.0, 0.0, 0.0), 5.0, 55.0, -90.0)
    cam.matrix_world = np.linalg.inv(camera.look_at(eye, (0.0, 0.0, 0.0))).T.tolist()
    bpy.context.scene.camera = cam
    return cam


BAKE_ARGS = ["--no-cycles", "--methods", "BUMP", "--resolution", "48x32", "--repeats", "1"]


def test_bake_command_and_operator_refuse_a_scene_with_only_bad_input(data, tmp_path, capsys):
    scene_camera()
    _obj, mat = textured("Bad", None, height="noise_math")
    missing = good_image(tmp_path, "moved.exr")
    missing.filepath = str(tmp_path / "not_there.exr")
    textured("Missing", missing, x=3.0)
    before = snapshot()
    assert cli.main(["bake", "--out", str(tmp_path / "out"), *BAKE_ARGS]) == 1
    err = capsys.readouterr().err
    assert "nothing to compare" in err and "Height comes from 'Math'" in err and "not_there.exr" in err, err
    assert "Traceback" not in err
    # The operator (run at once in background mode) reports the same error and cancels.
    with pytest.raises(RuntimeError, match="Bake Comparison: nothing to compare"):
        bpy.ops.pixel_displacement.bake_comparison(
            directory=str(tmp_path / "op"), width=48, height=32, cycles_samples=0, methods={"BUMP"}
        )
    assert snapshot() == before and mat.pixel_displacement.enabled


def test_bake_command_bakes_the_good_objects_and_warns_about_the_bad(data, tmp_path, capsys):
    scene_camera()
    image = good_image(tmp_path)
    textured("Good", image, x=-1.2)
    textured("Bad", image, x=1.2, uv=False)
    before = snapshot()
    out = tmp_path / "out"
    assert cli.main(["bake", "--out", str(out), *BAKE_ARGS]) == 0
    err = capsys.readouterr().err
    assert "warning: Bad / Bad_mat:" in err and "no UV map" in err, err
    assert (out / "report.html").exists()
    assert snapshot() == before


def test_bake_command_reports_a_failing_shader_as_a_message(data, tmp_path, capsys):
    scene_camera()
    textured("Good", good_image(tmp_path))
    failing = shaders.ShaderSpec(shaders.PASS_MARCH, method_id="BUMP", full_outputs=True)
    before = snapshot()
    try:
        with pytest.raises(shaders.ShaderCompileError):
            shaders.compile_info(broken_info(), failing.key)
        code = cli.main(["bake", "--out", str(tmp_path / "out"), *BAKE_ARGS])
    finally:
        shaders.free_all()
    err = capsys.readouterr().err
    assert code == 1 and f"shader {failing.key} failed to compile" in err and "Traceback" not in err, err
    assert snapshot() == before
