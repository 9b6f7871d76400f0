# SPDX-License-Identifier: GPL-3.0-or-later
"""The curved march (Blender's displaced surface face by face) on real GPU renders.

Judged against core/patches.py, the one definition of the surface: every hit
must lie on S = P + n d with d from the height at its own uv, its normal must
be that surface's normal, and on affine faces the curved march must agree with
the exact flat march.  The exact comparison against the curved numpy
reference and against Cycles lives in test_curved_accuracy.py and
test_cycles_curved.py.
"""

from __future__ import annotations

import numpy as np
import pytest
from pixel_displacement.core import curved_shell, height_maps, heightfield, meshes, patches
from pixel_displacement.core.heightfield import sample_bilinear
from pixel_displacement.core.records import MethodSettings
from pixel_displacement.core.shell import grid_mesh
from pixel_displacement.render import offscreen, synthetic

pytestmark = [pytest.mark.usefixtures("gpu_info"), pytest.mark.compat]

SCALE = 0.1
EXACT = ("CELLS", "MAXMIP")


def _field(name: str, size: int = 128, wrap: str = "REPEAT") -> heightfield.HeightField:
    return heightfield.from_raw(height_maps.make(name, size), wrap, scale=SCALE)


def _curved_scenes():
    flip = np.diag([1.0, -1.0, 1.0, 1.0])  # a mirrored object (negative scale)
    stretch = np.diag([1.3, 0.7, 1.0, 1.0])
    return {
        "sphere_32x16": (meshes.uv_sphere(32, 16), np.eye(4)),
        "sphere_12x6": (meshes.uv_sphere(12, 6), np.eye(4)),
        "torus": (meshes.torus(), np.eye(4)),
        "sphere_stretched": (meshes.uv_sphere(16, 8), stretch),
        "sphere_mirrored": (meshes.uv_sphere(16, 8), flip),
    }


SCENES = _curved_scenes()


def _render(mesh, matrix, field, method: str, *, elevation: float = 25.0, model: str = "AUTO"):
    surface = synthetic.surface(mesh, field, scale=SCALE, matrix_world=matrix, model=model)
    view = synthetic.orbit_view(elevation, width=240, height=135, distance=3.6)
    return surface, offscreen.render([surface], view, MethodSettings(method_id=method))


def _hit_points(surface, result):
    """(face, world position) of every hit pixel, in displacement space."""
    curved = surface.curved
    mask = result.mask
    face = np.rint(result.ray_end[mask]).astype(np.int64)
    world = result.position[mask].astype(np.float64)
    x = world @ curved.disp_from_world[:3, :3].T + curved.disp_from_world[:3, 3]
    return face, x


@pytest.mark.parametrize("name", list(SCENES))
@pytest.mark.parametrize("method", EXACT)
def test_every_hit_lies_on_blenders_displaced_surface(name, method):
    """Invert each hit into its face: (s, t) must lie in the face's domain and the displacement must be
    the height at that point's uv.  Bound: the chords' tolerance (curved_shell.CHORD_TOLERANCE_Z, 0.1% of
    the range) with the measured-constant safety, float32 positions (~1e-6 of the object) and the
    hit position: 0.2% of the displacement range on 99.5% of hits (measured on llvmpipe: p99.5 4.7e-4 to
    9.3e-4); every hit further than 0.5% off lies on a face edge (a seam's step, filled as Cycles does)."""
    mesh, matrix = SCENES[name]
    field = _field("smooth_noise")
    surface, result = _render(mesh, matrix, field, method)
    assert surface.curved is not None and surface.curved.stats()["curved_faces"] > 0
    assert result.mask.mean() > 0.05, "the object should fill part of the frame"
    face, x = _hit_points(surface, result)
    s, t, d, ok = patches.invert(surface.curved.patches, face, x)
    assert ok.mean() > 0.999
    kind = surface.curved.patches.kind[face]
    assert patches.inside_domain(kind, s, t, eps=2e-3).mean() > 0.999
    uv = patches.evaluate(surface.curved.patches, face, s, t).uv
    d_lo, d_hi = surface.curved.d_range
    h = sample_bilinear(field, uv[:, 0], uv[:, 1])
    expected = d_lo + (d_hi - d_lo) * h
    error = np.abs(d - expected) / (d_hi - d_lo)
    print(
        f"{name} {method}: hits {face.size}, displacement error p50 {np.median(error):.2e} "
        f"p99.5 {np.quantile(error, 0.995):.2e} max {error.max():.2e}"
    )
    assert np.quantile(error, 0.995) <= 0.002
    # Hits further off lie on a shared edge: the step a UV seam leaves between two faces' heights (the
    # poles' triangle fans), which the march fills as Cycles stitches it (curved_frag.glsl).
    off = error > 0.005
    tri = kind != patches.QUAD
    on_edge = np.where(
        tri, np.minimum(np.minimum(s, t), 1 - s - t), np.minimum(np.minimum(s, t), 1 - np.maximum(s, t))
    )
    assert (np.abs(on_edge[off]) <= 2e-3).all(), (
        f"{int((np.abs(on_edge[off]) > 2e-3).sum())} hits off the surface"
    )


