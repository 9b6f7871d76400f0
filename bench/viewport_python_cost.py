# SPDX-License-Identifier: GPL-3.0-or-later
"""Python work per viewport frame for 1, 10 and 100 enabled objects.

    .venv-5.2/bin/python bench/viewport_python_cost.py [--out bench/results/viewport_cost.json]

Each object is a small plane with the same height-mapped material (the usual
case: many objects, few materials), laid out in a grid that the camera sees
whole.  ``draw_view`` is called into an 8 x 8 offscreen target, so GPU time is
negligible and what is measured is the Python side: syncing the caches with
the scene (visibility, per-material signature, frustum test), grouping and
issuing the passes (uniform buffers, binds, draw calls).  The first frame
(building shells, uploading textures, compiling shaders) is reported apart;
the steady frames are the median of the repeats.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
import pkgroot  # noqa: E402

pkgroot.ensure()
import bpy  # noqa: E402
import gpu  # noqa: E402
import numpy as np  # noqa: E402
import pixel_displacement  # noqa: E402
from pixel_displacement.core import camera, height_maps  # noqa: E402
from pixel_displacement.core.records import View  # noqa: E402
from pixel_displacement.render import gpu_context, gpu_resources, viewport  # noqa: E402

SIZE = 8


def build_scene(count: int) -> None:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    image = bpy.data.images.new("height", 64, 64, float_buffer=True)
    raw = height_maps.make("rock_noise", 64).astype(np.float32)
    pixels = np.repeat(raw[..., None], 4, axis=2)
    image.pixels.foreach_set(pixels.reshape(-1))
    mat = bpy.data.materials.new("mat")
    if mat.node_tree is None:
        mat.use_nodes = True
    tree = mat.node_tree
    tex = tree.nodes.new("ShaderNodeTexImage")
    tex.image = image
    disp = tree.nodes.new("ShaderNodeDisplacement")
    out = next(n for n in tree.nodes if n.type == "OUTPUT_MATERIAL")
    tree.links.new(tex.outputs["Color"], disp.inputs["Height"])
    tree.links.new(disp.outputs["Displacement"], out.inputs["Displacement"])
    mat.pixel_displacement.enabled = True
    side = int(np.ceil(np.sqrt(count)))
    for i in range(count):
        mesh = bpy.data.meshes.new(f"p{i}")
        mesh.from_pydata([(-0.4, -0.4, 0), (0.4, -0.4, 0), (0.4, 0.4, 0), (-0.4, 0.4, 0)], [], [(0, 1, 2, 3)])
        uv = mesh.uv_layers.new(name="UVMap")
        for loop, coord in zip(mesh.loops, [(0, 0), (1, 0), (1, 1), (0, 1)]):
            uv.data[loop.index].uv = coord
        mesh.materials.append(mat)
        obj = bpy.data.objects.new(f"p{i}", mesh)
        obj.location = (i % side - side / 2, i // side - side / 2, 0.0)
        bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.update()


def measure(count: int, repeats: int) -> dict:
    build_scene(count)
    viewport.free_all()
    gpu_resources.free_all()
    side = int(np.ceil(np.sqrt(count)))
    eye = camera.orbit_eye((0, 0, 0), 1.2 * side + 2.0, 60, -90)
    view_matrix = camera.look_at(eye, (0, 0, 0))
    projection = camera.perspective(60, 1.0, 0.1, 1000.0)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    target = gpu.types.GPUOffScreen(SIZE, SIZE)
    start = time.perf_counter()
    drawn = viewport.draw_view(view_matrix, projection, (SIZE, SIZE), depsgraph, target=target)
    target.texture_color.read()
    first = time.perf_counter() - start
    rebuilds = viewport.stats()["rebuilds"]
    frames, syncs = [], []
    for _ in range(repeats):
        start = time.perf_counter()
        viewport.draw_view(view_matrix, projection, (SIZE, SIZE), depsgraph, target=target)
        frames.append(time.perf_counter() - start)
        start = time.perf_counter()
        viewport.visible_entries(View(view_matrix, projection, SIZE, SIZE), depsgraph)
        syncs.append(time.perf_counter() - start)
    target.texture_color.read()
    assert viewport.stats()["rebuilds"] == rebuilds, "an unchanged frame rebuilt something"
    target.free()
    return {
        "objects": count,
        "drawn": drawn,
        "first_frame_ms": first * 1e3,
        "frame_ms_median": statistics.median(frames) * 1e3,
        "sync_ms_median": statistics.median(syncs) * 1e3,
        "per_object_us": statistics.median(frames) * 1e6 / count,
        "repeats": repeats,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    default_out = Path(__file__).resolve().parent / "results" / "viewport_cost.json"
    parser.add_argument("--out", default=str(default_out))
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--counts", type=int, nargs="*", default=[1, 10, 100])
    args = parser.parse_args(argv)
    info = gpu_context.ensure_gpu_context()
    pixel_displacement.register()
    try:
        rows = [measure(n, args.repeats) for n in args.counts]
    finally:
        pixel_displacement.unregister()
    for row in rows:
        print(
            f"{row['objects']:4d} objects: {row['frame_ms_median']:7.3f} ms per frame "
            f"(sync {row['sync_ms_median']:.3f} ms, {row['per_object_us']:.0f} us per object), "
            f"first frame {row['first_frame_ms']:.0f} ms, drawn {row['drawn']}"
        )
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"gpu": str(info), "target": [SIZE, SIZE], "rows": rows}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
