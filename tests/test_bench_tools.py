# SPDX-License-Identifier: GPL-3.0-or-later
"""The benchmark's pure parts: schema, equal-error choice, Pareto front, README table.

No timing here (timings live in bench/); these check the logic that turns
measurements into claims, on hand-made records.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pixel_displacement.bench import analysis, sweep

MACHINE = {"backend": "OPENGL", "renderer": "llvmpipe (LLVM 15.0.6, 256 bits)", "version": "4.5 Mesa"}


def rec(scene, family, setting, ms, p99, fetches=10.0, wrong=0.0, holes=0.0, plain_ms=10.0, extra=0.0):
    return {
        "scene": scene,
        "family": family,
        "method": family.title(),
        "setting": setting,
        "frame_ms": ms,
        "ratio_to_plain": ms / plain_ms,
        "fetches_per_pixel": fetches,
        "iterations_per_pixel": fetches / 2,
        "uv_error_mean": p99 / 3,
        "uv_error_p99": p99,
        "hole_rate": holes,
        "extra_rate": extra,
        "wrong_hit_rate": wrong,
        "backend": MACHINE["backend"],
        "renderer": MACHINE["renderer"],
    }


def scene_records(scene: str, default_ms: float, pom_ms: float) -> list[dict]:
    return [
        rec(scene, "PLAIN", "shadow=off", 10.0, 9.0, fetches=1.0),
        rec(scene, "POM", "steps=8", pom_ms / 2, 0.3, fetches=8),  # loose only
        rec(scene, "POM", "steps=64", pom_ms, 0.01, fetches=60),  # strict
        rec(scene, "SECANT", "steps=16", pom_ms * 0.8, 0.02, fetches=30),
        rec(scene, "MAXMIP", "budget=256", default_ms * 1.2, 0.001, fetches=20),
        rec(scene, analysis.DEFAULT_FAMILY, "steps=2", default_ms, 0.002, fetches=2.5),
        rec(scene, analysis.DEFAULT_FAMILY, "steps=8", default_ms * 3, 0.001, fetches=6),
    ]


def test_meets_needs_every_bound():
    assert analysis.meets(rec("s", "POM", "a", 1, 0.04), "strict")
    assert not analysis.meets(rec("s", "POM", "a", 1, 0.06), "strict")
    assert analysis.meets(rec("s", "POM", "a", 1, 0.06), "loose")
    # A tiny p99 does not help a method that drops or misplaces pixels.
    assert not analysis.meets(rec("s", "POM", "a", 1, 0.01, wrong=0.002), "strict")
    assert not analysis.meets(rec("s", "POM", "a", 1, 0.01, holes=0.002), "strict")
    assert analysis.meets(rec("s", "POM", "a", 1, 0.01, holes=0.002), "loose")
    # Extra pixels (the holes' mirror) are held to the hole rate, as the Automatic method's promise holds them.
    assert not analysis.meets(rec("s", "POM", "a", 1, 0.01, extra=0.002), "strict")
    assert analysis.meets(rec("s", "POM", "a", 1, 0.01, extra=0.002), "loose")


def test_cheapest_is_the_fastest_setting_reaching_the_accuracy():
    rs = [
        rec("s", "POM", "fast-bad", 1.0, 0.9),
        rec("s", "POM", "mid", 2.0, 0.3),
        rec("s", "POM", "slow-good", 5.0, 0.01),
        rec("s", "POM", "slower-good", 6.0, 0.001),
    ]
    assert analysis.cheapest(rs, "loose")["setting"] == "mid"
    assert analysis.cheapest(rs, "strict")["setting"] == "slow-good"
    assert analysis.cheapest(rs[:2], "strict") is None
    # Equal times: fewer fetches wins.
    tie = [rec("s", "POM", "a", 2.0, 0.01, fetches=9), rec("s", "POM", "b", 2.0, 0.01, fetches=3)]
    assert analysis.cheapest(tie, "strict")["setting"] == "b"


def test_pareto_front_small_case():
    # (error, time)
    pts = [(1.0, 1.0), (0.5, 2.0), (0.8, 3.0), (0.1, 4.0), (0.1, 5.0), (2.0, 0.5)]
    assert analysis.pareto_front(pts) == [5, 0, 1, 3]


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(0.001, 100.0), st.floats(0.01, 100.0)), min_size=1, max_size=25))
def test_pareto_front_is_exactly_the_undominated_points(pts):
    front = set(analysis.pareto_front(pts))

    def dominates(a, b):
        return a[0] <= b[0] and a[1] <= b[1] and a != b

    for i, p in enumerate(pts):
        dominated = any(dominates(q, p) for q in pts)
        duplicate_before = any(q == p for q in pts[:i])
        assert (i in front) == (not dominated and not duplicate_before), (i, p)


def test_equal_error_rows_and_ratios_to_pom():
    records = scene_records("a", default_ms=10.0, pom_ms=40.0)
    rows = analysis.equal_error_rows(records)
    by = {(r["target"], r["family"]): r for r in rows}
    assert ("loose", "PLAIN") not in by  # the baseline is not a contender
    assert by[("strict", "POM")]["setting"] == "steps=64" and by[("strict", "POM")]["ratio_to_pom"] == 1.0
    assert by[("loose", "POM")]["setting"] == "steps=8"
    assert by[("strict", analysis.DEFAULT_FAMILY)]["ratio_to_pom"] == pytest.approx(10.0 / 40.0)
    assert by[("loose", analysis.DEFAULT_FAMILY)]["ratio_to_pom"] == pytest.approx(10.0 / 20.0)
    analysis.add_pom_ratios(records, rows)
    assert records[-1]["ratio_to_pom_strict"] == pytest.approx(30.0 / 40.0)


def test_target_checks_met_and_missed():
    records = scene_records("a", 10.0, 40.0) + scene_records("b", 10.0, 80.0) + scene_records("c", 10.0, 12.0)
    checks = {c["name"]: c for c in analysis.target_checks(analysis.equal_error_rows(records))}
    strict = checks["strict: default >= 5x faster than the best no-preprocessing method (median)"]
    # Best no-preprocessing at strict per scene: SECANT (0.8 x POM): 32, 64, 9.6 ms against 10 ms.
    assert strict["median"] == pytest.approx(3.2) and not strict["met"]
    fetches = checks["strict: default >= 10x fewer fetches than the best no-preprocessing method (median)"]
    assert fetches["value"] == pytest.approx(30 / 2.5) and fetches["met"]
    never_slower = checks["loose: default never slower than POM (every scene)"]
    assert never_slower["min"] == pytest.approx(6.0 / 10.0) and not never_slower["met"]
    assert checks["strict: default no slower than max-mip alone (every scene)"]["met"]


def test_the_oracle_check_weighs_the_automatic_method_against_every_familys_cheapest():
    """Issue 22's target: per scene, the cheapest setting of any family meeting the target over the
    Automatic method's time; met at ORACLE_SLACK (1.1x)."""
    # Scene a: MAXMIP's 12 ms is the cheapest setting meeting either target (POM steps=8: 20 ms); scene c:
    # POM steps=8 at 6 ms at loose, SECANT at 9.6 ms at strict. The default takes 10 ms everywhere.
    records = scene_records("a", 10.0, 40.0) + scene_records("c", 10.0, 12.0)
    checks = {c["name"]: c for c in analysis.oracle_target_checks(analysis.equal_error_rows(records))}
    loose = checks["loose: Automatic within 1.1x the cheapest setting meeting it (every scene)"]
    assert loose["min"] == pytest.approx(6.0 / 10.0) and not loose["met"]
    assert "PLAIN" not in loose["against"] and analysis.DEFAULT_FAMILY not in loose["against"]
    strict = checks["strict: Automatic within 1.1x the cheapest setting meeting it (every scene)"]
    assert strict["min"] == pytest.approx(9.6 / 10.0) and strict["met"]  # c's SECANT: 0.8 x 12 ms
    median = checks["loose: Automatic within 1.1x the cheapest setting meeting it (median)"]
    assert median["median"] == pytest.approx((12.0 / 10.0 + 6.0 / 10.0) / 2) and not median["met"]  # 0.9


