# SPDX-License-Identifier: GPL-3.0-or-later
"""The curved reference (core/curved_reference.py): the oracle for the curved GPU tracer.

Checked against the affine reference where the surface is affine, against an independent brute
force on curved meshes, against the closed form of a constant height field, for watertightness
at shared edges and vertices, and under non-uniform and negative object scale.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from pixel_displacement.core import camera, meshes, patches, rays, shell
from pixel_displacement.core import curved_reference as cr
from pixel_displacement.core.heightfield import HeightField, sample_bilinear

D_LO, D_HI = -0.04, 0.08  # displacement at z = 0 and z = 1: 0.12 thick, ~1/4 of a 12x6 sphere's face


def field(a, wrap: str = "REPEAT") -> HeightField:
    return HeightField(np.asarray(a, dtype=np.float32), wrap, 0.0, 1.0, False)


def smooth_field(H: int = 32, W: int = 64, waves: int = 3, seed: int = 0) -> HeightField:
    """A periodic smooth height map (integer wave numbers, so REPEAT has no seam), in [0, 1]."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float64)
    a = np.zeros((H, W))
    for _ in range(waves):
        kx, ky = rng.integers(1, 4, 2)
        phase = rng.uniform(0, 2 * np.pi)
        a += rng.uniform(0.3, 1.0) * np.sin(2 * np.pi * (kx * xx / W + ky * yy / H) + phase)
    return field((a - a.min()) / (a.max() - a.min()))


def rotation(axis, angle_deg: float) -> np.ndarray:
    axis = np.asarray(axis, dtype=np.float64)
    axis /= np.linalg.norm(axis)
    a = np.radians(angle_deg)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K


def affine(linear, translation) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = linear, translation
    return m


def texel_distance(uv_a, uv_b, f: HeightField) -> np.ndarray:
    return np.linalg.norm((np.asarray(uv_a) - np.asarray(uv_b)) * [f.width, f.height], axis=-1)


def quad_grid(nu: int, nv: int, size=(2.0, 2.0), uv_scale=(1.0, 1.0)) -> shell.MeshArrays:
    """shell.grid_mesh's plane as nu x nv quads (polygons), flat, normal +Z."""
    g = shell.grid_mesh(nu, nv, size, uv_scale)
    uu, vv = np.meshgrid(np.linspace(0, uv_scale[0], nu + 1), np.linspace(0, uv_scale[1], nv + 1))
    vert_uv = np.stack([uu, vv], axis=-1).reshape(-1, 2)
    idx = np.arange((nu + 1) * (nv + 1)).reshape(nv + 1, nu + 1)
    faces = np.stack([idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]], -1).reshape(-1, 4)
    return meshes._assemble(g.positions, faces.tolist(), [vert_uv[f] for f in faces], smooth=True)


def triangle_polygons(mesh: shell.MeshArrays) -> shell.MeshArrays:
    """The same mesh with its triangles as its polygons."""
    T = mesh.tri_loops.shape[0]
    loops = mesh.tri_loops.reshape(-1)
    return shell.MeshArrays(
        positions=mesh.positions,
        loop_vertex=mesh.loop_vertex[loops],
        loop_uv=mesh.loop_uv[loops],
        loop_normal=mesh.loop_normal[loops],
        tri_loops=np.arange(3 * T).reshape(-1, 3),
        face_loop_start=np.arange(T) * 3,
        face_loop_total=np.full(T, 3),
    )


# ---- (a) Affine meshes: the existing affine reference is exact there --------------------------

# Both references solve the same cell walk along the same straight texture-space ray (one chord
# per face piece, exact domain crossings), so they agree to float64 round-off of the two set-ups
# (~1e-12 texel); 1e-6 texel leaves margin and still catches any misplaced chord or map.
AFFINE_AGREEMENT_TEXELS = 1e-6


def plane_rays(rng, n: int, matrix: np.ndarray):
    """World rays from above a 2x2 plane at z = 0 (object space), 8-80 degrees above the horizon,
    some starting off the plane's edges so they enter through the boundary walls."""
    target = np.column_stack([rng.uniform(-1.2, 1.2, n), rng.uniform(-1.2, 1.2, n), np.zeros(n)])
    el = np.radians(rng.uniform(8, 80, n))
    az = rng.uniform(0, 2 * np.pi, n)
    back = np.column_stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    o = target + 0.6 * back
    return o @ matrix[:3, :3].T + matrix[:3, 3], -back @ matrix[:3, :3].T


@pytest.mark.parametrize("polygons", ["quads", "triangles"])
def test_flat_plane_agrees_with_the_affine_reference(polygons):
    rng = np.random.default_rng(11)
    if polygons == "quads":
        mesh = quad_grid(3, 2, uv_scale=(2.0, 1.0))
    else:
        mesh = triangle_polygons(shell.grid_mesh(3, 2))
    M = affine(rotation((1, 2, 0.5), 35) @ np.diag([1.3, 0.8, 1.1]), (0.3, -0.2, 0.5))
    pm = patches.patch_mesh(mesh, M)
    assert patches.affine_faces(pm).all()
    f = smooth_field(24, 40, seed=3)
    o, d = plane_rays(rng, 1500, M)
    got = cr.first_hits(pm, f, D_LO, D_HI, o, d)

    sh = shell.build_shell(mesh, M, (D_LO, D_HI))
    maps = np.broadcast_to(sh.tri_tex_from_world[0], (o.shape[0], 3, 4))
    assert np.allclose(sh.tri_tex_from_world, sh.tri_tex_from_world[0], atol=1e-9)  # one plane, one map
    want = rays.reference_hits(f, rays.texture_rays(o, d, maps, uv_domain=sh.uv_domain))
    # The set is not trivial: hits, misses off the edges, and rays refused for starting under the sheet.
    assert 0.3 * o.shape[0] < want.hit.sum() < 0.95 * o.shape[0]
    np.testing.assert_array_equal(got.hit, want.hit)
    assert texel_distance(got.uv[got.hit], want.uv[got.hit], f).max() <= AFFINE_AGREEMENT_TEXELS
    assert np.abs(got.z[got.hit] - want.z[got.hit]).max() <= 1e-9
    # World positions lie on the ray at t, and are the affine map's image of (u, v, z).
    world_of_tex = sh.tri_world_from_tex[0]
    x = np.column_stack([got.uv, got.z])[got.hit] @ world_of_tex[:, :3].T + world_of_tex[:, 3]
    np.testing.assert_allclose(got.position[got.hit], x, atol=1e-9)


