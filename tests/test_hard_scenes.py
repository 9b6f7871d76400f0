# SPDX-License-Identifier: GPL-3.0-or-later
"""Hard scenes x every method: finite buffers, exact methods exact, intervals conservative,
approximate methods within their documented (measured) quality.

The scenes are in hard_scenes.py.  Each (scene, method) pair is one test so a
failure names both; the exact reference of a scene is traced once and shared.
"""

from __future__ import annotations

from functools import lru_cache

import hard_scenes
import numpy as np
import pytest
from pixel_displacement.core import camera as camera_mod
from pixel_displacement.core import methods, rays
from pixel_displacement.core.records import MethodSettings
from pixel_displacement.render import accuracy

pytestmark = pytest.mark.compat  # Blender 4.5 runs these too (make test: -m compat)


def _variants() -> dict[str, MethodSettings]:
    out = {
        m.id: MethodSettings(method_id=m.id, steps=m.steps or 16, refine=m.refine) for m in methods.METHODS
    }
    for inner in ("CELLS", "SECANT", "MAXMIP"):
        for bounds in ("PYRAMID", "NONE"):
            steps = methods.method(inner).steps
            out[f"INTERVAL+{inner}/{bounds}"] = MethodSettings(
                method_id="INTERVAL", inner=inner, bounds=bounds, steps=steps, refine=4
            )
    out["INTERVAL+CELLS_MAXMIP/PYRAMID"] = MethodSettings(
        method_id="INTERVAL", inner="CELLS_MAXMIP", steps=256
    )
    return out


VARIANTS = _variants()

# Exact by construction (analytic leaf test, conservative bounds): any hole, extra hit or wrong hit
# is a bug, so none is allowed.  Measured on llvmpipe over every hard scene: no hole, extra or wrong
# hit, uv error at most 1e-3 texel, height error < 1e-4.  (distant_minification used to lose 1 of
# 678 pixels, a ray whose exact hit is 0.2 texel before it leaves the UV domain, judged along a ray
# rebuilt from the hit in float32; the march now stores its ray origin exactly.)
EXACT_VARIANTS = (
    "MAXMIP",
    "CELLS",
    "CELLS_MAXMIP",
    "INTERVAL+MAXMIP/PYRAMID",
    "INTERVAL+CELLS/PYRAMID",
    "INTERVAL+CELLS_MAXMIP/PYRAMID",
)
EXACT_BOUND = {"hole_rate": 0.0, "extra_rate": 0.0, "wrong_hit_rate": 0.0, "uv_max": 1e-3, "z_max": 1e-4}

# The interval grid's PYRAMID bound must contain the exact hit height of every pixel that searched
# inside it.  Pass 1 works in float32 on z in [0, 1]; measured violations were <= 0 (none).
INTERVAL_Z_TOLERANCE = 1e-5

