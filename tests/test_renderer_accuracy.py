# SPDX-License-Identifier: GPL-3.0-or-later
"""Every method on the canonical scenes against the exact reference, on the real GPU.

The canonical scenes (render/synthetic.canonical_scenes): a plane seen from
60, 30 and 10 degrees, a tiled and a clamped image, a curved base mesh.  Each
method runs at the catalogue's default quality.  The bounds below are the
methods' documented quality (README, "Accuracy"): exact methods are bounded by
construction (float rounding only); the others by the worst case measured on
these scenes with a margin of about 1.5x, so a regression fails and an
improvement does not.
"""

from __future__ import annotations

import numpy as np
import pytest
from pixel_displacement.core import evaluate, methods
from pixel_displacement.core.records import MethodSettings
from pixel_displacement.render import accuracy, synthetic

pytestmark = pytest.mark.compat  # Blender 4.5 runs these too (make test: -m compat)

# method label -> (p99 uv error in texels, wrong-hit rate, hole rate), worst over the canonical scenes.
# Exact by construction (analytic cell test, conservative skipping): float rounding only.
EXACT = (1e-3, 0.0, 0.0)
BOUNDS = {
    "BUMP": (22.0, 1.0, 0.0),  # no search at all: only its hole rate (none) is a property
    "PARALLAX": (30.0, 1.0, 0.0),
    "OFFSET_LIMIT": (30.0, 1.0, 0.0),
    "ITERATIVE_PARALLAX": (24.0, 0.7, 0.0),
    "LINEAR": (6.0, 0.08, 0.003),
    "BINARY": (21.0, 0.34, 0.08),
    "SECANT": (10.0, 0.042, 0.003),
    "RELIEF": (10.0, 0.042, 0.003),
    "POM": (10.0, 0.045, 0.003),
    "SPHERE": (0.01, 0.002, 0.0),  # safe steps + exact cell test; budget (64) can run out at grazing angles
    "CONE": (0.7, 0.01, 0.0),  # safe, but conservative cones crawl at 10 degrees and exhaust the budget
    "RELAXED_CONE": (14.0, 0.035, 0.01),
    "MAXMIP": EXACT,
    "CELLS": EXACT,
    "INTERVAL:CELLS": EXACT,
    "INTERVAL:SECANT": (7.0, 0.035, 0.002),
    "INTERVAL:POM": (10.0, 0.045, 0.003),
    "INTERVAL:RELIEF": (10.0, 0.042, 0.003),
    "INTERVAL:CONE": (0.7, 0.01, 0.0),
    "INTERVAL:MAXMIP": EXACT,
    "CELLS_MAXMIP": EXACT,
    "INTERVAL:CELLS_MAXMIP": EXACT,
    "INTERVAL:SECANT:NONE": (10.0, 0.10, 0.003),  # the paper's variant: not conservative
}


def settings_under_test() -> dict[str, MethodSettings]:
    out = {}
    for m in methods.METHODS:
        out[m.id] = MethodSettings(method_id=m.id, steps=m.steps or 16, refine=m.refine)
    for inner in ("CELLS", "SECANT", "POM", "RELIEF", "CONE", "MAXMIP", "CELLS_MAXMIP"):
        m = methods.method(inner)
        out[f"INTERVAL:{inner}"] = MethodSettings(
            method_id="INTERVAL", inner=inner, steps=m.steps or 16, refine=m.refine
        )
    out["INTERVAL:SECANT:NONE"] = MethodSettings(
        method_id="INTERVAL", inner="SECANT", bounds="NONE", steps=16, refine=4
    )
    return out


SCENES = synthetic.canonical_scenes()
SETTINGS = settings_under_test()


def test_every_method_and_composition_has_a_bound():
    assert set(BOUNDS) == set(SETTINGS)


@pytest.fixture(scope="module")
def evaluations(gpu_info):
    return {
        (scene, key): (surfaces, accuracy.evaluate_view(surfaces, view, settings))
        for scene, surfaces, view in SCENES
        for key, settings in SETTINGS.items()
    }


def exact_errors(surfaces, ev: accuracy.Evaluation) -> np.ndarray:
    """uv error in texels of every pixel both the method and the reference hit."""
    both = ev.result.mask & ev.reference.mask
    errors = [
        evaluate.uv_error_texels(ev.result.uv[sel], ev.reference.uv[sel], surfaces[index].field)
        for index in np.unique(ev.reference.surface_index[both])
        for sel in [both & (ev.reference.surface_index == index)]
    ]
    return np.concatenate(errors) if errors else np.zeros(0)


