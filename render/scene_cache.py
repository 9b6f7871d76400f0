# SPDX-License-Identifier: GPL-3.0-or-later
"""The viewport's scene cache: what each drawn surface was built from, rebuilt only when it changes.

Kept between frames, one ``_Entry`` per (object, material slot): the mesh
arrays (re-read on a geometry update), the height field (re-read when the
material, its node tree or the image changes), the shell (rebuilt from the
cached arrays on a transform-only update), the world bounding box and the
MethodSettings.

Change detection: ``depsgraph_update_post`` reports geometry, transform and
shading updates of objects, materials, node trees and images.  Setting a
Python property from a script reports nothing, so each frame also compares a
small signature of each enabled material's settings and of its image (size,
source, file, dirty flag, data or colour): a few attribute reads per material,
not per object.

Never raises per frame: a failing object is skipped, its error kept in
``errors`` (the panel shows it), printed once and passed to the error
listeners (ui/viewport_feedback.py puts it in the status bar); the others
still draw.  This module draws nothing: render/viewport.py does.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass, field

import bpy
import numpy as np

from ..core import curved_shell, hooks, method_choice, records, step_policy
from ..core.curved_shell import CurvedShellCache
from ..core.heightfield import HeightField
from ..core.log import ERROR, Entry, Log
from ..core.records import MethodSettings, Surface
from ..core.shell import MeshArrays, ShellCache
from ..core.surfaces import build_surface
from . import background, scene_reading

# Settings fields read per frame into the material signature.
_SETTING_NAMES = (
    "enabled",
    "method",
    "interval_inner",
    "interval_bounds",
    "block_size",
    "quality_mode",
    "error_target",
    "steps",
    "refine_steps",
    "height_source",
    "uv_map",
    "scale",
    "midlevel",
    "invert_height",
    "flip_tangent",
    "flip_bitangent",
    "lock_to_object_scale",
    "fade_distance",
    "self_shadow",
    "silhouettes",
    "debug_view",
    "preview_displacement",
)
# Triangle ids are float in the shader: exact below 2**24.  Past this the ids are reallocated.
_ID_LIMIT = 1 << 23
# In the 3D view, meshes of more triangles than this have their shells built on the worker thread (the
# faceted and curved shells take about 25 us of CPU per triangle: ~25 ms here, ~1.5 s at 65k); the
# surface built last is drawn meanwhile (the faceted model the first time, once its shell is ready).
# A move is done in place (the shells are moved, not built).  Offscreen draws (bakes, tests, benchmarks)
# build in place and draw the surface they were asked for.
INLINE_BUILD_TRIANGLES = 1024


def material_settings(mat: bpy.types.Material) -> dict:
    """The PropertyGroup as a plain dict (what core.step_policy reads)."""
    pg = mat.pixel_displacement
    out = {name: getattr(pg, name) for name in _SETTING_NAMES}
    out["height_image"] = pg.height_image.name if pg.height_image is not None else ""
    out["displacement_method"] = scene_reading.displacement_method(mat)
    if scene_reading.previews_as_bump(mat):
        out["method"] = "BUMP"  # what the final render will show (Bump Only), unless relief is asked for
    return out


def settings_from_material(mat: bpy.types.Material, surface: Surface | None = None) -> MethodSettings:
    """MethodSettings of a material; with a surface, AUTO quality uses its texture size and UV extent."""
    values = material_settings(mat)
    size, travel = (1024, 1.0) if surface is None else method_choice.map_extent([surface])
    return MethodSettings(**step_policy.settings_for(values, texture_size=(size, size), max_travel_uv=travel))


def _image_signature(image) -> tuple:
    if image is None:
        return ()
    try:
        return (
            image.name,
            tuple(image.size),
            image.source,
            image.filepath,
            image.is_dirty,
            image.packed_file is not None,
            # Not the colour space's name: reading it builds Blender's colour-space list (~27 us, most of a
            # still frame's Python); a change of it is reported by the depsgraph (the image's and its users' updates).
            image.colorspace_settings.is_data,
        )
    except ReferenceError:
        return ("removed",)


@dataclass
class _Entry:
    obj_name: str
    slot: int
    mat_name: str
    where: str
    geometry_dirty: bool = True
    transform_dirty: bool = True
    source_dirty: bool = True
    arrays: MeshArrays | None = None
    arrays_uv: str | None = None
    matrix: np.ndarray | None = None
    src: scene_reading.HeightSource | None = None
    height: HeightField | None = None
    signature: tuple = ()
    surface: Surface | None = None
    settings: MethodSettings | None = None
    albedo: np.ndarray | None = None
    albedo_key: str = ""
    corners: np.ndarray | None = None  # (8, 4) homogeneous world corners of the shell's bounding box
    # The mesh arrays the surface was last built from: after an edit that keeps the faces, the curved shell
    # rebuilds only the faces that changed (core/curved_shell.CurvedShellCache, which also shares one
    # build between the objects on one mesh and only places it again on a move).
    built_arrays: MeshArrays | None = None
    debug_view: str = "SHADED"
    chosen: MethodSettings | None = None  # the Automatic method's pick at the last frame drawn (viewport.py)
    building: _Build | None = None  # a surface being built on the worker thread (big meshes)
    problems: list = field(default_factory=list)
    error: str = ""


@dataclass(eq=False)
class _Build:
    """A surface built on the worker: the job, the mesh it builds, and the faceted surface once ready."""

    job: background.Job
    arrays: MeshArrays
    triangles: int
    faceted: tuple | None = None  # (Surface, problems) before the curved shell (set by the worker)


class _State:
    def __init__(self) -> None:
        self.entries: dict[tuple[str, int], _Entry] = {}
        self.candidates_dirty = True
        self.enabled_materials: tuple[str, ...] = ()
        self.next_id = 0
        self.errors = Log()  # one entry per "object / material" (or "viewport", "legend"), printed once
        self.rebuilds = 0  # entries rebuilt (any part), for tests and the benchmark
        # Curved shells by mesh content, field and settings, shared by the entries (linked duplicates).
        self.curved_shells = CurvedShellCache()
        self.shells = ShellCache()  # the faceted shells likewise: built once per mesh, moved per object
        self.background_builds = 0  # surfaces handed to the worker (tests, the benchmark)


_state = _State()
_builds = background.Worker("pixel_displacement_shell", cancelled=(curved_shell.BuildStopped,))

# Called with each new error of a surface (its where: "object / material"): the status bar's report
# (ui/viewport_feedback.py) listens here, since render/ never imports ui/.
error_listeners: list[Callable[[Entry], None]] = []


def errors() -> Log:
    """Errors recorded by the draw callback, one per where ("object / material"; the panel shows them)."""
    return Log(_state.errors)


def entry_problems(obj_name: str, mat_name: str) -> list:
    """Problems of the drawn surface of an object's material, as last read by the viewport."""
    return [
        p
        for e in _state.entries.values()
        if e.obj_name == obj_name and e.mat_name == mat_name
        for p in e.problems
    ]


