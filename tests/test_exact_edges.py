# SPDX-License-Identifier: GPL-3.0-or-later
"""The exact walks on maps with unit steps between neighbouring texels, on the real GPU.

Where neighbouring texels differ by the whole range (a checker of single
texels: every cell a saddle, every cell edge a ridge or a valley) the surface
height moves by a whole range per cell, so a float32 rounding of the ray's
cell coordinate of 3e-5 cell (a 512 map) moves it by as much, and a ray that
grazes a ridge at a cell edge within that distance hits there instead of
several texels later.  The exact claim (README, "Accuracy") must hold here
too: within 1e-3 texel on at least 99.9% of the pixels both hit, no holes, no
extra and no wrong hits, judged against the float64 reference traced along
the very rays the shader searched (stored exactly, not rebuilt from the hit).

Measured before the fix (cell coordinates formed absolutely, the leaf patch
extrapolated across an edge the nudge had crossed early, the traced ray
rebuilt as hit - t d in float32, a segment's rounded end past the cell's
edge extrapolating the patch over the ridge), on these views: 1 to 6 wrong
hits of 2 to 23 texels per view, every exact method alike; after: none.
Over both maps at 10, 20, 30 and 60 degrees and azimuths -80, -90 and -45
(1.26 million pixels per method) one pixel remains (20 degrees, azimuth -80,
a ray entering through the shell's wall): it hits where its ray passes 9e-8
above the surface, 1.5 float32 ulps of its height, as exact as float32 gets.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest
from pixel_displacement.core import camera, evaluate, height_maps, heightfield
from pixel_displacement.core import shell as shell_mod
from pixel_displacement.render import accuracy, gpu_resources
from pixel_displacement.render.passes import MethodSettings, Surface, View

pytestmark = pytest.mark.compat  # Blender 4.5 runs these too (make test: -m compat)

WIDTH, HEIGHT = 480, 270  # the benchmark's accuracy resolution: enough pixels graze a ridge
# The exact methods' bound (tests/test_renderer_accuracy.py EXACT): uv error within 1e-3 texel on 99.9%.
EXACT_UV_TEXELS, EXACT_FRACTION = 1e-3, 99.9

EXACT_VARIANTS = {
    "CELLS": MethodSettings(method_id="CELLS"),
    "MAXMIP": MethodSettings(method_id="MAXMIP"),
    "INTERVAL+CELLS": MethodSettings(method_id="INTERVAL", inner="CELLS"),
    "INTERVAL+MAXMIP": MethodSettings(method_id="INTERVAL", inner="MAXMIP"),
    "INTERVAL+CELLS_MAXMIP": MethodSettings(method_id="INTERVAL", inner="CELLS_MAXMIP"),
}

# (map, elevation, azimuth): the views that showed wrong hits before the fix.
VIEWS = [
    ("checker512x512", 10.0, -90.0),
    ("checker512x512", 20.0, -90.0),
    ("checker512x512", 30.0, -80.0),  # max-mip's segment end past a ridge edge, fixed last
    ("checker512x512", 60.0, -45.0),
    ("checker1024x128", 20.0, -45.0),
    ("checker1024x128", 60.0, -80.0),
]

MAPS = {
    "checker512x512": lambda: height_maps.checker(512, 512),  # every neighbour one whole range away
    "checker1024x128": lambda: height_maps.checker(1024, 128),  # squares of 8 texels: cliffs one cell wide
}


@lru_cache(maxsize=4)
def _surface(name: str) -> Surface:
    field = heightfield.from_raw(MAPS[name](), "REPEAT")
    depth = 0.1
    shell = shell_mod.build_shell(shell_mod.grid_mesh(1, 1), np.eye(4), field.displacement_range(0.5, depth))
    base_z = field.z_of_displacement(0.0, 0.5, depth)
    return Surface(
        name,
        shell,
        field,
        base_z,
        gpu_resources.shell_key(shell),
        gpu_resources.height_key(field),
        wrap_domain=shell.has_boundary,
    )


def _view(elevation: float, azimuth: float) -> View:
    eye = camera.orbit_eye((0.0, 0.0, 0.0), 2.2, elevation, azimuth)
    return View(
        camera.look_at(eye, (0.0, 0.0, 0.0)),
        camera.perspective(45.0, WIDTH / HEIGHT, 0.1, 100.0),
        WIDTH,
        HEIGHT,
    )


@pytest.mark.parametrize("variant", list(EXACT_VARIANTS))
@pytest.mark.parametrize("map_name, elevation, azimuth", VIEWS)
def test_exact_walks_are_watertight_at_cell_edges(gpu_info, map_name, elevation, azimuth, variant):
    surface = _surface(map_name)
    ev = accuracy.evaluate_view([surface], _view(elevation, azimuth), EXACT_VARIANTS[variant])
    m = ev.metrics
    both = ev.result.mask & ev.reference.mask
    errors = evaluate.uv_error_texels(ev.result.uv[both], ev.reference.uv[both], surface.field)
    where = (
        f"{variant} on {map_name} at {elevation:g} deg, azimuth {azimuth:g}: holes {m['holes']} "
        f"extra {m['extra']} wrong {m['wrong_hits']} of {m['reference_hits']}, "
        f"uv max {m['uv_error_texels']['max']:.3g}"
    )
    assert m["reference_hits"] > 20000, where
    assert m["holes"] == 0 and m["extra"] == 0 and m["wrong_hits"] == 0, where
    assert np.percentile(errors, EXACT_FRACTION) <= EXACT_UV_TEXELS, where
