# SPDX-License-Identifier: GPL-3.0-or-later
"""The records every layer passes around, and the content keys that cache GPU resources by them.

Pure data (numpy and dataclasses, no bpy, no gpu), so that building a scene
(scene reading, ``render/synthetic.py``, the bake) needs no draw layer, as
glTF-Blender-IO keeps its data classes in ``io/com/``:

* :class:`Surface`: one object's displaced surface, ready to draw (what
  ``core/surfaces.build_surface`` returns), with the base mesh it came from;
* :class:`View`: a camera (matrices and pixel size, optional clipping planes);
* :class:`MethodSettings`: which search draws it, and its budgets;
* ``Problem``: something an artist can act on (an error or a warning): core/log.py's Entry;
* ``fingerprint`` and the ``*_key`` helpers: a content hash, so a changed
  image or mesh gives a new key and stale resources are never drawn.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, fields, replace

import numpy as np

from . import methods as method_catalogue
from .curved_shell import CurvedShell
from .heightfield import HeightField
from .log import Entry
from .shell import MeshArrays, Shell

# A problem of a surface is a log entry: "ERROR": the surface is not drawn; "WARNING": drawn, but it
# differs from Blender.  One type, so the panel, the viewport, the bake and the CLI show the same records.
Problem = Entry


@dataclass(frozen=True)
class Surface:
    """One object's displaced surface, ready to draw: geometry, height field, and their cache keys."""

    name: str
    shell: Shell
    field: HeightField
    base_z: float  # texture-space z of displacement 0 (bump mapping's surface)
    shell_key: str
    height_key: str
    albedo: np.ndarray | None = None  # (H, W, 4) float32 base colour, row 0 at the bottom
    albedo_key: str = ""
    wrap_domain: bool = True  # the mesh ends where its UVs end (an open mesh): rays leaving the domain miss
    # Blender's curved surface (core/curved_shell.py) when some face is not affine: then the march is
    # drawn face by face from it, and the flat shell only serves culling and pass 1 is skipped.
    curved: CurvedShell | None = None
    curved_key: str = ""
    # What it was built from (core/surfaces.build_surface): the ground truth dices this base mesh, so it
    # reads no scene data of its own.  None on a Surface assembled by hand from a shell alone.
    mesh: MeshArrays | None = None
    matrix_world: np.ndarray | None = None  # (4, 4) object -> world
    displacement_range: tuple[float, float] = (0.0, 0.0)  # object-space displacement at z = 0 and z = 1
    lock_to_object_scale: bool = True  # the displacement scales with the object (Object space)


@dataclass(frozen=True)
class View:
    view_matrix: np.ndarray  # (4, 4) world -> view
    projection: np.ndarray  # (4, 4) view -> clip (OpenGL convention)
    width: int
    height: int
    # World-space planes (a, b, c, d) of a clipping region (Alt+B), inside where a x + b y + c z + d >= 0.
    clip_planes: tuple = ()

    @property
    def view_projection(self) -> np.ndarray:
        return np.asarray(self.projection, dtype=np.float64) @ np.asarray(self.view_matrix, dtype=np.float64)


@dataclass(frozen=True)
class MethodSettings:
    method_id: str = "INTERVAL"  # a core.methods id, or INTERVAL for the interval grid
    # The interval grid's inner search: the cell walk for short intervals, max-mip for long ones (both exact;
    # bench/inner_choice.py: 47% fewer fetches than the cell walk alone over the quick sweep's scenes).
    inner: str = "CELLS_MAXMIP"
    bounds: str = "PYRAMID"  # the interval grid's pass 1: PYRAMID or NONE
    block: int = 4
    steps: int = 16  # linear steps (fixed) or their cap (auto); traversal budget for MAXMIP
    refine: int = 4
    auto_steps: bool = False
    step_density: float = 1.0  # linear steps per texel of travel when auto_steps
    max_slabs: int = 64  # interval pass 1's budget per block
    silhouettes: bool = True
    shadow: bool = False
    shadow_steps: int = 16
    flip_u: bool = False
    flip_v: bool = False
    light_dir: tuple[float, float, float] = (0.35, -0.45, 0.82)
    fade_distance: float = 0.0  # past this view distance the relief fades to normal mapping (0: never)
    # The Automatic method (core/method_choice.py): these settings are the exact fallback until a view
    # picks the cheapest setting for `error_target`; a picked setting keeps why in `chosen_by`.
    automatic: bool = False
    error_target: float = 0.05  # texels (p99)
    chosen_by: str = ""

    def __hash__(self) -> int:
        # Settings key every per-draw cache (several lookups per object per frame): the dataclass's hash
        # of its 22 fields each time was a tenth of a frame's Python on ten objects.  Kept once computed.
        known = self.__dict__.get("_hash")
        if known is None:
            known = hash(tuple(getattr(self, f.name) for f in fields(self)))
            object.__setattr__(self, "_hash", known)
        return known

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state.pop("_hash", None)  # string hashes differ between processes: a copy computes its own
        state.pop("_unlabelled", None)
        return state

    def unlabelled(self) -> "MethodSettings":
        """These settings with no ``chosen_by``: what groups draws (kept once made: asked every frame)."""
        if not self.chosen_by:
            return self
        known = self.__dict__.get("_unlabelled")
        if known is None:
            known = replace(self, chosen_by="")
            object.__setattr__(self, "_unlabelled", known)
        return known

    @property
    def uses_interval(self) -> bool:
        return self.method_id == "INTERVAL"

    @property
    def search_method(self) -> str:
        return self.inner if self.uses_interval else self.method_id

    def label(self) -> str:
        if self.automatic:
            return f"{method_catalogue.AUTOMATIC_LABEL}: {self.with_(automatic=False).label()}"
        if self.uses_interval:
            bounds = "" if self.bounds == "PYRAMID" else ", no preprocessing"
            inner = method_catalogue.method(self.inner).label
            return f"Interval grid {self.block}x{self.block} + {inner}{bounds}"
        return method_catalogue.method(self.method_id).label

    def with_(self, **changes) -> "MethodSettings":
        return replace(self, **changes)


# ---- Content keys --------------------------------------------------------------------------------


def fingerprint(*arrays: np.ndarray, extra: str = "") -> str:
    """A short hash of arrays' shapes and bytes (and ``extra``): equal content, equal key."""
    h = hashlib.blake2b(digest_size=12)
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    h.update(extra.encode())
    return h.hexdigest()


def height_key(field_: HeightField) -> str:
    return fingerprint(field_.normalized, extra=field_.wrap)


def shell_key(shell: Shell) -> str:
    return fingerprint(shell.position, shell.tex_from_world, shell.tri_id, shell.floor)


def curved_key(curved: CurvedShell) -> str:
    return fingerprint(curved.position, curved.face_data, extra=repr(curved.d_range))


def albedo_key(albedo: np.ndarray | None) -> str:
    return fingerprint(albedo) if albedo is not None else ""


__all__ = [
    "MethodSettings",
    "Problem",
    "Surface",
    "View",
    "albedo_key",
    "curved_key",
    "fingerprint",
    "height_key",
    "shell_key",
]
