# SPDX-License-Identifier: GPL-3.0-or-later
"""What Blender's curved surface costs against the per-triangle (faceted) model, same frames.

    .venv-5.2/bin/python bench/curved_cost.py [--out bench/results/curved_cost.json] [--readme]

    .venv-5.2/bin/python bench/curved_cost.py --readme-only   (the README table from the JSON, no Blender)

For each curved scene (UV spheres, a torus) and method (the exact walks, POM
and the Automatic pick), the same view is drawn with the curved march (one
polytope per face, chords) and with the faceted march (one shell,
per-triangle planes), alternating in the same rounds; figures are medians of
the repeats.  Reported per configuration: frame-time ratio curved / faceted
(llvmpipe here: ratios, not milliseconds, carry over), fetches and loop
iterations per displaced pixel, and the curved march's own counters
(ShaderSpec.count_fragments): fragments run per covered pixel (every
fragment runs the shader on llvmpipe, which tests depth late when a shader
writes it), those that searched their face (not entered under its sheet),
those with a hit, chords walked per covered pixel, and the hit's chords per
ray; and the polytopes' geometric overdraw (screen area of every polytope's
front faces over the covered pixels).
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


SCENES = {  # name: (mesh, height map)
    "sphere_32x16_smooth_noise": ("uv_sphere", (32, 16), "smooth_noise"),
    "sphere_24x12_rock_noise": ("uv_sphere", (24, 12), "rock_noise"),
    "sphere_12x6_bricks": ("uv_sphere", (12, 6), "bricks"),
    "torus_bricks": ("torus", (), "bricks"),
}
ELEVATIONS = (60.0, 20.0)
METHODS = ("CELLS", "MAXMIP", "POM", "AUTO")  # AUTO: the Automatic method's pick for the curved surface


def _settings(method: str, curved_surface, view):
    from pixel_displacement.core import method_choice
    from pixel_displacement.core.records import MethodSettings

    if method == "AUTO":
        return method_choice.automatic_settings([curved_surface], view, {"error_target": 0.05})
    return MethodSettings(method_id=method)


def _counts(offscreen, surface, view, settings) -> dict:
    """The curved march's own counters: one render for the hits, one counting pass (every fragment)."""
    r = offscreen.render([surface], view, settings)
    counts = offscreen.curved_fragment_counts([surface], view, settings).reshape(-1, 4).astype(np.float64)
    covered = max(int(r.mask.sum()), 1)
    ran, searched, hits, walked = counts.sum(axis=0) / covered
    winner_chords = r.t_lo[r.mask]
    return {
        "coverage": float(r.mask.mean()),
        "fetches_per_pixel": r.fetches_per_pixel(),
        "iterations_per_pixel": float(r.iterations[r.mask].mean()),
        "fragments_per_covered_pixel": float(ran),
        "searched_fragments_per_covered_pixel": float(searched),
        "hit_fragments_per_covered_pixel": float(hits),
        "chords_walked_per_covered_pixel": float(walked),
        "chords_per_ray_median": float(np.median(winner_chords)) if winner_chords.size else 0.0,
        "chords_per_ray_mean": float(winner_chords.mean()) if winner_chords.size else 0.0,
        "overdraw": _overdraw(surface.curved, view, covered),
    }


def readme_table(doc: dict) -> str:
    """The README's curved cost table from a results file (bench/results/curved_cost.json)."""
    rows = doc["rows"]
    ratios = [r["time_ratio_curved_over_faceted"] for r in rows]
    frag = [r["curved"]["fragments_per_covered_pixel"] for r in rows]
    chords = [r["curved"]["chords_per_ray_median"] for r in rows]
    lines = [
        f"Curved / faceted frame time, same method and view ({doc['renderer']}, {doc['backend']}, "
        f"{doc['resolution'][0]}x{doc['resolution'][1]}, {doc['repeats']} interleaved rounds, medians; "
        f"`bench/curved_cost.py`, {doc['created']}): median {statistics.median(ratios):.2f}x, "
        f"{min(ratios):.2f} to {max(ratios):.2f}x; fragments run per covered pixel "
        f"{min(frag):.2f} to {max(frag):.2f} (counted by the shader); chords per ray (the hit's), median "
        f"{statistics.median(chords):.1f}.",
        "",
        "| scene | elevation | method | curved / faceted | fragments / px (run, searched, hit) | "
        "chords / ray (median, mean) | chords walked / px |",
        "|---|---:|---|---:|---|---|---:|",
    ]
    for r in rows:
        c = r["curved"]
        lines.append(
            f"| {r['scene']} | {r['elevation']:.0f} | {r['method_label']} | "
            f"{r['time_ratio_curved_over_faceted']:.2f} | {c['fragments_per_covered_pixel']:.2f}, "
            f"{c['searched_fragments_per_covered_pixel']:.2f}, {c['hit_fragments_per_covered_pixel']:.2f} | "
            f"{c['chords_per_ray_median']:.0f}, {c['chords_per_ray_mean']:.2f} | "
            f"{c['chords_walked_per_covered_pixel']:.2f} |"
        )
    return "\n".join(lines) + "\n"


