# SPDX-License-Identifier: GPL-3.0-or-later
"""The vectorised curved-shell build (core/curved_shell.py) against the per-point reference it replaced,
and the properties the GPU relies on, checked directly.

The reference here is the previous build, kept only in this test: every sample point inverted by
core/patches.invert (Newton on the normalised normal, from the affine guess, a fixed 5 steps) and the edge
bits matched through a Python dict.  The new build inverts the same points by the same Newton method in
blocks laid out per axis, on the unnormalised normal (the same root) and stops a block once its steps
are float64 round-off; its chord constants may therefore differ from the reference's in the last bits
only: relative 1e-9 is allowed, a thousand times the largest difference seen (4e-12), and far below
what can move ceil(L sqrt(c)), the chord count the shader derives from them.  The polytopes' corners come
from Cramer's rule instead of a LAPACK solve per corner: the same points to float64 round-off (1e-14 is
allowed), their float32 positions to one ulp.  The rest of the face texture (corners, normals, UVs, kind,
edge bits, planes) and the face ids are compared bit for bit.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from pixel_displacement.core import curved_shell, height_maps, heightfield, meshes, patches, shell

D_LO, D_HI = -0.05, 0.08
TEXELS = (256, 128)
MATRIX = np.array([[1.3, 0.2, 0.0, 0.5], [0.0, -0.8, 0.3, -0.2], [0.1, 0.0, 1.1, 0.3], [0, 0, 0, 1.0]])


def bent(mesh: shell.MeshArrays, amount: float, seed: int) -> shell.MeshArrays:
    """Corner normals tilted at random (custom split normals: the bounds' hardest case)."""
    rng = np.random.default_rng(seed)
    n = mesh.loop_normal + amount * rng.normal(size=mesh.loop_normal.shape)
    return dataclasses.replace(
        mesh, loop_normal=n / np.linalg.norm(n, axis=1, keepdims=True), vertex_normal=None
    )


def lumpy(mesh: shell.MeshArrays, amount: float, seed: int) -> shell.MeshArrays:
    """Vertices pushed at random: non-planar quads, uneven faces."""
    rng = np.random.default_rng(seed)
    return dataclasses.replace(
        mesh, positions=mesh.positions + amount * rng.normal(size=mesh.positions.shape)
    )


def triangles_only(mesh: shell.MeshArrays) -> shell.MeshArrays:
    """The mesh known by its loop triangles only (patches_from_triangles)."""
    return dataclasses.replace(mesh, face_loop_start=None, face_loop_total=None)


MESHES = {
    "sphere12x6": lambda: meshes.uv_sphere(12, 6),
    "sphere48x24": lambda: meshes.uv_sphere(48, 24),
    "sphere_flat": lambda: meshes.uv_sphere(16, 8, smooth=False),
    "torus": lambda: meshes.torus(18, 9),
    "cylinder_smooth": lambda: meshes.capped_cylinder(7, smooth=True),  # an n-gon cap: half edges
    "bent_sphere": lambda: bent(meshes.uv_sphere(10, 5), 0.35, seed=1),
    "very_bent": lambda: bent(meshes.uv_sphere(8, 4), 3.0, seed=2),  # normals past a hemisphere
    "lumpy_torus": lambda: lumpy(meshes.torus(16, 8), 0.03, seed=3),
    "triangulated_sphere": lambda: triangles_only(meshes.uv_sphere(14, 7)),
}


def _patches(mesh: shell.MeshArrays, lock: bool = True) -> patches.PatchMesh:
    pm = patches.patch_mesh(mesh, MATRIX, lock_to_object_scale=lock)
    return patches.subset(pm, patches.nondegenerate_faces(pm))


# ---- The reference: the previous build's per-point code -------------------------------------------


def reference_chord_constants(pm, planes, d_lo, d_hi, texels, affine):
    out = np.zeros(pm.face_count)
    curved = np.nonzero(~affine)[0]
    if curved.size == 0:
        return out
    hull = patches.hull_vertices(planes[curved], pm.kind[curved])
    centre = np.nanmean(hull, axis=1, keepdims=True)
    points = np.concatenate([hull, 0.5 * (hull + centre)], axis=1)
    i, j = np.array(curved_shell.SAMPLE_CHORDS).T
    a, b = points[:, i], points[:, j]
    C, P = a.shape[:2]
    face = np.repeat(curved, P)
    thickness = max(d_hi - d_lo, 1e-30)
    tex = []
    for x in (a, 0.5 * (a + b), b):
        s, t, d, ok = patches.invert(pm, face, x.reshape(-1, 3), iterations=curved_shell.CHORD_SAMPLE_NEWTON)
        pt = patches.evaluate(pm, face, s, t)
        tx = np.concatenate(
            [
                pt.uv * np.asarray(texels, dtype=np.float64) / curved_shell.CHORD_TOLERANCE_TEXELS,
                ((d - d_lo) / thickness / curved_shell.CHORD_TOLERANCE_Z)[..., None],
            ],
            axis=-1,
        )
        tex.append(np.where(ok[:, None], tx, np.nan))
    deviation = np.linalg.norm(0.5 * (tex[0] + tex[2]) - tex[1], axis=-1)
    length2 = np.sum((b - a) ** 2, axis=-1).reshape(-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        per = np.where(length2 > 0, deviation / length2, 0.0).reshape(C, P)
    worst = np.nan_to_num(np.nanmax(np.where(np.isnan(per), -np.inf, per), axis=1), nan=0.0, neginf=0.0)
    out[curved] = np.sqrt(curved_shell.CHORD_SAFETY * worst)
    return out


def reference_edge_bits(pm, with_uv):
    n = np.where(pm.kind == patches.QUAD, 4, 3)
    points = pm.position
    step = [1e-9 * max(float(np.abs(points).max()), 1e-30)] * 3
    if with_uv:
        points = np.concatenate([points, pm.uv], axis=-1)
        step += [1e-7, 1e-7]
    step = np.asarray(step)

    def key(p, q):
        qa, qb = tuple(np.rint(p / step).astype(np.int64)), tuple(np.rint(q / step).astype(np.int64))
        return (qa, qb) if qa < qb else (qb, qa)

    edges = []
    for f in range(pm.face_count):
        for k in range(n[f]):
            a, b = points[f, k], points[f, (k + 1) % n[f]]
            edges.append((f, k, (key(a, b), key(a, 0.5 * (a + b)), key(0.5 * (a + b), b))))
    owners: dict = {}
    for f, _, keys in edges:
        for k in keys:
            owners.setdefault(k, set()).add(f)
    out = np.zeros(pm.face_count, dtype=np.int64)
    for f, k, keys in edges:
        if any(len(owners[key_]) >= 2 for key_ in keys):
            out[f] |= 1 << k
    return out


def reference_placed(hull, M):
    F = hull.shape[0]
    hull_world = hull @ M[:3, :3].T + M[:3, 3]
    tris = np.take_along_axis(
        hull_world[:, None, :, :],
        np.broadcast_to(curved_shell._POLYTOPE_TRIANGLES, (F, 12, 3))[..., None],
        axis=2,
    )
    centre = np.nanmean(hull_world, axis=1)[:, None, :]
    normal = np.cross(tris[:, :, 1] - tris[:, :, 0], tris[:, :, 2] - tris[:, :, 0])
    inward = np.sum(normal * (tris.mean(axis=2) - centre), axis=-1) < 0
    tris[inward] = tris[inward][:, [0, 2, 1]]
    keep = (np.linalg.norm(normal, axis=-1) > 0) & np.isfinite(tris).all(axis=(2, 3))
    position = tris[keep].reshape(-1, 3).astype(np.float32)
    face_id = np.repeat(np.broadcast_to(np.arange(F)[:, None], keep.shape)[keep], 3).astype(np.float32)
    return position, face_id


# ---- New against the reference --------------------------------------------------------------------


@pytest.mark.parametrize("name", MESHES)
def test_chord_constants_match_the_per_point_reference(name):
    pm = _patches(MESHES[name]())
    planes = patches.face_planes(pm, D_LO, D_HI)
    affine = patches.affine_faces(pm)
    assert (~affine).any(), "a curved test mesh"
    new = curved_shell.chord_constants(pm, planes, D_LO, D_HI, TEXELS, affine)
    old = reference_chord_constants(pm, planes, D_LO, D_HI, TEXELS, affine)
    np.testing.assert_allclose(new, old, rtol=1e-9, atol=0.0)
    assert (new > 0).sum() == (old > 0).sum()


def test_chord_constants_are_the_same_in_any_block_size(monkeypatch):
    pm = _patches(MESHES["lumpy_torus"]())
    planes = patches.face_planes(pm, D_LO, D_HI)
    affine = patches.affine_faces(pm)
    whole = curved_shell.chord_constants(pm, planes, D_LO, D_HI, TEXELS, affine)
    monkeypatch.setattr(curved_shell, "CHORD_BLOCK_FACES", 7)  # blocks that split the kinds unevenly
    blocks = curved_shell.chord_constants(pm, planes, D_LO, D_HI, TEXELS, affine)
    np.testing.assert_allclose(blocks, whole, rtol=1e-9, atol=0.0)


@pytest.mark.parametrize("name", MESHES)
@pytest.mark.parametrize("with_uv", [False, True])
def test_edge_bits_match_the_dict_reference(name, with_uv):
    pm = _patches(MESHES[name]())
    np.testing.assert_array_equal(
        curved_shell._edge_bits(pm, with_uv=with_uv), reference_edge_bits(pm, with_uv)
    )


def test_edge_bits_see_an_ngons_half_edges_and_open_rims():
    pm = _patches(meshes.capped_cylinder(7, smooth=True))
    bits = curved_shell.open_edges(pm)
    cap = pm.kind == patches.QUAD  # every patch is a quad here: the ring's and the cap's split
    assert bits[cap].any(), "the ring's bottom rim is open"
    # The cap's patches meet the ring's top edges by halves: none of those is open.
    assert (reference_edge_bits(pm, False) ^ curved_shell._all_edge_bits(pm) == bits).all()


@pytest.mark.parametrize("name", ["sphere48x24", "cylinder_smooth", "very_bent", "triangulated_sphere"])
@pytest.mark.parametrize("lock", [True, False])
def test_what_the_gpu_reads_matches_the_previous_build(name, lock):
    mesh = MESHES[name]()
    field = heightfield.from_raw(height_maps.make("rock_noise", 64))
    d_range = field.displacement_range(0.5, 0.1)
    built = curved_shell.curved_shell_for(
        mesh,
        MATRIX,
        d_range,
        (field.width, field.height),
        field=field,
        lock_to_object_scale=lock,
        model="CURVED",
    )
    pm = _patches(mesh, lock)
    d_lo, d_hi = d_range
    top = (d_lo + (d_hi - d_lo) * curved_shell.face_tops(pm, field))[:, None]
    planes = patches.face_planes(pm, d_lo, top)
    affine = patches.affine_faces(pm)
    F = pm.face_count
    face = built.face_data.reshape(-1, curved_shell.FACE_TEXELS, 4)[:F]
    chord = reference_chord_constants(pm, planes, d_lo, d_hi, (field.width, field.height), affine)
    np.testing.assert_allclose(face[:, 8, 1], chord.astype(np.float32), rtol=1e-6)
    by_position = reference_edge_bits(pm, False)
    np.testing.assert_array_equal(
        face[:, 8, 2], (by_position ^ curved_shell._all_edge_bits(pm)).astype(np.float32)
    )
    np.testing.assert_array_equal(
        face[:, 8, 3], (by_position & ~reference_edge_bits(pm, True)).astype(np.float32)
    )
    np.testing.assert_array_equal(face[:, 9:15], planes.astype(np.float32))
    np.testing.assert_array_equal(face[:, 0:4, :3], pm.position.astype(np.float32))
    # The polytopes' corners by Cramer's rule (curved_shell.hull_corners) rather than one LAPACK solve per
    # corner: the same points to float64 round-off, so the drawn float32 positions agree to one ulp.
    hull = patches.hull_vertices(planes, pm.kind)
    np.testing.assert_allclose(curved_shell.hull_corners(planes, pm.kind), hull, rtol=0, atol=1e-14)
    position, face_id = reference_placed(hull, pm.to_world)
    np.testing.assert_array_equal(built.face_id, face_id)
    ulp = np.spacing(np.abs(position).max().astype(np.float32))
    np.testing.assert_allclose(built.position, position, rtol=0, atol=ulp)


# ---- The properties, directly ---------------------------------------------------------------------


@pytest.mark.parametrize("name", MESHES)
def test_every_point_of_a_faces_displaced_volume_is_inside_its_polytope(name):
    """The conservative bound the GPU's entry and exit rely on: S(s, t) + n(s, t) d for (s, t) over the
    face's domain and d over the face's own height range lies inside every plane of its polytope."""
    mesh = MESHES[name]()
    field = heightfield.from_raw(height_maps.make("rock_noise", 64))
    d_range = field.displacement_range(0.5, 0.1)
    built = curved_shell.curved_shell_for(
        mesh, MATRIX, d_range, (field.width, field.height), field=field, model="CURVED"
    )
    pm = built.patches
    F = pm.face_count
    planes = built.face_data.reshape(-1, curved_shell.FACE_TEXELS, 4)[:F, 9:15].astype(np.float64)
    rng = np.random.default_rng(7)
    per_face = 64
    face = np.repeat(np.arange(F), per_face)
    s, t = rng.random(face.size), rng.random(face.size)
    tri = pm.kind[face] == patches.TRIANGLE
    fold = tri & (s + t > 1.0)
    s[fold], t[fold] = 1.0 - s[fold], 1.0 - t[fold]
    top = built.d_range[0] + (built.d_range[1] - built.d_range[0]) * curved_shell.face_tops(pm, field)
    d = built.d_range[0] + rng.random(face.size) * (top[face] - built.d_range[0])
    # The sampled heights: over the face's whole uv footprint the field reaches at most top.
    x = patches.displaced_point(pm, face, s, t, d)
    slack = np.einsum("fjc,fc->fj", planes[face, :, :3], x) - planes[face, :, 3]
    assert slack.max() <= 0.0, f"{(slack > 0).sum()} points outside their face's polytope"


# ---- Incremental updates and the shared cache -----------------------------------------------------


def pushed(mesh: shell.MeshArrays, count: int, amount: float, seed: int) -> shell.MeshArrays:
    """``count`` vertices near one spot moved along their normals, their corners' normals tilted too
    (what Blender's recomputed normals do around a moved vertex); the topology is kept."""
    rng = np.random.default_rng(seed)
    centre = mesh.positions[rng.integers(len(mesh.positions))]
    near = np.argsort(np.linalg.norm(mesh.positions - centre, axis=1))[:count]
    positions = mesh.positions.copy()
    positions[near] += amount * (1.0 + rng.random((count, 1))) * centre / max(np.linalg.norm(centre), 1e-9)
    loops = np.isin(mesh.loop_vertex, near)
    normal = mesh.loop_normal.copy()
    normal[loops] += 0.2 * rng.normal(size=(int(loops.sum()), 3))
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    vertex_normal = None
    if mesh.vertex_normal is not None:
        vertex_normal = mesh.vertex_normal.copy()
        vertex_normal[near] += 0.2 * rng.normal(size=(count, 3))
        vertex_normal /= np.linalg.norm(vertex_normal, axis=1, keepdims=True)
    return dataclasses.replace(mesh, positions=positions, loop_normal=normal, vertex_normal=vertex_normal)


@pytest.mark.parametrize("name", ["sphere48x24", "lumpy_torus", "cylinder_smooth", "triangulated_sphere"])
@pytest.mark.parametrize("moved_matrix", [False, True])
def test_an_update_gives_what_a_full_build_gives(name, moved_matrix):
    mesh = MESHES[name]()
    field = heightfield.from_raw(height_maps.make("rock_noise", 64))
    d_lo, d_hi = field.displacement_range(0.5, 0.1)
    texels = (field.width, field.height)
    before = curved_shell.build_curved_shell(_patches(mesh), d_lo, d_hi, texels, field)
    edited = pushed(mesh, 5, 0.01, seed=4)
    pm = _patches(edited)
    if moved_matrix:  # the object moved too: same faces in object space, placed under another matrix
        pm = dataclasses.replace(pm, to_world=np.diag([2.0, 1.0, 0.5, 1.0]) @ MATRIX)
    changed = (pm.position != before.patches.position).any(axis=(1, 2)).sum()
    assert 0 < changed < pm.face_count, "an edit of some faces"
    update = curved_shell.updated_curved_shell(before, pm, d_lo, d_hi, texels, field)
    full = curved_shell.build_curved_shell(pm, d_lo, d_hi, texels, field)
    assert update is not None
    np.testing.assert_array_equal(update.hull, full.hull)
    np.testing.assert_array_equal(update.affine, full.affine)
    np.testing.assert_allclose(update.chord_constant, full.chord_constant, rtol=1e-9, atol=0.0)
    a = update.face_data.reshape(-1, curved_shell.FACE_TEXELS, 4)
    b = full.face_data.reshape(-1, curved_shell.FACE_TEXELS, 4)
    np.testing.assert_allclose(a[:, 8, 1], b[:, 8, 1], rtol=1e-6, atol=0.0)
    a, b = a.copy(), b.copy()
    a[:, 8, 1] = b[:, 8, 1] = 0.0
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(update.position, full.position)
    np.testing.assert_array_equal(update.face_id, full.face_id)
    assert update.bounds == full.bounds
    np.testing.assert_array_equal(update.disp_from_world, full.disp_from_world)


def test_an_update_refuses_other_faces():
    mesh = MESHES["sphere12x6"]()
    before = curved_shell.build_curved_shell(_patches(mesh), D_LO, D_HI, TEXELS)
    other = _patches(meshes.uv_sphere(12, 5))
    assert curved_shell.updated_curved_shell(before, other, D_LO, D_HI, TEXELS) is None
    # The same faces in another range (another strength): everything changes, so it is a full build.
    assert curved_shell.updated_curved_shell(before, _patches(mesh), D_LO, 2 * D_HI, TEXELS) is None


def test_objects_sharing_a_mesh_share_one_build():
    mesh = meshes.uv_sphere(24, 12)
    field = heightfield.from_raw(height_maps.make("rock_noise", 64))
    d_range = field.displacement_range(0.5, 0.1)
    texels = (field.width, field.height)
    cache = curved_shell.CurvedShellCache()
    matrices = [MATRIX, np.eye(4), np.diag([2.0, 1.0, 0.5, 1.0])]
    # Ten objects, three matrices among them, each reading its own copy of the mesh's arrays.
    for k in range(10):
        M = matrices[k % 3]
        copy = dataclasses.replace(mesh, positions=mesh.positions.copy())
        shared = cache.shell_for(copy, M, d_range, texels, field=field)
        alone = curved_shell.curved_shell_for(mesh, M, d_range, texels, field=field)
        np.testing.assert_array_equal(shared.position, alone.position)
        np.testing.assert_array_equal(shared.face_data, alone.face_data)
        np.testing.assert_array_equal(shared.disp_from_world, alone.disp_from_world)
        assert shared.bounds == alone.bounds
    assert cache.builds == 1 and cache.hits == 9
    # In world space the matrix shapes the shell: one build per matrix.
    world = curved_shell.CurvedShellCache()
    for k in range(6):
        world.shell_for(mesh, matrices[k % 3], d_range, texels, field=field, lock_to_object_scale=False)
    assert world.builds == 3
    # Another map or another strength is another shell.
    cache.shell_for(mesh, MATRIX, (d_range[0], 2 * d_range[1]), texels, field=field)
    assert cache.builds == 2


def test_the_cache_updates_from_the_previous_mesh():
    mesh = MESHES["lumpy_torus"]()
    field = heightfield.from_raw(height_maps.make("rock_noise", 64))
    d_range = field.displacement_range(0.5, 0.1)
    texels = (field.width, field.height)
    cache = curved_shell.CurvedShellCache()
    cache.shell_for(mesh, MATRIX, d_range, texels, field=field)
    edited = pushed(mesh, 4, 0.01, seed=5)
    shell = cache.shell_for(edited, MATRIX, d_range, texels, field=field, previous=mesh)
    assert cache.stats()["builds"] == 1 and cache.updates == 1
    full = curved_shell.curved_shell_for(edited, MATRIX, d_range, texels, field=field)
    np.testing.assert_array_equal(shell.position, full.position)
    np.testing.assert_allclose(shell.face_data, full.face_data, rtol=1e-6, atol=0.0)
    # The other objects on the edited mesh then share the update.
    cache.shell_for(dataclasses.replace(edited), np.eye(4), d_range, texels, field=field)
    assert cache.builds == 1 and cache.hits == 1


def test_an_update_opens_and_closes_edges_as_a_full_build_does():
    """Faces with their own vertices (edges shared by position only): moving one face's corner opens its
    edges there, moving it back closes them; the update's edge bits and the faces across its edges follow,
    as a full build's do."""
    mesh = meshes.torus(12, 6)
    split = dataclasses.replace(
        mesh,
        positions=mesh.positions[mesh.loop_vertex],
        loop_vertex=np.arange(len(mesh.loop_vertex)),
        vertex_normal=None,
    )
    texels = (64, 64)
    before = curved_shell.build_curved_shell(_patches(split), D_LO, D_HI, texels)
    positions = split.positions.copy()
    positions[5] += 0.01  # one corner of one face
    opened = dataclasses.replace(split, positions=positions)
    for edited, start in ((opened, before), (split, None)):
        pm = _patches(edited)
        start = start or curved_shell.build_curved_shell(_patches(opened), D_LO, D_HI, texels)
        update = curved_shell.updated_curved_shell(start, pm, D_LO, D_HI, texels)
        full = curved_shell.build_curved_shell(pm, D_LO, D_HI, texels)
        got = update.face_data.reshape(-1, curved_shell.FACE_TEXELS, 4)
        want = full.face_data.reshape(-1, curved_shell.FACE_TEXELS, 4)
        np.testing.assert_array_equal(got[:, 8, 2:], want[:, 8, 2:])
        np.testing.assert_array_equal(got[:, 15], want[:, 15])  # the faces across the edges, matched again
    opened_bits = curved_shell.open_edges(_patches(opened))
    assert (opened_bits != 0).sum() == 3, "the moved corner's two edges and the neighbour's facing edge"


def test_an_update_with_no_changed_face_is_at_most_a_move():
    pm = _patches(MESHES["torus"]())
    before = curved_shell.build_curved_shell(pm, D_LO, D_HI, TEXELS)
    same = curved_shell.updated_curved_shell(before, pm, D_LO, D_HI, TEXELS)
    assert same.face_data is before.face_data and same.position is before.position
    M = np.diag([2.0, 1.0, 1.0, 1.0]) @ MATRIX
    placed = curved_shell.updated_curved_shell(
        before, dataclasses.replace(pm, to_world=M), D_LO, D_HI, TEXELS
    )
    np.testing.assert_array_equal(placed.position, curved_shell.moved(before, M).position)
    assert placed.face_data is before.face_data


@pytest.mark.parametrize("name", MESHES)
def test_both_edge_bits_from_one_grouping_match_the_reference(name):
    pm = _patches(MESHES[name]())
    by_position, by_uv = curved_shell._edge_bits_both(pm)
    np.testing.assert_array_equal(by_position, reference_edge_bits(pm, False))
    np.testing.assert_array_equal(by_uv, reference_edge_bits(pm, True))


def test_an_update_that_grows_the_mesh_matches_every_edge_again():
    """The edges are matched at 1e-9 of the mesh's size: an edit that moves its farthest vertex changes
    every key, and the update's edge bits are then a full build's."""
    mesh = MESHES["lumpy_torus"]()
    before = curved_shell.build_curved_shell(_patches(mesh), D_LO, D_HI, TEXELS)
    positions = mesh.positions.copy()
    far = np.argmax(np.abs(positions).max(axis=1))
    positions[far] *= 1.05
    pm = _patches(dataclasses.replace(mesh, positions=positions))
    assert np.abs(pm.position).max() > np.abs(before.patches.position).max()
    update = curved_shell.updated_curved_shell(before, pm, D_LO, D_HI, TEXELS)
    full = curved_shell.build_curved_shell(pm, D_LO, D_HI, TEXELS)
    got = update.face_data.reshape(-1, curved_shell.FACE_TEXELS, 4)[:, 8, 2:]
    np.testing.assert_array_equal(got, full.face_data.reshape(-1, curved_shell.FACE_TEXELS, 4)[:, 8, 2:])


def test_a_build_asked_to_stop_stops_at_its_next_step_and_keeps_nothing():
    mesh = meshes.uv_sphere(64, 32)  # 2048 faces: four blocks of chord constants
    field = heightfield.from_raw(height_maps.make("rock_noise", 64))
    d_range = field.displacement_range(0.5, 0.1)
    texels = (field.width, field.height)
    checks = []

    def after(n):
        def should_stop():
            checks.append(n)
            return len(checks) > n

        return should_stop

    cache = curved_shell.CurvedShellCache()
    with curved_shell.stoppable(after(2)), pytest.raises(curved_shell.BuildStopped):
        cache.shell_for(mesh, MATRIX, d_range, texels, field=field)
    assert len(checks) == 3 and cache.builds == 0  # stopped at its third step, nothing kept
    # Outside `stoppable` (or never asked) a build runs to its end, as it does in place.
    checks.clear()
    with curved_shell.stoppable(after(10**6)):
        built = cache.shell_for(mesh, MATRIX, d_range, texels, field=field)
    steps = len(checks)
    alone = curved_shell.curved_shell_for(mesh, MATRIX, d_range, texels, field=field)
    np.testing.assert_array_equal(built.face_data, alone.face_data)
    assert cache.builds == 1 and steps >= 5 and len(checks) == steps  # no check outside the block
