# SPDX-License-Identifier: GPL-3.0-or-later
"""Bake comparisons: ground truth geometry, its agreement with the exact reference, the command, cleanliness."""

from __future__ import annotations

import hashlib

import bpy
import numpy as np
import pytest
from pixel_displacement import cli
from pixel_displacement.bake import cycles_reference, demo_scenes
from pixel_displacement.core import camera as camera_mod
from pixel_displacement.core import comparison, displaced_mesh, height_maps, heightfield, metrics
from pixel_displacement.core import shell as shell_mod
from pixel_displacement.core.records import MethodSettings, View
from pixel_displacement.core.surfaces import build_surface
from pixel_displacement.render import accuracy, ground_truth

pytestmark = pytest.mark.compat  # Blender 4.5 runs these too (make test: -m compat)


def _plane(field_, scale=0.1):
    surf, _ = build_surface(
        "plane", shell_mod.grid_mesh(1, 1), np.eye(4), field_, midlevel=0.5, scale=scale, model="FACETED"
    )
    return surf, ground_truth.GroundTruthSource.of(surf)


VIEW = View(
    camera_mod.look_at(camera_mod.orbit_eye((0, 0, 0), 2.2, 35, -80), (0, 0, 0)),
    camera_mod.perspective(45, 4 / 3, 0.1, 100),
    160,
    120,
)


def _info(surf):
    s = surf.shell
    return [
        comparison.SurfaceInfo(
            surf.field.width,
            surf.field.height,
            surf.field.wrap,
            s.id_offset,
            s.map_count,
            float(np.linalg.norm(s.map_world_from_tex[0, :, 2])),
        )
    ]


def _buffers(r):
    return comparison.Buffers(r.mask, r.uv, r.height, r.view_depth, r.normal, r.color, r.map_id)