def test_flat_shaded_capped_cylinder_agrees_with_the_affine_reference_per_face():
    # Every face of a flat-shaded cylinder (side quads, the n-gon cap split into quads) is affine.
    # Rays aimed at a face's interior within 30 degrees of its normal cross the 0.12-thick shell
    # within 0.07 of the aim point (faces are ~0.77 wide), so they meet no other face first: the
    # nearest hit is that face's, which the affine reference traces in the face's own map.
    mesh = meshes.capped_cylinder(8, smooth=False)
    M = affine(rotation((0.3, -1, 0.2), 25) @ np.diag([1.2, 0.9, 1.4]), (0.1, 0.2, -0.3))
    pm = patches.patch_mesh(mesh, M)
    assert patches.affine_faces(pm).all()
    f = smooth_field(32, 32, seed=5)
    rng = np.random.default_rng(7)
    tri_polygon = np.repeat(np.arange(mesh.face_loop_total.size), mesh.face_loop_total - 2)
    sh = shell.build_shell(mesh, M, (D_LO, D_HI))
    assert sh.dropped_triangles == 0
    n_per = 60
    for face in range(pm.face_count):
        s, t = rng.uniform(0.3, 0.7, (2, n_per))
        pt = patches.evaluate(pm, np.full(n_per, face), s, t)
        tilt = rng.normal(size=(n_per, 3)) * 0.25
        back = pt.normal + tilt - pt.normal * np.sum(tilt * pt.normal, axis=1, keepdims=True)
        back /= np.linalg.norm(back, axis=1, keepdims=True)
        o_obj = pt.position + 0.5 * back
        o, d = o_obj @ M[:3, :3].T + M[:3, 3], -back @ M[:3, :3].T
        got = cr.first_hits(pm, f, D_LO, D_HI, o, d)
        tri = np.nonzero(tri_polygon[sh.tri_source] == pm.source_face[face])[0][0]
        maps = np.broadcast_to(sh.tri_tex_from_world[tri], (n_per, 3, 4))
        want = rays.reference_hits(f, rays.texture_rays(o, d, maps))
        assert want.hit.all() and got.hit.all()
        assert (got.face == face).all()
        assert texel_distance(got.uv, want.uv, f).max() <= AFFINE_AGREEMENT_TEXELS
        assert np.abs(got.z - want.z).max() <= 1e-9


# ---- (c) A constant height field: the closed form S = P + n d ----------------------------------

# Chords are within Z_TOLERANCE (1e-6) of the true curve at the same ray parameter, and a chord's
# hit has z = h exactly, so every hit's exact inversion is within that of the constant height;
# 2x allows the midpoint-estimated deviation to be exceeded a little between midpoints.
CONSTANT_Z_BOUND = 2 * cr.Z_TOLERANCE


def sphere_view(
    mesh_patches,
    f,
    width: int = 64,
    height: int = 36,
    elevation: float = 25.0,
    azimuth: float = 30.0,
    distance: float = 3.2,
):
    V = camera.look_at(camera.orbit_eye((0, 0, 0), distance, elevation, azimuth), (0, 0, 0))
    P = camera.perspective(45, width / height, 0.1, 50)
    view = cr.reference_view(cr.CurvedSurface(mesh_patches, f, D_LO, D_HI), V, P, width, height)
    o, d = camera.pixel_rays(V, P, width, height)
    return view, o.reshape(-1, 3), d.reshape(-1, 3)


def test_constant_field_on_a_smooth_sphere_hits_the_closed_form_surface():
    c = 0.375
    f = field(np.full((8, 16), c))
    pm = patches.patch_mesh(meshes.uv_sphere(12, 6), np.eye(4))
    view, o, d = sphere_view(pm, f)
    mask = view.mask.reshape(-1)
    assert 0.2 * mask.size < mask.sum() < 0.8 * mask.size
    face = view.face.reshape(-1)[mask]
    x = view.position.reshape(-1, 3)[mask]
    s, t, disp, ok = patches.invert(pm, face, x)
    assert ok.all()
    assert patches.inside_domain(pm.kind[face], s, t, eps=1e-6).all()
    d_const = D_LO + c * (D_HI - D_LO)
    assert np.abs(disp - d_const).max() <= CONSTANT_Z_BOUND * (D_HI - D_LO)
    np.testing.assert_allclose(view.z.reshape(-1)[mask], c, atol=1e-12)
    # S(s, t) = P + n d_const at the reported (s, t) is the reported point.
    st = view.position.reshape(-1, 3)[mask]
    S = patches.displaced_point(pm, face, s, t, np.full(face.size, d_const))
    assert np.linalg.norm(S - st, axis=1).max() <= CONSTANT_Z_BOUND * (D_HI - D_LO) * 1.01
    # The shading normal is the displaced surface's own (here, with no height gradient, that of
    # P + n d_const), by central differences of S at the hit's (s, t); it faces outward.
    nrm = view.normal.reshape(-1, 3)[mask]
    assert fd_normal_angle(pm, face, s, t, lambda ss, tt: np.full(ss.size, d_const), nrm).max() < 1e-4
    assert (np.sum(nrm * x, axis=1) > 0).all() and (np.sum(nrm * d[mask], axis=1) < 0).all()
    # The reported point is the ray's at the reported t.
    np.testing.assert_allclose(x, o[mask] + view.t.reshape(-1)[mask][:, None] * d[mask], atol=1e-12)


