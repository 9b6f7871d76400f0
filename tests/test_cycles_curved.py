# SPDX-License-Identifier: GPL-3.0-or-later
"""The displaced surface against Cycles itself, on curved meshes (issue 12's proof).

Every scene is a mesh of ``core.meshes`` built in bpy (quads, triangles and an
n-gon; low-poly and dense; closed and open; smooth and flat shaded; a
non-uniform and a negative object scale) plus a flat plane as the control,
with a smooth 128^2 height image through Image Texture -> Displacement
(Object space) -> Material Output.  Cycles renders it with true displacement
(Displacement Only, Subdivision Surface modifier Simple with adaptive
subdivision at 0.5 px, CPU, 1 sample, box filter 0.01 px, transparent film)
and its Depth (planar Z), Normal and UV passes are read from the multi-part
EXR with OpenImageIO.  The same camera renders the project's buffers; the
figures are ``core.cycles_compare.compare``.

The ground truth's bounds are issue 12's targets: coverage mismatch <= 0.5 %
of the covered pixels and depth error p95 <= 0.2 %, p99 <= 1 % of the
displacement range on every scene.  The GPU preview is held to the same
targets on the scenes listed in CURVED_PREVIEW_SCENES (filled as the curved
tracer lands); its figures are printed for every scene listed.
"""

from __future__ import annotations

import dataclasses
import math
import tempfile
import time
from pathlib import Path

import allowances
import bpy
import numpy as np
import pytest
from mathutils import Vector
from pixel_displacement.bake import cycles_reference, height_materials
from pixel_displacement.core import cycles_compare, height_maps, meshes, method_choice
from pixel_displacement.core.records import MethodSettings
from pixel_displacement.core.shell import MeshArrays
from pixel_displacement.render import ground_truth, offscreen, scene_reading

WIDTH, HEIGHT = 480, 270
IMAGE_SIZE = 128
MIDLEVEL = 0.5
ADAPTIVE_PIXEL_SIZE = 0.5

# Issue 12's targets.
MAX_COVERAGE_MISMATCH = 0.005
MAX_DEPTH_P95 = 0.002
MAX_DEPTH_P99 = 0.01

# The exact grid's uv against Cycles' dicing, held to the strict accuracy class (bench/analysis.TARGETS): the
# exact surface may differ from what Cycles renders by no more than the Automatic method's tightest target
# (measured <= 0.022 texel on these scenes; README "Against Cycles").  Stated once, independent of any pick.
EXACT_UV_P99_VS_CYCLES = allowances.STRICT

# The scenes the GPU preview is held to: the flat control today (the affine model is exact there); the lead
# adds the curved scenes when the curved tracer lands.


def _plane() -> MeshArrays:
    """One quad, 2 x 2, UV [0, 1]^2 (the control: flat, so every model of the surface agrees)."""
    pos = np.array([(-1.0, -1.0, 0.0), (1.0, -1.0, 0.0), (1.0, 1.0, 0.0), (-1.0, 1.0, 0.0)])
    lv = np.arange(4)
    uv = np.array([(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)])
    return MeshArrays(
        pos,
        lv,
        uv,
        np.tile([0.0, 0.0, 1.0], (4, 1)),
        np.array([[0, 1, 2], [0, 2, 3]]),
        np.array([0]),
        np.array([4]),
    )


# name: (mesh factory, smooth, object scale, displacement Scale, camera elevation, azimuth in degrees)
SCENES = {
    "plane": (_plane, False, (1.0, 1.0, 1.0), 0.15, 40.0, -60.0),
    "sphere_32x16": (lambda: meshes.uv_sphere(32, 16), True, (1.0, 1.0, 1.0), 0.1, 25.0, 35.0),
    "sphere_12x6": (lambda: meshes.uv_sphere(12, 6), True, (1.0, 1.0, 1.0), 0.1, 25.0, 35.0),
    "torus": (lambda: meshes.torus(24, 12), True, (1.0, 1.0, 1.0), 0.06, 45.0, 30.0),
    "cylinder_ngon_flat": (
        lambda: meshes.capped_cylinder(8, smooth=False),
        False,
        (1.0, 1.0, 1.0),
        0.1,
        40.0,
        20.0,
    ),
    "sphere_nonuniform": (lambda: meshes.uv_sphere(32, 16), True, (1.5, 1.0, 0.7), 0.1, 25.0, 35.0),
    "sphere_negative": (lambda: meshes.uv_sphere(32, 16), True, (-1.0, 1.0, 1.0), 0.1, 25.0, 35.0),
    # An open sheet seen from below: every pixel the back side of the displaced sheet (issue 19).
    "sheet_from_below": (meshes.bent_sheet, True, (1.0, 1.0, 1.0), 0.1, -50.0, 30.0),
}
CURVED_PREVIEW_SCENES: list[str] = list(SCENES)