def test_displace_modifier_samples_like_our_bilinear():
    """Blender's Displace modifier (image texture, interpolation on) = sample_bilinear at the vertices' UVs."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    h = np.random.default_rng(0).random((8, 8)).astype(np.float32)
    img = bpy.data.images.new("h", 8, 8, float_buffer=True, alpha=False)
    px = np.ones((8, 8, 4), np.float32)
    px[..., :3] = h[..., None]
    img.pixels.foreach_set(px.ravel())
    img.update()
    bpy.ops.mesh.primitive_grid_add(x_subdivisions=33, y_subdivisions=33, size=2)
    obj = bpy.context.object
    tex = bpy.data.textures.new("t", "IMAGE")
    tex.image = img
    mod = obj.modifiers.new("d", "DISPLACE")
    mod.texture, mod.texture_coords, mod.strength, mod.mid_level = tex, "UV", 1.0, 0.0
    me = obj.evaluated_get(bpy.context.evaluated_depsgraph_get()).to_mesh()
    z = np.array([v.co[2] for v in me.vertices])
    uv = np.zeros((len(me.vertices), 2))
    for loop in me.loops:
        uv[loop.vertex_index] = me.uv_layers.active.data[loop.index].uv
    ours = heightfield.sample_bilinear(
        heightfield.HeightField(h, "REPEAT", 0.0, 1.0, False), uv[:, 0], uv[:, 1]
    )
    # Away from the image border (where the modifier's own edge handling takes over) it is the same sampler.
    inner = (uv.min(axis=1) > 0.5 / 8) & (uv.max(axis=1) < 1 - 0.5 / 8)
    assert inner.sum() > 500
    assert np.abs(z - ours)[inner].max() < 1e-5
    nearest = h[np.minimum((uv[:, 1] * 8).astype(int), 7), np.minimum((uv[:, 0] * 8).astype(int), 7)]
    assert np.abs(z - nearest)[inner].max() > 0.1  # the check can tell samplers apart


def test_ground_truth_against_itself_is_zero(gpu_info):
    field_ = heightfield.from_raw(height_maps.make("rock_noise", 64), "REPEAT")
    surf, src = _plane(field_)
    gt = ground_truth.render_ground_truth(ground_truth.build_ground_truth([src], VIEW, level=64), VIEW)
    out, err = comparison.compare_buffers(_buffers(gt), _buffers(gt), _info(surf))
    assert gt.mask.sum() > 5000
    assert out["uv_error_texels"]["max"] == 0.0 and out["depth_error_world"]["max"] == 0.0
    assert out["coverage"]["holes"] == out["coverage"]["extra"] == 0 and out["color_rmse"] == 0.0


def test_wrong_height_scale_gives_a_large_error(gpu_info):
    field_ = heightfield.from_raw(height_maps.make("rock_noise", 64), "REPEAT")
    surf, src = _plane(field_, 0.1)
    _, wrong = _plane(field_, 0.3)
    right = ground_truth.render_ground_truth(ground_truth.build_ground_truth([src], VIEW, level=64), VIEW)
    bad = ground_truth.render_ground_truth(ground_truth.build_ground_truth([wrong], VIEW, level=64), VIEW)
    out, _ = comparison.compare_buffers(_buffers(bad), _buffers(right), _info(surf))
    assert out["uv_error_texels"]["p99"] > 2.0
    assert out["depth_error_relative"]["p99"] > 0.2


def test_fine_subdivision_agrees_with_the_exact_reference(gpu_info):
    """Four micro-segments per texel on a flat plane: the mesh's hits within 0.05 texels (p99).

    Bound: the bilinear surface is smooth inside a cell; the mesh interpolates it linearly over
    1/4-texel triangles, whose error is largest across the creases between cells (first order in
    the segment length: about a quarter of a texel at most at the steepest crease, far less in
    almost every pixel).  At one segment per texel the p99 is about 0.16 texels.
    """
    field_ = heightfield.from_raw(height_maps.make("rock_noise", 64), "REPEAT")
    surf, src = _plane(field_)
    gt = ground_truth.build_ground_truth([src], VIEW, texels_per_segment=0.25)
    # ceil(64 * sqrt(2) / 0.25) = 363 for the texels; half a pixel asks 400 (the diagonal, clipped to the
    # screen's 200 px): the finer wins, within the budget, rounded up to the texel lattice's step (UV 0-1 over
    # 64 texels: 128, micro-edges of half a texel through the texel centres).
    assert gt.aligned_steps["plane"] == 128 and gt.is_aligned("plane")
    assert gt.levels["plane"] == gt.needed_levels["plane"] == 512
    result = ground_truth.render_ground_truth(gt, VIEW)
    ref = accuracy.reference([surf], VIEW, MethodSettings())
    both = result.mask & ref.mask
    err = metrics.uv_error_texels(result.uv[both], ref.uv[both], (64, 64), "REPEAT")
    assert np.percentile(err, 99) < 0.05
    cov = metrics.coverage(result.mask, ref.mask)
    assert cov["holes"] + cov["extra"] <= 0.001 * cov["ref_hits"]


def test_a_triangle_budget_below_the_map_dices_coarser_and_says_by_how_much():
    """No level cap: the budget decides.  256^2 bricks on one quad ask level 363 (the diagonal, a texel per
    micro-edge; about 263k triangles); a 1000-triangle budget builds level 22 and states the shortfall; a
    budget below the coarsest dicing (2 triangles) is refused before anything is built."""
    field_ = heightfield.from_raw(height_maps.make("bricks", 256), "REPEAT")
    _, src = _plane(field_)
    gt = ground_truth.build_ground_truth([src], VIEW, max_triangles=1000)
    assert 500 <= gt.triangles <= 1000
    (short,) = gt.coarser_than_asked().values()
    assert short["level"] < short["needed_level"] and short["needed_triangles"] > 1000
    assert short["max_triangles"] == 1000 and short["texels_per_segment"] > 1.0
    try:
        ground_truth.build_ground_truth([src], VIEW, max_triangles=1)
    except displaced_mesh.TooManyTriangles as error:
        assert "--max-triangles" in str(error)
    else:
        raise AssertionError("a 2-triangle mesh passed a 1-triangle limit")


def test_the_ground_truth_is_diced_to_half_a_pixel_where_the_budget_allows():
    """A smooth map of 16^2 texels seen up close: a texel per micro-edge would be level 23 (the diagonal);
    half a pixel on screen asks more, and the default budget gives it."""
    field_ = heightfield.from_raw(height_maps.make("rock_noise", 16), "REPEAT")
    _, src = _plane(field_)
    gt = ground_truth.build_ground_truth([src], VIEW)
    (name,) = gt.levels
    assert gt.coarser_than_asked() == {}
    assert gt.levels[name] == gt.needed_levels[name] > 23
    assert gt.pixel_edges[name] / gt.levels[name] <= displaced_mesh.MAX_PIXELS_PER_SEGMENT


@pytest.mark.parametrize(
    "primitive, size, step",
    [("cube", 256, 128), ("cube", 100, 50), ("uv_sphere", 256, None), ("cylinder", 256, None)],
)
def test_blenders_primitives_on_the_texel_lattice(primitive, size, step):
    """Blender's default cube is unwrapped to a grid of quarter squares (corners at multiples of 1/8): its
    faces follow the texels, so the ground truth dices it on their lattice (at 256^2: 64 texels a face,
    corners on texel corners, half a texel per micro-edge; at 100^2 corners on centres in u, not in v).  A UV
    sphere's and a cylinder's unwraps (curved, n-gon caps) do not."""
    from pixel_displacement.core import patches
    from pixel_displacement.render import scene_reading

    bpy.ops.wm.read_factory_settings(use_empty=True)
    getattr(bpy.ops.mesh, f"primitive_{primitive}_add")()
    arrays, problem = scene_reading.mesh_arrays(bpy.context.object.data, "UVMap", None)
    assert arrays is not None, problem
    pm = patches.patch_mesh(arrays, np.eye(4))
    field_ = heightfield.from_raw(np.zeros((size, size), np.float32), "REPEAT")
    assert displaced_mesh.texel_aligned_step(pm, field_, np.arange(pm.face_count)) == step


def _snapshot() -> dict:
    """Names and content hashes of the datablocks a bake could touch."""

    def digest(values) -> str:
        return hashlib.sha1(np.ascontiguousarray(values).tobytes()).hexdigest()

    snap = {}
    for attr in (
        "objects",
        "meshes",
        "materials",
        "images",
        "textures",
        "scenes",
        "cameras",
        "lights",
        "worlds",
        "node_groups",
        "collections",
    ):
        snap[attr] = sorted(b.name for b in getattr(bpy.data, attr))
    for me in bpy.data.meshes:
        co = np.empty(len(me.vertices) * 3, np.float32)
        me.vertices.foreach_get("co", co)
        snap[f"mesh:{me.name}"] = (digest(co), [m.name if m else None for m in me.materials])
    for mat in bpy.data.materials:
        tree = mat.node_tree
        nodes = sorted(
            (
                n.name,
                n.bl_idname,
                tuple(
                    round(float(i.default_value), 6)
                    for i in n.inputs
                    if hasattr(i, "default_value") and isinstance(i.default_value, float)
                ),
            )
            for n in tree.nodes
        )
        links = sorted(
            (lk.from_node.name, lk.from_socket.name, lk.to_node.name, lk.to_socket.name) for lk in tree.links
        )
        snap[f"mat:{mat.name}"] = (nodes, links, mat.displacement_method, mat.pixel_displacement.enabled)
    for img in bpy.data.images:
        if img.has_data:
            px = np.empty(len(img.pixels), np.float32)
            img.pixels.foreach_get(px)
            snap[f"img:{img.name}"] = digest(px)
    for obj in bpy.data.objects:
        snap[f"obj:{obj.name}"] = (
            [m.name for m in obj.modifiers],
            [(s.link, s.material.name if s.material else None) for s in obj.material_slots],
            obj.hide_render,
            tuple(obj.location),
            tuple(obj.rotation_euler),
        )
    for sc in bpy.data.scenes:
        r = sc.render
        snap[f"scene:{sc.name}"] = (
            r.engine,
            r.resolution_x,
            r.resolution_y,
            r.resolution_percentage,
            r.filepath,
            r.film_transparent,
            sc.camera.name if sc.camera else None,
            sc.cycles.samples,
            sc.cycles.device,
            sc.cycles.dicing_rate,
            r.image_settings.file_format,
        )
    return snap


def _add_camera(scene, y_z: tuple[float, float], tilt_deg: float) -> None:
    """The scene's camera at (0, y, z): looking straight down, then tilted toward +y by ``tilt_deg``."""
    cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    cam.location = (0.0, *y_z)
    cam.rotation_euler = (np.radians(tilt_deg), 0.0, 0.0)
    scene.collection.objects.link(cam)
    scene.camera = cam