def fd_normal_angle(pm, face, s, t, displacement, normal, h: float = 1e-5) -> np.ndarray:
    """Angle (radians) between `normal` and the central-difference normal of S = P + n d(s, t)
    (identity to_world); h = 1e-5 makes the truncation error ~1e-10, round-off ~1e-11."""

    def S(ss, tt):
        return patches.displaced_point(pm, face, ss, tt, displacement(ss, tt))

    ds = S(s + h, t) - S(s - h, t)
    dt = S(s, t + h) - S(s, t - h)
    n = np.cross(ds, dt)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return np.arccos(np.clip(np.abs(np.sum(n * normal, axis=1)), -1, 1))


def test_constant_field_silhouette_misses_pass_outside_the_displaced_surface():
    # Dense check: every ray the reference misses, sampled every 1/400 of its path through the
    # sphere's bounds, never has a point inside a face's domain under the constant sheet (by more
    # than the chord tolerance): no displaced surface is lost at the silhouette.  The hits next to
    # them are checked above; here the misses are.
    c = 0.6
    f = field(np.full((8, 16), c))
    pm = patches.patch_mesh(meshes.uv_sphere(12, 6), np.eye(4))
    view, o, d = sphere_view(pm, f, 48, 27)
    mask = view.mask.reshape(-1)
    # Misses that come near the sphere: the silhouette band.
    centre_dist = np.linalg.norm(np.cross(o, d), axis=1) / np.linalg.norm(d, axis=1)
    band = ~mask & (centre_dist < 1.0 + D_HI + 0.05)
    assert band.sum() >= 20
    sel = np.nonzero(band)[0]
    samples = 400
    planes = patches.face_planes(pm, D_LO, D_HI)
    worst = np.inf
    for face in range(pm.face_count):
        t_in, t_out = patches.ray_interval(planes[face][None], o[sel], d[sel])
        rows = np.nonzero(t_in <= t_out)[0]
        if rows.size == 0:
            continue
        u = np.linspace(0, 1, samples)
        ts = t_in[rows, None] + (t_out - t_in)[rows, None] * u[None]
        x = o[sel][rows][:, None] + ts[..., None] * d[sel][rows][:, None]
        s, t, disp, ok = patches.invert(pm, np.full(x.shape[0] * samples, face), x.reshape(-1, 3))
        z = (disp - D_LO) / (D_HI - D_LO)
        in_st = patches.inside_domain(pm.kind[np.full(s.size, face)], s, t, eps=0.0)
        inside = ok & in_st & (z >= 0) & (z <= 1)
        if inside.any():
            worst = min(worst, float((z[inside] - c).min()))
    assert worst > -1e-5, f"a missed ray passes {-worst} under the sheet"


# ---- (b) Curved meshes against an independent brute force -------------------------------------


def brute_force(pm, f, o, d, samples: int = 200, bisections: int = 45):
    """Per ray, the nearest face hit by the module's semantics, found without chords: every
    (ray, face) slab interval sampled uniformly with an exact inversion (patches.invert from the
    affine guess) at every sample; the domain entry and the first sample under the surface are
    refined by bisection on the exact predicates.  Misses crossings thinner than a sample."""
    planes = patches.face_planes(pm, D_LO, D_HI)
    Minv = np.linalg.inv(pm.to_world)  # world rays -> displacement space (affine: t is kept)
    o, d = o @ Minv[:3, :3].T + Minv[:3, 3], d @ Minv[:3, :3].T
    n = o.shape[0]
    best_t = np.full(n, np.inf)
    best_uv = np.full((n, 2), np.nan)
    best_face = np.full(n, -1)

    def state(face_, x):
        s, t, disp, ok = patches.invert(pm, face_, x)
        z = (disp - D_LO) / (D_HI - D_LO)
        inside = ok & patches.inside_domain(pm.kind[face_], s, t) & (z >= -1e-7) & (z <= 1.0)
        w, _, _ = patches.weights(pm.kind[face_], s, t)
        uv = np.einsum("nk,nkc->nc", w, pm.uv[face_])
        h = sample_bilinear(f, uv[:, 0], uv[:, 1])
        return inside, z, h, uv

    def bisect(face_, oo, dd, lo, hi, predicate):
        for _ in range(bisections):
            mid = 0.5 * (lo + hi)
            p = predicate(*state(face_, oo + mid[:, None] * dd))
            hi, lo = np.where(p, mid, hi), np.where(p, lo, mid)
        return hi

    t_in, t_out = patches.ray_interval(planes[None], o[:, None], d[:, None])  # (N, F)
    t_in = np.maximum(t_in, 0.0)
    rows, faces = np.nonzero(t_in <= t_out)
    ts = t_in[rows, faces, None] + (t_out - t_in)[rows, faces, None] * np.linspace(0, 1, samples)[None]
    fa = np.repeat(faces, samples)
    x = (o[rows, None] + ts[..., None] * d[rows, None]).reshape(-1, 3)
    inside, z, h, _ = (a.reshape(rows.size, samples, *a.shape[1:]) for a in state(fa, x))
    any_in = inside.any(axis=1)
    k_in = np.argmax(inside, axis=1)
    under = inside & (z <= h)
    any_under = under.any(axis=1)
    k_under = np.argmax(under, axis=1)
    r = np.nonzero(any_in & any_under)[0]
    fr = faces[r]
    oo, dd = o[rows[r]], d[rows[r]]
    # The exact first in-domain point: under the surface there means no hit from this face.
    t_entry = ts[r, k_in[r]]
    later = k_in[r] > 0
    t_entry = np.where(
        later,
        bisect(fr, oo, dd, ts[r, np.maximum(k_in[r] - 1, 0)], t_entry, lambda i, z_, h_, uv_: i),
        t_entry,
    )
    _, z0, h0, _ = state(fr, oo + t_entry[:, None] * dd)
    starts_under = (z0 < 1.0 - 1e-9) & (z0 < h0)
    # Otherwise the hit lies between the last sample (or the entry) above and the first under.
    lo = np.where(k_under[r] > k_in[r], ts[r, np.maximum(k_under[r] - 1, 0)], t_entry)
    t_hit = bisect(fr, oo, dd, lo, ts[r, k_under[r]], lambda i, z_, h_, uv_: i & (z_ <= h_))
    _, _, _, uv_hit = state(fr, oo + t_hit[:, None] * dd)
    for k in np.argsort(t_hit):  # nearest face hit per ray
        ray = rows[r[k]]
        if not starts_under[k] and t_hit[k] < best_t[ray]:
            best_t[ray], best_uv[ray], best_face[ray] = t_hit[k], uv_hit[k], fr[k]
    return np.isfinite(best_t), best_t, best_uv, best_face


