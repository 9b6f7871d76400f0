# SPDX-License-Identifier: GPL-3.0-or-later
"""The benchmark's pure parts (no bpy): schema, equal-error choice, Pareto front, README table.

Everything here works on the plain dicts stored in ``bench/results/*.json``,
so a claim can be re-checked from the file alone (and these functions are
tested without a GPU).  The schema is documented in ``bench/README.md``.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Iterable, Sequence

import numpy as np

from ..core import comparison, method_choice
from . import readme_section

SCHEMA = "pixel_displacement.bench/1"

# The accuracy classes of the equal-error comparison (issue 4), declared once with the Automatic method
# that promises them (core/method_choice.ACCURACY_CLASSES).
TARGETS: dict[str, dict[str, float]] = method_choice.ACCURACY_CLASSES

# Which family the issues' targets compare the default against: the panel's default, the Automatic
# method (bench/sweep.py asks it for each target); the exact default it falls back to is its own row.
DEFAULT_FAMILY = "AUTO"
EXACT_DEFAULT_FAMILY = "INTERVAL+CELLS_MAXMIP"  # MethodSettings(): the exact interval grid
POM_FAMILY = "POM"
NO_PREPROCESSING_FAMILIES = ("POM", "RELIEF", "SECANT", "CELLS")
MAXMIP_FAMILY = "MAXMIP"
PLAIN_FAMILY = "PLAIN"

RECORD_FIELDS: dict[str, tuple[type, ...]] = {
    "scene": (str,),
    "family": (str,),
    "method": (str,),
    "setting": (str,),
    "frame_ms": (float, int),
    "ratio_to_plain": (float, int),
    "fetches_per_pixel": (float, int),
    "iterations_per_pixel": (float, int),
    "uv_error_mean": (float, int),
    "uv_error_p99": (float, int),
    "hole_rate": (float, int),
    "wrong_hit_rate": (float, int),
    "backend": (str,),
    "renderer": (str,),
}
EQUAL_ERROR_FIELDS: dict[str, tuple[type, ...]] = {
    "scene": (str,),
    "target": (str,),
    "family": (str,),
    "setting": (str,),
    "frame_ms": (float, int),
    "ratio_to_pom": (float, int, type(None)),
    "ratio_to_plain": (float, int),
    "fetches_per_pixel": (float, int),
}


def validate(doc: dict) -> list[str]:
    """Problems with a results document (empty when it follows the schema)."""
    problems = []
    if doc.get("schema") != SCHEMA:
        problems.append(f"schema is {doc.get('schema')!r}, expected {SCHEMA!r}")
    machine = doc.get("machine")
    if not isinstance(machine, dict):
        problems.append("machine: missing")
    else:
        for key in ("backend", "renderer", "version"):
            if not isinstance(machine.get(key), str) or not machine.get(key):
                problems.append(f"machine.{key}: missing")
    for section, fields in (("records", RECORD_FIELDS), ("equal_error", EQUAL_ERROR_FIELDS)):
        rows = doc.get(section)
        if not isinstance(rows, list):
            problems.append(f"{section}: not a list")
            continue
        for i, row in enumerate(rows):
            for key, types in fields.items():
                if key not in row:
                    problems.append(f"{section}[{i}].{key}: missing")
                elif not isinstance(row[key], types) or isinstance(row[key], bool):
                    problems.append(
                        f"{section}[{i}].{key}: {type(row[key]).__name__}, expected "
                        + "/".join(t.__name__ for t in types)
                    )
                elif isinstance(row[key], float) and not math.isfinite(row[key]):
                    problems.append(f"{section}[{i}].{key}: not finite")
    return problems


def meets(record: dict, target: str) -> bool:
    """The record's accuracy reaches the named class of TARGETS (method_choice.within, the one rule)."""
    return method_choice.within(
        TARGETS[target],
        record["uv_error_p99"],
        record["wrong_hit_rate"],
        record["hole_rate"],
        record["extra_rate"],
    )


def cheapest(records: Iterable[dict], target: str) -> dict | None:
    """The fastest record meeting `target` (ties: fewer fetches); None when none does."""
    ok = [r for r in records if r.get("frame_ms") is not None and meets(r, target)]
    if not ok:
        return None
    return min(ok, key=lambda r: (r["frame_ms"], r["fetches_per_pixel"], r["setting"]))


