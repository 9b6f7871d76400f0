# SPDX-License-Identifier: GPL-3.0-or-later
"""Curved test meshes as polygon arrays (no Blender): spheres, tori, n-gon caps.

They carry what Blender would give scene reading for the same mesh (positions,
corner UVs, corner normals smooth or flat, polygons with quads kept as quads),
so the curved-surface tests, the benchmark and the Cycles comparisons can build
identical meshes in numpy and in bpy (``to_pydata``).
"""

from __future__ import annotations

import numpy as np

from .shell import MeshArrays


def _assemble(
    positions: np.ndarray, faces: list[list[int]], face_uvs: list[list[tuple[float, float]]], smooth: bool
) -> MeshArrays:
    positions = np.asarray(positions, dtype=np.float64)
    loop_vertex = np.concatenate([np.asarray(f, dtype=np.int64) for f in faces])
    loop_uv = np.concatenate([np.asarray(u, dtype=np.float64).reshape(-1, 2) for u in face_uvs])
    total = np.array([len(f) for f in faces], dtype=np.int64)
    start = np.concatenate([[0], np.cumsum(total)[:-1]]).astype(np.int64)
    # Face normals by Newell's method (any polygon), area-weighted vertex normals for smooth shading,
    # as Blender computes them.
    face_normal = np.zeros((len(faces), 3))
    for k, f in enumerate(faces):
        p = positions[f]
        q = np.roll(p, -1, axis=0)
        face_normal[k] = np.cross(p, q).sum(axis=0) * 0.5
    if smooth:
        vn = np.zeros_like(positions)
        for k, f in enumerate(faces):
            vn[f] += face_normal[k]
        vn /= np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-300)
        loop_normal = vn[loop_vertex]
    else:
        fn = face_normal / np.maximum(np.linalg.norm(face_normal, axis=1, keepdims=True), 1e-300)
        loop_normal = np.repeat(fn, total, axis=0)
    # Loop triangles as a fan per polygon (Blender's own triangulation differs for concave n-gons; the
    # affine path only needs a triangulation, the curved model uses the polygons).
    tris = []
    for s, n in zip(start, total):
        for k in range(1, n - 1):
            tris.append([s, s + k, s + k + 1])
    return MeshArrays(
        positions=positions,
        loop_vertex=loop_vertex,
        loop_uv=loop_uv,
        loop_normal=loop_normal,
        tri_loops=np.asarray(tris, dtype=np.int64),
        face_loop_start=start,
        face_loop_total=total,
    )


def uv_sphere(segments: int = 32, rings: int = 16, radius: float = 1.0, *, smooth: bool = True) -> MeshArrays:
    """Blender's UV sphere layout: triangle fans at the poles, quads between, UVs u around, v up."""
    verts = [(0.0, 0.0, radius)]
    for r in range(1, rings):
        theta = np.pi * r / rings
        for s in range(segments):
            phi = 2 * np.pi * s / segments
            verts.append(
                (
                    radius * np.sin(theta) * np.cos(phi),
                    radius * np.sin(theta) * np.sin(phi),
                    radius * np.cos(theta),
                )
            )
    verts.append((0.0, 0.0, -radius))
    bottom = len(verts) - 1

    def vi(r: int, s: int) -> int:
        return 1 + (r - 1) * segments + (s % segments)

    faces, uvs = [], []
    for s in range(segments):
        faces.append([0, vi(1, s), vi(1, s + 1)])
        uvs.append(
            [((s + 0.5) / segments, 1.0), (s / segments, 1 - 1 / rings), ((s + 1) / segments, 1 - 1 / rings)]
        )
    for r in range(1, rings - 1):
        for s in range(segments):
            faces.append([vi(r, s), vi(r + 1, s), vi(r + 1, s + 1), vi(r, s + 1)])
            uvs.append(
                [
                    (s / segments, 1 - r / rings),
                    (s / segments, 1 - (r + 1) / rings),
                    ((s + 1) / segments, 1 - (r + 1) / rings),
                    ((s + 1) / segments, 1 - r / rings),
                ]
            )
    for s in range(segments):
        faces.append([vi(rings - 1, s), bottom, vi(rings - 1, s + 1)])
        uvs.append([(s / segments, 1 / rings), ((s + 0.5) / segments, 0.0), ((s + 1) / segments, 1 / rings)])
    return _assemble(np.array(verts), faces, uvs, smooth)