def view_rays(width, height, elevation, azimuth, distance, stride=1):
    V = camera.look_at(camera.orbit_eye((0, 0, 0), distance, elevation, azimuth), (0, 0, 0))
    P = camera.perspective(45, width / height, 0.1, 50)
    o, d = camera.pixel_rays(V, P, width, height)
    return o.reshape(-1, 3)[::stride], d.reshape(-1, 3)[::stride]


def rough_field(H: int = 48, W: int = 96, seed: int = 0, wrap: str = "REPEAT") -> HeightField:
    """A smooth map plus per-texel noise: bilinear cells with kinks at every texel centre."""
    rng = np.random.default_rng(seed)
    a = smooth_field(H, W, seed=seed).normalized + 0.25 * rng.random((H, W))
    return field((a - a.min()) / (a.max() - a.min()), wrap)


@pytest.mark.parametrize(
    "name, height",
    [
        ("sphere12x6", "smooth"),
        ("sphere32x16", "smooth"),
        ("torus", "smooth"),
        ("sphere12x6", "rough"),
        ("cylinder", "rough"),
        ("sphere12x6_flat", "smooth"),
    ],
)
def test_curved_meshes_agree_with_brute_force(name, height):
    # The smooth-shaded capped cylinder has an open bottom (rays under its rim see the inside: the
    # "enters under the sheet" rule) and an n-gon cap whose corner normals bend 45 degrees at the rim.
    mesh = {
        "sphere12x6": lambda: meshes.uv_sphere(12, 6),
        "sphere32x16": lambda: meshes.uv_sphere(32, 16),
        "torus": lambda: meshes.torus(16, 8),
        "cylinder": lambda: meshes.capped_cylinder(8, smooth=True),
        # Flat shading: one normal per face, yet the quads' bilinear maps are curved in texture
        # space (trapezoids with rectangular UVs), and the faces' reliefs part at the edges.
        "sphere12x6_flat": lambda: meshes.uv_sphere(12, 6, smooth=False),
    }[name]()
    pm = patches.patch_mesh(mesh, np.eye(4) if name != "cylinder" else affine(np.eye(3), (0, 0, -0.5)))
    f = smooth_field(32, 64, seed=1) if height == "smooth" else rough_field(seed=2, wrap="EXTEND")
    o, d = view_rays(32, 18, 35 if name != "cylinder" else -15, 20, 3.4 if name != "torus" else 3.0)
    # The brute force knows no seams' walls (tested on their own below): compare without them.
    got = cr.first_hits(pm, f, D_LO, D_HI, o, d, stitch_seams=False)
    hit, t, uv, face = brute_force(pm, f, o, d)
    # The brute force misses crossings thinner than its sample spacing: disagreements are settled
    # by a 20x denser brute force on those rays.
    differ = np.nonzero(got.hit != hit)[0]
    if differ.size:
        dense = brute_force(pm, f, o[differ], d[differ], samples=4000)
        hit[differ], t[differ], uv[differ], face[differ] = dense
    np.testing.assert_array_equal(got.hit, hit)
    assert 100 <= hit.sum() <= 0.9 * hit.size  # hits, misses and silhouettes
    np.testing.assert_array_equal(got.face[hit], face[hit])
    # Chords are within 1e-4 texel of the curve; a transversal hit moves by that over the sine of
    # the crossing angle in texture space (observed: max 8e-5 texel on these views).  1e-3 texel
    # allows a 10x amplification and is still a hundredth of any GPU method's bound.
    err = texel_distance(got.uv[hit], uv[hit], f)
    assert np.percentile(err, 99) <= 2 * cr.UV_TOLERANCE_TEXELS
    assert err.max() <= 1e-3
    # The shading normal includes the height gradient: central differences of S = P + n d(h(uv))
    # agree, except where the difference straddles a bilinear cell edge (the gradient jumps there).
    thickness = D_HI - D_LO

    def displacement(ss, tt):
        fh = got.face[hit]
        uv_ = np.einsum("nk,nkc->nc", patches.weights(pm.kind[fh], ss, tt)[0], pm.uv[fh])
        return D_LO + thickness * sample_bilinear(f, uv_[:, 0], uv_[:, 1])

    angle = fd_normal_angle(pm, got.face[hit], got.st[hit, 0], got.st[hit, 1], displacement, got.normal[hit])
    assert np.percentile(angle, 95) < 1e-4
    # Front-facing: at the first hit of a ray coming from outside, the outward normal faces the ray.
    assert (np.sum(got.normal[hit] * d[hit], axis=1) < 0).all()


# ---- (d) Watertightness at shared edges and vertices ------------------------------------------