def test_target_missed_where_the_default_does_not_reach_the_accuracy():
    records = [r for r in scene_records("a", 10.0, 40.0) if r["family"] != analysis.DEFAULT_FAMILY]
    records += scene_records("b", 10.0, 80.0)
    check = analysis.target_checks(analysis.equal_error_rows(records))[0]
    assert check["default_missing"] == ["a"] and not check["met"]


def document() -> dict:
    records = scene_records("a", 10.0, 40.0) + scene_records("b", 10.0, 80.0)
    rows = analysis.equal_error_rows(records)
    return {
        "schema": analysis.SCHEMA,
        "mode": "quick",
        "created": "2026-01-01T00:00:00Z",
        "machine": MACHINE,
        "config": {"resolution": [960, 540], "accuracy_resolution": [480, 270]},
        "records": records,
        "equal_error": rows,
        "targets": analysis.target_checks(rows),
        "source": "bench/results/quick.json",
    }


def test_validate_accepts_a_complete_document_and_names_what_is_wrong():
    doc = document()
    assert analysis.validate(doc) == []
    doc["records"][1].pop("uv_error_p99")
    doc["records"][2]["frame_ms"] = math.nan
    doc["records"][3]["backend"] = None
    doc["machine"] = {"backend": "OPENGL"}
    problems = analysis.validate(doc)
    assert "records[1].uv_error_p99: missing" in problems
    assert "records[2].frame_ms: not finite" in problems
    assert any(p.startswith("records[3].backend:") for p in problems)
    assert "machine.renderer: missing" in problems
    assert analysis.validate({"schema": "other"})[0].startswith("schema is 'other'")


