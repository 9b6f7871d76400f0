# SPDX-License-Identifier: GPL-3.0-or-later
"""The one Surface builder: a base mesh, its object matrix and a height field in, a Surface out.

Scene reading (the bake and the panel), the viewport's cache and the
synthetic scenes of the tests and benchmarks all build their surfaces here,
so what is measured is what is drawn: the flat shell (core/shell.py), the
curved face polytopes where Blender's surface needs them (core/curved_shell.py),
the cache keys, the texture-space z of the base surface, and the problems the
mesh raises (said once, here).  The Surface keeps the base mesh it came from,
which the ground truth dices (render/ground_truth.py).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from . import curved_shell
from .curved_shell import curved_shell_for
from .heightfield import HeightField
from .records import Problem, Surface, albedo_key, curved_key, height_key, shell_key
from .shell import MeshArrays, ShellCache, build_shell

NO_TRIANGLES = "No triangle has both area and UV area."


def dropped_triangles_problem(count: int) -> Problem:
    return Problem("WARNING", f"{count} triangles with no area or no UV area are not displaced.")


def build_surface(
    name: str,
    mesh: MeshArrays,
    matrix_world,
    field: HeightField,
    *,
    midlevel: float,
    scale: float,
    lock_to_object_scale: bool = True,
    id_offset: int = 0,
    albedo: np.ndarray | None = None,
    albedo_key_: str | None = None,
    model: str = "AUTO",
    curved_from=None,
    curved_cache: curved_shell.CurvedShellCache | None = None,
    curved_previous: MeshArrays | None = None,
    on_faceted=None,
    shell_cache: ShellCache | None = None,
) -> tuple[Surface | None, list[Problem]]:
    """The Surface of ``mesh`` under ``matrix_world`` displaced by ``field`` ((h - midlevel) * scale).

    Returns (None, problems) when no triangle can be displaced.  ``model``: see
    core.curved_shell.curved_shell_for (AUTO: Blender's surface).  ``albedo_key_``
    spares hashing an albedo whose key the caller keeps (None: hashed here).
    ``curved_from``: the curved shell of the same mesh, field and lock under another matrix (a
    move): its polytopes are placed again (curved_shell.moved), not rebuilt.  ``curved_cache``: where the
    curved shell comes from instead, built once per mesh content and shared by every surface on the same
    mesh, field and settings (curved_shell.CurvedShellCache); ``curved_previous``, the mesh this surface was
    last built from, lets it rebuild only the faces an edit changed.  ``on_faceted``: called with
    (Surface, problems) of the faceted model once its shell is built, before the curved shell (the
    viewport draws it while a big mesh's curved shell is still being built on the worker thread).
    ``shell_cache``: where the faceted shell comes from, built once per mesh content and moved for every
    other object and matrix (core/shell.ShellCache).
    """
    matrix_world = np.asarray(matrix_world, dtype=np.float64).reshape(4, 4)
    d_range = field.displacement_range(midlevel, scale)
    if shell_cache is not None:
        mesh_key = curved_cache.key_of(mesh) if curved_cache is not None else curved_shell.mesh_key(mesh)
        shell, shell_key_ = shell_cache.shell_for(
            mesh,
            mesh_key,
            matrix_world,
            d_range,
            lock_to_object_scale=lock_to_object_scale,
            id_offset=id_offset,
            content_key=shell_key,
        )
    else:
        shell = build_shell(
            mesh, matrix_world, d_range, lock_to_object_scale=lock_to_object_scale, id_offset=id_offset
        )
        shell_key_ = None
    problems = [dropped_triangles_problem(shell.dropped_triangles)] if shell.dropped_triangles else []
    if shell.triangle_count == 0:
        return None, [*problems, Problem("ERROR", NO_TRIANGLES)]
    field_key = height_key(field)
    faceted = Surface(
        name=name,
        shell=shell,
        field=field,
        base_z=field.z_of_displacement(0.0, midlevel, scale),
        shell_key=shell_key_ or shell_key(shell),
        height_key=field_key,
        albedo=albedo,
        albedo_key=albedo_key(albedo) if albedo_key_ is None else albedo_key_,
        wrap_domain=shell.has_boundary,
        mesh=mesh,
        matrix_world=matrix_world,
        displacement_range=d_range,
        lock_to_object_scale=lock_to_object_scale,
    )
    if on_faceted is not None:
        on_faceted((faceted, problems))
    curved_key_ = None
    if curved_cache is not None:
        curved, curved_key_ = curved_cache.keyed_shell_for(
            mesh,
            matrix_world,
            d_range,
            (field.width, field.height),
            field=field,
            field_key=field_key,
            lock_to_object_scale=lock_to_object_scale,
            model=model,
            previous=curved_previous,
        )
    elif curved_from is not None and lock_to_object_scale:
        curved = curved_shell.moved(curved_from, matrix_world)
    else:
        curved = curved_shell_for(
            mesh,
            matrix_world,
            d_range,
            (field.width, field.height),
            field=field,
            lock_to_object_scale=lock_to_object_scale,
            model=model,
        )
    if curved is None:
        return faceted, problems
    surface = dataclasses.replace(faceted, curved=curved, curved_key=curved_key_ or curved_key(curved))
    return surface, problems


__all__ = ["NO_TRIANGLES", "build_surface", "dropped_triangles_problem"]
