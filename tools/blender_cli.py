#!/usr/bin/env python3
# SPDX-License-Identifier: GPL-3.0-or-later
"""Run the add-on's command line from the development environment's bpy wheel.

    python tools/blender_cli.py bake --out out/demo

does what ``blender -b -c pixel_displacement bake --out out/demo`` does in an
installed Blender: the repository is imported as ``pixel_displacement``, the
add-on is registered, ``cli.main`` runs, and its exit code is ours.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import pkgroot  # noqa: E402  (needs the line above)


def run(argv: list[str]) -> int:
    pkgroot.ensure()
    import bpy  # noqa: F401  (bpy first: the add-on's modules expect it loaded)
    import pixel_displacement
    from pixel_displacement import cli

    pixel_displacement.register()
    try:
        return cli.main(argv)
    finally:
        pixel_displacement.unregister()


if __name__ == "__main__":
    code = run(sys.argv[1:])
    import bpy

    if bpy.app.version < (5, 0, 0):
        # bpy 4.5 can hang for ever in a static destructor at exit after reading a .blend (its
        # delayed-close thread; see tests/conftest.py): the add-on is unregistered, so end here.
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)