def test_readme_table_is_generated_from_the_results_alone():
    doc = document()
    table = analysis.readme_table(doc)
    assert "llvmpipe" in table and "do not edit by hand" in table
    lines = table.splitlines()
    strict_start = next(i for i, line in enumerate(lines) if line.startswith("**strict**"))
    default_row = next(
        line for line in lines[strict_start:] if line.startswith(f"| {analysis.DEFAULT_FAMILY} |")
    )
    # Two scenes, default at 10 ms against POM's 40 and 80 ms: median ratio 0.1875; plain draw 10 ms: 1.00.
    assert default_row == f"| {analysis.DEFAULT_FAMILY} | 2/2 | 0.19 | 1.00 | 2.5 |"
    assert any("**missed**" in line for line in lines) and any("-> met" in line for line in lines)
    readme = "# Title\n\n## Benchmarks\n\n<!-- bench:begin -->\nold table\n<!-- bench:end -->\n\n## Layout\n"
    new = analysis.replace_between_markers(readme, table)
    assert "old table" not in new and new.startswith("# Title")
    assert new.endswith("<!-- bench:end -->\n\n## Layout\n")
    assert analysis.replace_between_markers(new, table) == new  # idempotent
    with pytest.raises(ValueError):
        analysis.replace_between_markers("no markers", table)


def test_ladders_go_from_cheap_to_expensive_and_timing_candidates():
    for family in sweep.FAMILIES:
        for ladder in sweep.ladders(family, full=False):
            cost = [(s.steps if not s.auto_steps else s.step_density, s.refine) for _, s in ladder]
            assert cost == sorted(cost), family
            assert len({label for label, _ in ladder}) == len(ladder)
    good = {"uv_error_p99": 0.01, "wrong_hit_rate": 0.0, "hole_rate": 0.0, "extra_rate": 0.0}
    loose = {"uv_error_p99": 0.2, "wrong_hit_rate": 0.0, "hole_rate": 0.0, "extra_rate": 0.0}
    bad = {"uv_error_p99": 3.0, "wrong_hit_rate": 0.5, "hole_rate": 0.0, "extra_rate": 0.0}
    # Rung indices 10..14: loose first reached at 12, strict at 14.
    assert sweep._candidates([10, 11, 12, 13, 14], [bad, bad, loose, loose, good]) == [12, 14]
    assert sweep._candidates([5, 6], [bad, bad]) == [6]  # never reached: the last rung
    assert sweep._candidates([7], [good]) == [7]