@pytest.mark.parametrize("key", sorted(SETTINGS))
def test_error_within_the_documented_bound(evaluations, key):
    p99_bound, wrong_bound, hole_bound = BOUNDS[key]
    report = []
    for scene, _surfaces, _view in SCENES:
        surfaces, ev = evaluations[(scene, key)]
        m = ev.metrics
        line = (
            f"{scene}: p99 {m['uv_error_texels']['p99']:.4f} max {m['uv_error_texels']['max']:.3f} "
            f"wrong {m['wrong_hit_rate']:.4f} holes {m['hole_rate']:.4f}"
        )
        report.append(line)
        assert m["finite"], f"{key} on {scene}: NaN or Inf in the hit buffers"
        assert m["common_hits"] > 500, f"{key} on {scene}: the scene shows almost nothing"
        if BOUNDS[key] is EXACT:
            # The bound for exact methods: within 1e-3 texel on at least 99.9% of hit pixels.
            assert np.percentile(exact_errors(surfaces, ev), 99.9) <= 1e-3, f"{key} not exact: {line}"
        assert m["uv_error_texels"]["p99"] <= p99_bound, f"{key}: {line}"
        assert m["wrong_hit_rate"] <= wrong_bound, f"{key}: {line}"
        assert m["hole_rate"] <= hole_bound, f"{key}: {line}"
    print(f"\n{key}:\n  " + "\n  ".join(report))


@pytest.mark.parametrize("inner", ["CELLS", "SECANT", "POM", "RELIEF", "CONE", "MAXMIP", "CELLS_MAXMIP"])
def test_interval_grid_is_at_least_as_accurate_as_the_search_it_accelerates(evaluations, inner):
    """Same settings, same inner search, restricted to the block's interval: its error must not be
    worse than the full search's beyond a small tolerance (equal steps spread over a shorter range)."""
    for scene, _surfaces, _view in SCENES:
        full = evaluations[(scene, inner)][1].metrics
        fast = evaluations[(scene, f"INTERVAL:{inner}")][1].metrics
        assert fast["uv_error_texels"]["p99"] <= full["uv_error_texels"]["p99"] * 1.1 + 0.01, scene
        assert fast["wrong_hit_rate"] <= full["wrong_hit_rate"] * 1.1 + 0.001, scene
        assert fast["hole_rate"] <= full["hole_rate"] * 1.1 + 0.001, scene


@pytest.mark.parametrize(
    "key", ["INTERVAL:CELLS", "INTERVAL:SECANT", "INTERVAL:MAXMIP", "INTERVAL:POM", "INTERVAL:CELLS_MAXMIP"]
)
def test_interval_grid_is_conservative(evaluations, key):
    """Every pixel that searched inside its block's interval has its exact first hit inside it.

    Tolerance 2e-5 in shell height: pass 1 bounds the beam in float32 and the
    reference recomputes the hit in float64 from the same float32 ray."""
    for scene, _surfaces, _view in SCENES:
        ev = evaluations[(scene, key)][1]
        violations, checked = interval_violations(ev)
        assert checked > 500, f"{scene}: the interval was used by too few pixels ({checked})"
        assert violations == 0, (
            f"{key} on {scene}: {violations} of {checked} pixels hit outside their interval"
        )


def test_interval_grid_without_preprocessing_reports_its_violations(evaluations):
    """The paper's variant is not conservative; its violation rate is measured, not hidden."""
    rates = {}
    for scene, _surfaces, _view in SCENES:
        violations, checked = interval_violations(evaluations[(scene, "INTERVAL:SECANT:NONE")][1])
        rates[scene] = violations / max(checked, 1)
    print("\nno-preprocessing interval violation rates:", rates)
    assert all(0.0 <= r < 0.2 for r in rates.values()), rates
    assert any(r > 0.0 for r in rates.values()), "expected the corner-ray intervals to miss somewhere"


def interval_violations(ev: accuracy.Evaluation, tolerance: float = 2e-5) -> tuple[int, int]:
    r, ref = ev.result, ev.reference
    block = r.settings.block
    used = r.used_interval & ref.mask & r.mask
    ys, xs = np.nonzero(used)
    intervals = r.intervals[ys // block, xs // block]
    z = ref.z[ys, xs]
    outside = (z > intervals[:, 0] + tolerance) | (z < intervals[:, 1] - tolerance)
    return int(outside.sum()), int(used.sum())
