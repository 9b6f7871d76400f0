# SPDX-License-Identifier: GPL-3.0-or-later
"""A pipeline script on the bpy module, run in its own process by tests/test_background_work.py.

It registers the add-on, draws a plane with a height map (``--size`` texels square) once through the
viewport's draw_view, which starts the Automatic method's profile in the worker thread, then:

* ``--mode finish``: waits for the profile (its duration is the baseline the other modes are judged
  by), draws again with the pick, renders through the offscreen API and exits *without* unregistering;
* ``--mode unregister``: once the worker is inside the profile, unregisters and exits at once;
* ``--mode exit``: once the worker is inside the profile, exits without unregistering;
* ``--mode bake``: a small bake through the command line's ``bake`` (a 32^2 map, two methods, no
  Cycles) into ``--out``, then exits without unregistering.

The last stdout line is JSON: what was measured, and ``exit_asked`` (time.time() as the script ends,
so the parent measures the exit from there to the process's end).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, os.fspath(REPO / "tools"))
import pkgroot  # noqa: E402

pkgroot.ensure()
os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="pixel_displacement_user_"))

import bpy  # noqa: E402
import numpy as np  # noqa: E402
import pixel_displacement  # noqa: E402
from pixel_displacement.bake import height_materials  # noqa: E402
from pixel_displacement.core import camera, height_maps  # noqa: E402
from pixel_displacement.render import (  # noqa: E402
    choice_profiles,
    gpu_context,
    offscreen,
    scene_cache,
    scene_reading,
    viewport,
)

W, H = 96, 72
# The worker counts as inside the profile once it has run this long (past its start, in its rungs).
INSIDE_SECONDS = 0.3


def make_scene(size: int):
    """A 2 x 2 plane, a rock height map through a Displacement node, the preview enabled, a camera."""
    mesh = bpy.data.meshes.new("Plane")
    mesh.from_pydata([(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0)], [], [(0, 1, 2, 3)])
    uv = mesh.uv_layers.new(name="UVMap")
    for loop, coord in zip(mesh.loops, [(0, 0), (1, 0), (1, 1), (0, 1)]):
        uv.data[loop.index].uv = coord
    obj = bpy.data.objects.new("Plane", mesh)
    bpy.context.scene.collection.objects.link(obj)
    image = height_materials.height_image("Height", height_maps.make("rock_noise", size), pack=False)
    mat = height_materials.displacement_material("Relief", image, 0.2)
    mesh.materials.append(mat)
    cam = bpy.data.objects.new("Cam", bpy.data.cameras.new("Cam"))
    bpy.context.scene.collection.objects.link(cam)
    eye = camera.orbit_eye((0, 0, 0), 3.0, 40, -70)
    cam.matrix_world = np.linalg.inv(camera.look_at(eye, (0, 0, 0))).T.tolist()
    return obj, mat, cam


def draw(view, target) -> int:
    depsgraph = bpy.context.evaluated_depsgraph_get()
    return viewport.draw_view(view.view_matrix, view.projection, (W, H), depsgraph, target=target)


def bake(out: str) -> None:
    from pixel_displacement import cli

    make_scene(32)
    bpy.context.scene.camera = bpy.data.objects["Cam"]
    argv = ["bake", "--out", out, "--methods", "POM:8", "BUMP", "--resolution", "64x48"]
    code = cli.main([*argv, "--cycles-samples", "0", "--repeats", "1"])
    print(json.dumps({"mode": "bake", "code": code, "exit_asked": time.time()}), flush=True)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--mode", choices=("finish", "unregister", "exit", "bake"), required=True)
    parser.add_argument("--size", type=int, default=2048)
    parser.add_argument("--out", default="")
    args = parser.parse_args()

    gpu_context.ensure_gpu_context()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    pixel_displacement.register()
    if args.mode == "bake":
        bake(args.out)
        return
    obj, mat, cam = make_scene(args.size)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    view = scene_reading.camera_view(depsgraph, cam, W, H)
    import gpu

    target = gpu.types.GPUOffScreen(W, H, format="RGBA32F")  # the script's own: it frees it
    out: dict = {"mode": args.mode, "drawn": draw(view, target)}
    out["first_pick"] = scene_cache.chosen_settings(obj.name, mat.name).chosen_by
    (job,) = choice_profiles.current_jobs()
    if args.mode == "finish":
        job.done.wait(600)
        out["profile_seconds"] = job.finished - job.started
        out["outcome"] = job.outcome
        draw(view, target)
        out["pick"] = scene_cache.chosen_settings(obj.name, mat.name).chosen_by
        read = scene_reading.read_surfaces(bpy.context.evaluated_depsgraph_get())
        result = offscreen.render(read.surfaces, view, scene_cache.chosen_settings(obj.name, mat.name))
        out["rendered_pixels"] = int(result.mask.sum())
    else:
        while not job.started or time.perf_counter() - job.started < INSIDE_SECONDS:
            time.sleep(0.01)
        out["running_for"] = time.perf_counter() - job.started
        if args.mode == "unregister":
            start = time.perf_counter()
            pixel_displacement.unregister()
            out["unregister_seconds"] = time.perf_counter() - start
            out["stop_asked"] = job.stop.is_set()  # and the script exits at once, as the did
        out["busy_at_exit"] = not job.done.is_set()
    target.free()
    out["exit_asked"] = time.time()
    print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