def _stage_doc(project_ms: tuple[float, float], textbook_ms: tuple[float, float]) -> dict:
    ms = {
        "floor": 2.0,
        "shell raster": 3.0,
        "PLAIN": 6.0,
        "pass 1": 4.0,
        "default": 20.0,
        "POM 8": project_ms[0],
        "POM 32": project_ms[1],
        "textbook POM 8": textbook_ms[0],
        "textbook POM 32": textbook_ms[1],
    }
    scene = {"ms": ms, "per_floor": {k: v / ms["floor"] for k, v in ms.items()}}
    return {
        "created": "2026-12-16T00:00:00Z",
        "resolution": [960, 540],
        "machine": MACHINE,
        "scenes": [scene, scene],
    }


def test_stage_table_states_ratios_to_the_floor_and_the_per_layer_ratio(tmp_path):
    from pixel_displacement.bench import stages

    doc = _stage_doc((10.0, 22.0), (4.0, 8.0))
    assert stages.per_layer_ratio(doc) == pytest.approx(3.0)  # 12 ms over 4 ms of added layers
    text = stages.table(doc)
    assert "| default | 10.00 |" in text and "| floor | 1.00 |" in text
    assert "(default - pass 1 - PLAIN)* | 5.00 |" in text  # 10 - 2 - 3 floors
    readme = tmp_path / "README.md"
    readme.write_text("a\n<!-- stages:begin -->\nold\n<!-- stages:end -->\nb\n")
    stages.update_readme(readme, doc, "bench/results/stages.json")
    out = readme.read_text()
    assert "old" not in out and out.startswith("a\n<!-- stages:begin -->\nGenerated by")
    assert out.endswith("<!-- stages:end -->\nb\n")
    assert "llvmpipe" in out


def test_game_layers_follow_the_view_angle():
    from pixel_displacement.bench import stages

    assert stages.game_layers(90.0, 8, 30) == 8  # looking straight down: the fewest layers
    assert stages.game_layers(0.0, 8, 30) == 30  # grazing: the most
    assert stages.game_layers(30.0, 8, 30) == 19


def test_slowest_lane_cost_charges_each_group_its_slowest_covered_pixel():
    values = np.zeros((4, 8))
    values[0, 0] = 8.0  # one slow lane in the first 4x2 group
    values[2:, 4:] = 3.0  # a uniform group
    mask = np.ones((4, 8), dtype=bool)
    mask[3, 7] = False  # an uncovered lane neither pays nor sets the cost
    values[3, 7] = 100.0
    covered = mask.sum()
    assert analysis.group_cost(values, mask, (4, 2)) == pytest.approx((8.0 * 8 + 3.0 * 7) / covered)
    # One 8x4 group over everything: every covered pixel pays the slowest covered one.
    assert analysis.group_cost(values, mask, (8, 4)) == pytest.approx(8.0)
    # Uniform lanes: the slowest lane is the mean; partial groups at the border are padded, not counted.
    assert analysis.group_cost(np.full((5, 9), 2.0), np.ones((5, 9), dtype=bool), (4, 2)) == pytest.approx(
        2.0
    )


