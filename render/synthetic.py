# SPDX-License-Identifier: GPL-3.0-or-later
"""Synthetic surfaces and views with no Blender objects: tests and benchmarks.

They go through the same Surface records scene reading produces, so what is
measured on them is what the viewport and the bake draw.
"""

from __future__ import annotations

import numpy as np

from ..core import camera, height_maps, heightfield
from ..core.records import Surface, View
from ..core.shell import MeshArrays, grid_mesh
from ..core.surfaces import build_surface


def surface(
    mesh: MeshArrays,
    field: heightfield.HeightField,
    *,
    midlevel: float = 0.5,
    scale: float = 0.1,
    matrix_world=None,
    name: str = "synthetic",
    lock_to_object_scale: bool = True,
    id_offset: int = 0,
    model: str = "FACETED",
) -> Surface:
    """``model``: see core.curved_shell.curved_shell_for.  Synthetic scenes default to the per-triangle
    (FACETED) model the search-accuracy tests are stated on; scene reading uses AUTO, Blender's surface."""
    matrix_world = np.eye(4) if matrix_world is None else matrix_world
    built, problems = build_surface(
        name,
        mesh,
        matrix_world,
        field,
        midlevel=midlevel,
        scale=scale,
        lock_to_object_scale=lock_to_object_scale,
        id_offset=id_offset,
        model=model,
    )
    if built is None:
        raise ValueError("; ".join(p.message for p in problems))
    return built


def plane(
    height_map: str | np.ndarray = "rock_noise",
    size: int = 256,
    *,
    wrap: str = "REPEAT",
    scale: float = 0.1,
    midlevel: float = 0.5,
    uv_scale: float = 1.0,
    extent: float = 2.0,
    invert: bool = False,
) -> Surface:
    """A 2x2 plane (XY, normal +Z) with a height map on UVs [0, uv_scale]^2."""
    raw = height_maps.make(height_map, size) if isinstance(height_map, str) else np.asarray(height_map)
    field = heightfield.from_raw(raw, wrap, scale=scale, invert=invert)
    return surface(
        grid_mesh(1, 1, size=(extent, extent), uv_scale=(uv_scale, uv_scale)),
        field,
        midlevel=midlevel,
        scale=scale,
    )


def bent(
    height_map: str | np.ndarray = "rock_noise",
    size: int = 256,
    *,
    wrap: str = "REPEAT",
    scale: float = 0.05,
    bend: float = 0.35,
    segments: int = 16,
    model: str = "FACETED",
) -> Surface:
    """A curved base mesh: a grid bent into a smooth trough (smooth corner normals).

    Drawn with the per-triangle (FACETED) model by default: the canonical scenes
    state the search's accuracy on it against the per-triangle reference; the
    curved tests ask for model="AUTO"."""
    raw = height_maps.make(height_map, size) if isinstance(height_map, str) else np.asarray(height_map)
    field = heightfield.from_raw(raw, wrap, scale=scale)
    mesh = grid_mesh(segments, segments, height_fn=lambda x, y: bend * x * x)
    return surface(mesh, field, scale=scale, model=model)


def orbit_view(
    elevation_deg: float,
    *,
    width: int = 320,
    height: int = 180,
    distance: float = 2.2,
    azimuth_deg: float = -80.0,
    fov_deg: float = 45.0,
    target=(0.0, 0.0, 0.0),
    orthographic_height: float | None = None,
) -> View:
    """A camera `elevation_deg` above the XY plane looking at `target`."""
    eye = camera.orbit_eye(target, distance, elevation_deg, azimuth_deg)
    aspect = width / height
    if orthographic_height is None:
        projection = camera.perspective(fov_deg, aspect, 0.05, 100.0)
    else:
        projection = camera.orthographic(orthographic_height, aspect, 0.05, 100.0)
    return View(camera.look_at(eye, target), projection, width, height)


def canonical_scenes(width: int = 192, height: int = 108) -> list[tuple[str, list[Surface], View]]:
    """The scenes every method's accuracy is stated on (tests/test_renderer_accuracy.py, bench/method_accuracy.py):
    a plane seen from 60, 30 and 10 degrees, a tiled and a clamped image, and a curved base mesh."""
    scenes = []
    for elevation in (60.0, 30.0, 10.0):
        scenes.append(
            (
                f"plane_rock_{int(elevation)}deg",
                [plane("rock_noise", 128)],
                orbit_view(elevation, width=width, height=height),
            )
        )
    scenes.append(
        (
            "plane_bricks_tiled_x2",
            [plane("bricks", 128, uv_scale=2.0)],
            orbit_view(35.0, width=width, height=height),
        )
    )
    scenes.append(
        (
            "plane_steps_clamped",
            [plane("steps", 96, wrap="EXTEND")],
            orbit_view(25.0, width=width, height=height),
        )
    )
    # The near edge in view: rays entering through the shell's side wall.
    scenes.append(
        (
            "plane_bricks_near_edge",
            [plane("bricks", 256)],
            orbit_view(30.0, width=width, height=height, distance=1.9),
        )
    )
    scenes.append(
        (
            "curved_smooth_noise",
            [bent("smooth_noise", 128)],
            orbit_view(40.0, width=width, height=height, target=(0.0, 0.0, 0.15)),
        )
    )
    return scenes
