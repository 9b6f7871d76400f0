# SPDX-License-Identifier: GPL-3.0-or-later
"""Install the built zip into a temporary extension repository and cycle it.

Run by test_packaging.py in its own Blender process (the bpy wheel), with
BLENDER_USER_RESOURCES pointing at a temporary folder:

    python package_install_check.py ZIP REPO_DIR

Exits 0 and prints ``install check passed`` when every step worked; on the
first failure prints what went wrong and exits 1.
"""

from __future__ import annotations

import sys

# isort: off
import bpy  # first: it puts Blender's script modules (addon_utils) on sys.path
import addon_utils

# isort: on
from blender_state import material_has_settings, registered_classes


def check(condition: bool, message: str) -> None:
    if not condition:
        print(f"install check failed: {message}")
        sys.exit(1)


def main(zip_path: str, repo_dir: str) -> None:
    result = bpy.ops.preferences.extension_repo_add(
        name="pixel_displacement_test", type="LOCAL", use_custom_directory=True, custom_directory=repo_dir
    )
    check(result == {"FINISHED"}, f"extension_repo_add returned {result}")
    repos = [r for r in bpy.context.preferences.extensions.repos if r.name == "pixel_displacement_test"]
    check(len(repos) == 1, "the new repository is not in the preferences")
    module = f"bl_ext.{repos[0].module}.pixel_displacement"

    result = bpy.ops.extensions.package_install_files(
        filepath=zip_path, repo=repos[0].module, enable_on_install=True
    )
    check(result == {"FINISHED"}, f"package_install_files returned {result}")
    check(module in bpy.context.preferences.addons, f"{module} is not enabled after install")
    check(material_has_settings(), "Material.pixel_displacement missing after install")
    check(registered_classes(module) != [], "no classes registered after install")

    for cycle in range(2):
        addon_utils.disable(module, default_set=True, handle_error=None)
        check(module not in bpy.context.preferences.addons, f"{module} still enabled after disable")
        left = registered_classes(module)
        check(left == [], f"classes left after disable #{cycle + 1}: {left}")
        check(not material_has_settings(), f"Material.pixel_displacement left after disable #{cycle + 1}")

        enabled = addon_utils.enable(module, default_set=True, handle_error=None)
        check(enabled is not None, f"enable #{cycle + 1} failed")
        check(material_has_settings(), f"Material.pixel_displacement missing after enable #{cycle + 1}")

    addon_utils.disable(module, default_set=True, handle_error=None)
    check(registered_classes(module) == [], "classes left after the last disable")
    print("install check passed")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