@pytest.mark.parametrize("method", EXACT)
def test_curved_march_is_the_flat_march_on_affine_faces(method):
    """A flat plane drawn through the curved march (model CURVED: one chord per ray, affine Newton) gives
    the flat march's hits: same coverage to the silhouette pixel, uv within 1e-3 texel on 99.9%."""
    plane = synthetic.plane("bricks", 128)
    field = plane.field
    view = synthetic.orbit_view(35.0, width=200, height=120)
    flat = offscreen.render([plane], view, MethodSettings(method_id=method))
    curved_surface = synthetic.surface(grid_mesh(1, 1), field, scale=SCALE, model="CURVED")
    assert curved_surface.curved is not None and curved_surface.curved.stats()["affine_faces"] == 2
    curved = offscreen.render([curved_surface], view, MethodSettings(method_id=method))
    both = flat.mask & curved.mask
    mismatch = (flat.mask ^ curved.mask).sum() / max(flat.mask.sum(), 1)
    assert mismatch <= 0.002, f"coverage differs on {mismatch:.3%} of the plane's pixels"
    du = np.abs(flat.uv[both] - curved.uv[both]) * np.array([field.width, field.height])
    err = du.max(axis=1)
    print(f"{method}: uv difference p99.9 {np.quantile(err, 0.999):.2e} texel, max {err.max():.2e}")
    assert np.quantile(err, 0.999) <= 1e-3
    depth = np.abs(flat.view_depth[both] - curved.view_depth[both])
    assert np.quantile(depth, 0.999) <= 1e-4


def test_smooth_sphere_shades_with_the_displaced_surface_normal():
    """With a constant height the displaced surface is P + n d: its normal (core/patches) must be the
    shading normal at every hit, within 1 degree on 99% (float32 and the chord's hit position)."""
    raw = np.full((32, 32), 0.75)
    raw[0, 0] = 0.0  # a range, so the shell has a thickness; the constant 0.75 covers all but one cell
    field = heightfield.from_raw(raw, "REPEAT", scale=SCALE)
    surface, result = _render(meshes.uv_sphere(12, 6), np.eye(4), field, "CELLS", elevation=10.0)
    face, x = _hit_points(surface, result)
    s, t, d, ok = patches.invert(surface.curved.patches, face, x)
    pt = patches.evaluate(surface.curved.patches, face, s, t)
    S_s = pt.dP[0] + pt.dn[0] * d[:, None]
    S_t = pt.dP[1] + pt.dn[1] * d[:, None]
    n = np.cross(S_s, S_t)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    n = np.where(np.sum(n * pt.normal, axis=1, keepdims=True) < 0, -n, n)
    shaded = result.normal[result.mask].astype(np.float64)
    shaded /= np.linalg.norm(shaded, axis=1, keepdims=True)
    flat_cell = sample_bilinear(field, pt.uv[:, 0], pt.uv[:, 1]) < 0.7499  # next to the one odd texel
    angle = np.degrees(np.arccos(np.clip(np.sum(n * shaded, axis=1), -1, 1)))[~flat_cell]
    print(f"normal angle p99 {np.quantile(angle, 0.99):.3f} deg, max {angle.max():.3f}")
    assert np.quantile(angle, 0.99) <= 1.0


