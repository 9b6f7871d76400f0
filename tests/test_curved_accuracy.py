# SPDX-License-Identifier: GPL-3.0-or-later
"""The GPU's curved march against the exact curved numpy reference (core/curved_reference.py).

The reference follows core/patches.py's surface exactly (chords within 1e-4
texel and 1e-6 in z, an exact cell walk per chord); the GPU follows it in
chords within curved_shell's tolerances (0.1 texel in uv, 0.05% of the range
in z), in float32.  The scenes use a tiling height image on a torus and a
sphere, whose UV seams are continuous in height except at the sphere's pole
fans, where both fill the seam's step as Cycles stitches it.
"""

from __future__ import annotations

import numpy as np
import pytest
from pixel_displacement.core import height_maps, heightfield, meshes, metrics
from pixel_displacement.core.records import MethodSettings
from pixel_displacement.render import accuracy, offscreen, synthetic

pytestmark = pytest.mark.usefixtures("gpu_info")

SCALE = 0.1


@pytest.mark.parametrize("mesh_name", ["torus", "sphere_32x16"])
@pytest.mark.parametrize("method", ["CELLS", "MAXMIP", "INTERVAL"])
def test_exact_methods_match_the_curved_reference(mesh_name, method):
    mesh = meshes.torus() if mesh_name == "torus" else meshes.uv_sphere(32, 16)
    field = heightfield.from_raw(height_maps.make("bricks", 128), "REPEAT", scale=SCALE)
    surface = synthetic.surface(mesh, field, scale=SCALE, model="AUTO")
    view = synthetic.orbit_view(30.0, width=160, height=90, distance=3.6)
    result = offscreen.render([surface], view, MethodSettings(method_id=method))
    ref = accuracy.curved_view([surface], view)[0]
    both = result.mask & ref.mask
    only_gpu = int((result.mask & ~ref.mask).sum())
    only_ref = int((ref.mask & ~result.mask).sum())
    err = metrics.uv_error_texels(result.uv[both], ref.uv[both], (field.width, field.height), field.wrap)
    depth = np.abs(result.view_depth[both] - ref.depth[both]) / (
        surface.curved.d_range[1] - surface.curved.d_range[0]
    )
    print(
        f"{mesh_name} {method}: hits {int(both.sum())}, only GPU {only_gpu}, only reference {only_ref}, "
        f"uv p99 {np.quantile(err, 0.99):.4f} texel, wrong (>1 texel) {np.mean(err > 1.0):.3%}, "
        f"depth p99 {np.quantile(depth, 0.99):.2e} of the range"
    )
    covered = max(int(ref.mask.sum()), 1)
    # Bounds: the chords' 0.1-texel uv tolerance (the p99; measured 0.005-0.012), a pixel on a silhouette or brick
    # edge where float32 and the chord tolerance tip the hit to the other side (wrong hits and coverage, 0.5%;
    # measured 0-1 pixel), depth 0.5% of the range: on the bricks' steep bevels a 0.01-texel uv shift moves the
    # hit along the wall (measured p99 0.08-0.2%).
    assert (only_gpu + only_ref) / covered <= 0.005
    assert np.quantile(err, 0.99) <= 0.1
    assert np.mean(err > 1.0) <= 0.005
    assert np.quantile(depth, 0.99) <= 0.005


def test_the_shared_evaluation_judges_curved_surfaces_against_the_curved_reference():
    """render/accuracy (the tests', the benchmark's and the debug view's judge) takes the curved reference for
    curved surfaces and the flat one for flat surfaces in the same view: a sphere resting on a plane."""

    field = heightfield.from_raw(height_maps.make("smooth_noise", 64), "REPEAT", scale=SCALE)
    sphere = synthetic.surface(
        meshes.uv_sphere(16, 8),
        field,
        scale=SCALE,
        model="AUTO",
        matrix_world=np.diag([0.6, 0.6, 0.6, 1.0]),
        name="sphere",
    )
    plane = synthetic.plane("bricks", 64)
    plane = synthetic.surface(
        plane_mesh(),
        plane.field,
        scale=SCALE,
        name="plane",
        matrix_world=_translate(0.0, 0.0, -0.65),
        id_offset=sphere.shell.map_count,
    )
    view = synthetic.orbit_view(25.0, width=120, height=68, distance=3.0)
    ev = accuracy.evaluate_view([sphere, plane], view, MethodSettings(method_id="CELLS"))
    on_sphere = ev.reference.mask & (ev.reference.surface_index == 0)
    on_plane = ev.reference.mask & (ev.reference.surface_index == 1)
    assert on_sphere.sum() > 300 and on_plane.sum() > 300
    m = ev.metrics
    print({k: m[k] for k in ("hole_rate", "wrong_hit_rate")}, m["uv_error_texels"])
    assert m["uv_error_texels"]["p99"] <= 0.05
    assert m["hole_rate"] <= 0.002 and m["wrong_hit_rate"] <= 0.002


def plane_mesh():
    from pixel_displacement.core.shell import grid_mesh

    return grid_mesh(1, 1, size=(4.0, 4.0))


def _translate(x: float, y: float, z: float) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = (x, y, z)
    return m