def test_divergence_metrics_report_p99_max_and_both_group_sizes():
    rng = np.random.default_rng(0)
    fetches = rng.integers(1, 50, size=(16, 32)).astype(np.float64)
    mask = rng.random((16, 32)) < 0.8
    d = analysis.divergence_metrics(fetches, fetches / 2, mask)
    assert d["fetches_max"] == fetches[mask].max()
    assert d["fetches_p99"] == pytest.approx(np.percentile(fetches[mask], 99))
    mean = fetches[mask].mean()
    assert mean <= d["fetches_slowest_lane_4x2"] <= d["fetches_slowest_lane_8x4"] <= d["fetches_max"]
    assert d["iterations_slowest_lane_8x4"] == pytest.approx(d["fetches_slowest_lane_8x4"] / 2)


def test_the_automatic_methods_target_check_names_the_scenes_it_misses():
    records = [
        rec("a", "AUTO", "target=0.5: POM, 2 steps", 5.0, 0.3),
        rec("a", "AUTO", "target=0.05: exact interval grid", 9.0, 0.0),
        rec("b", "AUTO", "target=0.5: POM, 2 steps", 5.0, 0.2, wrong=0.02),  # p99 fine, too many wrong hits
        rec("b", "AUTO", "target=0.05: secant, 8 steps", 6.0, 0.04),
        rec("b", "POM", "steps=2", 4.0, 0.9),  # other families are not judged here
    ]
    loose, strict = (
        {c["target"]: c for c in analysis.automatic_target_checks(records, "AUTO")}[t]
        for t in ("loose", "strict")
    )
    assert not loose["met"] and loose["default_missing"] == ["b"] and loose["scenes"] == 2
    assert strict["met"] and strict["value"] == 2.0
    assert not analysis.automatic_target_checks([], "AUTO")[0]["met"]  # nothing asked: nothing shown


def test_sample_costs_are_each_familys_time_per_fetch_beyond_the_plain_draw_over_poms():
    # POM takes 2x the plain draw for 10 fetches: 0.1 plain-draws per fetch beyond it.
    def row(scene, family, ratio_to_pom, fetches, target="loose"):
        return {
            "scene": scene,
            "target": target,
            "family": family,
            "ratio_to_pom": ratio_to_pom,
            "ratio_to_plain": None if ratio_to_pom is None else 2.0 * ratio_to_pom,
            "fetches_per_pixel": fetches,
            "pom_fetches_per_pixel": 10.0,
        }

    doc = {
        "equal_error": [
            row("a", "POM", 1.0, 10.0),
            row("a", analysis.EXACT_DEFAULT_FAMILY, 2.0, 10.0),  # 3 plain-draws beyond it for 10 fetches: 3x
            row("b", analysis.EXACT_DEFAULT_FAMILY, 1.5, 5.0),  # 2 beyond for 5 fetches: 4x
            row("c", analysis.EXACT_DEFAULT_FAMILY, 9.0, 1.0, target="strict"),  # another target
            row("a", analysis.MAXMIP_FAMILY, None, 5.0),  # POM did not reach it: no ratio
            row("d", "SECANT", 0.4, 5.0),  # faster than the plain draw (0.8x): noise, left out
        ]
    }
    costs = analysis.sample_costs(doc)
    assert costs == pytest.approx({"POM": 1.0, "EXACT": 3.5})


def test_the_automatic_methods_sample_costs_are_the_committed_sweeps():
    """core/method_choice.SAMPLE_COST states what the committed quick sweep measured (llvmpipe): regenerate
    the sweep and these follow, or this fails.  35%: a sweep's frame-time medians move by 10-15% between
    runs, and the weights are the time beyond the plain draw, a difference of two such medians, which
    moves about twice as much (the cell walk's: 1.62, 2.26 and 1.77 in three sweeps within a day)."""
    import json
    from pathlib import Path

    from pixel_displacement.core import method_choice

    doc = json.loads((Path(__file__).resolve().parents[1] / "bench" / "results" / "quick.json").read_text())
    measured = analysis.sample_costs(doc)
    assert set(measured) == set(method_choice.SAMPLE_COST)
    for key, cost in method_choice.SAMPLE_COST.items():
        assert abs(cost / measured[key] - 1.0) <= 0.35, (key, cost, measured[key])
