# SPDX-License-Identifier: GPL-3.0-or-later
"""The exact walks' cost against map size at grazing views (issues 26 and 27).

    .venv-5.2/bin/python bench/map_size_cost.py                    # 512^2 .. 8192^2, 10 and 3 degrees
    .venv-5.2/bin/python bench/map_size_cost.py --sizes 512 2048   # fewer maps
    .venv-5.2/bin/python bench/map_size_cost.py --readme           # also the README's table

An fBm map (core.height_maps.fbm, REPEAT) over 3 UV tiles of the 2-unit plane, Scale 0.1, seen by a
14-degree camera at 2.2 units, 10 and 3 degrees above the plane and aimed past its centre (the frame is
surface up to the horizon: the production scenes of tests/test_exact_production.py at a timed size).
Per scene, in the same interleaved rounds (one warm-up frame each, medians): PLAIN (the fixed per-pixel
cost) and every exact walk, as frame time / PLAIN; plus each walk's budget ends (pixels whose walk ran
out of iterations: misses, never hits; 0 expected).  Writes bench/results/map_size_cost.json and prints
the table the README quotes.

Why it exists: the stage benchmark's 512^2 scenes at 60-10 degrees favour the cell walk (the interval
grid over it is the fastest exact walk there), while long grazing ranges over big maps cost the cell
walk 10-30x the hierarchical walks; the default inner walk is chosen on both.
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
sys.path.insert(0, os.fspath(ROOT / "bench"))

from stages import _import_package  # noqa: E402  (the same set-up as the stage benchmark)

RESOLUTION = (480, 270)
TILES = 3.0
DEPTH = 0.1


def walks() -> dict:
    from pixel_displacement.core.records import MethodSettings

    return {
        "PLAIN": MethodSettings(method_id="BUMP", shadow=False),
        "default": MethodSettings(),
        "interval + cell walk": MethodSettings(inner="CELLS"),
        "interval + max-mip": MethodSettings(inner="MAXMIP"),
        "max-mip": MethodSettings(method_id="MAXMIP"),
        "cell walk": MethodSettings(method_id="CELLS"),
    }


def plane(tiles: float):
    """The 2-unit plane with UVs spanning `tiles` tiles, centred on the UV tile grid."""
    from pixel_displacement.core import shell as shell_mod
    from pixel_displacement.core.shell import MeshArrays

    m = shell_mod.grid_mesh(1, 1, uv_scale=(tiles, tiles))
    return MeshArrays(m.positions, m.loop_vertex, m.loop_uv - (tiles - 1) / 2, m.loop_normal, m.tri_loops)


def grazing_view(elevation: float, azimuth: float = -60.0):
    import numpy as np
    from pixel_displacement.core import camera
    from pixel_displacement.core.records import View

    eye = camera.orbit_eye((0.0, 0.0, 0.0), 2.2, elevation, azimuth)
    target = -0.35 * np.asarray(eye) * np.array([1.0, 1.0, 0.0])
    w, h = RESOLUTION
    return View(camera.look_at(eye, target), camera.perspective(14.0, w / h, 0.05, 100.0), w, h)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="*", default=[512, 2048, 4096, 8192])
    parser.add_argument("--elevations", type=float, nargs="*", default=[10.0, 3.0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "map_size_cost.json")
    parser.add_argument("--readme", action="store_true", help="also regenerate the README's table")
    args = parser.parse_args(argv)
    _import_package()
    import gpu
    import numpy as np
    from pixel_displacement.bench import regressions
    from pixel_displacement.core import height_maps, heightfield
    from pixel_displacement.core.surfaces import build_surface
    from pixel_displacement.render import gpu_context, gpu_resources, offscreen

    gpu_context.ensure_gpu_context()
    settings = walks()
    started = time.perf_counter()
    rows = []
    for size in args.sizes:
        gpu_resources.free_all()  # one big map on the GPU at a time
        field = heightfield.from_raw(height_maps.make("fbm", size), "REPEAT")
        surf, _ = build_surface(
            f"fbm{size}", plane(TILES), np.eye(4), field, midlevel=0.5, scale=DEPTH, model="FACETED"
        )
        for elevation in args.elevations:
            view = grazing_view(elevation)
            for s in settings.values():
                offscreen.time_frames([surf], view, s, repeats=1, warmup=1)
            times: dict[str, list[float]] = {k: [] for k in settings}
            for _ in range(args.repeats):
                for k, s in settings.items():
                    times[k] += offscreen.time_frames([surf], view, s, repeats=1, warmup=0)
            ms = {k: statistics.median(v) * 1e3 for k, v in times.items()}
            budget_ends = {}
            for k, s in settings.items():
                if k != "PLAIN":
                    r = offscreen.render([surf], view, s)
                    budget_ends[k] = int(r.budget_end.sum()) if r.budget_end is not None else 0
            row = {
                "map_size": size,
                "elevation_deg": elevation,
                "ms": ms,
                "per_plain": {k: v / ms["PLAIN"] for k, v in ms.items()},
                "budget_ends": budget_ends,
            }
            rows.append(row)
            print(
                f"fbm {size}^2 {elevation:g} deg: "
                + ", ".join(f"{k} {v:.1f}" for k, v in row["per_plain"].items()),
                file=sys.stderr,
                flush=True,
            )
    doc = {
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "commit": regressions.current_commit(),
        "resolution": list(RESOLUTION),
        "repeats": args.repeats,
        "machine": {
            "backend": gpu.platform.backend_type_get(),
            "renderer": gpu.platform.renderer_get(),
            "version": gpu.platform.version_get(),
        },
        "rows": rows,
        "seconds": time.perf_counter() - started,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=1) + "\n")
    print(table(doc))
    if args.readme:
        update_readme(ROOT / "README.md", doc, os.path.relpath(args.out, ROOT))
    return 0


def update_readme(path: Path, doc: dict, source: str) -> None:
    from pixel_displacement.bench import readme_section

    note = readme_section.generated_note(
        "bench/map_size_cost.py --readme", source, doc["created"], doc["machine"]
    )
    body = note + "\n\n" + table(doc)
    readme_section.write_section(path, "map_size_cost", body)


def table(doc: dict) -> str:
    """Markdown: per scene, each walk's frame time / PLAIN; budget ends summed over the walks."""
    names = [k for k in doc["rows"][0]["per_plain"] if k != "PLAIN"]
    lines = [
        f"fbm, REPEAT, 3 tiles, {doc['resolution'][0]}x{doc['resolution'][1]}, frame time / PLAIN "
        f"(PLAIN in ms), {doc['machine']['renderer']}:",
        "",
        "| map | view | PLAIN ms | " + " | ".join(names) + " | budget ends |",
        "|---|---|---:|" + "---:|" * len(names) + "---:|",
    ]
    for r in doc["rows"]:
        cells = " | ".join(f"{r['per_plain'][k]:.1f}" for k in names)
        lines.append(
            f"| {r['map_size']}^2 | {r['elevation_deg']:g} deg | {r['ms']['PLAIN']:.1f} | {cells} | "
            f"{sum(r['budget_ends'].values())} |"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
