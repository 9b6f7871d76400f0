# SPDX-License-Identifier: GPL-3.0-or-later
"""The interval grid's inner walk, measured from the shader counters on the quick sweep's scenes.

    .venv-5.2/bin/python bench/inner_choice.py [--out bench/results/inner_choice.json]

For each scene (bench/sweep.py quick_config, at its accuracy resolution) and each exact inner walk
(cell walk, max-mip, cell walk then max-mip) and max-mip alone: fetches and iterations per displaced
pixel (pass 1 amortised over its block), what each 4x2 and 8x4 pixel group pays for its slowest lane, p99
and max per pixel, and the errors against the exact reference (traced along the rays searched), so a
cheaper walk is only kept if it stays exact.  Counters, not time: hardware-independent.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

VARIANTS = ("INTERVAL+CELLS", "INTERVAL+MAXMIP", "INTERVAL+CELLS_MAXMIP", "MAXMIP")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "inner_choice.json")
    parser.add_argument("--scenes", type=int, default=None, help="only the first N scenes")
    parser.add_argument("--variants", nargs="*", default=list(VARIANTS), choices=VARIANTS, help="only these")
    args = parser.parse_args(argv)
    sys.path.insert(0, os.fspath(ROOT / "bench"))
    from run import _import_package

    _import_package()
    from pixel_displacement.bench import analysis, sweep
    from pixel_displacement.render import accuracy, gpu_context
    from pixel_displacement.render.passes import MethodSettings

    gpu_context.ensure_gpu_context()
    settings = {
        "INTERVAL+CELLS": MethodSettings(method_id="INTERVAL", inner="CELLS"),
        "INTERVAL+MAXMIP": MethodSettings(method_id="INTERVAL", inner="MAXMIP"),
        "INTERVAL+CELLS_MAXMIP": MethodSettings(method_id="INTERVAL", inner="CELLS_MAXMIP"),
        "MAXMIP": MethodSettings(method_id="MAXMIP"),
    }
    cfg = sweep.quick_config()
    scenes = cfg.scenes[: args.scenes] if args.scenes else cfg.scenes
    rows = []
    for scene in scenes:
        surfs = sweep.surfaces(scene)
        v = sweep.view(scene, *cfg.accuracy_resolution)
        for name in args.variants:
            ev = accuracy.evaluate_view(surfs, v, settings[name])
            r, m = ev.result, ev.metrics
            n = max(int(r.mask.sum()), 1)
            pass1 = float(r.block_fetches.sum()) / n if r.block_fetches is not None else 0.0
            lanes = analysis.divergence_metrics(r.fetches, r.iterations, r.mask)
            row = {
                "scene": scene.name,
                "variant": name,
                "fetches_per_pixel": m["fetches_per_pixel"],
                "pass1_fetches_per_pixel": pass1,
                "iterations_per_pixel": m["iterations_per_pixel"],
                "fallback_rate": float((~r.used_interval[r.mask]).mean())
                if r.block_fetches is not None
                else 1.0,
                **lanes,
                "holes": m["holes"],
                "extra": m["extra"],
                "wrong_hits": m["wrong_hits"],
                "uv_error_max": m["uv_error_texels"]["max"],
            }
            # Pass 1 runs once per block, its lanes alike: the slowest-lane cost adds it amortised.
            for group in ("4x2", "8x4"):
                row[f"fetches_slowest_lane_{group}_with_pass1"] = (
                    lanes[f"fetches_slowest_lane_{group}"] + pass1
                )
            rows.append(row)
            print(
                f"{scene.name:32s} {name:22s} fetches {row['fetches_per_pixel']:6.2f} (pass 1 {pass1:4.2f}) "
                f"iterations {row['iterations_per_pixel']:6.2f} slowest lane 4x2 "
                f"{row['fetches_slowest_lane_4x2_with_pass1']:6.2f} 8x4 {row['fetches_slowest_lane_8x4_with_pass1']:6.2f} "
                f"p99 {row['fetches_p99']:5.1f} max {row['fetches_max']:4.0f} fallback {row['fallback_rate']:.2f} "
                f"wrong {m['wrong_hits']} holes {m['holes']}",
                flush=True,
            )
    keys = (
        "fetches_per_pixel",
        "iterations_per_pixel",
        "fetches_slowest_lane_4x2_with_pass1",
        "fetches_slowest_lane_8x4_with_pass1",
        "iterations_slowest_lane_4x2",
        "fetches_p99",
        "fetches_max",
    )
    summary = {}
    for name in args.variants:
        sel = [row for row in rows if row["variant"] == name]
        summary[name] = {
            key: {"total": sum(row[key] for row in sel), "median": statistics.median(row[key] for row in sel)}
            for key in keys
        }
        print(name, json.dumps(summary[name]))
    doc = {"resolution": list(cfg.accuracy_resolution), "rows": rows, "summary": summary}
    args.out.write_text(json.dumps(doc, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