def pareto_front(points: Sequence[tuple[float, float]]) -> list[int]:
    """Indices of the (error, time) points no other point beats on both axes, by time: the report's one
    rule, core/comparison.pareto_front (equal points: the first one)."""
    return comparison.pareto_front([{"time_ms": t, "error": e} for e, t in points])


def equal_error_rows(records: list[dict]) -> list[dict]:
    """Per scene, target and family: the family's cheapest setting at that accuracy, with its ratios.

    The ratio to POM divides by POM's own cheapest setting at the same target
    in the same scene (None when POM does not reach it there).
    """
    rows = []
    scenes = sorted({r["scene"] for r in records})
    for scene in scenes:
        in_scene = [r for r in records if r["scene"] == scene and r["family"] != PLAIN_FAMILY]
        families = sorted({r["family"] for r in in_scene})
        for target in TARGETS:
            chosen = {f: cheapest([r for r in in_scene if r["family"] == f], target) for f in families}
            pom = chosen.get(POM_FAMILY)
            for family in families:
                c = chosen[family]
                if c is None:
                    continue
                rows.append(
                    {
                        "scene": scene,
                        "target": target,
                        "family": family,
                        "method": c["method"],
                        "setting": c["setting"],
                        "frame_ms": c["frame_ms"],
                        "ratio_to_pom": c["frame_ms"] / pom["frame_ms"] if pom else None,
                        "ratio_to_plain": c["ratio_to_plain"],
                        "fetches_per_pixel": c["fetches_per_pixel"],
                        "pom_fetches_per_pixel": pom["fetches_per_pixel"] if pom else None,
                        "uv_error_p99": c["uv_error_p99"],
                        "wrong_hit_rate": c["wrong_hit_rate"],
                        "hole_rate": c["hole_rate"],
                        "interval_violation_rate": c.get("interval_violation_rate"),
                        "iterations_slowest_lane_8x4": c.get("iterations_slowest_lane_8x4"),
                    }
                )
    return rows


# The Automatic method's cost model (core/method_choice.SAMPLE_COST): the family whose time per fetch, over
# POM's, gives each candidate's cost per height sample.
SAMPLE_COST_FAMILIES = {
    "POM": POM_FAMILY,
    "SECANT": "SECANT",
    "EXACT": EXACT_DEFAULT_FAMILY,
    "EXACT_CELLS": "INTERVAL+CELLS",
    "MAXMIP": MAXMIP_FAMILY,
    "CELLS": "CELLS",
}


def sample_costs(doc: dict, target: str = "loose") -> dict[str, float]:
    """Each cost-model key's time per fetch beyond the plain draw, relative to POM's: per scene, the family's
    cheapest setting at `target` (equal_error), ((its time - plain) / its fetches) / ((POM's time - plain) /
    POM's fetches), from ratio_to_plain and ratio_to_pom; the median over the scenes.  The plain draw (the
    mesh shaded with no search) is what every search pays alike, so the weight is what one more sample
    costs (render/cost_calibration.py measures the same on the user's GPU).  What
    core/method_choice.SAMPLE_COST states for the machine that ran the sweep."""
    out: dict[str, float] = {}
    for key, family in SAMPLE_COST_FAMILIES.items():
        per_scene = []
        for r in doc.get("equal_error", []):
            if r["family"] != family or r["target"] != target:
                continue
            if not (r.get("ratio_to_pom") and r.get("ratio_to_plain") and r.get("fetches_per_pixel")):
                continue
            if not r.get("pom_fetches_per_pixel"):
                continue
            pom_over_plain = r["ratio_to_plain"] / r["ratio_to_pom"]
            if r["ratio_to_plain"] <= 1.0 or pom_over_plain <= 1.0:
                continue  # no time beyond the plain draw to share out (noise)
            mine = (r["ratio_to_plain"] - 1.0) / r["fetches_per_pixel"]
            per_scene.append(mine / ((pom_over_plain - 1.0) / r["pom_fetches_per_pixel"]))
        if per_scene:
            out[key] = statistics.median(per_scene)
    return out


