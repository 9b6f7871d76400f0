# SPDX-License-Identifier: GPL-3.0-or-later
"""Both sides of every sheet on the curved march: an open mesh's displaced sheets are met from below where a
ray reaches them from under, as Cycles renders them (Backface Culling off), against the curved numpy
reference taught the same rule (core/curved_reference.first_hits(back_sides=True), which CurvedSurface takes
on open meshes as the GPU does).

Scenes: an open tube seen from inside (every hit on a sheet's back side, across the tube's UV seam, where
the march tells a seam's step from rays under both sheets by the face across the edge), a single bent
sheet seen from below (all back) and from above (all front), and a closed sphere seen from inside its
solid.  Bounds as tests/test_curved_accuracy.py states them for the front side (the same chords and walks,
the from-below walk the mirror of the exact cell walk), and issue 19's for any mesh: pixels off by more
than 10% of the range <= 0.05% of the covered ones (measured: 0 on all four)."""

from __future__ import annotations

import numpy as np
import pytest
from pixel_displacement.core import (
    camera,
    curved_reference,
    curved_shell,
    height_maps,
    heightfield,
    meshes,
    metrics,
)
from pixel_displacement.core.records import MethodSettings, View
from pixel_displacement.render import offscreen, synthetic

pytestmark = pytest.mark.usefixtures("gpu_info")

SCALE = 0.1


def _scenes():
    wide = camera.perspective(60.0, 16 / 9, 0.05, 100.0)
    return {
        "tube_from_inside": (
            meshes.open_tube(),
            View(camera.look_at((-1.6, 0.12, 0.05), (1.0, 0.0, 0.0), up=(0, 0, 1)), wide, 160, 90),
        ),
        "sheet_from_below": (
            meshes.bent_sheet(),
            View(
                camera.look_at((0.3, -0.4, -2.2), (0.0, 0.0, -0.3), up=(0, 1, 0)),
                camera.perspective(50.0, 16 / 9, 0.05, 100.0),
                160,
                90,
            ),
        ),
        "sheet_from_above": (
            meshes.bent_sheet(),
            synthetic.orbit_view(30.0, width=160, height=90, distance=3.6),
        ),
        # A closed mesh from inside its solid: the camera in the shell's bounds draws back sides too.
        "sphere_from_inside": (
            meshes.uv_sphere(32, 16),
            View(
                camera.look_at((0.2, -0.1, 0.1), (1.0, 0.5, 0.3), up=(0, 0, 1)),
                camera.perspective(70.0, 16 / 9, 0.05, 100.0),
                160,
                90,
            ),
        ),
    }


SCENES = _scenes()


@pytest.mark.parametrize("name", list(SCENES))
@pytest.mark.parametrize("method", ["CELLS", "MAXMIP"])
def test_both_sides_of_the_sheets_where_rays_meet_them(name, method):
    mesh, view = SCENES[name]
    field = heightfield.from_raw(height_maps.make("smooth_noise", 128), "REPEAT", scale=SCALE)
    surface = synthetic.surface(mesh, field, scale=SCALE, model="AUTO")
    closed = name == "sphere_from_inside"
    assert surface.curved is not None and curved_shell.is_closed(surface.curved) == closed
    d_lo, d_hi = surface.curved.d_range
    # A closed mesh's reference takes back sides where asked (the GPU: with the camera in the shell's bounds).
    both_sides = curved_reference.CurvedSurface(
        surface.curved.patches, field, d_lo, d_hi, True if closed else None
    )
    assert both_sides.shows_back_sides()
    ref = curved_reference.reference_view(
        both_sides, view.view_matrix, view.projection, view.width, view.height
    )
    front = curved_reference.reference_view(
        curved_reference.CurvedSurface(surface.curved.patches, field, d_lo, d_hi, back_sides=False),
        view.view_matrix,
        view.projection,
        view.width,
        view.height,
    )
    result = offscreen.render([surface], view, MethodSettings(method_id=method))
    covered = int(ref.mask.sum())
    assert covered > 1000, "the sheet should fill part of the view"
    if name == "sheet_from_above":
        assert (front.mask == ref.mask).all()  # from above every hit is on the front side
    else:
        assert front.mask.sum() < 0.01 * covered  # the sheets are seen from below: only their back sides
        # The shading normal faces the viewer, as on the front side.
        to_eye = -np.asarray(camera.pixel_rays(view.view_matrix, view.projection, view.width, view.height)[1])
        facing = np.sum(result.normal[result.mask] * to_eye[result.mask], axis=-1) > 0
        assert facing.mean() > 0.95
    both = result.mask & ref.mask
    mismatch = int((result.mask ^ ref.mask).sum())
    err = metrics.uv_error_texels(result.uv[both], ref.uv[both], (field.width, field.height), field.wrap)
    depth = np.abs(result.view_depth[both] - ref.depth[both]) / (d_hi - d_lo)
    print(
        f"{name} {method}: covered {covered}, mismatch {mismatch}, uv p99 {np.quantile(err, 0.99):.4f}, "
        f"depth p99 {np.quantile(depth, 0.99):.2e}, off > 10% {np.mean(depth > 0.1):.3%}"
    )
    assert mismatch / covered <= 0.005
    assert np.quantile(err, 0.99) <= 0.1
    assert np.quantile(depth, 0.99) <= 0.005
    assert np.mean(depth > 0.1) <= 0.0005
