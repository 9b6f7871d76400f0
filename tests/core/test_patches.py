# SPDX-License-Identifier: GPL-3.0-or-later
"""core/patches.py, the one definition of the displaced surface: inversion, bounding planes and
their drawn hull, the affine/curved split, the n-gon split, the slab test."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from pixel_displacement.core import meshes, patches, shell

D_LO, D_HI = -0.05, 0.1


def bent(mesh: shell.MeshArrays, amount: float, seed: int = 0) -> shell.MeshArrays:
    """The mesh with its corner normals tilted at random (up to ~amount radians): custom split
    normals, the hardest case for the bounds."""
    rng = np.random.default_rng(seed)
    n = mesh.loop_normal + amount * rng.normal(size=mesh.loop_normal.shape)
    return dataclasses.replace(mesh, loop_normal=n / np.linalg.norm(n, axis=1, keepdims=True))


MESHES = {
    "sphere12x6": lambda: meshes.uv_sphere(12, 6),
    "sphere32x16": lambda: meshes.uv_sphere(32, 16),
    "torus": lambda: meshes.torus(12, 6),
    "cylinder_smooth": lambda: meshes.capped_cylinder(7, smooth=True),  # n-gon cap with bent rim normals
    "cylinder_flat": lambda: meshes.capped_cylinder(6, smooth=False),
    "bent_sphere": lambda: bent(meshes.uv_sphere(8, 4), 0.35, seed=1),
}
# Corner normals spread past a hemisphere (face_planes' "bent over" branch: only |m . n| <= 1 is
# known there) for the bounds' tests; inversion is not unique on such faces.
BOUND_MESHES = {**MESHES, "very_bent": lambda: bent(meshes.uv_sphere(8, 4), 3.0, seed=2)}
MATRIX = np.array([[1.3, 0.2, 0.0, 0.5], [0.0, -0.8, 0.3, -0.2], [0.1, 0.0, 1.1, 0.3], [0, 0, 0, 1.0]])


def domain_samples(pm: patches.PatchMesh, per_axis: int, rng=None):
    """(face, s, t) on a grid over every face's domain (edges included), jittered inside if rng."""
    g = np.linspace(0.0, 1.0, per_axis)
    s, t = (a.reshape(-1) for a in np.meshgrid(g, g))
    faces = np.repeat(np.arange(pm.face_count), s.size)
    s, t = np.tile(s, pm.face_count), np.tile(t, pm.face_count)
    if rng is not None:
        s = np.clip(s + rng.uniform(-0.5, 0.5, s.size) / per_axis, 0, 1)
        t = np.clip(t + rng.uniform(-0.5, 0.5, t.size) / per_axis, 0, 1)
    tri = pm.kind[faces] == patches.TRIANGLE
    # Fold the unit square onto the triangle s + t <= 1 (covers its edges, hypotenuse included).
    over = tri & (s + t > 1)
    s, t = np.where(over, 1 - t, s), np.where(over, 1 - s, t)
    return faces, s, t


@pytest.mark.parametrize("name", sorted(MESHES))
def test_invert_round_trip(name):
    pm = patches.patch_mesh(MESHES[name](), MATRIX)
    rng = np.random.default_rng(2)
    faces, s, t = domain_samples(pm, 7, rng)
    d = rng.uniform(D_LO, D_HI, s.size)
    x = patches.displaced_point(pm, faces, s, t, d)
    s2, t2, d2, ok = patches.invert(pm, faces, x)
    assert ok.all()
    # Whatever it converged to is a preimage of x ...
    np.testing.assert_allclose(patches.displaced_point(pm, faces, s2, t2, d2), x, atol=1e-9)
    # ... and the one we started from (Newton in float64 from the affine guess leaves round-off
    # only), except where strongly bent normals fold the volume over itself so that x has two
    # preimages: random 0.35 rad tilts do that to a few samples of the bent sphere.
    same = (np.abs(s2 - s) <= 1e-9) & (np.abs(t2 - t) <= 1e-9) & (np.abs(d2 - d) <= 1e-9)
    assert same.mean() >= (0.99 if name == "bent_sphere" else 1.0)