# The documented quality of the approximate methods on these hard scenes (64x48, default steps of
# the catalogue): the worst rate over all hard scenes, measured on llvmpipe, with margin
# (x1.25 + 0.02, at most 1).  The parallax family does no search: it always reports a hit, so it
# never has holes, but almost every hit is wrong at grazing angles (a wrong-hit bound of ~1 is
# its honest quality).  Measured worst cases:
#   LINEAR holes 0.044 (scale_huge), wrong 0.71 (thin_1000x37)
#   BINARY holes 0.45 (scale_huge), wrong 0.94; SECANT/RELIEF/POM holes 0.092, wrong 0.80-0.83
#   SPHERE extra 0.20, wrong 0.17; CONE extra 0.11, wrong 0.81; RELAXED_CONE holes 0.17, wrong 0.64
#   INTERVAL+SECANT holes 0.096, wrong 0.80; INTERVAL+MAXMIP/NONE holes 0.048, wrong 0.44
APPROX_BOUND = {
    "BUMP": {"hole_rate": 0.0, "extra_rate": 0.72, "wrong_hit_rate": 1.0},
    "PARALLAX": {"hole_rate": 0.0, "extra_rate": 0.72, "wrong_hit_rate": 1.0},
    "OFFSET_LIMIT": {"hole_rate": 0.0, "extra_rate": 0.72, "wrong_hit_rate": 1.0},
    "ITERATIVE_PARALLAX": {"hole_rate": 0.0, "extra_rate": 0.72, "wrong_hit_rate": 1.0},
    "LINEAR": {"hole_rate": 0.075, "extra_rate": 0.02, "wrong_hit_rate": 0.91},
    "BINARY": {"hole_rate": 0.59, "extra_rate": 0.02, "wrong_hit_rate": 1.0},
    "SECANT": {"hole_rate": 0.135, "extra_rate": 0.02, "wrong_hit_rate": 1.0},
    "RELIEF": {"hole_rate": 0.135, "extra_rate": 0.02, "wrong_hit_rate": 1.0},
    "POM": {"hole_rate": 0.135, "extra_rate": 0.02, "wrong_hit_rate": 1.0},
    "SPHERE": {"hole_rate": 0.02, "extra_rate": 0.27, "wrong_hit_rate": 0.24},
    "CONE": {"hole_rate": 0.02, "extra_rate": 0.16, "wrong_hit_rate": 1.0},
    "RELAXED_CONE": {"hole_rate": 0.23, "extra_rate": 0.02, "wrong_hit_rate": 0.82},
    "INTERVAL+SECANT/PYRAMID": {"hole_rate": 0.14, "extra_rate": 0.02, "wrong_hit_rate": 1.0},
    "INTERVAL+SECANT/NONE": {"hole_rate": 0.14, "extra_rate": 0.045, "wrong_hit_rate": 0.93},
    "INTERVAL+MAXMIP/NONE": {"hole_rate": 0.08, "extra_rate": 0.065, "wrong_hit_rate": 0.57},
    "INTERVAL+CELLS/NONE": {
        "hole_rate": 0.08,
        "extra_rate": 0.105,
        "wrong_hit_rate": 0.57,
    },  # extra 0.067 (orthographic_grazing)
}


@lru_cache(maxsize=8)
def _scene(name: str) -> hard_scenes.HardScene:
    return hard_scenes.build(name)


@lru_cache(maxsize=8)
def _reference(name: str):
    sc = _scene(name)
    return accuracy.reference(sc.surfaces, sc.view, MethodSettings(flip_u=sc.flip_u, flip_v=sc.flip_v))


