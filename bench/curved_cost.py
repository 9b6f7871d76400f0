# SPDX-License-Identifier: GPL-3.0-or-later
"""What Blender's curved surface costs against the per-triangle (faceted) model, same frames.

    .venv-5.2/bin/python bench/curved_cost.py [--out bench/results/curved_cost.json]

For each curved scene (spheres, a torus) and exact method, the same view is
drawn with the curved march (one polytope per face, chords) and with the
faceted march (one shell, per-triangle planes), alternating in the same
rounds; figures are medians of the repeats.  Reported per configuration:
frame-time ratio curved / faceted (llvmpipe here: ratios, not milliseconds,
carry over), fetches and loop iterations per displaced pixel from the shader's
counters, chords per pixel, and the polytopes' overdraw (screen area of their
front faces over the covered pixels, from the geometry: fragments shaded per
covered pixel).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _import_package():
    sys.path.insert(0, os.fspath(ROOT / "tools"))
    import pkgroot

    pkgroot.ensure()
    import tempfile

    os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="pixel_displacement_bench_"))
    import bpy  # noqa: F401  (gpu needs bpy loaded)


def _overdraw(curved, view, mask_pixels: int) -> float:
    """Screen area of the polytopes' front-facing triangles per covered pixel."""
    vp = view.view_projection
    p = np.c_[curved.position.astype(np.float64), np.ones(len(curved.position))] @ vp.T
    ndc = p[:, :2] / p[:, 3:4]
    xy = (ndc * 0.5 + 0.5) * np.array([view.width, view.height])
    tri = xy.reshape(-1, 3, 2)
    area = 0.5 * (
        (tri[:, 1, 0] - tri[:, 0, 0]) * (tri[:, 2, 1] - tri[:, 0, 1])
        - (tri[:, 2, 0] - tri[:, 0, 0]) * (tri[:, 1, 1] - tri[:, 0, 1])
    )
    in_front = (p[:, 3].reshape(-1, 3) > 0).all(axis=1)
    return float(area[(area > 0) & in_front].sum() / max(mask_pixels, 1))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "curved_cost.json")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--width", type=int, default=960)
    parser.add_argument("--height", type=int, default=540)
    args = parser.parse_args(argv)
    _import_package()
    from pixel_displacement.core import height_maps, heightfield, meshes
    from pixel_displacement.core.records import MethodSettings
    from pixel_displacement.render import gpu_context, offscreen, synthetic

    info = gpu_context.ensure_gpu_context()
    scenes = {
        "sphere_32x16_smooth_noise": (meshes.uv_sphere(32, 16), "smooth_noise"),
        "sphere_12x6_bricks": (meshes.uv_sphere(12, 6), "bricks"),
        "torus_bricks": (meshes.torus(), "bricks"),
    }
    rows = []
    for name, (mesh, height_map) in scenes.items():
        field = heightfield.from_raw(height_maps.make(height_map, 512), "REPEAT", scale=0.1)
        curved = synthetic.surface(mesh, field, scale=0.1, model="CURVED")
        faceted = synthetic.surface(mesh, field, scale=0.1, model="FACETED")
        for elevation in (60.0, 20.0):
            view = synthetic.orbit_view(elevation, width=args.width, height=args.height, distance=3.6)
            small = synthetic.orbit_view(
                elevation, width=args.width // 2, height=args.height // 2, distance=3.6
            )
            for method in ("CELLS", "MAXMIP", "POM"):
                settings = MethodSettings(method_id=method)
                times = {"curved": [], "faceted": []}
                for _ in range(args.repeats):  # alternate, so drift hits both alike
                    for key, surface in (("curved", curved), ("faceted", faceted)):
                        times[key].extend(offscreen.time_frames([surface], view, settings, repeats=1))
                counters = {}
                for key, surface in (("curved", curved), ("faceted", faceted)):
                    r = offscreen.render([surface], small, settings)
                    counters[key] = {
                        "coverage": float(r.mask.mean()),
                        "fetches_per_pixel": r.fetches_per_pixel(),
                        "iterations_per_pixel": float(r.iterations[r.mask].mean()),
                    }
                    if key == "curved":
                        counters[key]["chords_per_pixel"] = float(r.t_lo[r.mask].mean())
                        counters[key]["overdraw"] = _overdraw(surface.curved, small, int(r.mask.sum()))
                row = {
                    "scene": name,
                    "elevation": elevation,
                    "method": method,
                    "time_ratio_curved_over_faceted": statistics.median(times["curved"])
                    / statistics.median(times["faceted"]),
                    "curved": counters["curved"],
                    "faceted": counters["faceted"],
                    "faces": curved.curved.stats(),
                }
                rows.append(row)
                print(
                    f"{name} {elevation:.0f}deg {method}: time x{row['time_ratio_curved_over_faceted']:.2f}, "
                    f"fetches {counters['curved']['fetches_per_pixel']:.1f} vs {counters['faceted']['fetches_per_pixel']:.1f}, "
                    f"chords {counters['curved']['chords_per_pixel']:.2f}, overdraw {counters['curved']['overdraw']:.2f}",
                    flush=True,
                )
    out = {
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "backend": info.backend,
        "renderer": info.renderer,
        "resolution": [args.width, args.height],
        "repeats": args.repeats,
        "rows": rows,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