def volume_samples(pm, rng, per_axis: int = 9, layers: int = 5):
    faces, s, t = domain_samples(pm, per_axis, rng)
    d = np.linspace(D_LO, D_HI, layers)
    faces, s, t = (np.repeat(a, layers) for a in (faces, s, t))
    d = np.tile(d, faces.size // layers)
    return faces, patches.displaced_point(pm, faces, s, t, d)


@pytest.mark.parametrize("name", sorted(BOUND_MESHES))
def test_face_planes_contain_the_displaced_volume(name):
    # Dense samples of {P + n d : (s, t) in the domain (edges and corners included), d in [lo, hi]}
    # all satisfy m . x <= offset for all six planes of their face.  The planes are widened by
    # 1e-5 of the face's extent for float32; the test asks for containment without that margin's
    # help beyond float64 round-off (1e-12), so a bound that is merely loose-by-luck would fail.
    pm = patches.patch_mesh(BOUND_MESHES[name](), MATRIX)
    planes = patches.face_planes(pm, D_LO, D_HI)
    rng = np.random.default_rng(3)
    faces, x = volume_samples(pm, rng)
    size = np.linalg.norm(pm.position.max(axis=1) - pm.position.min(axis=1), axis=-1) + abs(D_LO) + abs(D_HI)
    margin = 1e-5 * size[faces, None]
    slack = np.einsum("njc,nc->nj", planes[faces, :, :3], x) - (planes[faces, :, 3] - margin)
    assert slack.max() <= 1e-12
    np.testing.assert_allclose(np.linalg.norm(planes[..., :3], axis=-1), 1.0, atol=1e-12)


@pytest.mark.parametrize("name", sorted(BOUND_MESHES))
def test_hull_vertices_span_the_planes_polytope_and_contain_the_volume(name):
    # The drawn hull (a prism: top corners 0-3, bottom 4-7) must contain every sample of the
    # volume: checked against the prism's own faces, built from its vertices, not from the planes.
    pm = patches.patch_mesh(BOUND_MESHES[name](), MATRIX)
    planes = patches.face_planes(pm, D_LO, D_HI)
    hull = patches.hull_vertices(planes, pm.kind)
    assert np.isfinite(hull).all()
    F = pm.face_count
    # Every vertex satisfies every plane (the prism lies in the polytope).
    vslack = np.einsum("fjc,fvc->fvj", planes[..., :3], hull) - planes[:, None, :, 3]
    scale = 1.0 + np.abs(planes[..., 3]).max()
    assert vslack.max() <= 1e-9 * scale
    quad = pm.kind == patches.QUAD
    n_sides = np.where(quad, 4, 3)
    centre = np.where(quad[:, None], hull.mean(axis=1), hull[:, [0, 1, 2, 4, 5, 6]].mean(axis=1))
    faces, x = volume_samples(pm, np.random.default_rng(4))
    prism_faces = [(0, 1, 2), (4, 5, 6)] + [(k, (k + 1) % 4, k + 4) for k in range(4)]
    for j, (a, b, c) in enumerate(prism_faces):
        if j >= 2:
            k = j - 2
            nxt = np.where(k + 1 < n_sides, k + 1, 0)
            ia, ib, ic = np.full(F, k), nxt, np.full(F, k + 4)
            valid = k < n_sides
        else:
            ia, ib, ic = np.full(F, a), np.full(F, b), np.full(F, c)
            valid = np.ones(F, dtype=bool)
        r = np.arange(F)
        pa, pb, pc = hull[r, ia], hull[r, ib], hull[r, ic]
        m = np.cross(pb - pa, pc - pa)
        m /= np.linalg.norm(m, axis=1, keepdims=True)
        m *= np.where(np.sum(m * (pa - centre), axis=1) < 0, -1.0, 1.0)[:, None]
        off = np.sum(m * pa, axis=1)
        slack = np.sum(m[faces] * x, axis=1) - off[faces]
        assert slack[valid[faces]].max() <= 1e-9 * scale, f"prism face {j}"


def test_ray_interval_contains_every_volume_point_on_the_ray():
    pm = patches.patch_mesh(MESHES["bent_sphere"](), MATRIX)
    planes = patches.face_planes(pm, D_LO, D_HI)
    rng = np.random.default_rng(5)
    faces, x = volume_samples(pm, rng, per_axis=5, layers=3)
    d = rng.normal(size=x.shape)
    o = x - 2.0 * d  # the sample is at t = 2
    t_in, t_out = patches.ray_interval(planes[faces], o, d)
    assert (t_in <= 2.0).all() and (t_out >= 2.0).all()
    # A line test: from far along d, the polytope lies behind (t_out < 0), never ahead.
    d /= np.linalg.norm(d, axis=1, keepdims=True)  # every polytope is within 5 of its sample
    t_in, t_out = patches.ray_interval(planes[faces], x + 50 * d, d)
    assert (t_out < 0).all()
    # And a line that passes far off the face misses it.
    side = np.cross(d, rng.normal(size=d.shape))
    side *= 50 / np.linalg.norm(side, axis=1, keepdims=True)
    t_in, t_out = patches.ray_interval(planes[faces], x + side, d)
    assert (t_in > t_out).all()


def flat_quad_plane(nu: int = 3, nv: int = 2) -> shell.MeshArrays:
    g = shell.grid_mesh(nu, nv)
    idx = np.arange((nu + 1) * (nv + 1)).reshape(nv + 1, nu + 1)
    uu, vv = np.meshgrid(np.linspace(0, 1, nu + 1), np.linspace(0, 1, nv + 1))
    vert_uv = np.stack([uu, vv], axis=-1).reshape(-1, 2)
    faces = np.stack([idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]], -1).reshape(-1, 4)
    return meshes._assemble(g.positions, faces.tolist(), [vert_uv[f] for f in faces], smooth=True)


