# SPDX-License-Identifier: GPL-3.0-or-later
"""The ground-truth geometry: each base triangle subdivided regularly and displaced (no Blender).

This is what a Subdivision Surface modifier (Simple) followed by a Displace
modifier (image texture, UV coordinates, Normal direction, Local space)
produces, built directly in numpy:

* every base triangle is resampled as a regular grid of ``level`` segments per
  edge (``level**2`` micro-triangles), positions, UVs and corner normals
  interpolated barycentrically (Simple subdivision does not move vertices);
* each vertex moves along its interpolated, renormalised normal by
  ``(raw(u, v) - midlevel) * scale`` with ``raw`` the height image sampled
  bilinearly at the vertex's UV, texel centres at (i + 0.5) / W, as
  ``core.heightfield.sample_bilinear`` does (the Displace modifier samples
  image textures the same way with interpolation on: tests/test_bake_ground_truth.py
  checks it against the modifier);
* the shading normal is the area-weighted average of the micro-faces around
  a vertex (smooth shading), shared across base-triangle seams.

Building it here rather than through the modifiers keeps the user's data out
of it entirely (no temporary objects), is several times faster, and gives
exactly the sampler the per-pixel methods use.  A single level per surface
keeps neighbouring triangles' edges identical, so the mesh has no cracks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .heightfield import HeightField, sample_bilinear
from .shell import MeshArrays

BYTES_PER_TRIANGLE = 40  # ~0.5 vertex (40 B of attributes) + 3 indices (12 B) + build temporaries, per micro-triangle


class TooManyTriangles(ValueError):
    """The mesh needed for the chosen texel density would not fit; the message says how to override."""


@dataclass(frozen=True)
class DisplacedMesh:
    position: np.ndarray  # (V, 3) float32 world
    normal: np.ndarray  # (V, 3) float32 world shading normal
    uvz: np.ndarray  # (V, 3) float32: u, v and texture-space height z in [0, 1]
    tri_id: np.ndarray  # (V,) float32 global id of the base triangle (the shell's ids)
    indices: np.ndarray  # (F, 3) int32
    level: int

    @property
    def triangle_count(self) -> int:
        return int(self.indices.shape[0])


def _grid_pattern(level: int):
    """Barycentric weights of a regular triangle grid and its micro-triangles (shared by every base triangle)."""
    n = level
    ij = [(i, j) for j in range(n + 1) for i in range(n + 1 - j)]
    index = {p: k for k, p in enumerate(ij)}
    ij_arr = np.array(ij, dtype=np.float64)
    w1, w2 = ij_arr[:, 0] / n, ij_arr[:, 1] / n
    weights = np.stack([1.0 - w1 - w2, w1, w2], axis=1)
    tris = []
    for j in range(n):
        for i in range(n - j):
            tris.append((index[(i, j)], index[(i + 1, j)], index[(i, j + 1)]))
            if i + j < n - 1:
                tris.append((index[(i + 1, j)], index[(i + 1, j + 1)], index[(i, j + 1)]))
    return weights, np.array(tris, dtype=np.int64)


def texel_edge_lengths(mesh: MeshArrays, field_: HeightField, tris: np.ndarray | None = None) -> np.ndarray:
    """Longest UV edge of each triangle, in height texels."""
    tl = np.asarray(mesh.tri_loops, dtype=np.int64)
    if tris is not None:
        tl = tl[tris]
    uv = np.asarray(mesh.loop_uv, dtype=np.float64)[tl] * np.array([field_.width, field_.height])
    edges = np.stack([uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 1], uv[:, 0] - uv[:, 2]], axis=1)
    return np.linalg.norm(edges, axis=2).max(axis=1) if tl.size else np.zeros(0)


def visible_triangles(mesh: MeshArrays, matrix_world: np.ndarray, view_projection: np.ndarray,
                      displacement_range: tuple[float, float]) -> np.ndarray:
    """Indices of triangles whose displaced prism may be in the view frustum (conservative)."""
    M = np.asarray(matrix_world, dtype=np.float64)
    tl = np.asarray(mesh.tri_loops, dtype=np.int64)
    p = np.asarray(mesh.positions, dtype=np.float64)[np.asarray(mesh.loop_vertex)[tl]]  # (T, 3, 3)
    n = np.asarray(mesh.loop_normal, dtype=np.float64)[tl]
    n = n / np.maximum(np.linalg.norm(n, axis=2, keepdims=True), 1e-30)
    lo, hi = displacement_range
    corners = np.concatenate([p + n * lo, p + n * hi], axis=1)  # (T, 6, 3) object space
    world = corners @ M[:3, :3].T + M[:3, 3]
    clip = np.concatenate([world, np.ones(world.shape[:2] + (1,))], axis=2) @ np.asarray(view_projection).T
    w = clip[..., 3]
    outside = np.zeros(tl.shape[0], dtype=bool)
    for axis in range(3):
        outside |= (clip[..., axis] > w).all(axis=1) | (clip[..., axis] < -w).all(axis=1)
    return np.nonzero(~outside)[0]


def choose_level(texel_edges: np.ndarray, *, texels_per_segment: float = 1.0, max_level: int = 512) -> int:
    """Segments per base edge so that micro-triangle edges are about `texels_per_segment` texels."""
    if texel_edges.size == 0:
        return 1
    return int(np.clip(np.ceil(float(texel_edges.max()) / texels_per_segment), 1, max_level))


def triangle_count(base_triangles: int, level: int) -> int:
    return int(base_triangles) * int(level) ** 2


def check_budget(triangles: int, max_triangles: int) -> None:
    if triangles > max_triangles:
        raise TooManyTriangles(
            f"the subdivided ground truth needs {triangles:,} triangles (about "
            f"{triangles * BYTES_PER_TRIANGLE / 2**30:.1f} GiB), over the limit of {max_triangles:,}; "
            "lower the resolution of the height image, show less of the surface, or raise the limit "
            "with --max-triangles (the operator's Max Triangles)")


def build(mesh: MeshArrays, matrix_world: np.ndarray, field_: HeightField, displacement_range: tuple[float, float],
          level: int, *, tris: np.ndarray | None = None, tri_ids: np.ndarray | None = None,
          lock_to_object_scale: bool = True) -> DisplacedMesh:
    """Subdivide triangles `tris` (default all) `level` times per edge and displace them.

    ``displacement_range`` is (d_lo, d_hi) of the field (HeightField.displacement_range), so a
    vertex at texture height z moves by d_lo + z (d_hi - d_lo) = (raw - midlevel) * scale.
    ``tri_ids`` gives each triangle's id (default its index), written to every vertex.
    """
    M = np.asarray(matrix_world, dtype=np.float64)
    M3 = M[:3, :3]
    tl = np.asarray(mesh.tri_loops, dtype=np.int64)
    sel = np.arange(tl.shape[0]) if tris is None else np.asarray(tris, dtype=np.int64)
    tl = tl[sel]
    ids = sel if tri_ids is None else np.asarray(tri_ids)
    weights, pattern = _grid_pattern(max(int(level), 1))
    k = weights.shape[0]
    p = np.asarray(mesh.positions, dtype=np.float64)[np.asarray(mesh.loop_vertex)[tl]]  # (T, 3, 3)
    uv = np.asarray(mesh.loop_uv, dtype=np.float64)[tl]
    cn = np.asarray(mesh.loop_normal, dtype=np.float64)[tl]
    pos = np.einsum("kc,tcx->tkx", weights, p).reshape(-1, 3)
    uvs = np.einsum("kc,tcx->tkx", weights, uv).reshape(-1, 2)
    nor = np.einsum("kc,tcx->tkx", weights, cn).reshape(-1, 3)
    nor /= np.maximum(np.linalg.norm(nor, axis=1, keepdims=True), 1e-30)
    z = sample_bilinear(field_, uvs[:, 0], uvs[:, 1])
    d_lo, d_hi = displacement_range
    disp = d_lo + z * (d_hi - d_lo)
    if lock_to_object_scale:
        world = (pos + nor * disp[:, None]) @ M3.T + M[:3, 3]
    else:
        nw = nor @ np.linalg.inv(M3)  # normals transform with the inverse transpose
        nw /= np.maximum(np.linalg.norm(nw, axis=1, keepdims=True), 1e-30)
        world = pos @ M3.T + M[:3, 3] + nw * disp[:, None]
    T = tl.shape[0]
    faces = (pattern[None, :, :] + (np.arange(T) * k)[:, None, None]).reshape(-1, 3)
    if np.linalg.det(M3) < 0:
        faces = faces[:, [0, 2, 1]]  # keep the outside facing the camera under mirroring
    normals = _smooth_normals(world, faces)
    return DisplacedMesh(
        position=world.astype(np.float32), normal=normals.astype(np.float32),
        uvz=np.concatenate([uvs, z[:, None]], axis=1).astype(np.float32),
        tri_id=np.repeat(ids, k).astype(np.float32), level=int(level),
        indices=np.ascontiguousarray(faces, dtype=np.int32),  # GPUIndexBuf takes C order only; the mirror swap is not
    )


def _smooth_normals(world: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals, merged across vertices at the same place (base-triangle seams)."""
    fn = np.cross(world[faces[:, 1]] - world[faces[:, 0]], world[faces[:, 2]] - world[faces[:, 0]])
    # Weld by position: seams between base triangles duplicate vertices; a tolerance of
    # 1e-6 of the mesh size joins them without joining distinct vertices.
    extent = max(float(np.ptp(world, axis=0).max()) if world.size else 1.0, 1e-12)
    quant = np.rint(world / (extent * 1e-6)).astype(np.int64)
    _, weld = np.unique(quant, axis=0, return_inverse=True)
    weld = weld.reshape(-1)
    count = int(weld.max()) + 1 if weld.size else 0
    acc = np.zeros((count, 3))
    for corner in range(3):  # bincount: np.add.at is ~20x slower on millions of faces
        for axis in range(3):
            acc[:, axis] += np.bincount(weld[faces[:, corner]], weights=fn[:, axis], minlength=count)
    n = acc[weld]
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return n / np.maximum(length, 1e-30)