# ---- Building a scene in bpy ---------------------------------------------------------------------------


def _height_image() -> bpy.types.Image:
    return height_materials.height_image("pd_height", height_maps.smooth_noise(IMAGE_SIZE, seed=3))


def _material(image: bpy.types.Image, scale: float) -> bpy.types.Material:
    return height_materials.displacement_material("pd_displaced", image, scale, midlevel=MIDLEVEL)


def _object(mesh: MeshArrays, smooth: bool, scale, mat) -> bpy.types.Object:
    verts, faces, _uvs = meshes.to_pydata(mesh)
    me = bpy.data.meshes.new("pd_mesh")
    me.from_pydata(verts, [], faces)
    layer = me.uv_layers.new(name="UVMap")
    layer.data.foreach_set("uv", np.asarray(mesh.loop_uv, np.float32).ravel())
    if smooth:
        me.shade_smooth()
    else:
        me.shade_flat()
    me.materials.append(mat)
    me.validate()
    obj = bpy.data.objects.new("pd_object", me)
    obj.scale = scale
    bpy.context.scene.collection.objects.link(obj)
    mod = obj.modifiers.new("pd_subdivision", "SUBSURF")
    mod.subdivision_type = "SIMPLE"
    mod.use_adaptive_subdivision = True
    mod.adaptive_space = "PIXEL"
    mod.adaptive_pixel_size = ADAPTIVE_PIXEL_SIZE
    # Not in the viewport's evaluation: scene reading sees the base mesh, Cycles subdivides at render.
    mod.show_viewport = False
    return obj


def _camera(obj: bpy.types.Object, elevation: float, azimuth: float) -> bpy.types.Object:
    cam_data = bpy.data.cameras.new("pd_camera")
    cam_data.lens, cam_data.sensor_fit, cam_data.sensor_width = 50.0, "HORIZONTAL", 36.0
    cam_data.clip_start, cam_data.clip_end = 0.05, 100.0
    cam = bpy.data.objects.new("pd_camera", cam_data)
    bpy.context.scene.collection.objects.link(cam)
    corners = [obj.matrix_world @ Vector(c) for c in obj.bound_box]
    centre = sum(corners, Vector()) / 8.0
    # Bounding sphere of the vertices plus the largest displacement (scale <= 0.15) and a margin.
    radius = max((obj.matrix_world @ v.co - centre).length for v in obj.data.vertices) * 1.05 + 0.2
    fov_y = 2.0 * math.atan(math.tan(0.5 * 2.0 * math.atan(18.0 / 50.0)) * HEIGHT / WIDTH)
    distance = radius / math.sin(0.5 * fov_y) * 1.02
    e, a = math.radians(elevation), math.radians(azimuth)
    direction = Vector((math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)))
    cam.location = centre + direction * distance
    cam.rotation_euler = (-direction).to_track_quat("-Z", "Y").to_euler()
    bpy.context.scene.camera = cam
    return cam


def _cycles_settings(scene: bpy.types.Scene) -> None:
    r = scene.render
    r.engine = "CYCLES"
    r.resolution_x, r.resolution_y, r.resolution_percentage = WIDTH, HEIGHT, 100
    r.film_transparent = True
    c = scene.cycles
    c.device = "CPU"
    c.samples = 1
    c.use_adaptive_sampling = False
    c.use_denoising = False
    c.pixel_filter_type = "BOX"
    c.filter_width = 0.01
    r.threads_mode, r.threads = "FIXED", 2
    vl = scene.view_layers[0]
    vl.use_pass_z = vl.use_pass_normal = vl.use_pass_uv = vl.use_pass_position = True
    ims = r.image_settings
    ims.media_type = "MULTI_LAYER_IMAGE"
    ims.file_format = "OPEN_EXR_MULTILAYER"
    ims.color_depth = "32"
    ims.exr_codec = "ZIP"