def _median(values: list[float]) -> float | None:
    return statistics.median(values) if values else None


def _speedups(by: dict, scenes: list[str], target: str, others: Sequence[str], measure: str = "frame_ms"):
    """Per scene, (the best of ``others``) / (the default's) in ``measure``, and the scenes where the default
    or every other family has no figure (``by``: equal_error rows by (scene, target, family))."""
    values, default_missing, other_missing = [], [], []
    for scene in scenes:
        d = by.get((scene, target, DEFAULT_FAMILY))
        cands = [by[(scene, target, f)] for f in others if (scene, target, f) in by]
        if d is None:
            default_missing.append(scene)
            continue
        if not cands:
            other_missing.append(scene)
            continue
        known = [c[measure] for c in cands if c.get(measure) is not None]
        if not known or d.get(measure) is None:
            other_missing.append(scene)
            continue
        values.append(min(known) / max(d[measure], 1e-9))
    return values, default_missing, other_missing


def _check(
    rows: list[dict],
    name: str,
    target: str,
    others: Sequence[str],
    stat: str,
    bound: float,
    measure: str = "frame_ms",
) -> dict:
    """One target over the scenes of ``rows`` (equal_error rows): met when its statistic of the per-scene
    speed-ups is at least ``bound`` and the default reached the accuracy on every scene."""
    by = {(r["scene"], r["target"], r["family"]): r for r in rows}
    values, dmiss, omiss = _speedups(by, sorted({r["scene"] for r in rows}), target, others, measure)
    med = _median(values)
    worst = min(values) if values else None
    figure = med if stat == "median" else worst
    return {
        "name": name,
        "target": target,
        "against": list(others),
        "statistic": stat,
        "bound": bound,
        "value": figure,
        "median": med,
        "min": worst,
        "scenes": len(values),
        "default_missing": dmiss,
        "other_missing": omiss,
        "met": bool(figure is not None and figure >= bound and not dmiss),
    }


def target_checks(rows: list[dict]) -> list[dict]:
    """The issue's targets, each with the figures it was judged on and whether it is met.

    Speed-ups are per scene: (other method's time) / (default's time); a scene
    where the default does not reach the accuracy counts against it (missed),
    one where the other side does not reach it is left out and counted.
    """
    checks = []

    def add(
        name: str, target: str, others: Sequence[str], stat: str, bound: float, measure: str = "frame_ms"
    ):
        checks.append(_check(rows, name, target, others, stat, bound, measure))

    add(
        "strict: default >= 5x faster than the best no-preprocessing method (median)",
        "strict",
        NO_PREPROCESSING_FAMILIES,
        "median",
        5.0,
    )
    add(
        "strict: default >= 10x fewer fetches than the best no-preprocessing method (median)",
        "strict",
        NO_PREPROCESSING_FAMILIES,
        "median",
        10.0,
        measure="fetches_per_pixel",
    )
    add("loose: default >= 1.5x faster than POM (median)", "loose", (POM_FAMILY,), "median", 1.5)
    add("loose: default never slower than POM (every scene)", "loose", (POM_FAMILY,), "min", 1.0)
    for target in TARGETS:
        add(
            f"{target}: default no slower than max-mip alone (every scene)",
            target,
            (MAXMIP_FAMILY,),
            "min",
            1.0,
        )
    # Issue 13 (the Automatic method): strict everywhere, never more work than max-mip, far less than the
    # fixed-step searches; at loose, as fast as POM.
    add(
        "strict: default never more fetches than max-mip alone (every scene)",
        "strict",
        (MAXMIP_FAMILY,),
        "min",
        1.0,
        measure="fetches_per_pixel",
    )
    add(
        "strict: default never more slowest-lane (8x4) iterations than max-mip alone (every scene)",
        "strict",
        (MAXMIP_FAMILY,),
        "min",
        1.0,
        measure="iterations_slowest_lane_8x4",
    )
    add(
        "strict: default >= 2x fewer fetches than the best of POM, relief and secant where they reach it (median)",
        "strict",
        ("POM", "RELIEF", "SECANT"),
        "median",
        2.0,
        measure="fetches_per_pixel",
    )
    add("loose: default's time within 10% of POM's (every scene)", "loose", (POM_FAMILY,), "min", 1 / 1.1)
    add("loose: default faster than POM (median)", "loose", (POM_FAMILY,), "median", 1.0)
    return checks