def torus(
    major_segments: int = 24,
    minor_segments: int = 12,
    major_radius: float = 1.0,
    minor_radius: float = 0.35,
    *,
    smooth: bool = True,
) -> MeshArrays:
    """A torus of quads around Z, UVs [0, 1]^2 (one seam each way)."""
    verts = []
    for i in range(major_segments):
        a = 2 * np.pi * i / major_segments
        for j in range(minor_segments):
            b = 2 * np.pi * j / minor_segments
            r = major_radius + minor_radius * np.cos(b)
            verts.append((r * np.cos(a), r * np.sin(a), minor_radius * np.sin(b)))

    def vi(i: int, j: int) -> int:
        return (i % major_segments) * minor_segments + (j % minor_segments)

    faces, uvs = [], []
    for i in range(major_segments):
        for j in range(minor_segments):
            faces.append([vi(i, j), vi(i + 1, j), vi(i + 1, j + 1), vi(i, j + 1)])
            u0, u1 = i / major_segments, (i + 1) / major_segments
            v0, v1 = j / minor_segments, (j + 1) / minor_segments
            uvs.append([(u0, v0), (u1, v0), (u1, v1), (u0, v1)])
    return _assemble(np.array(verts), faces, uvs, smooth)


def capped_cylinder(
    segments: int = 8, radius: float = 1.0, height: float = 1.0, *, smooth: bool = False
) -> MeshArrays:
    """An open-ended ring of quads with an n-gon cap on top: quads and one n-gon, one UV island each."""
    verts = []
    for z in (0.0, height):
        for s in range(segments):
            phi = 2 * np.pi * s / segments
            verts.append((radius * np.cos(phi), radius * np.sin(phi), z))
    faces, uvs = [], []
    for s in range(segments):
        a, b = s, (s + 1) % segments
        faces.append([a, b, segments + b, segments + a])
        uvs.append(
            [(s / segments, 0.0), ((s + 1) / segments, 0.0), ((s + 1) / segments, 0.5), (s / segments, 0.5)]
        )
    faces.append([segments + s for s in range(segments)])
    uvs.append(
        [
            (0.5 + 0.25 * np.cos(2 * np.pi * s / segments), 0.75 + 0.25 * np.sin(2 * np.pi * s / segments))
            for s in range(segments)
        ]
    )
    return _assemble(np.array(verts), faces, uvs, smooth)


def open_tube(
    segments: int = 16, rings: int = 4, radius: float = 0.6, length: float = 2.0, *, smooth: bool = True
) -> MeshArrays:
    """A tube along X open at both ends (no caps): quads, normals outward, one UV island (u around, v along)."""
    verts = []
    for r in range(rings + 1):
        x = -0.5 * length + length * r / rings
        for s in range(segments):
            phi = 2 * np.pi * s / segments
            verts.append((x, radius * np.cos(phi), radius * np.sin(phi)))
    faces, uvs = [], []
    for r in range(rings):
        for s in range(segments):
            a, b = r * segments + s, r * segments + (s + 1) % segments
            faces.append([a, b, b + segments, a + segments])
            u0, u1 = s / segments, (s + 1) / segments
            v0, v1 = r / rings, (r + 1) / rings
            uvs.append([(u0, v0), (u1, v0), (u1, v1), (u0, v1)])
    return _assemble(np.array(verts), faces, uvs, smooth)


def bent_sheet(
    columns: int = 8, rows: int = 4, radius: float = 1.2, angle_deg: float = 100.0, width: float = 1.6
) -> MeshArrays:
    """A single smooth sheet: a strip of a cylinder around Y (arched over the origin, normals up and out),
    open on every side, one UV island."""
    angle = np.radians(angle_deg)
    verts = []
    for r in range(rows + 1):
        y = -0.5 * width + width * r / rows
        for c in range(columns + 1):
            phi = -0.5 * angle + angle * c / columns
            verts.append((radius * np.sin(phi), y, radius * np.cos(phi) - radius))
    faces, uvs = [], []
    for r in range(rows):
        for c in range(columns):
            a = r * (columns + 1) + c
            faces.append([a, a + 1, a + columns + 2, a + columns + 1])
            u0, u1 = c / columns, (c + 1) / columns
            v0, v1 = r / rows, (r + 1) / rows
            uvs.append([(u0, v0), (u1, v0), (u1, v1), (u0, v1)])
    return _assemble(np.array(verts), faces, uvs, True)


def to_pydata(mesh: MeshArrays) -> tuple[list, list, list]:
    """(vertices, faces, per-face corner UVs) for ``bpy.types.Mesh.from_pydata`` and a UV layer."""
    start, total = mesh.face_loop_start, mesh.face_loop_total
    faces = [mesh.loop_vertex[s : s + n].tolist() for s, n in zip(start, total)]
    uvs = [mesh.loop_uv[s : s + n].tolist() for s, n in zip(start, total)]
    return mesh.positions.tolist(), faces, uvs
