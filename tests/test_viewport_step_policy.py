# SPDX-License-Identifier: GPL-3.0-or-later
"""core.step_policy: step counts from the error target, without Blender."""

from __future__ import annotations

import math

import pytest
from pixel_displacement.core import step_policy

BASE = {
    "method": "INTERVAL",
    "interval_inner": "SECANT",
    "quality_mode": "AUTO",
    "error_target": 0.05,
    "block_size": "4",
    "steps": 16,
    "refine_steps": 4,
}


def test_default_is_one_step_per_texel_and_refines_to_the_target():
    out = step_policy.settings_for(BASE, texture_size=(512, 512), max_travel_uv=1.0)
    assert out["auto_steps"] and out["step_density"] == 1.0
    assert out["refine"] == 5  # 1 texel / 2**5 = 0.031 <= 0.05 < 1 / 2**4
    assert out["steps"] == 512  # a grazing ray crosses the whole 512-texel map
    assert out["block"] == 4 and out["method_id"] == "INTERVAL" and out["inner"] == "SECANT"


@pytest.mark.parametrize("target", [0.001, 0.01, 0.05, 0.2, 0.49])
def test_refined_bracket_is_under_the_target(target):
    out = step_policy.settings_for({**BASE, "error_target": target}, texture_size=(256, 256))
    spacing = 1.0 / out["step_density"]
    assert spacing <= 1.0  # never steps over a one-texel feature
    assert spacing / 2 ** out["refine"] <= target * (1 + 1e-9)
    # and not wastefully: one iteration less would miss the target (unless capped)
    assert out["refine"] == step_policy.MAX_REFINE or spacing / 2 ** (out["refine"] - 1) > target


def test_halving_the_target_costs_about_one_iteration_not_double_the_steps():
    a = step_policy.settings_for({**BASE, "error_target": 0.1})
    b = step_policy.settings_for({**BASE, "error_target": 0.05})
    assert b["refine"] - a["refine"] == 1 and b["steps"] == a["steps"]


def test_linear_only_methods_pay_in_density():
    pom = step_policy.settings_for({**BASE, "method": "POM", "error_target": 0.25}, texture_size=(256, 256))
    lin = step_policy.settings_for(
        {**BASE, "method": "LINEAR", "error_target": 0.25}, texture_size=(256, 256)
    )
    assert pom["step_density"] == pytest.approx(1.0) and lin["step_density"] == pytest.approx(2.0)
    assert lin["steps"] > pom["steps"]


def test_cap_follows_texture_size_and_travel_and_stays_in_range():
    small = step_policy.settings_for(BASE, texture_size=(64, 32), max_travel_uv=0.5)
    assert small["steps"] == 32
    huge = step_policy.settings_for(BASE, texture_size=(8192, 8192), max_travel_uv=4.0)
    assert huge["steps"] == step_policy.MAX_STEPS
    tiny = step_policy.settings_for(BASE, texture_size=(2, 2), max_travel_uv=0.01)
    assert tiny["steps"] == step_policy.MIN_CAP


def test_maxmip_budget_covers_levels_and_cells():
    out = step_policy.settings_for({**BASE, "interval_inner": "MAXMIP"}, texture_size=(256, 256))
    assert out["steps"] >= 4 * (math.log2(256) + 1) + 256


def test_fixed_passes_the_artist_values_through():
    out = step_policy.settings_for({**BASE, "quality_mode": "FIXED", "steps": 48, "refine_steps": 9})
    assert (out["steps"], out["refine"], out["auto_steps"]) == (48, 9, False)


def test_every_catalogue_method_gets_valid_fields():
    from pixel_displacement.core import methods

    for m in methods.METHODS:
        out = step_policy.settings_for({**BASE, "method": m.id}, texture_size=(1024, 1024))
        assert 1 <= out["steps"] <= step_policy.MAX_STEPS and out["refine"] >= 0 and out["step_density"] > 0


def test_automatic_starts_as_the_exact_default_for_its_target_whatever_the_quality_mode():
    for mode in ("AUTO", "FIXED"):
        out = step_policy.settings_for(
            {**BASE, "method": "AUTO", "quality_mode": mode, "error_target": 0.2}, texture_size=(256, 256)
        )
        assert out["automatic"] and out["error_target"] == 0.2
        assert (
            out["method_id"] == "INTERVAL" and out["inner"] == "CELLS_MAXMIP" and out["bounds"] == "PYRAMID"
        )
        assert out["auto_steps"] and out["refine"] == 0