def test_bake_command_writes_every_file_and_leaves_the_data_as_it_was(addon, gpu_info, tmp_path, capsys):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    image = demo_scenes.height_image("tiny", "bricks", 32)
    obj = demo_scenes._grid_object("tiny_plane", 1, 1, (2.0, 2.0), (1.0, 1.0))
    obj.data.materials.append(demo_scenes.displacement_material("tiny", image, 0.1))
    scene.collection.objects.link(obj)
    _add_camera(scene, (-3.0, 2.0), 55.0)
    before = _snapshot()
    out = tmp_path / "report"
    code = cli.main(
        [
            "bake",
            "--out",
            str(out),
            "--methods",
            "POM:8",
            "BUMP",
            "--resolution",
            "64x48",
            "--cycles-samples",
            "1",
            "--repeats",
            "1",
        ]
    )
    printed = capsys.readouterr()
    assert code == 0, printed.err
    assert "ground truth mesh" in printed.out and "report written" in printed.out
    assert _snapshot() == before
    expected = {
        "report.html",
        "results.json",
        "results.csv",
        "speed_error.svg",
        "ground_truth.png",
        "ground_truth_depth.exr",
        "cycles.png",
    }
    for slug in ("pom_8_steps", "bump_no_search"):
        expected |= {
            f"{slug}{suffix}"
            for suffix in (
                ".png",
                "_depth.exr",
                "_error.exr",
                "_fetches.exr",
                "_iterations.exr",
                "_diff.png",
                "_sheet.png",
            )
        }
    assert expected <= {p.name for p in out.iterdir()}
    html = (out / "report.html").read_text()
    assert "Pareto front" in html and "pom_8_steps_sheet.png" in html
    csv_text = (out / "results.csv").read_text()
    assert csv_text.count("\n") == 3 and "vs_reference.uv_error_texels.p99" in csv_text