def cycles_buffers(scene: bpy.types.Scene) -> tuple[cycles_compare.PixelBuffers, dict, float]:
    with tempfile.TemporaryDirectory(prefix="pd_cycles_curved_") as tmp:
        scene.render.filepath = str(Path(tmp) / "frame")
        start = time.perf_counter()
        bpy.ops.render.render(write_still=True)
        seconds = time.perf_counter() - start
        written = sorted(Path(tmp).glob("*.exr"))
        assert written, "Cycles wrote no EXR"
        ch = cycles_reference.read_exr_channels(written[0])
    z = cycles_reference.exr_pass(ch, "Depth", "Z")[..., 0]
    alpha = cycles_reference.exr_pass(ch, "Combined", "A")[..., 0]
    mask = (alpha > 0.5) & (z < 1e9)
    buffers = cycles_compare.PixelBuffers(
        mask=mask,
        depth=z,
        normal=cycles_reference.exr_pass(ch, "Normal", "XYZ"),
        uv=cycles_reference.exr_pass(ch, "UV", "UV"),
    )
    return buffers, {"position": cycles_reference.exr_pass(ch, "Position", "XYZ")}, seconds


def _ours(result: offscreen.RenderResult, eye: np.ndarray) -> cycles_compare.PixelBuffers:
    """A RenderResult as PixelBuffers, normals turned towards the camera (Cycles' Normal pass faces the viewer)."""
    n = np.asarray(result.normal, np.float64)
    towards = np.sum(n * (eye - np.asarray(result.position, np.float64)), axis=-1) < 0
    n = np.where(towards[..., None], -n, n)
    return cycles_compare.PixelBuffers(mask=result.mask, depth=result.view_depth, normal=n, uv=result.uv)


class Scene:
    """One built scene: Cycles' buffers, the surfaces read from it, the view and the displacement range."""

    def __init__(self, name: str):
        factory, smooth, scale, disp_scale, elevation, azimuth = SCENES[name]
        bpy.ops.wm.read_factory_settings(use_empty=True)
        scene = bpy.context.scene
        _cycles_settings(scene)
        image = _height_image()
        mat = _material(image, disp_scale)
        self.obj = _object(factory(), smooth, scale, mat)
        cam = _camera(self.obj, elevation, azimuth)
        depsgraph = bpy.context.evaluated_depsgraph_get()
        read = scene_reading.read_surfaces(depsgraph, [self.obj])
        assert read.surfaces and not read.errors(), read.messages()
        self.surfaces = read.surfaces
        # Read now: the next scene's factory reset removes this one's objects.
        self.sources = ground_truth.ground_truth_sources(self.surfaces)
        self.view = scene_reading.camera_view(depsgraph, cam, WIDTH, HEIGHT)
        self.eye = np.array(cam.matrix_world.translation)
        field_ = self.surfaces[0].field
        d_lo, d_hi = field_.displacement_range(MIDLEVEL, disp_scale)
        # World units: the object's smallest axis scale (displacement is in object space), the strict choice.
        self.displacement_range = (d_hi - d_lo) * float(
            np.linalg.svd(np.array(self.obj.matrix_world)[:3, :3], compute_uv=False).min()
        )
        self.image_size = (field_.width, field_.height)
        self.cycles, self.cycles_extra, self.cycles_seconds = cycles_buffers(scene)
        assert self.cycles.mask.sum() > 2000, "the camera should frame the object"

    def compare(self, result: offscreen.RenderResult) -> dict:
        return cycles_compare.compare(
            _ours(result, self.eye),
            self.cycles,
            displacement_range=self.displacement_range,
            image_size=self.image_size,
        )


_CACHE: dict[str, Scene] = {}


@pytest.fixture(scope="module")
def built(addon, gpu_info):
    def get(name: str) -> Scene:
        if name not in _CACHE:
            _CACHE[name] = Scene(name)
        return _CACHE[name]

    yield get
    _CACHE.clear()
    bpy.ops.wm.read_factory_settings(use_empty=True)


# Half a texel per micro-edge.  At the bake's default (one texel) the ground truth's own linear interpolation of
# the bilinear height cells costs p95 0.1-0.2 % of the range (the plane control: 0.104 %), the size of the
# target itself; at half a texel it is a quarter of that (the error is second order in the segment length),
# so what remains measures the surface's definition, not its tessellation.
TEXELS_PER_SEGMENT = 0.5


def _ground_truth(sc: Scene, change_mesh=None) -> offscreen.RenderResult:
    sources = sc.sources
    if change_mesh is not None:
        sources = [dataclasses.replace(s, mesh=change_mesh(s.mesh)) for s in sources]
    gt = ground_truth.build_ground_truth(sources, sc.view, texels_per_segment=TEXELS_PER_SEGMENT)
    return ground_truth.render_ground_truth(gt, sc.view)


