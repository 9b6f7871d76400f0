# SPDX-License-Identifier: GPL-3.0-or-later
"""What the curved march reads of a mesh's topology (core/curved_shell.py): the face across each edge, whether
the mesh is closed, and which drawn polytope triangles are floors."""

from __future__ import annotations

import numpy as np
from pixel_displacement.core import curved_shell, meshes, patches


def _faces_of(mesh):
    return patches.patch_mesh(mesh, np.eye(4))


def test_every_edge_of_a_closed_mesh_has_the_face_across_it():
    pm = _faces_of(meshes.torus(12, 6))
    across = curved_shell.edge_neighbours(pm)
    assert (across >= 0).all()  # quads only: four neighbours each
    faces = np.arange(pm.face_count)
    for k in range(4):
        other = across[:, k]
        # Symmetric: the face across edge k has this face across one of its edges.
        assert (across[other] == faces[:, None]).any(axis=1).all()
    shell = curved_shell.build_curved_shell(pm, -0.05, 0.05, (64, 64))
    assert curved_shell.is_closed(shell)
    stored = shell.face_data.reshape(-1, curved_shell.FACE_TEXELS, 4)[: pm.face_count, 15]
    np.testing.assert_array_equal(stored, across)


def test_an_open_tube_has_no_face_across_its_rims():
    pm = _faces_of(meshes.open_tube(segments=8, rings=3))
    across = curved_shell.edge_neighbours(pm)
    open_bits = curved_shell.open_edges(pm)
    for k in range(4):
        is_open = (open_bits >> k) & 1 == 1
        assert (across[is_open, k] == -1).all() and (across[~is_open, k] >= 0).all()
    assert open_bits.any() and not curved_shell.is_closed(
        curved_shell.build_curved_shell(pm, -0.05, 0.05, (64, 64))
    )


def test_triangles_have_no_fourth_neighbour_and_floors_are_one_or_two_triangles_a_polytope():
    pm = _faces_of(meshes.uv_sphere(8, 4))
    across = curved_shell.edge_neighbours(pm)
    tri = pm.kind != patches.QUAD
    assert (across[tri, 3] == -1).all() and (across[tri, :3] >= 0).all()
    shell = curved_shell.build_curved_shell(pm, -0.05, 0.05, (64, 64))
    floors = curved_shell.floor_triangles(shell)
    face = np.rint(shell.face_id.reshape(-1, 3)[:, 0]).astype(np.int64)
    per_face = np.bincount(face[floors], minlength=pm.face_count)
    np.testing.assert_array_equal(per_face, np.where(tri, 1, 2))


def _floors_measured(shell) -> np.ndarray:
    """floor_triangles from the drawn positions alone (each vertex measured against its face's corners)."""
    import dataclasses

    return curved_shell._floor_triangles(dataclasses.replace(shell, corners=None))


def test_floors_read_from_the_corner_indices_are_the_floors_measured_from_the_positions():
    """floor_triangles reads each vertex's hull corner (shell.corners); measured from the positions alone it
    must give the same triangles: closed and open meshes, a thick shell and one so thin that polytopes'
    tops and floors meet (a triangle on both is no floor), and the cached drawn arrays are those triangles."""
    for mesh in (meshes.uv_sphere(16, 8), meshes.torus(12, 6), meshes.open_tube(segments=8, rings=3)):
        pm = _faces_of(mesh)
        for d_lo, d_hi in ((-0.05, 0.05), (0.0, 1e-7)):
            shell = curved_shell.build_curved_shell(pm, d_lo, d_hi, (64, 64))
            floors = curved_shell.floor_triangles(shell)
            assert floors.any() or d_hi - d_lo < 1e-3  # a thick shell's polytopes have floors
            np.testing.assert_array_equal(floors, _floors_measured(shell))
            position, face_id = curved_shell.drawn_triangles(shell, floors=False)
            keep = np.repeat(~floors, 3)
            np.testing.assert_array_equal(position, shell.position[keep])
            np.testing.assert_array_equal(face_id, shell.face_id[keep])
            assert curved_shell.drawn_triangles(shell, floors=False)[0] is position  # kept
            assert curved_shell.drawn_triangles(shell)[0] is shell.position