def surface_targets(pm, f, faces, st):
    """Points of the displaced surface at (s, t) of the given faces, with their base normals."""
    pt = patches.evaluate(pm, faces, st[:, 0], st[:, 1])
    disp = D_LO + (D_HI - D_LO) * sample_bilinear(f, pt.uv[:, 0], pt.uv[:, 1])
    return pt.position + pt.normal * disp[:, None], pt.normal


@pytest.mark.parametrize("name", ["sphere12x6", "torus", "torus_triangles"])
def test_rays_at_shared_edges_and_vertices_never_pass_through(name):
    # Every ray aimed from outside at a point of the displaced surface on a face's boundary (its
    # corners, and 1/4, 1/2, 3/4 along each edge) must hit at or before that point: a crack between
    # neighbouring faces would let it through to the far side.  Quads only: a UV sphere's pole
    # triangles give their shared pole vertex a different uv per face, a crack Blender has too.
    # The triangulated torus checks triangles' edges, diagonals included.
    mesh = {
        "sphere12x6": lambda: meshes.uv_sphere(12, 6),
        "torus": lambda: meshes.torus(12, 6),
        "torus_triangles": lambda: triangle_polygons(meshes.torus(12, 6)),
    }[name]()
    pm = patches.patch_mesh(mesh, np.eye(4))
    f = smooth_field(32, 64, seed=2)
    kind = patches.TRIANGLE if name == "torus_triangles" else patches.QUAD
    chosen = np.nonzero(pm.kind == kind)[0]
    corners = np.array(
        [[0, 0], [1, 0], [1, 1], [0, 1]] if kind == patches.QUAD else [[0, 0], [1, 0], [0, 1]],
        dtype=np.float64,
    )
    along = []
    for a in range(len(corners)):
        b = (a + 1) % len(corners)
        for w in (0.25, 0.5, 0.75):
            along.append(corners[a] + w * (corners[b] - corners[a]))
    st = np.concatenate([corners, np.array(along)])
    faces = np.repeat(chosen, st.shape[0])
    st = np.tile(st, (chosen.size, 1))
    target, n = surface_targets(pm, f, faces, st)
    rng = np.random.default_rng(4)
    tilt = rng.normal(size=n.shape) * 0.3
    back = n + tilt - n * np.sum(tilt * n, axis=1, keepdims=True)
    back /= np.linalg.norm(back, axis=1, keepdims=True)
    o = target + 0.5 * back
    d = -0.5 * back  # t = 1 at the target
    got = cr.first_hits(pm, f, D_LO, D_HI, o, d)
    assert got.hit.all()
    # At or before the target, within the chord tolerance's effect on t (~1e-6 of the 0.5 path).
    assert got.t.max() <= 1.0 + 1e-5
    # And mostly at it (the others meet relief in front of the target first).
    assert np.mean(np.abs(got.t - 1.0) <= 1e-5) >= 0.9


# ---- (e) Non-uniform and negative object scale ------------------------------------------------


def test_non_uniform_and_negative_scale_is_the_object_space_result_mapped():
    # Displacement in object space (locked to the object's scale, Blender's default): tracing world
    # rays through M is tracing M^-1 of them through the object, with positions mapped by M and
    # normals by its inverse transpose (checked by central differences of the world surface, so
    # the mirroring's orientation is checked too: the normal must face the ray).
    mesh = meshes.uv_sphere(12, 6)
    M = affine(rotation((1, -0.5, 0.3), 40) @ np.diag([1.5, -0.7, 1.2]), (0.4, -0.3, 0.2))
    pm_world = patches.patch_mesh(mesh, M)
    pm_obj = patches.patch_mesh(mesh, np.eye(4))
    f = smooth_field(32, 64, seed=6)
    o, d = view_rays(32, 18, 30, 60, 4.0)
    o = o + M[:3, 3]  # look at the object's centre
    got = cr.first_hits(pm_world, f, D_LO, D_HI, o, d)
    Minv = np.linalg.inv(M)
    ref = cr.first_hits(pm_obj, f, D_LO, D_HI, o @ Minv[:3, :3].T + Minv[:3, 3], d @ Minv[:3, :3].T)
    np.testing.assert_array_equal(got.hit, ref.hit)
    hit = got.hit
    assert 100 <= hit.sum() <= 0.9 * hit.size
    np.testing.assert_array_equal(got.face[hit], ref.face[hit])
    # Same arithmetic up to the round-off of the transformed rays; a refinement decision flipped by
    # round-off moves a hit by at most the chord tolerance.
    assert texel_distance(got.uv[hit], ref.uv[hit], f).max() <= 2 * cr.UV_TOLERANCE_TEXELS
    np.testing.assert_allclose(got.t[hit], ref.t[hit], rtol=1e-6)
    np.testing.assert_allclose(got.position[hit], ref.position[hit] @ M[:3, :3].T + M[:3, 3], atol=1e-5)
    thickness = D_HI - D_LO
    fc, s, t = got.face[hit], got.st[hit, 0], got.st[hit, 1]

    def world_surface(ss, tt):
        uv_ = np.einsum("nk,nkc->nc", patches.weights(pm_obj.kind[fc], ss, tt)[0], pm_obj.uv[fc])
        disp = D_LO + thickness * sample_bilinear(f, uv_[:, 0], uv_[:, 1])
        return patches.displaced_point(pm_obj, fc, ss, tt, disp) @ M[:3, :3].T + M[:3, 3]

    h = 1e-5
    n_fd = np.cross(
        world_surface(s + h, t) - world_surface(s - h, t), world_surface(s, t + h) - world_surface(s, t - h)
    )
    n_fd /= np.linalg.norm(n_fd, axis=1, keepdims=True)
    angle = np.arccos(np.clip(np.abs(np.sum(n_fd * got.normal[hit], axis=1)), -1, 1))
    assert np.percentile(angle, 95) < 1e-4  # (cell edges: see the brute-force test)
    assert (np.sum(got.normal[hit] * d[hit], axis=1) < 0).all()


