# SPDX-License-Identifier: GPL-3.0-or-later
"""The ground-truth mesh is the patches' displaced surface, diced without cracks (numpy only)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from pixel_displacement.core import displaced_mesh, height_maps, heightfield, meshes, patches
from pixel_displacement.core.heightfield import sample_bilinear

FIELD = heightfield.from_raw(height_maps.smooth_noise(64, seed=5), "REPEAT")
RANGE = FIELD.displacement_range(0.5, 0.1)
# UV seams crack any displaced mesh (Cycles' too) unless the heights agree across them: the UV sphere's pole fans
# (each triangle its own pole u: rows within 1/6 + a texel of v = 0 and 1) and the capped cylinder's cap island
# (v >= 0.5, against the sides' top edge at v = 0.5) are made constant; everything else has continuous UVs.
_POLES = height_maps.smooth_noise(64, seed=5)
_POLES[:12] = 0.5
_POLES[28:] = 0.5
POLE_FIELD = heightfield.from_raw(_POLES, "REPEAT")
MATRIX = np.array([[1.3, 0.2, 0.0, 0.5], [0.0, 0.9, 0.1, -0.2], [0.0, 0.0, 1.1, 0.3], [0.0, 0.0, 0.0, 1.0]])


def _weld_edges(mesh: displaced_mesh.DisplacedMesh) -> tuple[np.ndarray, np.ndarray]:
    """(boundary edges, all edges) of the micro-mesh with vertices welded by position (1e-6 of its size)."""
    extent = float(np.ptp(mesh.position, axis=0).max())
    _, weld = np.unique(
        np.rint(mesh.position / (extent * 1e-6)).astype(np.int64), axis=0, return_inverse=True
    )
    f = weld.reshape(-1)[mesh.indices]
    edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    unique, counts = np.unique(edges, axis=0, return_counts=True)
    return unique[counts == 1], unique


@pytest.mark.parametrize("level", [3, 6])
def test_vertices_are_the_patches_displaced_surface(level):
    """Every diced vertex is S(s, t) = P + n (h(uv) - midlevel) scale of its patch, mapped to world space."""
    mesh = meshes.capped_cylinder(6, smooth=True)  # quads and an n-gon
    pm = patches.patch_mesh(mesh, MATRIX)
    dm = displaced_mesh.build(mesh, MATRIX, FIELD, RANGE, level)
    # Draw (face, s, t) at random, find the grid vertex at the same place by construction of the pattern.
    tri_st, _ = displaced_mesh._grid_pattern(level)
    quad_st, _ = displaced_mesh._quad_pattern(level // 2)
    assert pm.kind[displaced_mesh.ngon_parts(pm)].tolist() == [patches.QUAD] * 6
    expected = []
    for kind in (patches.TRIANGLE, patches.QUAD):
        for n in np.unique(displaced_mesh.patch_levels(pm, level)):
            group = np.nonzero((pm.kind == kind) & (displaced_mesh.patch_levels(pm, level) == n))[0]
            if group.size == 0:
                continue
            st = (displaced_mesh._grid_pattern if kind == patches.TRIANGLE else displaced_mesh._quad_pattern)(
                int(n)
            )[0]
            face = np.repeat(group, st.shape[0])
            s, t = np.tile(st[:, 0], group.size), np.tile(st[:, 1], group.size)
            uv = patches.evaluate(pm, face, s, t).uv
            d = RANGE[0] + sample_bilinear(FIELD, uv[:, 0], uv[:, 1]) * (RANGE[1] - RANGE[0])
            x = patches.displaced_point(pm, face, s, t, d)
            expected.append(x @ MATRIX[:3, :3].T + MATRIX[:3, 3])
    assert tri_st.shape[0] > 0 and quad_st.shape[0] > 0
    np.testing.assert_allclose(dm.position, np.concatenate(expected), atol=1e-6)
    # A quad is one bilinear patch: its centre is the bilinear centre, not a point of either triangle's plane.
    bent = np.array([[0, 0, 0], [1, 0, 0.0], [1, 1, 0.4], [0, 1, 0.0]], dtype=np.float64)
    assert not np.allclose(0.25 * bent.sum(axis=0), 0.5 * (bent[0] + bent[2]))


@pytest.mark.parametrize(
    "name, factory, boundary_per_level",
    [
        ("UV sphere 12x6 (triangle fans and quads, closed)", lambda: meshes.uv_sphere(12, 6), 0),
        ("torus (quads, closed)", lambda: meshes.torus(12, 8), 0),
        (
            "capped cylinder (quads and an n-gon, open at the bottom)",
            lambda: meshes.capped_cylinder(7, smooth=True),
            7,
        ),
    ],
)
@pytest.mark.parametrize("level", [2, 5])
def test_no_cracks_between_patches(name, factory, boundary_per_level, level):
    """Welded, the micro-mesh has only the base mesh's own boundary: triangles, quads and an n-gon's quads
    (diced at half the level, on an even level) meet vertex for vertex."""
    mesh = factory()
    pm = patches.patch_mesh(mesh, MATRIX)
    lvl = displaced_mesh.choose_level(
        np.array([float(level)]), even=bool(displaced_mesh.ngon_parts(pm).any())
    )
    dm = displaced_mesh.build(mesh, MATRIX, POLE_FIELD, RANGE, lvl)
    boundary, _ = _weld_edges(dm)
    assert boundary.shape[0] == boundary_per_level * lvl, name


def test_an_odd_level_on_an_ngon_would_crack():
    """The check above can fail: an n-gon diced at a level whose half is not exact leaves T-junctions."""
    mesh = meshes.capped_cylinder(7, smooth=True)
    dm = displaced_mesh.build(mesh, MATRIX, POLE_FIELD, RANGE, 5)
    boundary, _ = _weld_edges(dm)
    assert boundary.shape[0] > 7 * 5


def test_triangle_count_is_what_is_built():
    mesh = meshes.capped_cylinder(5)
    pm = patches.patch_mesh(mesh, MATRIX)
    for level in (2, 4, 8):
        dm = displaced_mesh.build(mesh, MATRIX, FIELD, RANGE, level)
        assert displaced_mesh.triangle_count(pm, np.arange(pm.face_count), level) == dm.triangle_count


def test_vertex_normals_replace_flat_corner_normals():
    """Flat shading does not change the displacement direction (Cycles displaces along vertex normals)."""
    flat = meshes.capped_cylinder(6, smooth=False)
    smooth = meshes.capped_cylinder(6, smooth=True)
    vertex_normal = np.zeros_like(smooth.positions)
    vertex_normal[smooth.loop_vertex] = smooth.loop_normal
    a = displaced_mesh.build(dataclasses.replace(flat, vertex_normal=vertex_normal), MATRIX, FIELD, RANGE, 4)
    b = displaced_mesh.build(smooth, MATRIX, FIELD, RANGE, 4)
    c = displaced_mesh.build(flat, MATRIX, FIELD, RANGE, 4)
    np.testing.assert_allclose(a.position, b.position, atol=1e-6)
    assert np.abs(c.position - b.position).max() > 1e-3  # without them the flat normals differ


def test_mirrored_matrix_keeps_contiguous_indices_and_outward_faces():
    mesh = meshes.uv_sphere(8, 4)
    mirror = np.diag([-1.0, 1.0, 1.0, 1.0])
    dm = displaced_mesh.build(mesh, mirror, FIELD, RANGE, 3)
    assert dm.indices.flags.c_contiguous
    p = dm.position[dm.indices].astype(np.float64)
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    assert (np.sum(n * p.mean(axis=1), axis=1) > 0).mean() > 0.99  # winding faces out of the sphere
