# SPDX-License-Identifier: GPL-3.0-or-later
"""The Automatic method's replay of the exact walks against the shaders' own fetch counters.

    .venv-5.2/bin/python bench/replay_fetches.py            # writes bench/results/replay_fetches.json
    .venv-5.2/bin/python bench/replay_fetches.py --readme   # and the README's table (Automatic method)

The profile prices the exact walks by replaying them in numpy (pass 1's first touch of the max pyramid at
a block's beam, the cell walk, max-mip's node visits: ``core.method_choice.exact_walk_samples``); the GPU
counts the height fetches it really made. Per scene of ``COST_SCENES`` (the canonical scenes and the hard
scenes of tests/hard_scenes.py that span head-on to grazing, spikes, a sphere, orthographic and distant
views) each walk's predicted samples per pixel over its measured fetches per pixel. Counters, no timing:
the figures are the same on any machine whose GPU runs the same shader. tests/test_auto_method.py holds
the same ratios (``ratios``, this module's) to their bound and their ranking.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

COST_SCENES = (
    "plane_rock_60deg",
    "plane_rock_30deg",
    "plane_rock_10deg",
    "plane_bricks_tiled_x2",
    "plane_steps_clamped",
    "curved_smooth_noise",
    "hard:grazing_5deg",
    "hard:single_texel_spikes",
    "hard:sphere",
    "hard:orthographic_grazing",
    "hard:distant_minification",
)
WALKS = ("interval", "maxmip", "interval_cells", "cells")


# Each column's key in core.method_choice.EXACT_WALKS.
WALK_KEYS = {"interval": "EXACT", "maxmip": "MAXMIP", "interval_cells": "EXACT_CELLS", "cells": "CELLS"}


def _walk_settings():
    from pixel_displacement.core import method_choice
    from pixel_displacement.core.records import MethodSettings

    return {key: MethodSettings(**method_choice.EXACT_WALK_FIELDS[walk]) for key, walk in WALK_KEYS.items()}


def predicted(surface, view) -> dict[str, float]:
    """The profile's replayed samples per pixel of each exact walk on this view."""
    from pixel_displacement.core import method_choice

    travel, weight, level = method_choice.surface_travels(surface, view)
    samples = method_choice.exact_walk_samples(
        method_choice.profile_for(surface), travel, weight / weight.sum(), level
    )
    return {key: samples[walk] for key, walk in WALK_KEYS.items()}


def measured(surfaces, view) -> dict[str, float]:
    """The GPU's height fetches per covered pixel of each exact walk (pass 1 amortised)."""
    from pixel_displacement.render import accuracy

    return {
        key: accuracy.evaluate_view(surfaces, view, settings).metrics["fetches_per_pixel"]
        for key, settings in _walk_settings().items()
    }


def ratios(scenes: dict) -> list[dict]:
    """One row per scene of COST_SCENES: ``scenes[name]`` starts with (surfaces, view)."""
    out = []
    for name in COST_SCENES:
        surfaces, view = scenes[name][:2]
        p, m = predicted(surfaces[0], view), measured(surfaces, view)
        out.append({"scene": name, "predicted": p, "measured": m, "ratio": {k: p[k] / m[k] for k in WALKS}})
    return out


def summary(rows: list[dict]) -> dict:
    every = [r["ratio"][k] for r in rows for k in WALKS]
    return {
        "ratio_min": min(every),
        "ratio_median": statistics.median(every),
        "ratio_max": max(every),
        "per_walk": {
            k: {"min": min(r["ratio"][k] for r in rows), "max": max(r["ratio"][k] for r in rows)}
            for k in WALKS
        },
    }


def table(doc: dict) -> str:
    s = doc["summary"]
    lines = [
        f"Replayed samples / measured fetches per pixel, {len(doc['rows'])} scenes: "
        f"{s['ratio_min']:.2f} to {s['ratio_max']:.2f} (median {s['ratio_median']:.2f}).",
        "",
        "| scene | interval grid | max-mip | interval grid over the cell walk | cell walk |",
        "|---|---:|---:|---:|---:|",
    ]
    for r in doc["rows"]:
        cells = " | ".join(
            f"{r['ratio'][k]:.2f} ({r['predicted'][k]:.1f} / {r['measured'][k]:.1f})" for k in WALKS
        )
        lines.append(f"| {r['scene']} | {cells} |")
    return "\n".join(lines)


def _scenes() -> dict:
    sys.path.insert(0, os.fspath(ROOT / "tests"))
    import hard_scenes
    from pixel_displacement.render import synthetic

    out = {name: (surfaces, view) for name, surfaces, view in synthetic.canonical_scenes()}
    for name in hard_scenes.NAMES:
        if f"hard:{name}" in COST_SCENES:
            scene = hard_scenes.build(name)
            out[f"hard:{name}"] = (scene.surfaces, scene.view)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "replay_fetches.json")
    parser.add_argument("--readme", action="store_true", help="also regenerate the README's table")
    args = parser.parse_args(argv)
    sys.path.insert(0, os.fspath(ROOT / "bench"))
    from stages import _import_package  # the same set-up as the stage benchmark

    _import_package()
    import gpu
    from pixel_displacement.bench import readme_section, regressions
    from pixel_displacement.render import gpu_context

    gpu_context.ensure_gpu_context()
    started = time.perf_counter()
    rows = ratios(_scenes())
    doc = {
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "commit": regressions.current_commit(),
        "machine": {
            "backend": gpu.platform.backend_type_get(),
            "renderer": gpu.platform.renderer_get(),
            "version": gpu.platform.version_get(),
        },
        "rows": rows,
        "summary": summary(rows),
        "seconds": time.perf_counter() - started,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=1) + "\n")
    print(table(doc))
    if args.readme:
        source = os.path.relpath(args.out, ROOT)
        note = readme_section.generated_note(
            "bench/replay_fetches.py --readme", source, doc["created"], doc["machine"]
        )
        readme_section.write_section(ROOT / "README.md", "replay_fetches", note + "\n\n" + table(doc))
    return 0


if __name__ == "__main__":
    sys.exit(main())
