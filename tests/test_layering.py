# SPDX-License-Identifier: GPL-3.0-or-later
"""The layers import only downwards, read from the source with ast (nothing is imported):

core/            pure numpy: no bpy, no gpu, nothing of render/, bake/, operators/ or ui/
gpu_shaders/     pure Python tables and the source assembler: no bpy, no gpu
render/          never bake/, operators/ or ui/; scene reading (Blender data in) never the draw layer
bake/            the bake pipeline: core/ and render/, never operators/ or ui/
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGE = "pixel_displacement"
DRAW_LAYER = {"render.passes", "render.shaders", "render.gpu_resources", "render.offscreen"}


def _module_name(path: Path) -> str:
    parts = path.relative_to(REPO).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports(path: Path) -> set[str]:
    """Every module a file imports, anywhere in it (function-level imports too), as names relative to the
    repository ("render.passes") for the add-on's own modules and as written for the others ("bpy")."""
    here = _module_name(path).split(".")
    package = here if path.name == "__init__.py" else here[:-1]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - (node.level - 1)] if node.level > 1 else package
                module = ".".join([*base, node.module] if node.module else base)
                # "from . import passes" imports a module too.
                out.update(f"{module}.{alias.name}".lstrip(".") for alias in node.names)
                out.add(module)
            else:
                out.add(node.module)
                out.update(f"{node.module}.{alias.name}" for alias in node.names)
    return {name[len(PACKAGE) + 1 :] if name.startswith(PACKAGE + ".") else name for name in out}


def _files(folder: str) -> list[Path]:
    return sorted((REPO / folder).rglob("*.py"))


def _hits(names: set[str], forbidden: set[str]) -> set[str]:
    return {n for n in names if any(n == f or n.startswith(f + ".") for f in forbidden)}


def test_the_import_reader_sees_relative_absolute_and_function_level_imports():
    """The reader must see what the checks below look for, or they could not fail."""
    folder = REPO / "render"
    assert {"bpy", "core.records", "core.surfaces"} <= imports(folder / "scene_reading.py")
    # "import gpu" and "from ..core import displaced_mesh" and "from . import shaders".
    assert {"gpu", "core.displaced_mesh", "render.shaders"} <= imports(folder / "ground_truth.py")
    # "from . import scene_cache" inside a function.
    assert "render.scene_cache" in imports(folder / "panel_messages.py")
    # "from pixel_displacement.render import ..." in a test, as absolute names.
    assert "render.accuracy" in imports(REPO / "tests" / "test_bake.py")


@pytest.mark.parametrize("path", _files("core"), ids=lambda p: p.name)
def test_core_imports_no_blender_no_gpu_and_no_upper_layer(path):
    assert not _hits(
        imports(path),
        {
            "bpy",
            "gpu",
            "gpu_extras",
            "mathutils",
            "blf",
            "bmesh",
            "render",
            "bake",
            "operators",
            "ui",
            "properties",
            "cli",
        },
    ), path


@pytest.mark.parametrize("path", _files("gpu_shaders"), ids=lambda p: p.name)
def test_the_shader_tables_import_no_blender_and_no_gpu(path):
    assert not _hits(imports(path), {"bpy", "gpu", "gpu_extras", "render", "operators", "ui"}), path


def test_scene_reading_and_the_synthetic_scenes_do_not_import_the_draw_layer():
    for name in ("scene_reading.py", "synthetic.py"):
        assert not _hits(imports(REPO / "render" / name), DRAW_LAYER | {"gpu", "gpu_extras"}), name


@pytest.mark.parametrize("path", _files("core") + _files("render"), ids=lambda p: p.name)
def test_core_and_render_never_import_operators_or_ui(path):
    assert not _hits(imports(path), {"operators", "ui"}), path


@pytest.mark.parametrize("path", _files("core") + _files("render"), ids=lambda p: p.name)
def test_core_and_render_never_import_the_bake(path):
    assert not _hits(imports(path), {"bake"}), path


@pytest.mark.parametrize("path", _files("bake"), ids=lambda p: p.name)
def test_the_bake_never_imports_operators_or_ui(path):
    assert not _hits(imports(path), {"operators", "ui", "properties"}), path