def test_affine_faces_flat_versus_curved():
    assert patches.affine_faces(patches.patch_mesh(flat_quad_plane(), MATRIX)).all()
    assert patches.affine_faces(patches.patch_mesh(meshes.capped_cylinder(8, smooth=False), MATRIX)).all()
    # Smooth shading bends every face of a sphere.
    assert not patches.affine_faces(patches.patch_mesh(meshes.uv_sphere(12, 6), MATRIX)).any()
    # Flat-shaded sphere: the pole triangles are affine; the quads are trapezoids with rectangular
    # UVs, so their bilinear map is not affine even with one normal.
    pm = patches.patch_mesh(meshes.uv_sphere(12, 6, smooth=False), MATRIX)
    aff = patches.affine_faces(pm)
    np.testing.assert_array_equal(aff, pm.kind == patches.TRIANGLE)
    # A flat quad whose UVs are not an affine image of its positions (a trapezoid in UV) is curved
    # in texture space even on a plane.
    plane = flat_quad_plane(1, 1)
    skewed = dataclasses.replace(plane, loop_uv=np.array([[0, 0], [1, 0], [0.7, 1], [0.3, 1.0]]))
    assert not patches.affine_faces(patches.patch_mesh(skewed, np.eye(4))).any()


def test_ngon_is_split_into_quads_that_meet_along_the_spokes():
    # capped_cylinder(7): 7 side quads and a 7-gon cap split into 7 quads (corner, next edge
    # midpoint, centroid, previous edge midpoint).  Quad i's edge s = 1 (midpoint -> centroid)
    # is quad i+1's edge t = 1 (midpoint -> centroid): positions, normals and UVs must agree there.
    mesh = meshes.capped_cylinder(7, smooth=True)
    pm = patches.patch_mesh(mesh, np.eye(4))
    cap = np.nonzero(pm.source_face == 7)[0]
    assert cap.size == 7 and (pm.kind[cap] == patches.QUAD).all()
    tau = np.linspace(0, 1, 11)
    for i in range(7):
        a = patches.evaluate(pm, np.full(tau.size, cap[i]), np.ones_like(tau), tau)
        b = patches.evaluate(pm, np.full(tau.size, cap[(i + 1) % 7]), tau, np.ones_like(tau))
        np.testing.assert_allclose(a.position, b.position, atol=1e-12)
        np.testing.assert_allclose(a.normal, b.normal, atol=1e-12)
        np.testing.assert_allclose(a.uv, b.uv, atol=1e-12)
    # The centroid corner is the polygon's mean, and every corner 0 is a polygon corner.
    ring = mesh.positions[mesh.loop_vertex[mesh.face_loop_start[7] : mesh.face_loop_start[7] + 7]]
    np.testing.assert_allclose(pm.position[cap, 2], np.broadcast_to(ring.mean(axis=0), (7, 3)), atol=1e-12)
    np.testing.assert_allclose(pm.position[cap, 0], ring, atol=1e-12)


