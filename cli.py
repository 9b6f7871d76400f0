# SPDX-License-Identifier: GPL-3.0-or-later
"""Command line: ``blender -b -c pixel_displacement <subcommand> ...``.

Subcommands live in ``SUBCOMMANDS``: name -> (add_arguments, run).
``add_arguments(parser)`` fills an argparse sub-parser; ``run(args) -> int``
does the work and returns the exit code; the first line of its docstring is
the subcommand's help.  A module adds its subcommand with one line::

    cli.SUBCOMMANDS["bake"] = (add_arguments, run)

``main`` never lets a traceback out: usage errors return 2, failures return
1 with a one-line message on stderr.
"""

from __future__ import annotations

import argparse
import platform
import sys
from collections.abc import Callable, Sequence

import bpy

from .core.version import addon_version

PROG = "blender -b -c pixel_displacement"
CLI_ID = "pixel_displacement"

AddArguments = Callable[[argparse.ArgumentParser], None]
Run = Callable[[argparse.Namespace], int]


def _add_info_arguments(parser: argparse.ArgumentParser) -> None:
    del parser  # info takes no options


def _run_info(args: argparse.Namespace) -> int:
    """Print the GPU context and the versions this add-on runs with."""
    del args
    import numpy

    from .render.gpu_context import ensure_gpu_context

    try:
        import OpenImageIO

        oiio = str(getattr(OpenImageIO, "__version__", None) or OpenImageIO.VERSION_STRING)
    except ImportError:
        oiio = "not importable"
    info = ensure_gpu_context()
    lines = (
        ("Pixel Displacement", addon_version()),
        ("Blender", info.blender_version),
        ("Python", platform.python_version()),
        ("numpy", numpy.__version__),
        ("OpenImageIO", oiio),
        ("GPU backend", info.backend),
        ("GPU vendor", info.vendor),
        ("GPU renderer", info.renderer),
        ("GPU version", info.version),
    )
    width = max(len(name) for name, _ in lines)
    for name, value in lines:
        print(f"{name + ':':<{width + 1}} {value}")
    return 0


SUBCOMMANDS: dict[str, tuple[AddArguments, Run]] = {
    "info": (_add_info_arguments, _run_info),
}


def _first_doc_line(function: Callable[..., object]) -> str:
    doc = (function.__doc__ or "").strip()
    return doc.splitlines()[0] if doc else ""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Pixel Displacement: per-pixel displacement preview, checked against true geometry.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, (add_arguments, run) in SUBCOMMANDS.items():
        help_text = _first_doc_line(run)
        sub_parser = sub.add_parser(name, help=help_text, description=help_text)
        add_arguments(sub_parser)
        sub_parser.set_defaults(_run=run)
    return parser


def main(argv: Sequence[str]) -> int:
    """Parse ``argv`` (without the program name), run the subcommand, return its exit code."""
    parser = build_parser()
    try:
        args = parser.parse_args(list(argv))
    except SystemExit as exit_:
        # argparse exits on --help (0) and on usage errors (2, message printed).
        return exit_.code if isinstance(exit_.code, int) else 2
    try:
        return int(args._run(args))
    except KeyboardInterrupt:
        print(f"{PROG} {args.command}: interrupted", file=sys.stderr)
        return 130
    except Exception as error:  # a message, never a traceback, for the person at the terminal
        print(f"{PROG} {args.command}: error: {error}", file=sys.stderr)
        return 1


_handle = None


def register() -> None:
    global _handle
    _handle = bpy.utils.register_cli_command(CLI_ID, main)


def unregister() -> None:
    global _handle
    if _handle is not None:
        bpy.utils.unregister_cli_command(_handle)
        _handle = None
