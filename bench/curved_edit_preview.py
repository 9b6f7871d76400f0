# SPDX-License-Identifier: GPL-3.0-or-later
"""The viewport's first frame and its frame after a vertex edit, on a curved mesh (Blender, 8 x 8 target).

    .venv-5.2/bin/python bench/curved_edit_preview.py [--segments 256] [--repeats 3]
                                                        [--out bench/results/curved_edit_preview.json]

A smooth UV sphere (``--segments`` x segments / 2: 32k faces by default) with a Displacement Only
material (a 256^2 rock-noise map, strength 0.1), drawn by ``viewport.draw_view`` into an 8 x 8 offscreen
target so that GPU time is negligible: what is timed is the Python side of the frame.

* ``first_frame``: one object, nothing cached but the shaders (the curved shell built from scratch);
* ``first_frame_10_linked``: ten linked duplicates of it (one mesh datablock), likewise;
* ``edit_frame``: the frame after 60 vertices near one spot of the one object's mesh are moved along their
  normals (the topology kept); with its parts, timed apart on the same arrays: ``mesh_arrays`` (reading the
  evaluated mesh), ``faceted_shell`` (core/shell.build_shell, rebuilt on every geometry change) and
  ``curved_update`` (the curved shell's incremental update, core/curved_shell.CurvedShellCache).

As the 3D view's draw callback draws (``build_in_background``: the shells of big meshes built on the worker
thread, render/scene_cache.py), redrawing every 1/60 s as a viewport that is being worked in would:

* ``move_frame``: the frame after the object is moved (its shells are moved, not built);
* ``first_drawn_background`` / ``first_curved_background``: from the first draw until the faceted stand-in,
  then the curved surface, is drawn; ``edit_to_updated_background``: from the draw after a second edit until
  the updated surface is drawn;
* ``first_call_background`` / ``edit_call_background``: the draw call that hands the build over, and
  ``first_longest_call_background`` / ``edit_longest_call_background``: the longest draw call until the
  build landed, the landing included (what the artist feels: the draw never waits for a build, but shares
  the interpreter with it, and with the Automatic method's first profile of the map).

Medians of ``--repeats`` (each repeat a fresh scene), wall-clock and CPU seconds of this process (CPU
includes the worker's; the draw calls' CPU is not told apart).
"""

from __future__ import annotations

import argparse
import json
import os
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
from pixel_displacement.bake import height_materials  # noqa: E402
from pixel_displacement.core import camera, curved_shell, height_maps, shell  # noqa: E402
from pixel_displacement.render import gpu_context, gpu_resources, scene_cache, scene_reading, viewport  # noqa: E402

SIZE = 8


