# SPDX-License-Identifier: GPL-3.0-or-later
"""A shell moved to another object matrix (core/shell.moved, core/curved_shell.moved) is the shell a build
under that matrix gives: the faceted one's maps to float64 round-off and positions to float32 rounding (one
ulp of the extent, bounded here by 1e-6 of it), the curved one's positions bit for bit; the same triangles,
ids and floors.  Where a move cannot give it (a mirror, world-space displacement) the faceted move says so
and the curved one places its polytopes again."""

from __future__ import annotations

import numpy as np
import pytest
from pixel_displacement.core import curved_shell, height_maps, heightfield, meshes, shell

D_RANGE = (-0.05, 0.1)


def _matrix(angle: float, scale, offset) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ np.array(
        [[1.0, 0.0, 0.0], [0.0, np.cos(0.4), -np.sin(0.4)], [0.0, np.sin(0.4), np.cos(0.4)]]
    )
    M = np.eye(4)
    M[:3, :3] = rotation @ np.diag(scale)
    M[:3, 3] = offset
    return M


FROM = _matrix(0.3, (1.0, 1.2, 0.9), (0.5, -1.0, 2.0))
TO = _matrix(-1.1, (2.0, 0.7, 1.5), (-3.0, 4.0, 0.25))
MIRROR = _matrix(0.2, (-1.0, 1.0, 1.0), (0.0, 0.0, 0.0))
MESHES = {
    "sphere": meshes.uv_sphere(16, 8),
    "torus": meshes.torus(),
    "open_tube": meshes.open_tube(),
    "bent_grid": shell.grid_mesh(12, 9, height_fn=lambda x, y: 0.2 * np.sin(3 * x) * np.cos(2 * y)),
}


def _extent(s: shell.Shell) -> float:
    lo, hi = (np.asarray(b) for b in s.bounds)
    return float(np.linalg.norm(hi - lo))


@pytest.mark.parametrize("name", sorted(MESHES))
def test_a_moved_shell_is_the_shell_built_there(name):
    mesh = MESHES[name]
    built = shell.build_shell(mesh, FROM, D_RANGE, id_offset=10)
    expected = shell.build_shell(mesh, TO, D_RANGE, id_offset=700)
    got = shell.moved(built, FROM, TO, lock_to_object_scale=True, id_offset=700)
    assert got is not None
    extent = _extent(expected)
    assert np.abs(got.position - expected.position).max() <= 1e-6 * extent
    for field in ("tri_world_from_tex", "tri_tex_from_world", "map_world_from_tex", "map_tex_from_world"):
        a, b = getattr(got, field), getattr(expected, field)
        assert np.abs(a - b).max() <= 1e-9 * np.abs(b).max(), field
    for field in ("tex_from_world", "world_from_tex"):
        a, b = getattr(got, field), getattr(expected, field)
        assert np.abs(a - b).max() <= 1e-6 * np.abs(b).max(), field
    for field in ("tri_id", "floor", "tri_source", "tri_map", "vertex_owner"):
        np.testing.assert_array_equal(getattr(got, field), getattr(expected, field), err_msg=field)
    assert np.allclose(got.bounds, expected.bounds, atol=1e-6 * extent)
    assert (got.uv_domain, got.has_boundary, got.id_offset) == (
        expected.uv_domain,
        expected.has_boundary,
        700,
    )


def test_what_a_move_cannot_give_is_refused():
    mesh = MESHES["sphere"]
    built = shell.build_shell(mesh, FROM, D_RANGE)
    assert shell.moved(built, FROM, MIRROR, lock_to_object_scale=True, id_offset=0) is None  # winding flips
    world = shell.build_shell(mesh, FROM, D_RANGE, lock_to_object_scale=False)
    assert shell.moved(world, FROM, TO, lock_to_object_scale=False, id_offset=0) is None
    assert shell.moved(world, FROM, FROM, lock_to_object_scale=False, id_offset=0) is world
    renumbered = shell.moved(world, FROM, FROM, lock_to_object_scale=False, id_offset=5)
    np.testing.assert_array_equal(renumbered.tri_id, world.tri_id + 5)


def test_the_cache_builds_once_and_moves_for_each_object():
    cache = shell.ShellCache()
    mesh = MESHES["torus"]
    keys = []
    for k, M in enumerate((FROM, TO, FROM)):
        got, key = cache.shell_for(
            mesh,
            "torus",
            M,
            D_RANGE,
            lock_to_object_scale=True,
            id_offset=100 * k,
            content_key=lambda s: "built",
        )
        assert got.id_offset == 100 * k
        keys.append(key)
    assert (cache.builds, cache.moves) == (1, 2)
    assert keys[0] == "built" and len(set(keys)) == 3, "each placement its own key"
    cache.shell_for(
        mesh, "torus", MIRROR, D_RANGE, lock_to_object_scale=True, id_offset=0, content_key=lambda s: "mirror"
    )
    assert cache.builds == 2, "a mirrored object is built"


@pytest.mark.parametrize("name", ["sphere", "torus", "open_tube"])
def test_a_moved_curved_shell_is_the_one_placed_there(name):
    field = heightfield.from_raw(height_maps.make("rock_noise", 64).astype(np.float32))
    built = curved_shell.curved_shell_for(MESHES[name], FROM, D_RANGE, (64, 64), field=field)
    assert built is not None
    floors = curved_shell.floor_triangles(built)
    got = curved_shell.moved(built, TO)
    placed = curved_shell.moved(curved_shell.moved(built, MIRROR), TO)  # a mirror places the hull again
    np.testing.assert_array_equal(got.position, placed.position)  # the same corners placed the same way
    np.testing.assert_array_equal(got.face_id, placed.face_id)
    np.testing.assert_array_equal(got.corners, placed.corners)
    assert got.bounds == placed.bounds
    np.testing.assert_array_equal(curved_shell.floor_triangles(got), floors)
    np.testing.assert_array_equal(curved_shell._floor_triangles(got), floors)