# Issue 22: the Automatic method's frame time within this factor of the oracle's, the cheapest timed setting
# of any family of the project that meets the target on that scene.
ORACLE_SLACK = 1.1


def oracle_target_checks(rows: list[dict]) -> list[dict]:
    """Issue 22 over every scene of ``rows`` (equal_error rows): per target, the oracle's frame time (the
    cheapest setting of any other family meeting the target) over the Automatic method's, its median and
    its worst scene against 1 / ORACLE_SLACK."""
    others = sorted({r["family"] for r in rows} - {DEFAULT_FAMILY, PLAIN_FAMILY})
    checks = []
    for target in TARGETS:
        for stat, where in (("median", "median"), ("min", "every scene")):
            name = f"{target}: Automatic within {ORACLE_SLACK:g}x the cheapest setting meeting it ({where})"
            checks.append(_check(rows, name, target, others, stat, 1.0 / ORACLE_SLACK))
    return checks


def automatic_target_checks(records: list[dict], family: str) -> list[dict]:
    """Issue 13: the panel's quality target is met: the Automatic method asked for a target (its setting
    reads ``target=T: ...``) has p99 <= T on every scene, with wrong hits and holes within the benchmark's
    allowance at that accuracy."""
    checks = []
    for name, bound in TARGETS.items():
        target = bound["p99_texels"]
        asked = [
            r for r in records if r["family"] == family and r["setting"].startswith(f"target={target:g}:")
        ]
        missing = sorted({r["scene"] for r in asked if not meets(r, name)})
        checks.append(
            {
                "name": f"{name}: Automatic asked for {target:g} texel meets it (every scene)",
                "target": name,
                "against": [family],
                "statistic": "count",
                "bound": len(asked),
                "value": float(len(asked) - len(missing)),
                "median": None,
                "min": None,
                "scenes": len(asked),
                "default_missing": missing,
                "other_missing": [],
                "met": bool(asked) and not missing,
            }
        )
    return checks


def _fmt(value: float | None, digits: int = 2) -> str:
    if value is None:
        return "-"
    if value >= 100:
        return f"{value:.0f}"
    return f"{value:.{digits}f}"


def readme_table(doc: dict) -> str:
    """Markdown for README.md between the bench markers, from a results document only."""
    rows = doc["equal_error"]
    machine = doc["machine"]
    scenes = sorted({r["scene"] for r in doc["records"]})
    timed, judged = doc["config"]["resolution"], doc["config"]["accuracy_resolution"]
    lines = [
        f"Generated by `bench/update_readme.py` from `{doc.get('source', 'bench/results')}` "
        f"({doc.get('mode', '?')} sweep, {doc.get('created', '?')}); do not edit by hand.",
        "",
        f"Backend: {machine['backend']}, renderer: {machine['renderer']}, {machine['version']}. "
        + (
            "These figures come from llvmpipe (Mesa's software rasteriser on the CPU), not a GPU: ratios, "
            "not milliseconds, are what carries over, and even they only roughly."
            if "llvmpipe" in machine["renderer"]
            else ""
        ),
        "",
        f"Timed at {timed[0]}x{timed[1]}; accuracy at {judged[0]}x{judged[1]} of the same views; "
        f"{len(scenes)} scenes (height map / mesh / camera elevation). "
        "At each accuracy, each method's cheapest setting that reaches it per scene; "
        "figures are medians over "
        "the scenes where both sides reach it.",
        "",
    ]
    for target, bound in TARGETS.items():
        lines += [
            f"**{target}** (p99 UV error <= {bound['p99_texels']} texel, wrong hits and holes < "
            f"{bound['wrong_hit_rate'] * 100:g}%)",
            "",
            "| method | scenes reached | time / POM | time / plain draw | fetches per pixel |",
            "|---|---|---|---|---|",
        ]
        sel = [r for r in rows if r["target"] == target]
        families = sorted(
            {r["family"] for r in sel}, key=lambda f: (f != DEFAULT_FAMILY, f != EXACT_DEFAULT_FAMILY, f)
        )
        all_families = sorted({r["family"] for r in doc["records"] if r["family"] != PLAIN_FAMILY})
        for family in families + [f for f in all_families if f not in families]:
            fr = [r for r in sel if r["family"] == family]
            to_pom = [r["ratio_to_pom"] for r in fr if r["ratio_to_pom"] is not None]
            lines.append(
                f"| {family} | {len(fr)}/{len(scenes)} | {_fmt(_median(to_pom))} | "
                f"{_fmt(_median([r['ratio_to_plain'] for r in fr]))} | "
                f"{_fmt(_median([r['fetches_per_pixel'] for r in fr]), 1)} |"
            )
        lines.append("")
    lines += ["Targets (issues 4 and 13; the default is the Automatic method, AUTO):", ""]
    for c in doc.get("targets", []):
        verdict = "met" if c["met"] else "**missed**"
        extra = []
        if c["default_missing"]:
            extra.append(f"default did not reach the accuracy on {len(c['default_missing'])} scene(s)")
        if c["other_missing"]:
            extra.append(f"{'/'.join(c['against'])} did not reach it on {len(c['other_missing'])} scene(s)")
        lines.append(
            f"- {c['name']}: {_fmt(c['value'])} over {c['scenes']} scene(s) -> {verdict}"
            + (f" ({'; '.join(extra)})" if extra else "")
        )
    return "\n".join(lines) + "\n"