def test_bake_command_failures_exit_non_zero(addon, gpu_info, tmp_path, capsys):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    assert cli.main(["bake", "--out", str(tmp_path), "--no-cycles"]) == 1
    assert "camera" in capsys.readouterr().err
    assert cli.main(["bake", "--out", str(tmp_path), "--methods", "NOPE"]) == 2
    assert cli.main(["bake", "--help"]) == 0
    assert "--max-triangles" in capsys.readouterr().out


def test_a_mirrored_object_renders_its_ground_truth(gpu_info):
    """Negative scale: the winding swap must still give the GPU a C-ordered index buffer."""
    field_ = heightfield.from_raw(height_maps.make("rock_noise", 32), "REPEAT")
    surf, src = _plane(field_)
    mirrored = ground_truth.GroundTruthSource(
        surf, src.mesh, np.diag([-1.0, 1.0, 1.0, 1.0]), src.displacement_range
    )
    gt = ground_truth.build_ground_truth([mirrored], VIEW, level=8)
    assert gt.meshes[0][1].indices.flags["C_CONTIGUOUS"]
    result = ground_truth.render_ground_truth(gt, VIEW)
    assert result.mask.sum() > 1000


def test_bake_on_a_smooth_sphere_judges_methods_against_blenders_curved_surface(
    addon, gpu_info, tmp_path, capsys
):
    """A smooth UV sphere (quads and triangle fans) is drawn with the curved march and judged against the
    curved exact reference (core/curved_reference.py): the exact walks within 0.05 texel of it (p99), no
    holes; the subdivided ground truth (the same patches diced at a texel per segment) within 1 texel p99
    of the method, the mesh's own resolution."""
    import json

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    image = demo_scenes.height_image("tiny", "smooth_noise", 64)
    bpy.ops.mesh.primitive_uv_sphere_add(segments=16, ring_count=8, radius=1.0)
    obj = bpy.context.object
    bpy.ops.object.shade_smooth()
    obj.data.materials.append(demo_scenes.displacement_material("tiny", image, 0.1))
    _add_camera(scene, (-3.2, 1.6), 63.0)
    out = tmp_path / "report"
    code = cli.main(
        [
            "bake",
            "--out",
            str(out),
            "--methods",
            "CELLS",
            "MAXMIP",
            "--resolution",
            "96x72",
            "--no-cycles",
            "--repeats",
            "1",
        ]
    )
    printed = capsys.readouterr()
    assert code == 0, printed.err
    results = json.loads((out / "results.json").read_text())
    for row in results["methods"]:
        ref = row["vs_reference"]
        print(
            row["label"],
            "vs reference p99",
            ref["uv_error_texels"]["p99"],
            "vs mesh p99",
            row["vs_ground_truth"]["uv_error_texels"]["p99"],
        )
        assert ref["uv_error_texels"]["p99"] <= 0.05
        assert ref["coverage"]["hole_rate"] <= 0.001
        assert row["vs_ground_truth"]["uv_error_texels"]["p99"] <= 1.0