def test_a_curved_surface_reports_its_faces():
    """What the scene needs: a flat-shaded, planar mesh keeps the affine path (no CurvedShell); a smooth
    sphere is curved face by face, with more chords where its faces bend more."""
    field = _field("smooth_noise", 64)
    flat = synthetic.surface(meshes.capped_cylinder(8, height=0.5), field, scale=SCALE, model="AUTO")
    assert flat.curved is None
    coarse = curved_shell.curved_shell_for(meshes.uv_sphere(12, 6), np.eye(4), (-0.05, 0.05), (64, 64))
    fine = curved_shell.curved_shell_for(meshes.uv_sphere(48, 24), np.eye(4), (-0.05, 0.05), (64, 64))
    assert coarse.stats()["curved_faces"] == coarse.face_count

    # Chords for a ray across one face: the coarse sphere's faces bend more.
    def chords(shell):
        size = np.linalg.norm(shell.patches.position.max(axis=1) - shell.patches.position.min(axis=1), axis=1)
        return np.median(np.ceil(size * shell.chord_constant))

    assert chords(coarse) > chords(fine) >= 1


def test_camera_inside_a_curved_shell_sees_the_surface_from_its_polytopes_back_faces():
    """A camera 0.045 above a smooth sphere (inside its shell, thickness 0.1): rays start inside face
    polytopes, whose back faces start them (no conservative depth there); the hits still lie on the surface."""
    from pixel_displacement.core import camera
    from pixel_displacement.core.records import View

    raw = np.full((32, 32), 0.5)
    raw[0, 0] = 0.0
    field = heightfield.from_raw(raw, "REPEAT", scale=SCALE)  # the surface at d = 0: the camera is above it
    surface = synthetic.surface(meshes.uv_sphere(32, 16), field, scale=SCALE, model="AUTO")
    eye = np.array([1.045, 0.0, 0.0])
    view = View(
        camera.look_at(eye, (0.9, 0.6, 0.0), up=(0.0, 0.0, 1.0)),
        camera.perspective(70.0, 16 / 9, 0.001, 100.0),
        160,
        90,
    )
    result = offscreen.render([surface], view, MethodSettings(method_id="CELLS"))
    assert result.mask.mean() > 0.2, "the sphere's surface should fill much of the view"
    face, x = _hit_points(surface, result)
    s, t, d, ok = patches.invert(surface.curved.patches, face, x)
    error = np.abs(d - 0.0) / (surface.curved.d_range[1] - surface.curved.d_range[0])
    far_from_odd_texel = (
        sample_bilinear(field, *patches.evaluate(surface.curved.patches, face, s, t).uv.T) > 0.4999
    )
    assert np.quantile(error[far_from_odd_texel], 0.995) <= 0.002


def test_flips_mirror_the_rays_motion_on_the_curved_march():
    """Flip tangent / bitangent change the curved march's hits (the ray's motion across the surface is
    mirrored about its entry into the face's polytope), and every flipped hit is finite."""
    field = _field("bricks")
    surface = synthetic.surface(meshes.uv_sphere(16, 8), field, scale=SCALE, model="AUTO")
    view = synthetic.orbit_view(20.0, width=120, height=68, distance=3.6)
    plain = offscreen.render([surface], view, MethodSettings(method_id="CELLS"))
    flipped = offscreen.render([surface], view, MethodSettings(method_id="CELLS", flip_u=True, flip_v=True))
    both = plain.mask & flipped.mask
    moved = np.abs(plain.uv[both] - flipped.uv[both]).max(axis=1) * field.width
    assert np.mean(moved > 0.5) > 0.05, "flipping should move hits on a grazing sphere"
    assert np.isfinite(flipped.uv[flipped.mask]).all()


