# SPDX-License-Identifier: GPL-3.0-or-later
"""The Automatic method's per-sample costs measured on the GPU it runs on (issue 22, item 2): the pure part.

core/method_choice weighs each candidate's height samples by a cost per sample relative to one POM layer
(SAMPLE_COST).  The built-in weights were measured on llvmpipe; a GPU balances fetches and arithmetic
differently, so render/cost_calibration.py times a few small frames of each kind of search on the GPU and
driver in use.  Here: the weights from those measurements (the same rule bench/analysis.sample_costs
applies to the quick sweep), and the calibration file kept in the user's config folder, one record per
GPU, driver and add-on version (a driver or add-on update calibrates again).
"""

from __future__ import annotations

import json
import math
import os
import statistics
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass
from pathlib import Path

SCHEMA = 1
REFERENCE = "POM"  # costs are per sample relative to one POM layer
FLOOR = "FLOOR"  # the frame every search pays alike (no search), taken off the others


@dataclass(frozen=True)
class Measurement:
    """One kind of search timed on one calibration scene."""

    scene: str
    family: str  # a core/method_choice.SAMPLE_COST key
    seconds: float  # median seconds per frame (read-back synchronised)
    fetches_per_pixel: float  # height fetches per covered pixel (pass 1 amortised)


def costs_from(measurements: Iterable[Measurement], families: Iterable[str]) -> dict[str, float]:
    """Each family's time per fetch relative to POM's on the same scene, the median over the scenes.

    Where a scene has a FLOOR frame (the mesh drawn with no search: raster, shading and the pass set-up
    every method pays alike), its time and fetches are taken off first, so a weight is what one more
    sample costs: the choice ranks candidates by samples x weight, and a cost every candidate pays would
    only blur it.  A family with no usable scene (no fetches or time beyond the floor, or no POM frame
    beside it) is left out: the caller then has no complete calibration and keeps the built-in weights."""
    by_scene: dict[str, dict[str, Measurement]] = {}
    for m in measurements:
        by_scene.setdefault(m.scene, {})[m.family] = m
    out: dict[str, float] = {}
    for family in families:
        ratios = []
        for rows in by_scene.values():
            mine, pom, floor = rows.get(family), rows.get(REFERENCE), rows.get(FLOOR)
            if mine is None or pom is None:
                continue
            base_seconds, base_fetches = (floor.seconds, floor.fetches_per_pixel) if floor else (0.0, 0.0)
            spans = [(m.seconds - base_seconds, m.fetches_per_pixel - base_fetches) for m in (mine, pom)]
            if min(value for span in spans for value in span) <= 0.0:
                continue
            (seconds, fetches), (pom_seconds, pom_fetches) = spans
            ratios.append((seconds / fetches) / (pom_seconds / pom_fetches))
        if ratios:
            out[family] = statistics.median(ratios)
    return out


def record(
    costs: Mapping[str, float], gpu: str, measurements: Iterable[Measurement], measured_at: str, size
) -> dict:
    """What the calibration file keeps for one GPU: the weights and what they were measured from."""
    return {
        "schema": SCHEMA,
        "gpu": gpu,
        "measured_at": measured_at,
        "target": list(size),
        "costs": dict(costs),
        "measurements": [asdict(m) for m in measurements],
    }


def valid_costs(costs: object, keys: Iterable[str]) -> dict[str, float] | None:
    """``costs`` as floats when it holds every key, each positive and finite; else None."""
    if not isinstance(costs, Mapping):
        return None
    try:
        out = {key: float(costs[key]) for key in keys}
    except (KeyError, TypeError, ValueError):
        return None
    return out if all(math.isfinite(v) and v > 0.0 for v in out.values()) else None


def read(path: Path, gpu: str, keys: Iterable[str]) -> dict | None:
    """This GPU's record from the calibration file, its costs checked; None when there is none usable
    (no file, unreadable, another schema, another GPU / driver / add-on version, bad weights)."""
    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None
    entry = doc.get("gpus", {}).get(gpu) if isinstance(doc, dict) and doc.get("schema") == SCHEMA else None
    if not isinstance(entry, dict):
        return None
    costs = valid_costs(entry.get("costs"), keys)
    return None if costs is None else {**entry, "costs": costs}


def write(path: Path, entry: dict) -> None:
    """Keep ``entry`` for its GPU in the calibration file (the other GPUs' records stay); written whole to a
    temporary file first, so an interrupted write leaves the old file."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
        if not isinstance(doc, dict) or doc.get("schema") != SCHEMA:
            doc = {}
    except (OSError, ValueError):
        doc = {}
    gpus = doc.get("gpus") if isinstance(doc.get("gpus"), dict) else {}
    gpus[entry["gpu"]] = entry
    path.parent.mkdir(parents=True, exist_ok=True)
    scratch = path.with_name(path.name + ".tmp")
    scratch.write_text(json.dumps({"schema": SCHEMA, "gpus": gpus}, indent=2) + "\n")
    os.replace(scratch, path)


def describe(entry: Mapping) -> str:
    """One line for the panel and reports: where the weights in use were measured."""
    return f"calibrated on {entry['gpu'].split(' | ')[1] if ' | ' in entry['gpu'] else entry['gpu']}, {entry['measured_at']}"
