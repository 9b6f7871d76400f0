# SPDX-License-Identifier: GPL-3.0-or-later
"""``blender -b file.blend -c pixel_displacement bake --out DIR``: the bake from the command line."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import bpy

from ..bake import job as bake_job
from ..core import bake_plan
from ..core.results import Results
from ..render import ground_truth
from . import sweep_cli


def _resolution(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT such as 640x360, got {text!r}") from None
    if not (8 <= w <= 8192 and 8 <= h <= 8192):
        raise argparse.ArgumentTypeError("width and height must be between 8 and 8192")
    return w, h


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a number above 0, got {text!r}")
    return value


def _int_at_least(low: int, meaning: str):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"expected {meaning}, got {value}")
        return value

    return parse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--out",
        required=True,
        metavar="DIR",
        help="output folder (created if missing); //DIR is next to the .blend file, as in Blender",
    )
    parser.add_argument(
        "--methods",
        nargs="+",
        default=None,
        metavar="METHOD",
        help="methods to compare: ID for its default quality settings, or ID:N for N steps "
        "(N x N blocks for INTERVAL, an error target of N texels for AUTO); e.g. AUTO:0.1 INTERVAL POM:16 BUMP. "
        "Default: the Automatic method at 0.05 and 0.5 texel, the interval grid, "
        f"POM, relief, secant, max-mip, parallax and bump at 2-3 settings each. N is 1 to {bake_plan.MAX_STEPS} "
        "(a second per frame past that)",
    )
    parser.add_argument(
        "--resolution",
        type=_resolution,
        default=None,
        metavar="WxH",
        help="render size (default: the scene's render resolution at its percentage, as F12)",
    )
    parser.add_argument(
        "--objects",
        nargs="+",
        default=(),
        metavar="NAME",
        help="compare only these objects (default: every visible one)",
    )
    parser.add_argument(
        "--materials",
        nargs="+",
        default=(),
        metavar="NAME",
        help="compare only these materials (default: every one with the preview enabled)",
    )
    parser.add_argument(
        "--enable-preview",
        action="store_true",
        help="enable the preview for this run on the chosen materials (all with a displacement "
        "image when --materials is not given); the file is not changed",
    )
    parser.add_argument(
        "--camera", default="", metavar="NAME", help="camera object (default: the scene camera)"
    )
    parser.add_argument(
        "--demo",
        action="store_true",
        help="build the built-in demo scene (bricks, rock noise, spikes, steps on a plane, a sphere "
        "and a bent sheet) in a new scene and bake it",
    )
    parser.add_argument(
        "--max-triangles",
        type=_int_at_least(1, "at least 1"),
        default=ground_truth.DEFAULT_MAX_TRIANGLES,
        metavar="N",
        help="triangle budget of the ground-truth mesh: it is diced coarser (the report says by how much) "
        f"where a texel and half a pixel per micro-edge would exceed it (default {ground_truth.DEFAULT_MAX_TRIANGLES:,})",
    )
    parser.add_argument(
        "--texels-per-segment",
        type=_positive_float,
        default=1.0,
        metavar="T",
        help="ground-truth micro-triangle edge in height texels, above 0 (default 1)",
    )
    parser.add_argument(
        "--repeats",
        type=_int_at_least(1, "at least 1"),
        default=5,
        help="timed frames per method (median reported)",
    )
    parser.add_argument(
        "--docs",
        type=Path,
        default=None,
        metavar="DIR",
        help="also copy the interval grid's sheet and the speed-vs-error plot to DIR as small "
        "images (make demo: docs/)",
    )
    parser.add_argument("--no-cycles", action="store_true", help="skip the Cycles final-look reference")
    parser.add_argument(
        "--cycles-samples",
        type=_int_at_least(0, "0 (skip Cycles) or more"),
        default=16,
        metavar="N",
        help="Cycles samples (default 16); 0 skips the Cycles reference, as in the operator",
    )
    sweep_cli.add_task_arguments(parser)
    sweep_cli.add_plan_arguments(parser)


def run(args: argparse.Namespace) -> int:
    """Compare the per-pixel methods with true subdivided displacement and write a report."""
    try:
        plan = bake_plan.parse_methods(args.methods) if args.methods else bake_plan.default_plan()
        if args.blend and not args.plan:
            sweep_cli.open_task_file(args.blend)  # first: a // folder is next to the opened file
        out = bake_job.resolve_out_dir(args.out)
        if args.plan:
            return sweep_cli.run_plan(args, out.resolve())
        if not sweep_cli.claim_task(args, out):
            print(f"bake: task {args.sweep_task} is already done in {out}; nothing to do")
            return 0
    except (ValueError, bake_job.BakeError) as error:  # SweepError is a ValueError
        print(f"bake: {error}", file=sys.stderr)
        return 2
    if args.demo:
        from ..bake import demo_scenes

        scene = demo_scenes.build()
        print(f"demo scene built: {scene.name}", flush=True)
    else:
        scene = bpy.context.scene
    if args.frame is not None:
        scene.frame_set(args.frame)
    options = bake_job.BakeOptions(
        out_dir=out,
        plan=plan,
        resolution=args.resolution,
        camera=args.camera,
        max_triangles=args.max_triangles,
        texels_per_segment=args.texels_per_segment,
        repeats=args.repeats,
        cycles=not args.no_cycles and args.cycles_samples > 0,
        cycles_samples=args.cycles_samples,
        objects=tuple(args.objects),
        materials=tuple(args.materials),
        enable_preview=args.enable_preview,
    )
    try:
        job = bake_job.BakeJob(scene, options)
        results = job.run(progress=lambda text: print(text, flush=True))
    except bake_job.BakeError as error:
        print(f"bake: {error}", file=sys.stderr)
        return 1
    finally:
        if args.demo:
            from ..bake import demo_scenes

            demo_scenes.remove(scene)
    if args.docs is not None:
        _copy_docs(results, out, args.docs)
    job.log.replay(lambda entry: print(f"{entry.severity.lower()}: {entry.text}", file=sys.stderr))
    print(f"done in {results.seconds or 0:.1f} s: {out / 'report.html'}")
    return 0


def _copy_docs(results: Results, out: Path, docs: Path) -> None:
    """The README's demo images: one sheet (the interval grid's, else the first) scaled down, and the plot."""
    from ..core import images

    docs.mkdir(parents=True, exist_ok=True)
    rows = results.rows
    if not rows:
        return
    interval = [r for r in rows if r.method_id == "INTERVAL"]
    row = interval[len(interval) // 2] if interval else rows[0]
    sheet = images.read_image(out / row.files["sheet"])
    images.write_png_encoded(docs / "demo_sheet.png", images.resize(sheet, 960))
    (docs / "demo_speed_error.svg").write_text(
        (out / "speed_error.svg").read_text(encoding="utf-8"), encoding="utf-8"
    )
    print(f"docs images written: {docs / 'demo_sheet.png'}, {docs / 'demo_speed_error.svg'}", flush=True)
