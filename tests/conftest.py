# SPDX-License-Identifier: GPL-3.0-or-later
"""Real Blender (the bpy wheel), real GPU: no mocks, no skips.

The repository is imported as the package ``pixel_displacement`` through
``tools/pkgroot.py``, as Blender would import the installed extension.
Blender's user folders point at a temporary directory, so the tests never
read or write the preferences or extensions of the person running them.

With ``PD_PURE_PYTHON=1`` (``make test`` runs the pure tests, ``tests/core``
and ``tests/test_layering.py``, so first) importing Blender's or the GPU's
modules fails outright, which proves they need neither; otherwise bpy is
loaded here first, as Blender's gpu module needs it.
"""

from __future__ import annotations

import atexit
import importlib.abc
import os
import shutil
import sys
import tempfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, os.fspath(REPO / "tools"))
import pkgroot  # noqa: E402  (needs the line above)

pkgroot.ensure()

# Must be set before bpy is imported: Blender reads it once at start-up.
_USER_RESOURCES = tempfile.mkdtemp(prefix="pixel_displacement_user_")
atexit.register(shutil.rmtree, _USER_RESOURCES, ignore_errors=True)
os.environ["BLENDER_USER_RESOURCES"] = _USER_RESOURCES
# The Automatic method weighs with its built-in costs whatever this machine calibrated (render/
# cost_calibration.py): picks stay those the tests are stated on.  tests/test_cost_calibration.py unsets it.
os.environ["PIXEL_DISPLACEMENT_COSTS"] = "built-in"

BLENDER_MODULES = ("bpy", "gpu", "gpu_extras", "mathutils", "bmesh", "blf", "bpy_extras")


class _NoBlender(importlib.abc.MetaPathFinder):
    """Refuses Blender's modules (PD_PURE_PYTHON=1): a pure test that reaches for them fails."""

    def find_spec(self, fullname, path=None, target=None):
        if fullname.split(".")[0] in BLENDER_MODULES:
            raise ImportError(f"{fullname} imported by a pure test (PD_PURE_PYTHON=1: no Blender, no GPU)")
        return None


PURE_PYTHON = os.environ.get("PD_PURE_PYTHON") == "1"
if PURE_PYTHON:
    assert not set(BLENDER_MODULES) & set(sys.modules), "Blender was imported before the pure tests started"
    sys.meta_path.insert(0, _NoBlender())
else:
    # Blender's gpu and mathutils modules exist only once bpy is loaded: load it first, so any one test
    # file runs alone as well as in the suite.
    import bpy  # noqa: E402, F401

import pixel_displacement  # noqa: E402, F401  (the package, as Blender imports it; no bpy at import)


def reset_factory_settings() -> None:
    """An empty scene and factory preferences, as a fresh Blender would start."""
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)


@pytest.fixture(scope="session")
def gpu_info():
    from pixel_displacement.render import gpu_context

    try:
        return gpu_context.ensure_gpu_context()
    except gpu_context.GPUUnavailableError as error:
        pytest.fail(f"these tests need a GPU context: {error}", pytrace=False)


@pytest.fixture(scope="session")
def addon():
    """The add-on, registered once for the session and unregistered at its end."""
    pixel_displacement.register()
    yield pixel_displacement
    pixel_displacement.unregister()


def pytest_sessionfinish(session, exitstatus):
    if PURE_PYTHON and set(BLENDER_MODULES) & set(sys.modules):  # pragma: no cover - the finder forbids it
        session.exitstatus = 1
    session.config._pd_exitstatus = int(session.exitstatus)  # what pytest_unconfigure exits with on 4.x


# The bpy 4.5 module can hang for ever in a static destructor at process exit (its delayed-close thread's
# condition variable destroyed while that thread waits on it: seen once in a pytest run that had loaded
# .blend files, the main thread blocked in GlobalState::~GlobalState).  On 4.x the run therefore ends with
# os._exit once pytest has reported, after the temporary user folder is removed; 5.x exits normally.
_LEGACY_BPY_EXIT = not PURE_PYTHON and bpy.app.version < (5, 0, 0)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    if _LEGACY_BPY_EXIT:
        shutil.rmtree(_USER_RESOURCES, ignore_errors=True)
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(int(getattr(config, "_pd_exitstatus", 3)))  # 3: no session result (internal error)
