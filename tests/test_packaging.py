# SPDX-License-Identifier: GPL-3.0-or-later
"""The extension zip: built and validated by Blender's own tool, installed, enabled, disabled."""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import package
import pytest

REPO = Path(__file__).resolve().parents[1]
HERE = Path(__file__).resolve().parent

# Paths that must never ship (blender_manifest.toml [build] paths_exclude_pattern).
EXCLUDED_PREFIXES = (
    "tests/",
    ".ci/",
    "bench/",
    "tools/",
    "requirements/",
    ".venv-",
    "out/",
    "docs/",
    "build/",
    ".git",
    ".pytest_cache/",
    ".hypothesis/",
    "pyproject.toml",
)
REQUIRED = (
    "blender_manifest.toml",
    "__init__.py",
    "properties.py",
    "cli.py",
    "render/__init__.py",
    "render/gpu_context.py",
    "core/__init__.py",
    "core/methods.py",
    "operators/__init__.py",
    "bake/__init__.py",
    "bake/job.py",
    "ui/__init__.py",
    "gpu_shaders/assemble.py",
    "gpu_shaders/displace_frag.glsl",
    "gpu_shaders/interval_frag.glsl",
    "gpu_shaders/methods/cells.glsl",
)


@pytest.fixture(scope="module")
def built_zip(tmp_path_factory) -> Path:
    return package.build(tmp_path_factory.mktemp("package"))


@pytest.mark.compat
def test_zip_is_named_after_the_manifest(built_zip):
    with (REPO / "blender_manifest.toml").open("rb") as file:
        manifest = tomllib.load(file)
    assert built_zip.name == f"{manifest['id']}-{manifest['version']}.zip"
    assert manifest["blender_version_min"] == "4.5.0"
    assert len(manifest["tagline"]) < 64 and not manifest["tagline"].endswith(".")


@pytest.mark.compat
def test_zip_holds_the_addon_and_nothing_else(built_zip):
    with zipfile.ZipFile(built_zip) as archive:
        names = archive.namelist()
    for required in REQUIRED:
        assert required in names, f"{required} missing from {built_zip.name}"
    shipped_junk = [
        name
        for name in names
        if name.startswith(EXCLUDED_PREFIXES) or "__pycache__/" in name or name == "Makefile"
    ]
    assert shipped_junk == []


@pytest.mark.compat
def test_install_enable_disable_enable(built_zip, tmp_path):
    env = dict(os.environ, BLENDER_USER_RESOURCES=os.fspath(tmp_path / "user"))
    repo_dir = tmp_path / "extensions"
    check_script = HERE / "package_install_check.py"
    result = subprocess.run(
        [sys.executable, os.fspath(check_script), os.fspath(built_zip), os.fspath(repo_dir)],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        timeout=300,
        check=False,
    )
    output = result.stdout + result.stderr
    assert result.returncode == 0, output
    assert "install check passed" in result.stdout, output
    assert "Traceback" not in output, output
    assert (repo_dir / "pixel_displacement" / "blender_manifest.toml").is_file()
    assert not (repo_dir / "pixel_displacement" / "tests").exists()