def update_readme(readme: Path, doc: dict) -> None:
    from pixel_displacement.bench import readme_section

    readme_section.write_section(readme, "curved_cost", readme_table(doc))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "curved_cost.json")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--width", type=int, default=960)
    parser.add_argument("--height", type=int, default=540)
    parser.add_argument("--scenes", default=",".join(SCENES), help="comma-separated names")
    parser.add_argument("--methods", default=",".join(METHODS))
    parser.add_argument("--readme", action="store_true", help="also regenerate README.md's curved cost table")
    parser.add_argument(
        "--readme-only", action="store_true", help="only regenerate the README table from --out (no Blender)"
    )
    args = parser.parse_args(argv)
    if args.readme_only:
        update_readme(ROOT / "README.md", json.loads(args.out.read_text()))
        print(f"README.md curved cost table regenerated from {args.out}")
        return 0
    _import_package()
    from pixel_displacement.core import height_maps, heightfield, meshes
    from pixel_displacement.render import gpu_context, offscreen, synthetic

    info = gpu_context.ensure_gpu_context()
    rows = []
    for name in args.scenes.split(","):
        builder, shape, height_map = SCENES[name]
        mesh = getattr(meshes, builder)(*shape)
        field = heightfield.from_raw(height_maps.make(height_map, 512), "REPEAT", scale=0.1)
        curved = synthetic.surface(mesh, field, scale=0.1, model="CURVED")
        faceted = synthetic.surface(mesh, field, scale=0.1, model="FACETED")
        for elevation in ELEVATIONS:
            view = synthetic.orbit_view(elevation, width=args.width, height=args.height, distance=3.6)
            small = synthetic.orbit_view(
                elevation, width=args.width // 2, height=args.height // 2, distance=3.6
            )
            for method in args.methods.split(","):
                settings = _settings(method, curved, view)
                times = {"curved": [], "faceted": []}
                for _ in range(args.repeats):  # alternate, so drift hits both alike
                    for key, surface in (("curved", curved), ("faceted", faceted)):
                        times[key].extend(offscreen.time_frames([surface], view, settings, repeats=1))
                r_faceted = offscreen.render([faceted], small, settings)
                row = {
                    "scene": name,
                    "elevation": elevation,
                    "method": method,
                    "method_label": settings.label() if method == "AUTO" else method,
                    "time_ratio_curved_over_faceted": statistics.median(times["curved"])
                    / statistics.median(times["faceted"]),
                    "curved_ms": 1e3 * statistics.median(times["curved"]),
                    "faceted_ms": 1e3 * statistics.median(times["faceted"]),
                    "curved": _counts(offscreen, curved, small, settings),
                    "faceted": {
                        "coverage": float(r_faceted.mask.mean()),
                        "fetches_per_pixel": r_faceted.fetches_per_pixel(),
                        "iterations_per_pixel": float(r_faceted.iterations[r_faceted.mask].mean()),
                    },
                    "faces": curved.curved.stats(),
                }
                rows.append(row)
                c = row["curved"]
                print(
                    f"{name} {elevation:.0f}deg {row['method_label']}: "
                    f"time x{row['time_ratio_curved_over_faceted']:.2f}, fragments/px "
                    f"{c['fragments_per_covered_pixel']:.2f} (searched {c['searched_fragments_per_covered_pixel']:.2f}), "
                    f"chords/ray median {c['chords_per_ray_median']:.0f} mean {c['chords_per_ray_mean']:.2f}",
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
    if args.readme:
        update_readme(ROOT / "README.md", out)
        print("README.md curved cost table regenerated")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