def test_world_space_displacement_is_not_stretched_by_the_object_scale():
    # lock_to_object_scale=False: the relief is world-sized along the world normal.  The patches are
    # then the world mesh's (to_world = identity), so a non-uniformly scaled unit sphere traced this
    # way equals the same ellipsoid built directly in world coordinates with world normals.
    mesh = meshes.uv_sphere(12, 6)
    M = affine(np.diag([1.5, 0.7, -1.2]), (0.0, 0.0, 0.0))
    pm = patches.patch_mesh(mesh, M, lock_to_object_scale=False)
    assert np.allclose(pm.to_world, np.eye(4))
    world_normals = mesh.loop_normal @ np.linalg.inv(M[:3, :3])
    direct = dataclasses.replace(mesh, positions=mesh.positions @ M[:3, :3].T, loop_normal=world_normals)
    pm_direct = patches.patch_mesh(direct, np.eye(4))
    np.testing.assert_allclose(pm.position, pm_direct.position, atol=1e-12)
    np.testing.assert_allclose(pm.normal, pm_direct.normal, atol=1e-12)
    f = smooth_field(32, 64, seed=6)
    o, d = view_rays(32, 18, 20, 10, 4.0)
    got = cr.first_hits(pm, f, D_LO, D_HI, o, d)
    hit = got.hit
    assert hit.sum() >= 50
    # The hits are on the world-space relief: |x - P(s, t) - n d(h)| = 0 in world units.
    disp = D_LO + (D_HI - D_LO) * got.z[hit]
    S = patches.displaced_point(pm, got.face[hit], got.st[hit, 0], got.st[hit, 1], disp)
    assert np.linalg.norm(S - got.position[hit], axis=1).max() <= 1e-5
    assert (np.sum(got.normal[hit] * d[hit], axis=1) < 0).all()


def test_the_references_newton_is_patches_invert():
    # The reference inverts with its own unrolled copy of patches.invert's iteration (speed); from
    # warm starts a little off (as chords give) it must land on patches.invert's answer.
    pm = patches.patch_mesh(meshes.capped_cylinder(7, smooth=True), np.eye(4))
    rng = np.random.default_rng(9)
    n = 3000
    face = rng.integers(0, pm.face_count, n)
    s, t = rng.uniform(0, 1, (2, n))
    tri = pm.kind[face] == patches.TRIANGLE
    s, t = np.where(tri & (s + t > 1), 1 - t, s), np.where(tri & (s + t > 1), 1 - s, t)
    d = rng.uniform(D_LO, D_HI, n)
    x = patches.displaced_point(pm, face, s, t, d)
    s0, t0, d0, ok0 = patches.invert(pm, face, x)
    s1, t1, d1, ok1 = cr._newton(
        pm,
        face,
        x,
        s + rng.normal(0, 1e-2, n),
        t + rng.normal(0, 1e-2, n),
        d + rng.normal(0, 1e-2, n),
        cr.WARM_NEWTON,
    )
    assert ok0.all() and ok1.all()
    for a, b in ((s0, s1), (t0, t1), (d0, d1)):
        np.testing.assert_allclose(a, b, atol=1e-12)


def test_view_of_a_flat_plane_agrees_with_the_affine_view_pixel_by_pixel():
    # core/evaluate.reference_view (the affine oracle every accuracy test uses) against
    # curved_reference.reference_view on a quad plane under a grazing-ish camera that also sees
    # past the plane's edges: same mask, uv to 1e-6 texel, and the curved view's depth, position
    # and t are consistent with the camera.
    from pixel_displacement.core import evaluate

    mesh = quad_grid(4, 3, uv_scale=(1.0, 1.0))
    M = affine(rotation((0, 0, 1), 20) @ np.diag([1.2, 0.9, 1.0]), (0.1, 0.0, 0.0))
    f = smooth_field(32, 32, seed=8)
    pm = patches.patch_mesh(mesh, M)
    sh = shell.build_shell(mesh, M, (D_LO, D_HI))
    W, H = 48, 27
    V = camera.look_at(camera.orbit_eye((0, 0, 0), 2.6, 28, 35), (0, 0, 0))
    P = camera.perspective(50, W / H, 0.1, 50)
    surfaces = [evaluate.SurfaceMaps(f, sh.map_tex_from_world, 0, sh.uv_domain)]
    want = evaluate.reference_view(surfaces, V, P, W, H, np.zeros((H, W), dtype=np.int64))
    got = cr.reference_view(cr.CurvedSurface(pm, f, D_LO, D_HI), V, P, W, H)
    assert sh.map_count == 1
    assert 0.2 * W * H < want.mask.sum() < 0.9 * W * H
    np.testing.assert_array_equal(got.mask, want.mask)
    m = got.mask
    assert texel_distance(got.uv[m], want.uv[m], f).max() <= AFFINE_AGREEMENT_TEXELS
    assert np.abs(got.z[m] - want.z[m]).max() <= 1e-9
    o, d = camera.pixel_rays(V, P, W, H)
    np.testing.assert_allclose(got.position[m], o[m] + got.t[m][:, None] * d[m], atol=1e-12)
    view_z = got.position[m] @ V[:3, :3].T + V[:3, 3]
    np.testing.assert_allclose(got.depth[m], -view_z[:, 2], atol=1e-12)
    assert (got.depth[m] > 0).all() and (got.surface_index[m] == 0).all() and (got.face[m] >= 0).all()
    assert np.isnan(got.depth[~m]).all() and (got.face[~m] == -1).all() and (got.polygon[~m] == -1).all()
    np.testing.assert_array_equal(got.polygon[m], pm.source_face[got.face[m]])


