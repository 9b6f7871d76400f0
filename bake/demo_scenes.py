# SPDX-License-Identifier: GPL-3.0-or-later
"""The built-in demo scene: the project's height maps on a plane, a sphere and a bent sheet.

Everything is generated (no files): height images are float images made from
``core.height_maps`` and packed, so a saved demo .blend is self-contained.
The camera looks down a long floor (grazing at the back, steeper at the
front) at a sphere (frontal in the middle, grazing at its limb) and a bent
sheet standing behind.
"""

from __future__ import annotations

import bmesh
import bpy
import numpy as np

from ..core import height_maps
from ..core.shell import grid_mesh
from . import height_materials

PREFIX = "PD_demo_"


def height_image(name: str, kind: str, size: int) -> bpy.types.Image:
    """The demo's packed height image of ``core.height_maps`` kind ``kind``."""
    return height_materials.height_image(f"{PREFIX}{name}", height_maps.make(kind, size))


def displacement_material(
    name: str, image: bpy.types.Image, scale: float, color=(0.8, 0.8, 0.8, 1.0)
) -> bpy.types.Material:
    """The demo's displacement material (see ``height_materials.displacement_material``)."""
    return height_materials.displacement_material(f"{PREFIX}{name}", image, scale, color=color)


def _grid_object(name: str, nu: int, nv: int, size, uv_scale, height_fn=None) -> bpy.types.Object:
    arrays = grid_mesh(nu, nv, size, uv_scale, height_fn)
    mesh = bpy.data.meshes.new(f"{PREFIX}{name}")
    # grid_mesh gives triangles with per-corner UVs; vertices are shared.
    faces = arrays.loop_vertex.reshape(-1, 3).tolist()
    mesh.from_pydata(arrays.positions.tolist(), [], faces)
    uv = mesh.uv_layers.new(name="UVMap")
    uv.data.foreach_set("uv", arrays.loop_uv.reshape(-1).astype(np.float32))
    mesh.update()
    if height_fn is not None:
        mesh.shade_smooth()
    return bpy.data.objects.new(f"{PREFIX}{name}", mesh)


def _sphere_object(name: str, radius: float) -> bpy.types.Object:
    mesh = bpy.data.meshes.new(f"{PREFIX}{name}")
    bm = bmesh.new()
    bm.loops.layers.uv.new("UVMap")  # create_uvsphere fills the UVs only of an existing layer
    bmesh.ops.create_uvsphere(bm, u_segments=48, v_segments=24, radius=radius, calc_uvs=True)
    bm.to_mesh(mesh)
    bm.free()
    mesh.shade_smooth()
    return bpy.data.objects.new(f"{PREFIX}{name}", mesh)


def build(scene: bpy.types.Scene | None = None, *, map_size: int = 256) -> bpy.types.Scene:
    """Build the demo in a new scene (or `scene`); returns the scene."""
    scene = scene or bpy.data.scenes.new(f"{PREFIX}scene")
    # The bake follows the scene's render size: 640x360 keeps the demo to a minute or two on a CPU.
    scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = 640, 360, 100
    objects = []
    floor = _grid_object("floor_bricks", 1, 1, (6.0, 6.0), (3.0, 3.0))
    floor.data.materials.append(
        displacement_material(
            "bricks", height_image("bricks", "bricks", map_size), 0.12, (0.7, 0.45, 0.35, 1.0)
        )
    )
    objects.append(floor)
    spikes = _grid_object("plane_spikes", 1, 1, (1.6, 1.6), (1.0, 1.0))
    spikes.location = (1.5, -1.9, 0.02)
    spikes.data.materials.append(
        displacement_material("spikes", height_image("spikes", "spikes", map_size // 2), 0.25)
    )
    objects.append(spikes)
    sphere = _sphere_object("sphere_rock", 0.8)
    sphere.location = (-0.4, 0.2, 0.85)
    sphere.data.materials.append(
        displacement_material(
            "rock", height_image("rock", "rock_noise", map_size), 0.1, (0.6, 0.6, 0.55, 1.0)
        )
    )
    objects.append(sphere)
    sheet = _grid_object(
        "sheet_steps", 24, 4, (3.0, 1.6), (2.0, 1.0), height_fn=lambda x, y: 0.35 * np.cos(x * 1.1)
    )
    sheet.rotation_euler = (np.radians(90.0), 0.0, 0.0)
    sheet.location = (0.6, 2.2, 0.9)
    sheet.data.materials.append(
        displacement_material("steps", height_image("steps", "steps", map_size), 0.1, (0.45, 0.55, 0.7, 1.0))
    )
    objects.append(sheet)
    cam_data = bpy.data.cameras.new(f"{PREFIX}camera")
    cam_data.lens = 30.0
    cam = bpy.data.objects.new(f"{PREFIX}camera", cam_data)
    cam.location = (0.3, -5.2, 2.1)
    cam.rotation_euler = (np.radians(72.0), 0.0, 0.0)
    sun_data = bpy.data.lights.new(f"{PREFIX}sun", "SUN")
    sun_data.energy = 3.0
    sun = bpy.data.objects.new(f"{PREFIX}sun", sun_data)
    sun.rotation_euler = (np.radians(40.0), np.radians(20.0), np.radians(30.0))
    for obj in objects + [cam, sun]:
        scene.collection.objects.link(obj)
    scene.camera = cam
    if scene.world is None:
        scene.world = bpy.data.worlds.new(f"{PREFIX}world")
    return scene


def remove(scene: bpy.types.Scene) -> None:
    """Remove a demo scene and every datablock the demo made (names start with PD_demo_)."""
    if scene.name.startswith(PREFIX):
        bpy.data.scenes.remove(scene)
    for collection in (
        bpy.data.objects,
        bpy.data.meshes,
        bpy.data.materials,
        bpy.data.images,
        bpy.data.cameras,
        bpy.data.lights,
        bpy.data.worlds,
    ):
        for block in [b for b in collection if b.name.startswith(PREFIX)]:
            collection.remove(block)
