# SPDX-License-Identifier: GPL-3.0-or-later
"""The add-on's version, read from the manifest that ships with it (the command line's info, the cost
calibration's record of what measured it)."""

from __future__ import annotations

import tomllib
from pathlib import Path

MANIFEST = Path(__file__).resolve().parents[1] / "blender_manifest.toml"


def addon_version() -> str:
    """The version in the manifest that ships with the add-on."""
    with MANIFEST.open("rb") as file:
        return str(tomllib.load(file)["version"])
