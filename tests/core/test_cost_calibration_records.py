# SPDX-License-Identifier: GPL-3.0-or-later
"""core/cost_calibration.py: weights from measured frames, and the calibration file kept per GPU."""

from __future__ import annotations

import json

import pytest
from pixel_displacement.core import cost_calibration, method_choice
from pixel_displacement.core.cost_calibration import Measurement

KEYS = tuple(method_choice.SAMPLE_COST)


def _measurements(scale: float = 1.0) -> list[Measurement]:
    # Two scenes; per fetch, SECANT costs 0.8x POM on one and 1.0x on the other, MAXMIP 2x on both.
    rows = []
    for scene, secant in (("a", 0.8), ("b", 1.0)):
        rows.append(Measurement(scene, "POM", 0.010 * scale, 20.0))
        rows.append(Measurement(scene, "SECANT", 0.010 * scale * secant * 0.5, 10.0))
        rows.append(Measurement(scene, "MAXMIP", 0.010 * scale * 2.0 * 0.25, 5.0))
        rows.append(Measurement(scene, "EXACT", 0.004 * scale, 4.0))
        rows.append(Measurement(scene, "EXACT_CELLS", 0.003 * scale, 6.0))
        rows.append(Measurement(scene, "CELLS", 0.010 * scale * 1.1 * 0.5, 10.0))
    return rows


def test_weights_are_time_per_fetch_over_poms_median_over_scenes():
    costs = cost_calibration.costs_from(_measurements(), KEYS)
    assert costs["POM"] == pytest.approx(1.0)
    assert costs["SECANT"] == pytest.approx(0.9)  # the median of 0.8 and 1.0
    assert costs["MAXMIP"] == pytest.approx(2.0)
    assert costs["CELLS"] == pytest.approx(1.1)
    assert costs["EXACT"] == pytest.approx((0.004 / 4.0) / (0.010 / 20.0))
    # A uniformly faster GPU has the same weights: only the balance between searches counts.
    assert cost_calibration.costs_from(_measurements(0.01), KEYS) == pytest.approx(costs)


def test_a_family_without_a_usable_frame_is_left_out():
    rows = [m for m in _measurements() if m.family != "MAXMIP"] + [Measurement("a", "MAXMIP", 0.01, 0.0)]
    costs = cost_calibration.costs_from(rows, KEYS)
    assert "MAXMIP" not in costs
    assert cost_calibration.valid_costs(costs, KEYS) is None


def test_the_file_keeps_one_record_per_gpu_and_refuses_what_it_cannot_use(tmp_path):
    path = tmp_path / "config" / "sample_costs.json"
    assert cost_calibration.read(path, "gpu A", KEYS) is None  # no file yet
    costs = cost_calibration.costs_from(_measurements(), KEYS)
    a = cost_calibration.record(
        costs, "vendor | GPU A | 1.0", _measurements(), "2026-12-20 04:00", (192, 108)
    )
    b = cost_calibration.record(
        {**costs, "POM": 1.0}, "vendor | GPU B | 2.0", [], "2026-12-20 04:01", (192, 108)
    )
    cost_calibration.write(path, a)
    cost_calibration.write(path, b)
    assert cost_calibration.read(path, "vendor | GPU A | 1.0", KEYS)["costs"] == pytest.approx(costs)
    assert cost_calibration.read(path, "vendor | GPU B | 2.0", KEYS)["measured_at"] == "2026-12-20 04:01"
    assert cost_calibration.read(path, "vendor | GPU A | 1.1", KEYS) is None  # a driver update: recalibrate
    assert cost_calibration.describe(a) == "calibrated on GPU A, 2026-12-20 04:00"
    doc = json.loads(path.read_text())
    doc["gpus"]["vendor | GPU A | 1.0"]["costs"]["SECANT"] = -1.0
    path.write_text(json.dumps(doc))
    assert cost_calibration.read(path, "vendor | GPU A | 1.0", KEYS) is None  # a weight that cannot be used
    older = {key: value for key, value in costs.items() if key != "CELLS"}  # kept before a new candidate
    doc["gpus"]["vendor | GPU A | 1.0"]["costs"] = older
    path.write_text(json.dumps(doc))
    assert cost_calibration.read(path, "vendor | GPU A | 1.0", KEYS) is None  # a weight missing: recalibrate
    path.write_text("{not json")
    assert cost_calibration.read(path, "vendor | GPU B | 2.0", KEYS) is None
    cost_calibration.write(path, a)  # a broken file is replaced, not merged
    assert set(json.loads(path.read_text())["gpus"]) == {"vendor | GPU A | 1.0"}


def test_the_method_choice_uses_the_weights_given_and_refuses_bad_ones():
    try:
        method_choice.use_sample_costs({key: 2.0 for key in KEYS}, "calibrated on test")
        assert method_choice.sample_costs() == {key: 2.0 for key in KEYS}
        assert method_choice.sample_costs_source() == "calibrated on test"
        with pytest.raises(ValueError):
            method_choice.use_sample_costs({"POM": 1.0}, "half")
        with pytest.raises(ValueError):
            method_choice.use_sample_costs({key: float("nan") for key in KEYS}, "nan")
        assert method_choice.sample_costs_source() == "calibrated on test"  # a refused one changes nothing
    finally:
        method_choice.use_sample_costs(None)
    assert method_choice.sample_costs() == method_choice.SAMPLE_COST
    assert method_choice.sample_costs_source() == method_choice.BUILT_IN_COSTS


def test_the_floor_every_search_pays_is_taken_off_first():
    # 4 ms of raster and shading in every frame; beyond it POM's samples cost 0.5 ms each, the exact
    # grid's 1 ms each: 2x POM per sample, though its whole frames are only 1.2x POM's per fetch.
    rows = [
        Measurement("a", cost_calibration.FLOOR, 0.004, 0.0),
        Measurement("a", "POM", 0.004 + 10 * 0.0005, 10.0),
        Measurement("a", "EXACT", 0.004 + 4 * 0.001, 4.0),
    ]
    assert cost_calibration.costs_from(rows, ("POM", "EXACT")) == pytest.approx({"POM": 1.0, "EXACT": 2.0})
    without_floor = cost_calibration.costs_from(rows[1:], ("POM", "EXACT"))
    assert without_floor["EXACT"] == pytest.approx((0.008 / 4.0) / (0.009 / 10.0))
    # A search no slower than the floor (noise, or no search at all) gives no weight.
    rows.append(Measurement("a", "MAXMIP", 0.0039, 6.0))
    assert "MAXMIP" not in cost_calibration.costs_from(rows, ("POM", "MAXMIP"))