def test_the_curved_march_counts_its_fragments_and_a_closed_mesh_draws_no_floors(monkeypatch):
    """The counting permutation (ShaderSpec.count_fragments) sees every fragment the march runs: each covered
    pixel has at least one fragment with a hit, and hits only where the march draws.  On a closed sphere seen
    from outside, leaving the polytopes' floors out (curved_shell.floor_triangles) draws the same image with
    fewer fragments: a ray enters a floor only from under every sheet."""
    from pixel_displacement.render import passes

    field = _field("bricks")
    surface = synthetic.surface(meshes.uv_sphere(16, 8), field, scale=SCALE, model="AUTO")
    assert curved_shell.is_closed(surface.curved)
    floors = curved_shell.floor_triangles(surface.curved)
    assert surface.curved.face_count <= floors.sum() <= 2 * surface.curved.face_count  # 1 or 2 per polytope
    view = synthetic.orbit_view(30.0, width=160, height=90, distance=3.6)
    settings = MethodSettings(method_id="CELLS")
    without = offscreen.render([surface], view, settings)
    counts = offscreen.curved_fragment_counts([surface], view, settings)
    ran, searched, hits, chords = (counts[..., i] for i in range(4))
    assert (hits[without.mask] >= 1).all() and (hits[~without.mask] == 0).all()
    assert (ran >= searched).all() and (searched >= hits).all() and (chords[hits > 0] >= 1).all()

    monkeypatch.setattr(passes.curved_shell, "is_closed", lambda shell: False)
    with_floors = offscreen.render([surface], view, settings)
    counts_floors = offscreen.curved_fragment_counts([surface], view, settings)
    assert (with_floors.mask == without.mask).all()
    same = without.mask
    assert np.abs(with_floors.view_depth[same] - without.view_depth[same]).max() <= 1e-6
    assert counts_floors[..., 0].sum() > 1.2 * ran.sum()


def test_the_curved_march_fades_to_normal_mapping_with_distance():
    """Fade to normal mapping (MethodSettings.fade_distance) on the curved march, as on the flat one: past the
    distance every hit lies on the base sheet (displacement 0 at midlevel 0.5), within 0.2% of the range (the
    chords' tolerance); far beyond the object the image is the unfaded one; in the last fifth of the distance
    the hit lies between the relief's and the base sheet's."""
    field = _field("bricks")
    surface = synthetic.surface(meshes.uv_sphere(16, 8), field, scale=SCALE, model="AUTO")
    view = synthetic.orbit_view(30.0, width=160, height=90, distance=3.6)
    plain = offscreen.render([surface], view, MethodSettings(method_id="CELLS"))
    far = offscreen.render([surface], view, MethodSettings(method_id="CELLS", fade_distance=100.0))
    assert (far.mask == plain.mask).all()
    assert np.abs(far.view_depth[plain.mask] - plain.view_depth[plain.mask]).max() <= 1e-6

    faded = offscreen.render([surface], view, MethodSettings(method_id="CELLS", fade_distance=1.0))
    d_lo, d_hi = surface.curved.d_range
    face, x = _hit_points(surface, faded)
    _s, _t, d, ok = patches.invert(surface.curved.patches, face, x)
    assert ok.mean() > 0.999 and faded.mask.mean() > 0.05
    base = np.abs(d) / (d_hi - d_lo)
    print(f"faded: base-sheet error p99.5 {np.quantile(base, 0.995):.2e}")
    assert np.quantile(base, 0.995) <= 0.002

    # The band: the nearest hits at 3.6 - 1 = 2.6, the fade's last fifth from 0.8 of its distance.
    band = offscreen.render([surface], view, MethodSettings(method_id="CELLS", fade_distance=3.2))
    both = band.mask & plain.mask & faded.mask
    lo = np.minimum(plain.view_depth[both], faded.view_depth[both]) - 1e-4
    hi = np.maximum(plain.view_depth[both], faded.view_depth[both]) + 1e-4
    inside = (band.view_depth[both] >= lo) & (band.view_depth[both] <= hi)
    assert inside.mean() > 0.99
    moved = np.abs(band.view_depth[both] - plain.view_depth[both]) > 1e-4
    assert moved.mean() > 0.1, "part of the sphere lies in the fade's band"