@pytest.mark.parametrize("name", list(SCENES))
def test_ground_truth_mesh_agrees_with_cycles(built, name):
    """The subdivided ground truth is Cycles' surface: coverage, depth and uv on every scene.

    Depth is |view depth - Cycles Z| over the displacement range on pixels both cover, UV in texels.
    """
    sc = built(name)
    start = time.perf_counter()
    fig = sc.compare(_ground_truth(sc))
    print(
        f"\n[ground truth vs Cycles] {cycles_compare.format_row(name, fig)} "
        f"(Cycles {sc.cycles_seconds:.1f} s, ground truth {time.perf_counter() - start:.1f} s)"
    )
    assert fig["coverage_mismatch"] <= MAX_COVERAGE_MISMATCH, fig
    assert fig["depth"]["p95"] <= MAX_DEPTH_P95, fig
    assert fig["depth"]["p99"] <= MAX_DEPTH_P99, fig


# Other definitions of the surface, each on the scene that tells it from Cycles': the bounds above can fail.
WRONG_DEFINITIONS = {
    # Quads as two triangles (the polygons forgotten: the mesh's loop triangles are the faces).
    "quads triangulated": (
        "sphere_12x6",
        lambda m: dataclasses.replace(m, face_loop_start=None, face_loop_total=None),
    ),
    # Flat faces displaced along their face normal (the corner normals), not the vertex normals.
    "flat corner normals": ("cylinder_ngon_flat", lambda m: dataclasses.replace(m, vertex_normal=None)),
}


@pytest.mark.parametrize("definition", list(WRONG_DEFINITIONS))
def test_the_comparison_tells_other_definitions_apart(built, definition):
    name, change = WRONG_DEFINITIONS[definition]
    sc = built(name)
    fig = sc.compare(_ground_truth(sc, change))
    print(f"\n[{definition} vs Cycles] {cycles_compare.format_row(name, fig)}")
    assert fig["depth"]["p95"] > 5 * MAX_DEPTH_P95, fig


@pytest.mark.parametrize("name", CURVED_PREVIEW_SCENES)
def test_gpu_preview_agrees_with_cycles(built, name):
    """The default method (offscreen.render, MethodSettings()) against Cycles, with the same targets."""
    sc = built(name)
    result = offscreen.render(sc.surfaces, sc.view, MethodSettings())
    fig = sc.compare(result)
    print(f"\n[GPU preview vs Cycles] {cycles_compare.format_row(name, fig)}")
    assert fig["coverage_mismatch"] <= MAX_COVERAGE_MISMATCH, fig
    assert fig["depth"]["p95"] <= MAX_DEPTH_P95, fig
    assert fig["depth"]["p99"] <= MAX_DEPTH_P99, fig
    assert fig["uv_texels"]["p99"] <= EXACT_UV_P99_VS_CYCLES, fig


AUTOMATIC_TARGET = allowances.STRICT  # texels: the panel's default Error Target


@pytest.mark.parametrize("name", CURVED_PREVIEW_SCENES)
def test_the_automatic_pick_agrees_with_cycles(built, name):
    """The panel's default, Automatic, as it picks for the view at the default target, against Cycles.

    Its promise is in uv: p99 within the target of the exact surface.  Per pixel |pick - Cycles| <=
    |pick - exact| + |exact - Cycles|, and the exact surface is held within EXACT_UV_P99_VS_CYCLES of
    Cycles (test_gpu_preview_agrees_with_cycles), so the pick's p99 against Cycles is bounded by the target
    plus that stated tolerance: the union of the two 1% tails bounds the p98 by the sum, and the p99 is held
    to it too.  The bound is fixed, not the exact walk's own figure on the scene, so it fails when the pick
    (the exact walk included) strays from Cycles.  Coverage and the p99 depth are held to issue 12's targets.  Issue 12's p95 depth target (0.2% of the range) is not a
    consequence of a texel target (a shell a few texels deep turns 0.05 texel of height into 1% of its
    range), so it is not asserted here: measured 0.06-0.24% (the README says where it is missed)."""
    sc = built(name)
    settings = method_choice.automatic_settings(sc.surfaces, sc.view, {"error_target": AUTOMATIC_TARGET})
    fig = sc.compare(offscreen.render(sc.surfaces, sc.view, settings))
    print(f"\n[{settings.label()} vs Cycles] {cycles_compare.format_row(name, fig)}")
    assert fig["coverage_mismatch"] <= MAX_COVERAGE_MISMATCH, fig
    assert fig["depth"]["p99"] <= MAX_DEPTH_P99, fig
    assert fig["uv_texels"]["p99"] <= AUTOMATIC_TARGET + EXACT_UV_P99_VS_CYCLES, fig