def test_the_report_says_which_surfaces_are_curved(addon, gpu_info, tmp_path):
    """results.json names each surface's model: the flat plane keeps the flat march, a smooth sphere is
    Blender's curved surface with all its faces curved."""
    import json

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    image = demo_scenes.height_image("tiny", "smooth_noise", 32)
    mat = demo_scenes.displacement_material("tiny", image, 0.1)
    plane = demo_scenes._grid_object("tiny_plane", 1, 1, (4.0, 4.0), (1.0, 1.0))
    plane.location = (0.0, 0.0, -1.2)
    plane.data.materials.append(mat)
    scene.collection.objects.link(plane)
    bpy.ops.mesh.primitive_uv_sphere_add(segments=12, ring_count=6, radius=0.8)
    bpy.ops.object.shade_smooth()
    bpy.context.object.data.materials.append(mat)
    _add_camera(scene, (-3.5, 1.2), 75.0)
    out = tmp_path / "report"
    assert (
        cli.main(
            [
                "bake",
                "--out",
                str(out),
                "--methods",
                "CELLS",
                "--resolution",
                "64x48",
                "--no-cycles",
                "--repeats",
                "1",
            ]
        )
        == 0
    )
    models = json.loads((out / "results.json").read_text())["surface_models"]
    by_model = {name.split(" / ")[0]: m for name, m in models.items()}
    assert by_model["PD_demo_tiny_plane"]["model"] == "flat"
    sphere = by_model["Sphere"]
    assert sphere["model"] == "curved" and sphere["curved_faces"] == sphere["faces"] == 72


# Issue 21's targets for the exact methods against Cycles' passes (coverage mismatch in % of the pixels
# Cycles covers, depth in % of the displacement range): issue 12's, which the ground truth meets on the curved
# proof's scenes (tests/test_cycles_curved.py).
CYCLES_MAX_MISMATCH_PCT = 0.5
CYCLES_MAX_DEPTH_P99_PCT = 1.0


def test_a_large_view_gets_coarser_cycles_micro_polygons_not_a_render_out_of_memory():
    """Full HD fully covered would dice 100 M micro-triangles at 0.2 px: the judge coarsens to its budget."""
    assert cycles_reference.pixel_size_for(20_000) == cycles_reference.ADAPTIVE_PIXEL_SIZE
    size = cycles_reference.pixel_size_for(1920 * 1080)
    assert size > 0.5 and 2 * 1920 * 1080 / size**2 <= cycles_reference.MAX_MICRO_TRIANGLES * 1.001