def test_triangle_and_quad_interpolation_reach_their_corners():
    pm = patches.patch_mesh(meshes.uv_sphere(6, 3), MATRIX)
    for kind, corners in (
        (patches.TRIANGLE, [(0, 0), (1, 0), (0, 1)]),
        (patches.QUAD, [(0, 0), (1, 0), (1, 1), (0, 1)]),
    ):
        faces = np.nonzero(pm.kind == kind)[0]
        for k, (s, t) in enumerate(corners):
            pt = patches.evaluate(pm, faces, np.full(faces.size, float(s)), np.full(faces.size, float(t)))
            np.testing.assert_allclose(pt.position, pm.position[faces, k], atol=1e-12)
            np.testing.assert_allclose(pt.uv, pm.uv[faces, k], atol=1e-12)
            np.testing.assert_allclose(pt.normal, pm.normal[faces, k], atol=1e-12)


def test_invert_survives_collapsed_and_zero_area_faces():
    # A quad whose corners 0 and 1 coincide (pole quads of some meshes) made the affine guess's
    # 3x3 system singular and np.linalg.solve raise for the whole batch; a zero-area triangle too.
    pos = np.array([[0, 0, 1.0], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0.5, 0.5, 0.5]])
    faces = [[0, 0, 1, 2], [0, 2, 3], [4, 4, 4]]
    uvs = [[(0.5, 1), (0.5, 1), (1, 0), (0, 0)], [(0.5, 1), (0, 0), (1, 0)], [(0, 0), (1, 0), (0, 1)]]
    pm = patches.patch_mesh(meshes._assemble(pos, faces, uvs, smooth=True), np.eye(4))
    rng = np.random.default_rng(8)
    n = 200
    face = np.repeat([0, 1], n)
    s, t = rng.uniform(0.05, 0.95, (2, 2 * n))
    s, t = np.where((face == 1) & (s + t > 1), 1 - t, s), np.where((face == 1) & (s + t > 1), 1 - s, t)
    t = np.where(face == 0, np.maximum(t, 0.2), t)  # away from the collapsed edge t = 0, where J is singular
    d = rng.uniform(D_LO, D_HI, 2 * n)
    x = patches.displaced_point(pm, face, s, t, d)
    s2, t2, d2, ok = patches.invert(pm, face, x)
    assert ok.all()
    np.testing.assert_allclose(patches.displaced_point(pm, face, s2, t2, d2), x, atol=1e-9)
    # The zero-area face inverts without raising (it has no volume: nothing to converge to).
    patches.invert(pm, np.array([2, 2]), np.array([[0.5, 0.5, 0.6], [0.0, 0.0, 0.0]]))
