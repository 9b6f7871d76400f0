# SPDX-License-Identifier: GPL-3.0-or-later
"""One command for the benchmark: the quick sweep, or the full one with --full.

    .venv-5.2/bin/python bench/run.py            # quick: a few minutes on 2 cores with llvmpipe
    .venv-5.2/bin/python bench/run.py --full     # every scene, resolution and map size of issue 7

Writes bench/results/<mode>.json and one speed-vs-error SVG per scene under
bench/results/<mode>/, then regenerates the README table (bench/update_readme.py)
unless --no-readme.  The schema is in bench/README.md.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _import_package():
    sys.path.insert(0, os.fspath(ROOT / "tools"))
    import pkgroot

    pkgroot.ensure()
    # Blender reads its user folders once at start-up: keep the run away from the user's preferences.
    import tempfile

    os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="pixel_displacement_bench_"))
    import bpy  # noqa: F401  (gpu needs bpy loaded)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--full", action="store_true", help="the full sweep (720p/1080p/4K, maps 256..4096)")
    parser.add_argument("--out", type=Path, default=None, help="results JSON (bench/results/<mode>.json)")
    parser.add_argument("--families", nargs="*", default=None, help="only these method families")
    parser.add_argument("--scenes", type=int, default=None, help="only the first N scenes (a smoke run)")
    parser.add_argument("--no-readme", action="store_true", help="do not regenerate the README table")
    args = parser.parse_args(argv)
    _import_package()
    import json
    from dataclasses import replace

    from pixel_displacement.bench import analysis, plots, regressions, sweep, update_readme

    cfg = sweep.full_config() if args.full else sweep.quick_config()
    if args.scenes is not None:
        cfg = replace(cfg, scenes=cfg.scenes[: args.scenes])
    out = args.out or ROOT / "bench" / "results" / f"{cfg.mode}.json"
    doc = sweep.run(cfg, args.families)
    doc["source"] = os.path.relpath(out, ROOT)
    doc["commit"] = regressions.current_commit()
    # What moved against the committed results (read before this run's file replaces them).
    committed, measured_at = regressions.committed_results(ROOT / "bench" / "results" / f"{cfg.mode}.json")
    comparable = committed is not None and args.scenes is None and args.families is None
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(doc, indent=1, sort_keys=False) + "\n")
    svgs = plots.write_scene_plots(doc, out.parent / cfg.mode)
    print(f"wrote {out} and {len(svgs)} plots in {out.parent / cfg.mode} ({doc['seconds']:.0f} s)")
    for check in doc["targets"]:
        print(f"  {'met   ' if check['met'] else 'MISSED'} {check['name']}: {check['value']}")
    print(
        regressions.report(
            f"{cfg.mode} sweep",
            regressions.sweep_medians(committed) if comparable else {},
            regressions.sweep_medians(doc),
            measured_at,
            doc["commit"],
            unit="median frame time / PLAIN",
        )
    )
    if not args.no_readme:
        update_readme.update(ROOT / "README.md", doc)
        print("README.md benchmark table regenerated")
    problems = analysis.validate(doc)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
