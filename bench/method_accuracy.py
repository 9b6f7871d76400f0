# SPDX-License-Identifier: GPL-3.0-or-later
"""Every method's error and hardware-independent cost on the canonical scenes.

    .venv-5.2/bin/python bench/method_accuracy.py [--out bench/results/method_accuracy.json]

Prints one row per (scene, method) at the catalogue's default quality: uv
error in texels against the exact reference (mean, p99, max), wrong-hit and
hole rates, and height fetches per pixel from the shader's own counters.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
import pkgroot  # noqa: E402

pkgroot.ensure()
import bpy  # noqa: E402,F401  (loads Blender's gpu module)
from pixel_displacement.core import methods as catalogue  # noqa: E402
from pixel_displacement.core.records import MethodSettings  # noqa: E402
from pixel_displacement.render import accuracy, gpu_context, synthetic  # noqa: E402


def default_settings() -> list[MethodSettings]:
    out = []
    for m in catalogue.METHODS:
        out.append(MethodSettings(method_id=m.id, steps=m.steps or 16, refine=m.refine))
    for inner in ("CELLS_MAXMIP", "CELLS", "SECANT", "MAXMIP"):
        m = catalogue.method(inner)
        out.append(MethodSettings(method_id="INTERVAL", inner=inner, steps=m.steps or 16, refine=m.refine))
    out.append(MethodSettings(method_id="INTERVAL", inner="SECANT", bounds="NONE", steps=16, refine=4))
    return out


def measure(settings_list=None, scenes=None) -> list[dict]:
    rows = []
    for scene_name, surfaces, view in scenes or synthetic.canonical_scenes():
        for settings in settings_list or default_settings():
            ev = accuracy.evaluate_view(surfaces, view, settings)
            m = ev.metrics
            rows.append(
                {
                    "scene": scene_name,
                    "method": settings.label(),
                    "method_id": settings.method_id,
                    "inner": settings.inner if settings.uses_interval else "",
                    "bounds": settings.bounds if settings.uses_interval else "",
                    "uv_mean": m["uv_error_texels"]["mean"],
                    "uv_p99": m["uv_error_texels"]["p99"],
                    "uv_max": m["uv_error_texels"]["max"],
                    "wrong_hit_rate": m["wrong_hit_rate"],
                    "hole_rate": m["hole_rate"],
                    "extra_rate": m["extra_rate"],
                    "fetches_per_pixel": m["fetches_per_pixel"],
                    "finite": m["finite"],
                }
            )
    return rows


README = Path(__file__).resolve().parents[1] / "README.md"


def readme_table(rows: list[dict], backend: str) -> str:
    """Per method, the worst case over the canonical scenes (and the mean cost)."""
    by_method: dict[str, list[dict]] = {}
    for r in rows:
        by_method.setdefault(r["method"], []).append(r)
    lines = [
        f"Worst case over the {len({r['scene'] for r in rows})} canonical scenes at each method's default "
        f"quality; uv error in texels against the exact reference; fetches = height samples and map reads "
        f"per displaced pixel from the shader's counters (pass 1 amortised). Backend: {backend}. "
        "Regenerate: `make accuracy`.",
        "",
        "| method | p99 uv error | max uv error | wrong hits | holes | fetches / pixel |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for method, rs in by_method.items():
        lines.append(
            f"| {method} | {max(r['uv_p99'] for r in rs):.3f} | {max(r['uv_max'] for r in rs):.2f} | "
            f"{100 * max(r['wrong_hit_rate'] for r in rs):.2f}% | {100 * max(r['hole_rate'] for r in rs):.2f}% | "
            f"{sum(r['fetches_per_pixel'] for r in rs) / len(rs):.1f} |"
        )
    return "\n".join(lines)


def write_readme(table: str, readme: Path = README) -> None:
    from pixel_displacement.bench import readme_section

    readme_section.write_section(readme, "accuracy", table)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None, help="also write the rows as JSON")
    parser.add_argument("--readme", action="store_true", help="regenerate the README's accuracy table")
    args = parser.parse_args(argv)
    info = gpu_context.ensure_gpu_context()
    rows = measure()
    print(f"backend: {info.backend} / {info.renderer}")
    print(
        f"{'scene':24s} {'method':62s} {'mean':>7s} {'p99':>7s} {'max':>7s} {'wrong%':>7s} {'hole%':>6s} {'fetch':>6s}"
    )
    for r in rows:
        print(
            f"{r['scene']:24s} {r['method']:62s} {r['uv_mean']:7.3f} {r['uv_p99']:7.3f} {r['uv_max']:7.2f} "
            f"{100 * r['wrong_hit_rate']:7.3f} {100 * r['hole_rate']:6.3f} {r['fetches_per_pixel']:6.2f}"
        )
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(
            json.dumps({"backend": info.backend, "renderer": info.renderer, "rows": rows}, indent=1)
        )
    if args.readme:
        write_readme(readme_table(rows, f"{info.backend} / {info.renderer}"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
