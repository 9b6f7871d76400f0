# SPDX-License-Identifier: GPL-3.0-or-later
"""register() / unregister() can run again and again and leave nothing behind."""

from __future__ import annotations

import importlib

import bpy
import pytest
from blender_state import material_has_settings, registered_classes
from pixel_displacement import cli

PACKAGE = "pixel_displacement"


def cli_command_registered(capfd) -> bool:
    """Blender has no query for CLI commands; it warns when an id is registered twice."""
    capfd.readouterr()
    probe = bpy.utils.register_cli_command(cli.CLI_ID, lambda argv: 0)
    bpy.utils.unregister_cli_command(probe)
    out, err = capfd.readouterr()
    return "duplicate" in (out + err)


def assert_clean(capfd) -> None:
    assert registered_classes(PACKAGE) == []
    assert not material_has_settings()
    assert not cli_command_registered(capfd)


def assert_registered(capfd) -> None:
    # Exactly the classes each submodule declares in its `classes` tuple, no more, no fewer.
    declared = sorted(
        f"{c.__module__}.{c.__qualname__}"
        for name in ("properties", "operators", "ui")
        for c in importlib.import_module(f"{PACKAGE}.{name}").classes
    )
    assert f"{PACKAGE}.properties.PixelDisplacementSettings" in declared
    assert registered_classes(PACKAGE) == declared
    assert material_has_settings()
    assert isinstance(bpy.data.materials.new("Probe").pixel_displacement.enabled, bool)
    assert cli_command_registered(capfd)


@pytest.mark.compat
def test_register_unregister_twice(addon, capfd):
    # The session fixture has registered the add-on; leave it registered again at the end.
    assert_registered(capfd)
    for _ in range(2):
        addon.unregister()
        assert_clean(capfd)
        addon.register()
        assert_registered(capfd)


@pytest.mark.compat
def test_register_twice_does_not_duplicate(addon, capfd):
    addon.register()  # already registered: must not register the classes twice
    assert_registered(capfd)
    addon.unregister()
    assert_clean(capfd)
    addon.register()
