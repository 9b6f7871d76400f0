# SPDX-License-Identifier: GPL-3.0-or-later
"""Property-based: random height maps, cameras and settings; MAXMIP and the interval grid
(+MAXMIP, PYRAMID bounds) against the exact reference.  Profiles in hypothesis_profiles.py."""

from __future__ import annotations

import hypothesis_profiles  # noqa: F401  (loads the ci/long profile)
import numpy as np
import pytest
from hard_scenes import orbit_view, surface
from hypothesis import given
from hypothesis import strategies as st
from pixel_displacement.core import shell as shell_mod
from pixel_displacement.core.records import MethodSettings
from pixel_displacement.render import accuracy
from test_hard_scenes import EXACT_BOUND, INTERVAL_Z_TOLERANCE, interval_violation

W, H = 48, 36


@st.composite
def scenes(draw):
    rows = draw(st.integers(8, 64))
    cols = draw(st.integers(8, 64))
    seed = draw(st.integers(0, 2**31 - 1))
    kind = draw(st.sampled_from(["noise", "binary", "smooth"]))
    wrap = draw(st.sampled_from(["REPEAT", "EXTEND", "CLIP"]))
    magnitude = draw(st.floats(1e-3, 1.5))
    scale = magnitude * draw(st.sampled_from([1.0, -1.0]))
    midlevel = draw(st.sampled_from([0.0, 0.5, 1.0]))
    elevation = draw(st.floats(2.0, 89.0))
    azimuth = draw(st.floats(0.0, 360.0))
    distance = draw(st.floats(2.0, 8.0))
    ortho = draw(st.sampled_from([None, 2.5]))
    block = draw(st.sampled_from([2, 4, 8]))
    # Plain parameters, so a falsifying example prints readably; build() turns them into a scene.
    return dict(
        rows=rows,
        cols=cols,
        seed=seed,
        kind=kind,
        wrap=wrap,
        scale=scale,
        midlevel=midlevel,
        elevation=elevation,
        azimuth=azimuth,
        distance=distance,
        ortho=ortho,
        block=block,
    )


def build(p: dict):
    rng = np.random.default_rng(p["seed"])
    shape = (p["rows"], p["cols"])
    if p["kind"] == "noise":
        raw = rng.random(shape)
    elif p["kind"] == "binary":  # exact 0/1 cliffs
        raw = (rng.random(shape) < 0.3).astype(np.float64)
    else:
        raw = np.cumsum(np.cumsum(rng.normal(size=shape), 0), 1)
    # At low elevations and thick shells the eye can be inside the shell (rays start on its floor).
    distance = p["distance"]
    view = orbit_view(distance, p["elevation"], p["azimuth"], ortho=p["ortho"], width=W, height=H, far=1000.0)
    surf = surface(
        "random", shell_mod.grid_mesh(1, 1), raw, wrap=p["wrap"], scale=p["scale"], midlevel=p["midlevel"]
    )
    return surf, view, p["block"]


def _check(surf, view, settings):
    ev = accuracy.evaluate_view([surf], view, settings)
    m = ev.metrics
    where = (
        f"{settings.label()}: holes={m['holes']} extra={m['extra']} wrong={m['wrong_hits']} "
        f"of {m['reference_hits']}, uv={m['uv_error_texels']}"
    )
    assert m["finite"], where
    # The exact methods' documented bound (test_hard_scenes.EXACT_BOUND: none), with one pixel allowed:
    # random 0/1 cliffs at random angles can graze a ridge within float32 rounding of the travel, the
    # residual the README states (Accuracy, "Cell edges": 1 pixel in 1.26 million).
    n = max(m["reference_hits"], 1)
    for key, count in (("hole_rate", "holes"), ("extra_rate", "extra"), ("wrong_hit_rate", "wrong_hits")):
        assert m[count] <= max(1, EXACT_BOUND[key] * n), where
    return ev


@given(scenes())
def test_maxmip_matches_the_reference(gpu_info, scene):
    surf, view, _ = build(scene)
    _check(surf, view, MethodSettings(method_id="MAXMIP", steps=256))


@given(scenes())
def test_interval_grid_is_conservative_and_exact_with_maxmip(gpu_info, scene):
    surf, view, block = build(scene)
    settings = MethodSettings(method_id="INTERVAL", inner="MAXMIP", bounds="PYRAMID", block=block, steps=256)
    ev = _check(surf, view, settings)
    v = interval_violation(ev.result, ev.reference, block)
    assert v <= INTERVAL_Z_TOLERANCE, (
        f"a reference hit lies {v:.3g} outside its block's interval (block {block})"
    )


# Falsifying examples found by the long profile (elevation 2..89), kept as regression tests.
GRAZING_NPOT_HOLES = {
    "rows": 23,
    "cols": 53,
    "seed": 60409,
    "kind": "smooth",
    "wrap": "REPEAT",
    "scale": -1.0,
    "midlevel": 0.0,
    "elevation": 3.0,
    "azimuth": 0.0,
    "distance": 2.0,
    "ortho": None,
    "block": 2,
}
GRAZING_BINARY_HOLES = {
    "rows": 8,
    "cols": 10,
    "seed": 0,
    "kind": "binary",
    "wrap": "REPEAT",
    "scale": 1.5,
    "midlevel": 0.0,
    "elevation": 2.0,
    "azimuth": 0.0,
    "distance": 2.0,
    "ortho": None,
    "block": 2,
}


def test_maxmip_grazing_npot_repeat(gpu_info):
    """Used to leave 2 of 84 holes: exact walks ran out of their fixed budget, and rays that did not
    descend took a linear search (fixed by per-ray budgets and the exact walk for every direction)."""
    _check(*build(GRAZING_NPOT_HOLES)[:2], MethodSettings(method_id="MAXMIP", steps=256))


def test_maxmip_grazing_binary_repeat(gpu_info):
    _check(*build(GRAZING_BINARY_HOLES)[:2], MethodSettings(method_id="MAXMIP", steps=256))


@pytest.mark.parametrize("inner", ["MAXMIP", "CELLS"])
def test_interval_grid_on_the_grazing_regressions(gpu_info, inner):
    for case in (GRAZING_NPOT_HOLES, GRAZING_BINARY_HOLES):
        surf, view, block = build(case)
        settings = MethodSettings(method_id="INTERVAL", inner=inner, block=block, steps=256)
        ev = _check(surf, view, settings)
        assert interval_violation(ev.result, ev.reference, block) <= INTERVAL_Z_TOLERANCE