def build_scene(segments: int, copies: int):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    image = height_materials.height_image("height", height_maps.make("rock_noise", 256), pack=False)
    mat = height_materials.displacement_material("mat", image, 0.1)  # Displacement Only: relief, no bump
    bpy.ops.mesh.primitive_uv_sphere_add(segments=segments, ring_count=segments // 2, radius=1.0)
    sphere = bpy.context.object
    bpy.ops.object.shade_smooth()
    sphere.data.materials.append(mat)
    for k in range(1, copies):
        twin = sphere.copy()  # linked duplicate
        twin.location = (0.2 * k, 0.0, -0.2 * k)  # all in view
        bpy.context.scene.collection.objects.link(twin)
    bpy.context.view_layer.update()
    return sphere


def _timed(work):
    start, start_cpu = time.perf_counter(), time.process_time()
    result = work()
    return result, time.perf_counter() - start, time.process_time() - start_cpu


def _frame(target, view_matrix, projection, *, in_background: bool = False):
    depsgraph = bpy.context.evaluated_depsgraph_get()
    depsgraph.update()

    def draw():
        drawn = viewport.draw_view(
            view_matrix,
            projection,
            (SIZE, SIZE),
            depsgraph,
            target=target,
            build_in_background=in_background,
        )
        target.texture_color.read()
        return drawn

    return _timed(draw)


REDRAW_SECONDS = 1.0 / 60.0  # how often the views redraw while the artist works


def _redraw_until(target, view_matrix, projection, done) -> tuple[list[float], list[float]]:
    """Draw as the draw callback does every REDRAW_SECONDS until ``done(entry)``: (each call's wall
    seconds, the time from the first call's start at which each call ended)."""
    calls, ends = [], []
    start = time.perf_counter()
    while True:
        _, wall, _ = _frame(target, view_matrix, projection, in_background=True)
        calls.append(wall)
        ends.append(time.perf_counter() - start)
        if done(next(iter(scene_cache._state.entries.values()))):
            return calls, ends
        if ends[-1] > 600:
            raise RuntimeError("the background build never landed")
        time.sleep(REDRAW_SECONDS)


def measure(segments: int) -> dict:
    eye = camera.orbit_eye((0, 0, 0), 4.0, 30, -90)
    view_matrix = camera.look_at(eye, (0, 0, 0))
    projection = camera.perspective(60, 1.0, 0.1, 1000.0)
    target = gpu.types.GPUOffScreen(SIZE, SIZE)
    row = {}
    # Shaders compiled once on a small sphere first: the first frames below time the scene's own work.
    build_scene(16, 1)
    _frame(target, view_matrix, projection)
    for copies, name in ((10, "first_frame_10_linked"), (1, "first_frame")):
        sphere = build_scene(segments, copies)
        viewport.free_all()
        gpu_resources.trim()
        gpu_resources.trim()  # twice with no draw between: every cached texture and batch goes, shaders stay
        drawn, wall, cpu = _frame(target, view_matrix, projection)
        assert drawn == copies, drawn
        assert scene_cache.stats()["curved_builds"] == 1, scene_cache.stats()
        row[name] = (wall, cpu)
    row["faces"] = len(sphere.data.polygons)
    # The edit, on the one object's mesh: 60 vertices near one spot pushed out along their normals.
    mesh = sphere.data
    co = np.empty(len(mesh.vertices) * 3)
    mesh.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3)
    near = np.argsort(np.linalg.norm(co - co[len(co) // 3], axis=1))[:60]
    before = scene_reading.mesh_arrays(
        sphere.evaluated_get(bpy.context.evaluated_depsgraph_get()).data, "UVMap", None
    )[0]
    co[near] *= 1.02
    mesh.vertices.foreach_set("co", co.reshape(-1))
    mesh.update()
    _, wall, cpu = _frame(target, view_matrix, projection)
    stats = scene_cache.stats()
    assert (stats["curved_builds"], stats["curved_updates"]) == (1, 1), stats
    row["edit_frame"] = (wall, cpu)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    after, wall, cpu = _timed(
        lambda: scene_reading.mesh_arrays(sphere.evaluated_get(depsgraph).data, "UVMap", None)[0]
    )
    row["mesh_arrays"] = (wall, cpu)
    entry = next(iter(scene_cache._state.entries.values()))
    field = entry.height
    d_range = field.displacement_range(entry.src.midlevel, entry.src.scale)
    _, wall, cpu = _timed(lambda: shell.build_shell(after, np.eye(4), d_range))
    row["faceted_shell"] = (wall, cpu)
    cache = curved_shell.CurvedShellCache()
    texels = (field.width, field.height)
    cache.shell_for(before, np.eye(4), d_range, texels, field=field)
    _, wall, cpu = _timed(
        lambda: cache.shell_for(after, np.eye(4), d_range, texels, field=field, previous=before)
    )
    assert cache.updates == 1, cache.stats()
    row["curved_update"] = (wall, cpu)

    # A move of the edited object: its shells moved, not built (in place, also in the draw callback's way).
    sphere.location.x += 0.05
    _, wall, cpu = _frame(target, view_matrix, projection, in_background=True)
    row["move_frame"] = (wall, cpu)

    # The draw callback's way: builds on the worker, the views redrawn while they run.
    co[near] *= 1.02
    mesh.vertices.foreach_set("co", co.reshape(-1))
    mesh.update()
    calls, ends = _redraw_until(target, view_matrix, projection, lambda e: e.building is None)
    assert scene_cache.stats()["curved_updates"] == 2, scene_cache.stats()
    row["edit_call_background"] = (calls[0], calls[0])
    row["edit_to_updated_background"] = (ends[-1], ends[-1])
    row["edit_longest_call_background"] = (max(calls), max(calls))
    sphere = build_scene(segments, 1)
    viewport.free_all()
    gpu_resources.trim()
    gpu_resources.trim()
    calls, ends = _redraw_until(target, view_matrix, projection, lambda e: e.surface is not None)
    row["first_call_background"] = (calls[0], calls[0])
    row["first_drawn_background"] = (ends[-1], ends[-1])
    more, more_ends = _redraw_until(
        target, view_matrix, projection, lambda e: e.surface.curved is not None and e.building is None
    )
    row["first_curved_background"] = (ends[-1] + more_ends[-1], ends[-1] + more_ends[-1])
    longest = max(*calls, *more)
    row["first_longest_call_background"] = (longest, longest)
    target.free()
    return row


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--segments", type=int, default=256)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--out", type=Path, default=Path(__file__).resolve().parent / "results" / "curved_edit_preview.json"
    )
    args = parser.parse_args(argv)
    info = gpu_context.ensure_gpu_context()
    pixel_displacement.register()
    try:
        runs = [measure(args.segments) for _ in range(args.repeats)]
    finally:
        pixel_displacement.unregister()
    cases = [k for k in runs[0] if k != "faces"]
    row = {
        "faces": runs[0]["faces"],
        "wall_s": {k: statistics.median(r[k][0] for r in runs) for k in cases},
        "cpu_s": {k: statistics.median(r[k][1] for r in runs) for k in cases},
    }
    for label in ("wall_s", "cpu_s"):
        print(
            f"{row['faces']} faces, {label[:-2]}: "
            + ", ".join(f"{k} {v:.3f} s" for k, v in row[label].items())
        )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    out = {
        "gpu": str(info),
        "target": [SIZE, SIZE],
        "repeats": args.repeats,
        "load_average_1min_at_end": os.getloadavg()[0],
        **row,
    }
    args.out.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
