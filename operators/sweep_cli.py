# SPDX-License-Identifier: GPL-3.0-or-later
"""The sweep on the command line: ``bake --plan`` (and ``--jobs N``), a task's own options, ``bake-merge``.

    blender -b -c pixel_displacement bake --plan --out SWEEP --files a.blend b.blend --cameras ALL
    blender -b -c pixel_displacement bake --plan --out SWEEP --files ... --jobs 2     # a farm of one machine
    blender -b -c pixel_displacement bake-merge SWEEP

``--plan`` writes SWEEP/plan.json and prints one command line per task; each is what a farm runs.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from ..bake import sweep as bake_sweep
from ..core import sweep, sweep_report
from ..core.sweep import SweepError


def add_task_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of one bake that a sweep task sets (useful alone too)."""
    parser.add_argument(
        "--blend", default=None, metavar="FILE", help="open this .blend before baking (a sweep task's file)"
    )
    parser.add_argument("--frame", type=int, default=None, metavar="N", help="bake at this frame")
    parser.add_argument(
        "--sweep-task",
        default=None,
        metavar="ID",
        help="this bake is task ID of a sweep: --out is its own folder; a finished task is not baked again",
    )


def add_plan_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--plan",
        action="store_true",
        help="plan a sweep instead of baking: --out is the sweep folder; writes plan.json and prints one "
        "command line per task (files x cameras x frames x method groups)",
    )
    parser.add_argument("--files", nargs="+", default=[], metavar="FILE", help="the sweep's .blend files")
    parser.add_argument(
        "--cameras",
        nargs="+",
        default=[],
        metavar="NAME",
        help="cameras per file: names, or ALL for every camera object (default: the scene camera)",
    )
    parser.add_argument(
        "--frames",
        nargs="+",
        default=[],
        metavar="N",
        help="frames, such as 1 12 20-24 (default: the saved one)",
    )
    parser.add_argument(
        "--method-groups",
        nargs="+",
        default=[],
        metavar="NAME=METHODS",
        help="split each bake into tasks by method, e.g. fast=POM:8,PARALLAX exact=INTERVAL,MAXMIP",
    )
    parser.add_argument(
        "--jobs",
        type=int,
        default=0,
        metavar="N",
        help="run the planned tasks here as N processes, then merge (0: only plan)",
    )


def _shared_bake_args(args: argparse.Namespace) -> tuple[str, ...]:
    """The options every task of the sweep bakes with, as command-line words."""
    out = []
    if args.resolution is not None:
        out += ["--resolution", f"{args.resolution[0]}x{args.resolution[1]}"]
    out += ["--repeats", str(args.repeats), "--max-triangles", str(args.max_triangles)]
    out += [
        "--texels-per-segment",
        repr(args.texels_per_segment),
        "--cycles-samples",
        str(args.cycles_samples),
    ]
    if args.no_cycles:
        out.append("--no-cycles")
    if args.objects:
        out += ["--objects", *args.objects]
    if args.materials:
        out += ["--materials", *args.materials]
    if args.enable_preview:
        out.append("--enable-preview")
    return tuple(out)


def run_plan(args: argparse.Namespace, sweep_dir: Path) -> int:
    """bake --plan: write the plan, print its commands; with --jobs N run them here and merge."""
    try:
        if args.blend or args.sweep_task or args.frame is not None or args.demo:
            raise SweepError(
                "--plan takes --files, --cameras and --frames, not --blend, --frame, --sweep-task or --demo"
            )
        if args.jobs < 0:
            raise SweepError(f"--jobs is 0 (only plan) or more, got {args.jobs}")
        tasks = bake_sweep.make_plan(
            sweep_dir,
            args.files,
            args.cameras,
            sweep.parse_frames(args.frames),
            sweep.parse_groups(args.method_groups),
            tuple(args.methods or ()),
            _shared_bake_args(args),
        )
    except SweepError as error:
        print(f"bake --plan: {error}", file=sys.stderr)
        return 2
    print(f"{len(tasks)} tasks planned: {sweep_dir / sweep.PLAN_NAME}")
    for task in tasks:
        print(shlex.join(task.command(sweep_dir)))
    if not args.jobs:
        return 0
    codes = bake_sweep.run_local(tasks, sweep_dir, args.jobs)
    failed = [task_id for task_id, code in codes.items() if code != 0]
    if failed:
        print(
            f"bake --plan: {len(failed)} of {len(tasks)} tasks failed (logs in {sweep_dir / sweep.LOGS_DIR})"
        )
    return max(_merge(sweep_dir), 1 if failed else 0)


def open_task_file(path: str) -> None:
    """--blend: open the task's file before anything else is read."""
    bake_sweep.open_blend(path)


def claim_task(args: argparse.Namespace, out: Path) -> bool:
    """--sweep-task: claim the task's folder before the bake writes.  False: the task is already done."""
    if args.sweep_task is None:
        return True
    return bake_sweep.begin_task(out, args.sweep_task)


def _merge(sweep_dir: Path) -> int:
    try:
        merged = sweep.merge(sweep_dir)
    except SweepError as error:
        print(f"bake-merge: {error}", file=sys.stderr)
        return 2
    path = sweep_report.write(merged, sweep_dir)
    for problem in merged.problems:
        print(f"bake-merge: {problem}", file=sys.stderr)
    for shard in merged.not_done:
        print(f"bake-merge: {shard.task.id}: {shard.status}: {shard.why}", file=sys.stderr)
    print(f"merged {len(merged.done)} of {len(merged.shards)} shards: {path}")
    return 0 if not merged.not_done and not merged.problems else 1


def add_merge_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("sweep", metavar="SWEEP", help="the sweep folder (holding plan.json and tasks/)")


def run_merge(args: argparse.Namespace) -> int:
    """Merge a sweep's shards into one report (SWEEP/merged/); exit 1 if any shard is missing or failed."""
    return _merge(Path(args.sweep))