def chosen_settings(obj_name: str, mat_name: str) -> MethodSettings | None:
    """What the Automatic method drew an object's material with at its last frame (None: not yet)."""
    for e in _state.entries.values():
        if e.obj_name == obj_name and e.mat_name == mat_name and e.chosen is not None:
            return e.chosen
    return None


def entry_building(obj_name: str, mat_name: str) -> str:
    """What the panel says while an object's material has its shell built in the background ("": none)."""
    for e in _state.entries.values():
        if e.obj_name == obj_name and e.mat_name == mat_name and e.building is not None:
            shown = "the last one built is drawn" if e.surface is not None else "drawn when ready"
            return f"Building the displacement shell of {e.building.triangles:,} triangles; {shown}."
    return ""


def pending_builds() -> int:
    """Surfaces being built on the worker thread."""
    return _builds.pending()


def wait_for_builds(timeout: float | None = None) -> None:
    """Block until every background build is done (the next draw installs them)."""
    _builds.wait(timeout)


def stats() -> dict:
    return {
        "entries": len(_state.entries),
        "rebuilds": _state.rebuilds,
        "background_builds": _state.background_builds,
        "pending_builds": sum(e.building is not None for e in _state.entries.values()),
        "errors": len(_state.errors),
        "curved_builds": _state.curved_shells.builds,
        "curved_updates": _state.curved_shells.updates,
        "faceted_builds": _state.shells.builds,
        "faceted_moves": _state.shells.moves,
    }


def note_error(where: str, message: str) -> bool:
    """Keep an error under ``where`` and print it once; True when it is new (not the one kept)."""
    if not _state.errors.set_at(where, ERROR, message):
        return False
    print(f"Pixel Displacement: {where}: {message}", file=sys.stderr)
    return True


def record_error(entry: _Entry, message: str) -> None:
    """A surface that cannot be drawn: kept for the panel, printed and passed to the listeners once."""
    entry.error = message
    if note_error(entry.where, message):
        for listener in list(error_listeners):
            listener(Entry(ERROR, message, entry.where))