def test_accepted_chords_are_within_the_tolerance_between_their_midpoints():
    # The bound is checked at each chord's midpoint; the claim is that this is the chord's largest
    # deviation once chords are short.  Sample the true curve at 1/8 ... 7/8 of every accepted
    # chord of a sphere view and compare with the chord there: for a quadratic deviation the
    # largest off-midpoint value is 15/16 of the midpoint's; 1.5x the tolerance allows cubic terms.
    pm = patches.patch_mesh(meshes.uv_sphere(12, 6), np.eye(4))
    f = smooth_field(32, 64, seed=1)
    o, d = view_rays(24, 14, 35, 20, 3.4)
    thickness = D_HI - D_LO
    planes = patches.face_planes(pm, D_LO, D_HI)
    ray, face, t0, t1 = cr._candidate_pairs(pm, planes, o, d, np.zeros(o.shape[0]))
    pyr = cr.pyramids.build_minmax_pyramid(f)
    pair, ta, tb, sa, sb, status, unresolved = cr._chords(
        pm, f, pyr, D_LO, thickness, o[ray], d[ray], face, t0, t1, cr.UV_TOLERANCE_TEXELS, cr.Z_TOLERANCE
    )
    assert unresolved == 0
    fine = status == cr.FINE
    counts = np.bincount(status, minlength=4)
    assert counts[cr.FINE] > 1000 and counts[cr.ABOVE] > 100 and counts[cr.BELOW] > 10, counts
    p, a, b, sa, sb = pair[fine], ta[fine], tb[fine], sa[fine], sb[fine]
    worst_uv, worst_z = 0.0, 0.0
    for w in np.arange(1, 8) / 8:
        tau = a + w * (b - a)
        x = o[ray][p] + tau[:, None] * d[ray][p]
        s, t, disp, ok = patches.invert(pm, face[p], x)
        assert ok.all()
        uv = np.einsum("nk,nkc->nc", patches.weights(pm.kind[face[p]], s, t)[0], pm.uv[face[p]])
        chord = sa + w * (sb - sa)
        worst_uv = max(worst_uv, texel_distance(uv, chord[:, 3:5], f).max())
        worst_z = max(worst_z, np.abs((disp - D_LO) / thickness - chord[:, 5]).max())
    assert worst_uv <= 1.5 * cr.UV_TOLERANCE_TEXELS
    assert worst_z <= 1.5 * cr.Z_TOLERANCE
    # Chords left coarse because they are clear of the surface really are: their curve, sampled
    # 64 times, stays strictly above (ABOVE) or below (BELOW) the height field wherever it is
    # in the face's domain.
    for code, sign in ((cr.ABOVE, 1.0), (cr.BELOW, -1.0)):
        sel = status == code
        p, a, b = pair[sel], ta[sel], tb[sel]
        for w in np.linspace(0, 1, 64):
            x = o[ray][p] + (a + w * (b - a))[:, None] * d[ray][p]
            s, t, disp, ok = patches.invert(pm, face[p], x)
            uv = np.einsum("nk,nkc->nc", patches.weights(pm.kind[face[p]], s, t)[0], pm.uv[face[p]])
            gap = (disp - D_LO) / thickness - sample_bilinear(f, uv[:, 0], uv[:, 1])
            assert (sign * gap[ok] > 0).all()


# ---- Seams: the steps UV seams leave between neighbouring sheets are walls (Cycles stitches) ----


def seam_plane() -> shell.MeshArrays:
    """Two unit quads side by side in z = 0 sharing the edge x = 0, with a UV seam there: the left
    quad maps to u in [0, 0.25], the right one to u in [0.7, 0.95], so on a ramp h = u the right
    sheet is 0.45 of the range higher along the shared edge."""
    pos = np.array([[-1, 0, 0], [0, 0, 0], [0, 1, 0], [-1, 1, 0], [1, 0, 0], [1, 1, 0]], dtype=np.float64)
    faces = [[0, 1, 2, 3], [1, 4, 5, 2]]
    uvs = [
        [(0.0, 0.0), (0.25, 0.0), (0.25, 1.0), (0.0, 1.0)],
        [(0.7, 0.0), (0.95, 0.0), (0.95, 1.0), (0.7, 1.0)],
    ]
    return meshes._assemble(pos, faces, uvs, smooth=True)


def ramp_field(W: int = 16) -> HeightField:
    """h = u exactly between the outermost texel centres (EXTEND), rows identical."""
    return field(np.tile((np.arange(W) + 0.5) / W, (4, 1)), "EXTEND")


def test_a_seam_step_is_a_wall_and_under_both_sheets_is_a_miss():
    mesh = seam_plane()
    pm = patches.patch_mesh(mesh, np.eye(4))
    f = ramp_field()
    thickness = D_HI - D_LO
    z_left, z_right = 0.25, 0.7
    # Rays travelling in +x just below the right sheet's edge height and above the left's: they meet
    # the wall x = 0 at the height they travel at.
    n = 40
    y = np.linspace(0.1, 0.9, n)
    zr = np.linspace(z_left + 0.05, z_right - 0.05, n)
    height = D_LO + thickness * zr
    o = np.column_stack([np.full(n, -0.2), y, height + 0.002])
    d = np.column_stack([np.ones(n), np.zeros(n), np.full(n, -0.01)])  # descends 0.002 by x = 0
    got = cr.first_hits(pm, f, D_LO, D_HI, o, d)
    assert got.hit.all() and (got.face == 1).all()
    np.testing.assert_allclose(got.position[:, 0], 0.0, atol=1e-5)  # on the wall (DOMAIN_EPSILON of the edge)
    assert got.stats["stitched"] == n
    # The wall's normal: across the edge, facing the ray (-x here).
    np.testing.assert_allclose(got.normal, np.tile([-1.0, 0.0, 0.0], (n, 1)), atol=1e-9)
    # Without the walls they pass through the step, under the right sheet: no hit at all.
    assert not cr.first_hits(pm, f, D_LO, D_HI, o, d, stitch_seams=False).hit.any()
    # Rays entering through the open edge y = 0 under both sheets, crossing the seam still under
    # both: a miss with or without walls (they came from under the sheet).
    zl = np.linspace(0.02, z_left - 0.05, n)
    o = np.column_stack([np.linspace(-0.6, -0.05, n), np.full(n, -0.1), D_LO + thickness * zl])
    d = np.column_stack([np.full(n, 0.6), np.ones(n), np.zeros(n)])  # level, across x = 0 by y ~ 1
    for stitch in (True, False):
        assert not cr.first_hits(pm, f, D_LO, D_HI, o, d, stitch_seams=stitch).hit.any()


