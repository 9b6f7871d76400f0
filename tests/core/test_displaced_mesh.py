# SPDX-License-Identifier: GPL-3.0-or-later
"""The ground-truth mesh is the patches' displaced surface, diced without cracks (numpy only)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from pixel_displacement.core import displaced_mesh, height_maps, heightfield, meshes, patches, shell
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


def _quad_grid(nu: int, nv: int, uv_of) -> "meshes.MeshArrays":
    """An nu x nv grid of quads in the XY plane whose corner (i, j) has UV ``uv_of(i, j)``."""
    positions = [(i, j, 0.0) for j in range(nv + 1) for i in range(nu + 1)]
    faces, uvs = [], []
    for j in range(nv):
        for i in range(nu):
            corners = [(i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)]
            faces.append([c[1] * (nu + 1) + c[0] for c in corners])
            uvs.append([uv_of(*c) for c in corners])
    return meshes._assemble(np.array(positions, dtype=np.float64), faces, uvs, smooth=True)


def _cells_crossed(dm: displaced_mesh.DisplacedMesh, field_) -> int:
    """Micro-triangles with a line through texel centres strictly inside them (in u or in v)."""
    x = dm.uvz[:, :2].astype(np.float64)[dm.indices] * np.array([field_.width, field_.height]) - 0.5
    lo, hi = x.min(axis=1) + 1e-4, x.max(axis=1) - 1e-4
    return int((np.floor(hi) > lo).any(axis=1).sum())


BRICKS = heightfield.from_raw(height_maps.make("bricks", 32), "REPEAT")


@pytest.mark.parametrize(
    "name, mesh, step",
    [
        # UV 0 is a texel corner, half a texel from the centres: micro-edges of half a texel are the coarsest
        # lattice through them (32 texels per edge -> 64).
        ("one plane, UV 0-1", shell.grid_mesh(1, 1), 64),
        ("a plane over 3 tiles", shell.grid_mesh(1, 1, uv_scale=(3.0, 3.0)), 192),
        # 8 x 16 texels per cell, corners at texel corners: 16 puts the centres on the lattice along u only.
        ("4 x 2 triangle grid", shell.grid_mesh(4, 2), 32),
        # Corners on texel centres: one micro-edge per texel already lies on the lattice.
        (
            "quads on texel centres",
            _quad_grid(4, 4, lambda i, j: ((8 * i + 0.5) / 32, (8 * j + 0.5) / 32)),
            8,
        ),
        ("quads, 2:1 texels", _quad_grid(2, 2, lambda i, j: (16 * i / 32, 8 * j / 32)), 32),
    ],
)
def test_a_texel_aligned_step_puts_every_micro_triangle_inside_one_bilinear_cell(name, mesh, step):
    """Diced at any multiple of the step, no micro-triangle has a texel-centre line inside it (the bilinear
    surface's kinks all lie on micro-edges); at levels that are not multiples, some do (the check can fail)."""
    pm = patches.patch_mesh(mesh, np.eye(4))
    assert displaced_mesh.texel_aligned_step(pm, BRICKS, np.arange(pm.face_count)) == step, name
    for level in (step, 2 * step):
        dm = displaced_mesh.build(mesh, np.eye(4), BRICKS, RANGE, level)
        assert _cells_crossed(dm, BRICKS) == 0, (name, level)
    assert _cells_crossed(displaced_mesh.build(mesh, np.eye(4), BRICKS, RANGE, step + 1), BRICKS) > 0, name


@pytest.mark.parametrize(
    "name, mesh",
    [
        ("UV sphere", meshes.uv_sphere(8, 4)),
        (
            "UVs turned by 30 degrees",
            _quad_grid(2, 2, lambda i, j: (0.3 * (i * 0.866 - j * 0.5), 0.3 * (i * 0.5 + j * 0.866))),
        ),
        ("a quad whose UVs are no parallelogram", _quad_grid(1, 1, lambda i, j: (i * (1 + 0.5 * j), j))),
        # 0.03 texel from the centres: no lattice of up to 16 micro-edges per texel within the tolerance.
        ("corners 0.03 texel off", _quad_grid(2, 2, lambda i, j: ((8 * i + 0.53) / 32, (8 * j + 0.5) / 32))),
        ("an n-gon", meshes.capped_cylinder(6)),
    ],
)
def test_no_texel_aligned_step_where_the_uvs_do_not_follow_the_texels(name, mesh):
    pm = patches.patch_mesh(mesh, np.eye(4))
    assert displaced_mesh.texel_aligned_step(pm, BRICKS, np.arange(pm.face_count)) is None, name


def test_an_aligned_mesh_is_the_bilinear_surface_where_the_map_has_walls():
    """Bricks (walls along u and v, flat tops): on the texel lattice the micro-mesh's linear interpolation is
    the bilinear surface to rounding except in the cells at the bricks' corners (a saddle); off the lattice
    it cuts the walls (errors of a large part of a wall's height)."""
    mesh = shell.grid_mesh(1, 1)
    pm = patches.patch_mesh(mesh, np.eye(4))
    step = displaced_mesh.texel_aligned_step(pm, BRICKS, np.arange(pm.face_count))
    rng = np.random.default_rng(3)

    h = BRICKS.normalized.astype(np.float64)
    saddle = (
        np.abs(h + np.roll(h, (-1, -1), (0, 1)) - np.roll(h, -1, 0) - np.roll(h, -1, 1)) > 1e-6
    )  # [row, col]

    def errors(level: int) -> np.ndarray:
        """|mesh - bilinear| at random points of the micro-triangles, in cells without a saddle."""
        dm = displaced_mesh.build(mesh, np.eye(4), BRICKS, RANGE, level)
        tri = rng.integers(0, dm.indices.shape[0], 20_000)
        w = rng.dirichlet((1.0, 1.0, 1.0), tri.size)
        corners = dm.uvz[dm.indices[tri]].astype(np.float64)  # (N, 3, 3): u, v, z
        uvz = np.einsum("nk,nkc->nc", w, corners)
        col = np.floor(uvz[:, 0] * BRICKS.width - 0.5).astype(int) % BRICKS.width
        row = np.floor(uvz[:, 1] * BRICKS.height - 0.5).astype(int) % BRICKS.height
        err = np.abs(uvz[:, 2] - sample_bilinear(BRICKS, uvz[:, 0], uvz[:, 1]))
        return err[~saddle[row, col]]

    assert 0.01 < saddle.mean() < 0.1  # the bricks' corners: a few cells
    aligned, off = errors(step), errors(step - 1)
    assert aligned.max() < 1e-5 and off.max() > 0.1, (aligned.max(), off.max())


def test_the_budget_aligns_the_surfaces_that_fit_cheapest_first():
    """Alignment is taken in order of its cost against the level each surface asks, while every texel level
    still fits; the first that does not fit, or costs more than MAX_ALIGNMENT_COST, ends it."""
    per_level2 = [2, 1, 1]

    def count(i, level):
        return per_level2[i] * level * level

    def aligned(steps, budget):
        return displaced_mesh.budget_alignment([30, 10, 10], [40, 20, 12], steps, count, budget)

    # Costs against the levels asked: 2*48^2 / 2*40^2 = 1.44, 16^2 / 20^2 = 0.64, 14^2 / 12^2 = 1.36.
    assert aligned([48, 16, 14], 20_000) == [48, 16, 14]
    # 48 no longer fits beside the others' texel levels (4608 + 256 + 196 > 5000): the list ends there.
    assert aligned([48, 16, 14], 5000) == [None, 16, 14]
    # A lattice dearer than MAX_ALIGNMENT_COST times what is asked (100^2 / 12^2) is not taken, whatever the budget.
    assert aligned([48, 16, 100], 10**9) == [48, 16, None]
    levels = displaced_mesh.budget_levels(
        [64, 16, 10], [64, 32, 12], count, 9000, even=[False] * 3, steps=[64, 16, None]
    )
    assert levels[0] == 64 and levels[1] % 16 == 0 and sum(count(i, v) for i, v in enumerate(levels)) <= 9000