# ---------------------------------------------------------------------------
# Change tracking
# ---------------------------------------------------------------------------


def _enabled_materials() -> tuple[str, ...]:
    return tuple(m.name for m in bpy.data.materials if m.pixel_displacement.enabled)


def _rebuild_candidates(depsgraph) -> None:
    """Entries for every mesh object with an enabled material slot (kept entries keep their caches)."""
    wanted: dict[tuple[str, int], str] = {}
    for obj in depsgraph.view_layer.objects:
        if obj.type != "MESH":
            continue
        for index, mat in scene_reading.enabled_material_slots(obj):
            wanted[(obj.name, index)] = mat.name
    for key in [k for k, e in _state.entries.items() if wanted.get(k) != e.mat_name]:
        del _state.entries[key]
    for key, mat_name in wanted.items():
        if key not in _state.entries:
            _state.entries[key] = _Entry(key[0], key[1], mat_name, f"{key[0]} / {mat_name}")
    _state.candidates_dirty = False


def _mark(predicate, *, geometry=False, transform=False, source=False) -> None:
    for entry in _state.entries.values():
        if predicate(entry):
            entry.geometry_dirty |= geometry
            entry.transform_dirty |= transform
            entry.source_dirty |= source


def on_depsgraph_update(depsgraph) -> None:
    """Turn depsgraph updates into dirty flags; the rebuild happens at the next draw."""
    for update in depsgraph.updates:
        id_ = update.id
        original = getattr(id_, "original", id_)
        if isinstance(id_, bpy.types.Object):
            name = original.name
            if update.is_updated_geometry:
                _mark(lambda e: e.obj_name == name, geometry=True)
            elif update.is_updated_transform:
                _mark(lambda e: e.obj_name == name, transform=True)
            if update.is_updated_shading or not (update.is_updated_geometry or update.is_updated_transform):
                # Material assignment and visibility come as shading / plain object updates.
                _state.candidates_dirty = True
        elif isinstance(id_, (bpy.types.Material, bpy.types.NodeTree)):
            _state.candidates_dirty = True
            _mark(lambda e: True, source=True)
        elif isinstance(id_, bpy.types.Image):
            _mark(lambda e: True, source=True)
        elif isinstance(id_, (bpy.types.Scene, bpy.types.Collection)):
            _state.candidates_dirty = True


# ---------------------------------------------------------------------------
# Building entries
# ---------------------------------------------------------------------------


def _allocate_ids(count: int) -> int:
    if _state.next_id + count > _ID_LIMIT:
        # Ids only need to be unique among the surfaces drawn together: start over, rebuilding every shell.
        _state.next_id = 0
        _mark(lambda e: True, transform=True)
    offset = _state.next_id
    _state.next_id += count
    return offset


def _surface_builder(entry: _Entry, settings_pg, on_faceted=None):
    """The build of ``entry``'s surface from what it holds now, as a function of nothing: pure numpy on
    arrays nothing changes, so it may run on the worker thread.  Returns (Surface | None, problems)."""
    src = entry.src
    # Allocate ids for every input triangle (an upper bound of those kept): one build, not two.
    offset = _allocate_ids(int(len(entry.arrays.tri_loops)))
    lock = src.object_space and settings_pg.lock_to_object_scale
    # One curved build per mesh content (shared with every entry on the same mesh, map and settings); a
    # move only places it again, an edit that keeps the faces rebuilds only those that changed.
    _state.curved_shells.kept = _state.shells.kept = max(16, 2 * len(_state.entries))
    arguments = dict(
        name=entry.where,
        mesh=entry.arrays,
        matrix_world=entry.matrix,
        field=entry.height,
        midlevel=src.midlevel,
        scale=src.scale,
        lock_to_object_scale=lock,
        id_offset=offset,
        albedo=entry.albedo,
        albedo_key_=entry.albedo_key,
        curved_cache=_state.curved_shells,
        curved_previous=entry.built_arrays,
        shell_cache=_state.shells,
        on_faceted=on_faceted,
    )

    def build():
        built = build_surface(**arguments)
        curved = built[0].curved if built[0] is not None else None
        if curved is not None and curved_shell.is_closed(curved):
            # A closed mesh is first drawn from outside, without its polytopes' floors: those triangles are
            # picked out here (on the worker, for big meshes), not in the draw that uploads them.
            curved_shell.drawn_triangles(curved, floors=False)
        return built

    return build