def interval_violation(result, ref, block: int) -> float:
    """Largest distance (in z) of a reference hit outside its block's [z_far, z_near]; -inf if none checked."""
    ys, xs = np.nonzero(result.used_interval & ref.mask)
    if ys.size == 0:
        return -np.inf
    blk = result.intervals[ys // block, xs // block]
    z = ref.z[ys, xs]
    return float(np.max(np.maximum(z - blk[:, 0], blk[:, 1] - z)))


def _describe(metrics: dict) -> str:
    keys = ("reference_hits", "holes", "extra", "wrong_hits", "hole_rate", "extra_rate", "wrong_hit_rate")
    return (
        ", ".join(f"{k}={metrics[k]:.4g}" for k in keys) + f", uv_error_texels={metrics['uv_error_texels']}"
    )


def check_method_on_scene(scene_name: str, variant: str, record=None) -> dict:
    sc = _scene(scene_name)
    settings = VARIANTS[variant].with_(flip_u=sc.flip_u, flip_v=sc.flip_v)
    # The reference traces each pixel in the map the method hit in (evaluate_view's own reference), so
    # float differences between the two triangles' maps of one plane are not counted as errors.
    ev = accuracy.evaluate_view(sc.surfaces, sc.view, settings)
    m = ev.metrics
    if record is not None:
        record("metrics", _describe(m))
    where = f"{scene_name} / {variant}: {_describe(m)}"
    for name, buf in ev.result.float_buffers().items():
        bad = int((~np.isfinite(buf)).sum())
        assert bad == 0, f"{where}: {bad} NaN/Inf values in the {name} buffer"
    assert m["finite"], where
    # No walk may run out of iterations on these scenes (a budget end is a counted miss, never a hit).
    assert m["budget_ends"] == 0, f"{where}: {m['budget_ends']} pixels ran out of iterations"
    if variant in EXACT_VARIANTS:
        for key in ("hole_rate", "extra_rate", "wrong_hit_rate"):
            assert m[key] <= EXACT_BOUND[key], (
                f"{where}: {key} above the exact methods' bound {EXACT_BOUND[key]}"
            )
        assert m["uv_error_texels"]["max"] <= EXACT_BOUND["uv_max"], where
        assert m["height_error"]["max"] <= EXACT_BOUND["z_max"], where
    else:
        bound = APPROX_BOUND.get(variant)
        assert bound is not None, (
            f"{variant} has no documented quality bound on the hard scenes: measure it "
            "(tests/test_hard_scenes.py APPROX_BOUND) and state it"
        )
        for key, limit in bound.items():
            assert m[key] <= limit, f"{where}: {key} above {variant}'s documented bound {limit}"
    if settings.uses_interval and settings.bounds == "PYRAMID":
        v = interval_violation(ev.result, ev.reference, settings.block)
        assert v <= INTERVAL_Z_TOLERANCE, (
            f"{where}: a reference hit lies {v:.3g} outside its block's interval"
        )
    return m


@pytest.mark.parametrize("variant", list(VARIANTS))
@pytest.mark.parametrize("scene_name", hard_scenes.NAMES)
def test_hard_scene(gpu_info, scene_name, variant, record_property):
    check_method_on_scene(scene_name, variant, record_property)


def test_every_hard_scene_shows_the_surface(gpu_info):
    """A scene the reference sees nothing of tests nothing; camera_inside_shell is checked apart."""
    empty = [
        n
        for n in hard_scenes.NAMES
        if n not in ("camera_inside_shell", "flip_both_off_axis") and int(_reference(n).mask.sum()) < 50
    ]
    assert not empty, f"hard scenes with (almost) no reference hits: {empty}"


def planar_truth(scene_name: str) -> np.ndarray:
    """Reference hits of every pixel traced in the plane's single texture map, independently of which
    shell face (if any) the GPU rasterised: the ground truth for coverage on flat, uniformly mapped planes."""
    sc = _scene(scene_name)
    s = sc.surfaces[0]
    v = sc.view
    origin, direction = camera_mod.pixel_rays(v.view_matrix, v.projection, v.width, v.height)
    tr = rays.texture_rays(
        origin.reshape(-1, 3),
        direction.reshape(-1, 3),
        s.shell.map_tex_from_world[0],
        uv_domain=s.shell.uv_domain,
    )
    # Rays from a camera inside the shell start at the camera: keep only those the camera sees forward.
    return rays.reference_hits(s.field, tr).hit.reshape(v.height, v.width)


# Regressions fixed by the shell's floor, which starts rays where the cap cannot:
# - near_plane_cuts_shell (eye distance 0.6, near 0.55, shell 0.3 thick): 1369 of 1848 visible pixels
#   used to be missing where the near plane clipped the cap away;
# - camera_inside_shell: the cap and walls are back faces from inside, and the whole surface used to
#   disappear.
@pytest.mark.parametrize("name", ["near_plane_cuts_shell", "camera_inside_shell"])
def test_rays_starting_inside_the_shell_lose_no_pixel(gpu_info, name):
    truth = planar_truth(name)
    sc = _scene(name)
    result = accuracy.evaluate_view(sc.surfaces, sc.view, VARIANTS["MAXMIP"], _reference(name))
    holes = int((truth & ~result.result.mask).sum())
    assert truth.sum() > 100
    assert holes <= 0.002 * truth.sum(), f"{holes} of {int(truth.sum())} visible pixels missing"


def test_flip_mirrors_about_the_entry_point(gpu_info):
    """With both flips, the plane must still show wherever the unflipped plane shows (the flips used to
    mirror the ray about the camera's (u, v), so an off-axis camera saw nothing; fixed in c561f1d)."""
    sc = _scene("flip_both_off_axis")
    plain = accuracy.evaluate_view(sc.surfaces, sc.view, VARIANTS["MAXMIP"]).result.mask
    flipped = accuracy.evaluate_view(sc.surfaces, sc.view, VARIANTS["MAXMIP"].with_(flip_u=True, flip_v=True))
    assert plain.sum() > 100
    assert flipped.result.mask.sum() >= 0.9 * plain.sum(), (
        f"flipped view drew {int(flipped.result.mask.sum())} of {int(plain.sum())} pixels"
    )