def test_uv_sphere_pole_fans_are_closed_by_seam_walls():
    # Blender's UV sphere gives the pole vertex a different u in every fan triangle, so a height map
    # that varies along u at v = 1 leaves a step along every pole edge (Cycles stitches it).  Rays
    # aimed into the step, halfway between the two sheets on a pole edge, must stop at or before it;
    # without the walls they pass through.
    pm = patches.patch_mesh(meshes.uv_sphere(12, 6), np.eye(4))
    f = smooth_field(32, 64, seed=2)
    thickness = D_HI - D_LO
    fans = np.nonzero((pm.kind == patches.TRIANGLE) & (pm.position[:, 0, 2] > 0))[0]  # the north fan
    w = np.array([0.2, 0.4, 0.6, 0.8])
    # Edge s = 0 of each fan triangle runs from the pole (corner 0) to its corner 2.
    faces = np.repeat(fans, w.size)
    st = np.column_stack([np.zeros(faces.size), np.tile(w, fans.size)])
    pt = patches.evaluate(pm, faces, st[:, 0], st[:, 1])
    h_own = sample_bilinear(f, pt.uv[:, 0], pt.uv[:, 1])
    # The neighbour across that edge holds the same base point with another uv.
    h_other = np.full(faces.size, np.nan)
    for g in fans:
        g_all = np.full(faces.size, g)
        s, t, _, ok = patches.invert(pm, g_all, pt.position)
        inside = ok & (g != faces) & patches.inside_domain(pm.kind[g_all], s, t, eps=1e-6)
        uv = np.einsum("nk,nkc->nc", patches.weights(pm.kind[g_all], s, t)[0], pm.uv[g_all])
        h_other = np.where(inside, sample_bilinear(f, uv[:, 0], uv[:, 1]), h_other)
    step = np.abs(h_own - h_other)
    keep = step > 0.05  # a real step, well above the chords' tolerances
    assert keep.sum() >= 10
    target = pt.position + pt.normal * (D_LO + thickness * 0.5 * (h_own + h_other))[:, None]
    # Coming down at 30 degrees from above the lower sheet, across the edge towards the higher one:
    # the ray reaches the edge between the two sheets, i.e. it meets the step's wall.
    across = pt.dP[0] - pt.normal * np.sum(pt.dP[0] * pt.normal, axis=1, keepdims=True)
    across /= np.linalg.norm(across, axis=1, keepdims=True)
    across *= np.where(h_own > h_other, 1.0, -1.0)[:, None]  # into this face where it is the higher
    d = 0.3 * (-0.5 * pt.normal + np.sqrt(0.75) * across)
    target, d = target[keep], d[keep]
    o = target - d  # t = 1 at the target
    got = cr.first_hits(pm, f, D_LO, D_HI, o, d)
    assert got.hit.all() and got.t.max() <= 1.0 + 1e-5
    assert got.stats["stitched"] > 0
    open_ = cr.first_hits(pm, f, D_LO, D_HI, o, d, stitch_seams=False)
    assert (~open_.hit | (open_.t > 1.0 + 1e-5)).mean() > 0.5


def test_t_min_and_rays_starting_inside_the_shell():
    # Rays from inside the shell (the camera or near plane in the relief): above the sheet they
    # hit it ahead; under it (inside the solid) their face gives nothing, as on the flat march.
    # t_min: no hit before it, the next one after it.
    pm = patches.patch_mesh(meshes.uv_sphere(12, 6), np.eye(4))
    f = smooth_field(32, 64, seed=4)
    rng = np.random.default_rng(13)
    quads = np.nonzero(pm.kind == patches.QUAD)[0]
    n = 200
    faces = rng.choice(quads, n)
    s, t = rng.uniform(0.2, 0.8, (2, n))
    pt = patches.evaluate(pm, faces, s, t)
    h = sample_bilinear(f, pt.uv[:, 0], pt.uv[:, 1])
    thickness = D_HI - D_LO
    surface = pt.position + pt.normal * (D_LO + thickness * h)[:, None]
    # Start a little above the sheet (inside the shell where h < 0.9), straight down the normal.
    above = pt.position + pt.normal * (D_LO + thickness * np.minimum(h + 0.1, 1.0))[:, None]
    got = cr.first_hits(pm, f, D_LO, D_HI, above, -pt.normal)
    assert got.hit.all()
    inside_shell = h < 0.9
    np.testing.assert_allclose(got.position[inside_shell], surface[inside_shell], atol=1e-5)
    # From under the sheet: the ray's own face gives nothing; it goes on through the solid and out
    # of the far side's floor (a miss there too): no hit at all.
    under = pt.position + pt.normal * (D_LO + thickness * 0.5 * h)[:, None]
    assert not cr.first_hits(pm, f, D_LO, D_HI, under, -pt.normal).hit.any()
    # t_min: just before the hit changes nothing; just past it the ray starts inside the solid,
    # under the sheet, and everything further is entered from below (the far side's floor): a miss.
    same = cr.first_hits(pm, f, D_LO, D_HI, above, -pt.normal, t_min=got.t - 1e-7)
    assert same.hit.all()
    np.testing.assert_allclose(same.t, got.t, atol=1e-9)
    late = cr.first_hits(pm, f, D_LO, D_HI, above, -pt.normal, t_min=got.t + 1e-4)
    assert not late.hit.any()