def _cycles_scene(kind: str) -> None:
    """A flat displaced plane (grazing toward the back) or a smooth UV sphere, each with its camera."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    if kind == "flat":
        image = demo_scenes.height_image("tiny", "bricks", 64)
        obj = demo_scenes._grid_object("tiny_plane", 1, 1, (2.0, 2.0), (1.0, 1.0))
        obj.data.materials.append(demo_scenes.displacement_material("tiny", image, 0.1))
        scene.collection.objects.link(obj)
        _add_camera(scene, (-2.6, 1.6), 58.0)
    else:
        image = demo_scenes.height_image("tiny", "smooth_noise", 64)
        bpy.ops.mesh.primitive_uv_sphere_add(segments=16, ring_count=8, radius=1.0)
        bpy.ops.object.shade_smooth()
        bpy.context.object.data.materials.append(demo_scenes.displacement_material("tiny", image, 0.1))
        _add_camera(scene, (-3.2, 1.6), 63.0)


@pytest.mark.parametrize("kind", ["flat", "curved"])
def test_cycles_judges_every_method_pixel_by_pixel(addon, gpu_info, tmp_path, capsys, kind):
    """Cycles' passes (true displacement, adaptive 0.5 px, centre rays) judge every row: the exact walk
    meets the targets above, bump mapping (no relief) misses the depth target by far, and each row's
    sheet gets the error image against Cycles."""
    import json

    _cycles_scene(kind)
    out = tmp_path / "report"
    code = cli.main(
        ["bake", "--out", str(out), "--methods", "CELLS", "BUMP", "--resolution", "192x144"]
        + ["--cycles-samples", "1", "--repeats", "1"]
    )
    printed = capsys.readouterr()
    assert code == 0, printed.err
    results = json.loads((out / "results.json").read_text())
    assert results["schema_version"] == 2
    assert results["cycles"]["covered_pixels"] > 1500, results["cycles"]
    assert results["cycles"]["adaptive_pixel_size"] == cycles_reference.ADAPTIVE_PIXEL_SIZE
    rows = {row["method_id"]: row for row in results["methods"]}
    for row in rows.values():
        c = row["vs_cycles"]
        print(kind, row["label"], c)
        assert set(c) >= {
            "coverage_mismatch_pct",
            "depth_p50_pct",
            "depth_p95_pct",
            "depth_p99_pct",
            "normal_p95_deg",
            "uv_p99_texels",
        }
        assert (out / row["files"]["cycles_error"]).is_file()
    print(kind, "ground truth", results["ground_truth"]["vs_cycles"])
    exact = rows["CELLS"]["vs_cycles"]
    assert exact["coverage_mismatch_pct"] <= CYCLES_MAX_MISMATCH_PCT, exact
    assert exact["depth_p99_pct"] <= CYCLES_MAX_DEPTH_P99_PCT, exact
    assert rows["BUMP"]["vs_cycles"]["depth_p99_pct"] > 5 * CYCLES_MAX_DEPTH_P99_PCT, rows["BUMP"]
    # The mesh diced for the view (half a pixel here, within the budget; the flat plane on the texel lattice) is
    # a truth the exact walk meets to the 0.1 texel, and Blender's image test passes it and fails bump.
    print(kind, "vs mesh", rows["CELLS"]["vs_ground_truth"]["uv_error_texels"], rows["CELLS"]["image_test"])
    assert rows["CELLS"]["vs_ground_truth"]["uv_error_texels"]["p99"] <= 0.1, rows["CELLS"]["vs_ground_truth"]
    assert not results["ground_truth"]["coarser_than_asked"]
    assert rows["CELLS"]["image_test"]["passed"] and not rows["BUMP"]["image_test"]["passed"]
    html = (out / "report.html").read_text()
    assert "vs Cycles" in html and "depth error against Cycles" in html


def test_the_image_test_passes_an_exact_method_and_fails_a_wrong_one(addon, gpu_info, tmp_path, capsys):
    """Blender's image test (0.016 per pixel, 1% of pixels) against the mesh shaded with the preview's own
    model: the exact cell walk passes; bump mapping (no relief) and plain parallax (one fetch) fail.
    The mesh is diced as every bake dices it: the plane on the texel lattice (each micro-triangle inside one
    bilinear cell), so its own tessellation leaves the walls where the exact surface has them."""
    import json

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    image = demo_scenes.height_image("tiny", "bricks", 32)
    obj = demo_scenes._grid_object("tiny_plane", 1, 1, (2.0, 2.0), (1.0, 1.0))
    obj.data.materials.append(demo_scenes.displacement_material("tiny", image, 0.1))
    scene.collection.objects.link(obj)
    _add_camera(scene, (-3.0, 2.0), 55.0)
    out = tmp_path / "report"
    code = cli.main(
        ["bake", "--out", str(out), "--methods", "CELLS", "PARALLAX", "BUMP", "--resolution", "128x96"]
        + ["--no-cycles", "--repeats", "1"]
    )
    assert code == 0, capsys.readouterr().err
    results = json.loads((out / "results.json").read_text())
    assert results["ground_truth"]["texel_lattice"] == ["PD_demo_tiny_plane / PD_demo_tiny"]
    rows = {r["method_id"]: r["image_test"] for r in results["methods"]}
    for method, test in rows.items():
        print(method, test)
    assert rows["CELLS"]["passed"], rows["CELLS"]
    assert not rows["BUMP"]["passed"] and not rows["PARALLAX"]["passed"], rows