def replace_between_markers(text: str, body: str) -> str:
    """`text` with the bench section replaced by `body`; the markers must be there once."""
    return readme_section.replace_section(text, "bench", body)


def add_pom_ratios(records: list[dict], rows: list[dict]) -> None:
    """Each record's frame-time ratio to POM's equal-error setting in its scene, per target (or None)."""
    pom = {(r["scene"], r["target"]): r["frame_ms"] for r in rows if r["family"] == POM_FAMILY}
    for rec in records:
        for target in TARGETS:
            ms = pom.get((rec["scene"], target))
            rec[f"ratio_to_pom_{target}"] = rec["frame_ms"] / ms if ms else None


# ---- Divergence: what SIMD groups pay ---------------------------------------------------------------------

# Pixel groups that run in lock-step: 4 x 2 (llvmpipe's 8 lanes of 32 bits in a 256-bit vector) and 8 x 4
# (a GPU warp or wave of 32).  A group runs its loop for as long as its slowest lane.
SIMD_GROUPS: tuple[tuple[int, int], ...] = ((4, 2), (8, 4))


def group_cost(values, mask, group: tuple[int, int]) -> float:
    """Mean per covered pixel when every pixel of each `group` (width, height) pays its slowest covered lane.

    `values` and `mask` are (H, W) arrays; groups are aligned to pixel (0, 0), as rasterisers tile the
    screen.  Equal to the plain mean when all lanes of every group cost the same."""
    gw, gh = group
    h, w = mask.shape
    ph, pw = -h % gh, -w % gw
    v = np.pad(np.where(mask, values, -np.inf), ((0, ph), (0, pw)), constant_values=-np.inf)
    m = np.pad(mask, ((0, ph), (0, pw)))
    v = v.reshape(v.shape[0] // gh, gh, v.shape[1] // gw, gw)
    m = m.reshape(m.shape[0] // gh, gh, m.shape[1] // gw, gw)
    lanes = m.sum(axis=(1, 3))
    slowest = v.max(axis=(1, 3))
    n = int(lanes.sum())
    return float((np.where(lanes > 0, slowest, 0.0) * lanes).sum() / n) if n else 0.0


def divergence_metrics(fetches, iterations, mask) -> dict[str, float]:
    """Per-pixel cost beyond the mean: slowest-lane cost of each SIMD group, p99 and max per pixel."""
    out: dict[str, float] = {}
    for name, values in (("fetches", fetches), ("iterations", iterations)):
        sel = values[mask]
        out[f"{name}_p99"] = float(np.percentile(sel, 99)) if sel.size else 0.0
        out[f"{name}_max"] = float(sel.max()) if sel.size else 0.0
        for gw, gh in SIMD_GROUPS:
            out[f"{name}_slowest_lane_{gw}x{gh}"] = group_cost(values, mask, (gw, gh))
    return out