def _install(entry: _Entry, mat: bpy.types.Material, built: tuple, arrays: MeshArrays | None) -> None:
    """Make a built (surface, problems) the one drawn; ``arrays``: the mesh it was built from (None for the
    faceted stand-in, whose curved shell was not built)."""
    surface, problems = built
    for problem in problems:
        if problem.severity == "ERROR":
            entry.surface = entry.corners = None
            record_error(entry, problem.message)
            return
        if problem not in entry.problems:  # once, not once per transform rebuild
            entry.problems.append(problem)
    if arrays is not None:
        entry.built_arrays = arrays
    entry.surface = surface
    shell, curved = surface.shell, surface.curved
    entry.settings = settings_from_material(mat, surface)
    entry.debug_view = mat.pixel_displacement.debug_view
    lo, hi = (np.asarray(b, dtype=np.float64) for b in shell.bounds)  # the positions' AABB, from the build
    if curved is not None:  # face polytopes reach a little past the shell's cap
        lo, hi = np.minimum(lo, curved.bounds[0]), np.maximum(hi, curved.bounds[1])
    entry.corners = np.array(
        [[x, y, z, 1.0] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    )


def _start_build(entry: _Entry, settings_pg) -> None:
    """Build ``entry``'s surface on the worker; a build of it still running is stopped (the latest wins)."""
    _cancel_build(entry)
    pending = _Build(None, entry.arrays, int(len(entry.arrays.tri_loops)))

    def on_faceted(built) -> None:  # the worker, before the curved shell: drawn if nothing else is
        pending.faceted = built

    build = _surface_builder(entry, settings_pg, on_faceted)

    def work(should_stop):
        with curved_shell.stoppable(should_stop):  # a newer edit stops it between its steps
            surface, problems = build()
        if surface is not None and surface.curved is not None:
            curved_shell.floor_triangles(surface.curved)  # kept with the shell: the draw would pay it
        return surface, problems

    pending.job = background.Job(entry.where, _builds.generation, work)
    entry.building = pending
    _state.background_builds += 1
    _builds.submit(pending.job)


def _cancel_build(entry: _Entry) -> None:
    if entry.building is not None:
        entry.building.job.stop.set()
        entry.building = None


def _collect_build(entry: _Entry, mat: bpy.types.Material) -> None:
    """Install what the worker finished for ``entry`` (or its faceted stand-in, when nothing is drawn)."""
    pending = entry.building
    if pending is None:
        return
    job = pending.job
    if job.done.is_set():
        entry.building = None
        if job.outcome == "stored":
            _install(entry, mat, job.result, pending.arrays)
        elif job.outcome == "failed":
            entry.surface = entry.corners = None
            record_error(entry, job.failure)
    elif entry.surface is None and pending.faceted is not None:
        _install(entry, mat, pending.faceted, None)


def _update_entry(
    entry: _Entry,
    obj: bpy.types.Object,
    mat: bpy.types.Material,
    depsgraph,
    signature: tuple,
    in_background: bool = False,
) -> None:
    """Rebuild what is dirty; ``signature`` is (settings, image signature) of the material this frame;
    ``in_background``: big meshes are built on the worker (see INLINE_BUILD_TRIANGLES)."""
    _collect_build(entry, mat)
    if signature != entry.signature:
        entry.source_dirty = True
    if not (entry.source_dirty or entry.geometry_dirty or entry.transform_dirty):
        return
    _state.rebuilds += 1
    obj_eval = obj.evaluated_get(depsgraph)
    pg = mat.pixel_displacement
    rebuild_shell = entry.transform_dirty
    # A move of a surface built in full: its shells come from the caches, moved (core/shell.moved,
    # curved_shell.moved: tens of ms at 32k faces), so it is done here even for big meshes, without lag.
    moved_only = (
        entry.transform_dirty
        and not (entry.geometry_dirty or entry.source_dirty)
        and entry.surface is not None
        and entry.building is None
        and entry.src is not None
        and entry.src.object_space
        and pg.lock_to_object_scale
    )
    if entry.source_dirty:
        entry.problems = []
        src = scene_reading.read_height_source(mat)
        entry.src = src
        entry.problems.extend(src.problems)
        entry.signature = (signature[0], _image_signature(src.image))
        entry.height = None
        entry.albedo, entry.albedo_key = None, ""
        if src.albedo_image is not None:
            entry.albedo, _ = scene_reading.image_pixels(src.albedo_image)
            entry.albedo_key = records.albedo_key(entry.albedo)
        if src.ok:
            entry.height, field_problems = scene_reading.read_height_field(src, pg.invert_height)
            entry.problems.extend(field_problems)
        if entry.arrays_uv != src.uv_map:
            entry.geometry_dirty = True
        rebuild_shell = True
        entry.source_dirty = False
    if entry.geometry_dirty:
        entry.arrays = None
        if entry.src is not None and entry.src.ok:
            index = entry.slot if len(obj.material_slots) > 1 else None
            arrays, message = scene_reading.mesh_arrays(obj_eval.data, entry.src.uv_map, index)
            if arrays is None:
                entry.problems.append(Entry(ERROR, message))
            entry.arrays, entry.arrays_uv = arrays, entry.src.uv_map
        rebuild_shell = True
        entry.geometry_dirty = False
    entry.transform_dirty = False
    if not rebuild_shell:
        return
    entry.matrix = np.array(obj_eval.matrix_world)
    entry.error = ""
    _state.errors.drop(entry.where)
    if entry.height is None or entry.arrays is None:
        _cancel_build(entry)
        entry.surface = entry.corners = None
        return
    if in_background and not moved_only and len(entry.arrays.tri_loops) > INLINE_BUILD_TRIANGLES:
        _start_build(entry, pg)  # the surface drawn until it lands: the one built last
        return
    _cancel_build(entry)
    entry.surface = entry.corners = None
    _install(entry, mat, _surface_builder(entry, pg)(), entry.arrays)


def _sync(depsgraph) -> None:
    enabled = _enabled_materials()
    if enabled != _state.enabled_materials:
        _state.enabled_materials = enabled
        _state.candidates_dirty = True
    if _state.candidates_dirty:
        _rebuild_candidates(depsgraph)


def _visible(obj, depsgraph, space) -> bool:
    if not obj.visible_get(view_layer=depsgraph.view_layer):
        return False
    if space is not None and not obj.visible_in_viewport_get(space):
        return False  # local view, viewport-local collections and hidden-in-viewport
    return True


def current_entries(depsgraph, *, space=None, build_in_background: bool = False) -> list[_Entry]:
    """Sync the cache with the scene; the visible entries with a surface to draw (not culled yet).

    ``build_in_background`` (the 3D view's draw callback): shells of big meshes are built on the worker
    thread and the surface built last is drawn meanwhile; otherwise every surface is built here."""
    _sync(depsgraph)
    kept: list[_Entry] = []
    objects = depsgraph.view_layer.objects
    # Per material, once per frame: a few attribute reads per material, not per object.
    signatures: dict[str, tuple] = {}
    for entry in list(_state.entries.values()):
        obj = objects.get(entry.obj_name)
        if obj is None:
            _state.candidates_dirty = True
            continue
        try:
            if not _visible(obj, depsgraph, space):
                continue
            mat = obj.material_slots[entry.slot].material if entry.slot < len(obj.material_slots) else None
            if mat is None or mat.name != entry.mat_name:
                _state.candidates_dirty = True
                continue
            signature = signatures.get(mat.name)
            if signature is None:
                image = entry.src.image if entry.src is not None else None
                signature = (tuple(material_settings(mat).values()), _image_signature(image))
                signatures[mat.name] = signature
            _update_entry(entry, obj, mat, depsgraph, signature, build_in_background)
        except Exception as error:  # never raise per frame: skip this object, say why once
            entry.surface = None
            record_error(entry, f"{type(error).__name__}: {error}")
            continue
        if entry.surface is not None and entry.corners is not None:
            kept.append(entry)
    return kept


def free_all() -> None:
    """Drop every cached entry and error (unregister, file load); builds running are stopped and dropped."""
    _builds.cancel_all()
    _state.__init__()


# ---------------------------------------------------------------------------
# Handlers
# ---------------------------------------------------------------------------


@bpy.app.handlers.persistent
def _depsgraph_handler(scene, depsgraph) -> None:
    try:
        on_depsgraph_update(depsgraph)
    except Exception as error:  # a handler that raises is reported by Blender on every update
        _state.candidates_dirty = True
        _mark(lambda e: True, geometry=True, source=True)
        print(f"Pixel Displacement: depsgraph update: {error}", file=sys.stderr)


def register() -> None:
    hooks.add_once(bpy.app.handlers.depsgraph_update_post, _depsgraph_handler)
    _builds.stop_at_exit()


def unregister() -> None:
    hooks.remove_all(bpy.app.handlers.depsgraph_update_post, _depsgraph_handler)
    _builds.close()
    free_all()
