# SPDX-License-Identifier: GPL-3.0-or-later
"""Material settings are saved in the .blend and come back on reload."""

from __future__ import annotations

import bpy
import pytest
from conftest import reset_factory_settings
from pixel_displacement.core import methods

# Every setting away from its default, so a value that is not saved shows.
CHANGED = {
    "enabled": True,
    "method": "RELIEF",
    "interval_inner": "MAXMIP",
    "interval_bounds": "NONE",
    "block_size": "8",
    "quality_mode": "FIXED",
    "error_target": 0.25,
    "steps": 48,
    "refine_steps": 9,
    "height_source": "IMAGE",
    "uv_map": "Baked UVs",
    "scale": -0.3,
    "midlevel": 0.25,
    "invert_height": True,
    "flip_tangent": True,
    "flip_bitangent": True,
    "lock_to_object_scale": False,
    "fade_distance": 12.5,
    "self_shadow": True,
    "silhouettes": False,
    "debug_view": "ERROR",
}

DEFAULTS = {
    "enabled": False,
    "method": "AUTO",
    "interval_inner": "CELLS_MAXMIP",
    "interval_bounds": "PYRAMID",
    "block_size": "4",
    "quality_mode": "AUTO",
    "error_target": 0.05,
    "steps": 16,
    "refine_steps": 4,
    "height_source": "NODE",
    "uv_map": "",
    "scale": 0.1,
    "midlevel": 0.5,
    "invert_height": False,
    "flip_tangent": False,
    "flip_bitangent": False,
    "lock_to_object_scale": True,
    "fade_distance": 0.0,
    "self_shadow": False,
    "silhouettes": True,
    "debug_view": "SHADED",
}


def test_defaults(addon):
    reset_factory_settings()
    settings = bpy.data.materials.new("Defaults").pixel_displacement
    for name, value in DEFAULTS.items():
        assert getattr(settings, name) == pytest.approx(value), name
    assert settings.height_image is None


def test_method_enum_follows_the_catalogue(addon):
    items = addon.properties.PixelDisplacementSettings.bl_rna.properties["method"].enum_items
    assert [item.identifier for item in items] == ["AUTO", "INTERVAL", *(m.id for m in methods.METHODS)]
    inner = addon.properties.PixelDisplacementSettings.bl_rna.properties["interval_inner"].enum_items
    assert [item.identifier for item in inner] == list(methods.INTERVAL_INNER_METHODS)


def test_every_setting_has_a_tooltip(addon):
    properties = addon.properties.PixelDisplacementSettings.bl_rna.properties
    for prop in properties:
        if prop.identifier in ("rna_type", "name"):
            continue
        assert prop.description, f"{prop.identifier} has no tooltip"


def test_settings_survive_save_and_reload(addon, tmp_path):
    reset_factory_settings()
    material = bpy.data.materials.new("Displaced")
    image = bpy.data.images.new("Height", 8, 8, float_buffer=True)
    settings = material.pixel_displacement
    for name, value in CHANGED.items():
        setattr(settings, name, value)
    settings.height_image = image
    material.use_fake_user = True  # nothing else uses it in an empty file

    path = tmp_path / "settings.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    reset_factory_settings()
    assert "Displaced" not in bpy.data.materials
    bpy.ops.wm.open_mainfile(filepath=str(path))

    reloaded = bpy.data.materials["Displaced"].pixel_displacement
    for name, value in CHANGED.items():
        assert getattr(reloaded, name) == pytest.approx(value), name
    assert reloaded.height_image is not None
    assert reloaded.height_image.name == "Height"
    reset_factory_settings()
