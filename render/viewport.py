# SPDX-License-Identifier: GPL-3.0-or-later
"""The viewport preview: a POST_VIEW draw handler over the same passes as the offscreen API.

``draw_view`` is the whole frame, callable without a 3D view (tests, the
benchmark): view and projection matrices, region size and the evaluated
depsgraph in, pixels into the bound framebuffer (or ``target``) out.  The
handler only reads those from the region it is called for.

Kept between frames, rebuilt only when their inputs change:

* one ``_Entry`` per (object, material slot): the mesh arrays (re-read on a
  geometry update), the height field (re-read when the material, its node
  tree or the image changes), the shell (rebuilt from the cached arrays on a
  transform-only update), the world bounding box and the MethodSettings;
* GPU batches, height textures and shaders in ``gpu_resources`` / ``shaders``
  (keyed by content, so an unchanged frame creates nothing);
* the interval grid's low-resolution target per region and size.

Change detection: ``depsgraph_update_post`` reports geometry, transform and
shading updates of objects, materials, node trees and images.  Setting a
Python property from a script reports nothing, so each frame also compares a
small signature of each enabled material's settings and of its image (size,
source, file, dirty flag): a few attribute reads per material, not per object.

Never raises per frame: a failing object is skipped, its error kept in
``errors`` (the panel shows it) and printed once; the others still draw.

Debug views (the material's debug_view): SHADED draws the lean passes; the
others go through render/debug_views.py (full outputs into region-sized
targets, one buffer as colour at the hit's depth), and a POST_PIXEL handler
writes their legend (``legend_lines``) in the region.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field

import bpy
import gpu
import numpy as np

from ..core import method_choice, records, step_policy
from ..core.heightfield import HeightField
from ..core.records import MethodSettings, Surface, View
from ..core.shell import MeshArrays
from ..core.surfaces import build_surface
from . import debug_views, gpu_resources, passes, scene_reading, shaders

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
    size, travel = (1024, 1024), 1.0
    if surface is not None:
        size = (surface.field.width, surface.field.height)
        u0, v0, u1, v1 = surface.shell.uv_domain
        travel = max(u1 - u0, v1 - v0, 1e-6)
    return MethodSettings(**step_policy.settings_for(values, texture_size=size, max_travel_uv=travel))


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
            image.colorspace_settings.name,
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
    # The curved shell and what it was built from (mesh arrays, source signature, lock): a move only
    # places its polytopes again (curved_shell.moved), as the flat shell rebuilds only its world arrays.
    curved: object = None
    curved_basis: tuple = ()
    debug_view: str = "SHADED"
    chosen: MethodSettings | None = None  # the Automatic method's pick at the last frame drawn
    chosen_key: tuple = ()  # what it was picked for (settings, surface, view)
    problems: list = field(default_factory=list)
    error: str = ""


@dataclass
class _RegionTarget:
    size: tuple[int, int]
    colors: list
    depth: object
    framebuffer: object


class _State:
    def __init__(self) -> None:
        self.entries: dict[tuple[str, int], _Entry] = {}
        self.candidates_dirty = True
        self.enabled_materials: tuple[str, ...] = ()
        self.targets: dict[object, _RegionTarget] = {}
        self.next_id = 0
        self.errors: dict[str, str] = {}  # "object / material" -> message, printed once
        self.rebuilds = 0  # entries rebuilt (any part), for tests and the benchmark
        self.frames = 0
        self.legends: dict[object, list[str]] = {}  # region key -> debug view legends of its last frame
        self.pending_reports: list[str] = []  # new errors the status bar has not shown yet (flush_reports)


_state = _State()


def errors() -> dict[str, str]:
    """Errors recorded per "object / material" by the draw callback (the panel shows them)."""
    return dict(_state.errors)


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


def stats() -> dict:
    return {
        "entries": len(_state.entries),
        "targets": len(_state.targets),
        "rebuilds": _state.rebuilds,
        "frames": _state.frames,
        "errors": len(_state.errors),
    }


def _record_error(entry: _Entry, message: str) -> None:
    entry.error = message
    if _state.errors.get(entry.where) != message:
        _state.errors[entry.where] = message
        print(f"Pixel Displacement: {entry.where}: {message}", file=sys.stderr)
        _state.pending_reports.append(f"{entry.where}: {message}")
        if not bpy.app.timers.is_registered(flush_reports):
            bpy.app.timers.register(flush_reports, first_interval=0.0)


def pending_reports() -> list[str]:
    """Errors waiting for the status bar (flush_reports shows them)."""
    return list(_state.pending_reports)


def flush_reports() -> None:
    """Timer: new errors to the status bar, once each, outside the draw callback (an operator's report;
    the status bar's own text is left alone, since a running tool may be showing it)."""
    messages, _state.pending_reports = _state.pending_reports, []
    if not messages:
        return None
    text = (
        messages[0] if len(messages) == 1 else f"{messages[0]} (and {len(messages) - 1} more, see the panel)"
    )
    try:
        bpy.ops.pixel_displacement.report_viewport_errors(message=text)
    except Exception as error:  # a timer that raises is reported by Blender every time; never do that
        print(f"Pixel Displacement: status bar report failed: {error}", file=sys.stderr)
    return None  # one-shot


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


def _build_surface(entry: _Entry, settings_pg) -> Surface:
    src = entry.src
    # Allocate ids for every input triangle (an upper bound of those kept): one build, not two.
    offset = _allocate_ids(int(len(entry.arrays.tri_loops)))
    lock = src.object_space and settings_pg.lock_to_object_scale
    # A move keeps the curved shell's face data: same arrays (held, compared by identity), source
    # signature, lock and height; build_surface then only places its polytopes again.
    basis = (entry.arrays, entry.signature, lock, gpu_resources.height_key(entry.height))
    same = (
        bool(entry.curved_basis) and entry.curved_basis[0] is basis[0] and entry.curved_basis[1:] == basis[1:]
    )
    surface, problems = build_surface(
        entry.where,
        entry.arrays,
        entry.matrix,
        entry.height,
        midlevel=src.midlevel,
        scale=src.scale,
        lock_to_object_scale=lock,
        id_offset=offset,
        albedo=entry.albedo,
        albedo_key_=entry.albedo_key,
        curved_from=entry.curved if same else None,
    )
    entry.curved = surface.curved if surface is not None else None
    entry.curved_basis = basis
    for problem in problems:
        if problem.severity == "ERROR":
            raise ValueError(problem.message)
        if problem not in entry.problems:  # once, not once per transform rebuild
            entry.problems.append(problem)
    return surface


def _update_entry(
    entry: _Entry, obj: bpy.types.Object, mat: bpy.types.Material, depsgraph, signature: tuple
) -> None:
    """Rebuild what is dirty; ``signature`` is (settings, image signature) of the material this frame."""
    if signature != entry.signature:
        entry.source_dirty = True
    if not (entry.source_dirty or entry.geometry_dirty or entry.transform_dirty):
        return
    _state.rebuilds += 1
    obj_eval = obj.evaluated_get(depsgraph)
    pg = mat.pixel_displacement
    rebuild_shell = entry.transform_dirty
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
                entry.problems.append(scene_reading.Problem("ERROR", message))
            entry.arrays, entry.arrays_uv = arrays, entry.src.uv_map
        rebuild_shell = True
        entry.geometry_dirty = False
    entry.transform_dirty = False
    if not rebuild_shell:
        return
    entry.matrix = np.array(obj_eval.matrix_world)
    entry.surface = None
    entry.corners = None
    entry.error = ""
    _state.errors.pop(entry.where, None)
    if entry.height is None or entry.arrays is None:
        return
    entry.surface = _build_surface(entry, pg)
    shell, curved = entry.surface.shell, entry.surface.curved
    entry.settings = settings_from_material(mat, entry.surface)
    entry.debug_view = pg.debug_view
    lo, hi = shell.position.min(axis=0), shell.position.max(axis=0)
    if curved is not None:  # face polytopes reach a little past the shell's cap
        lo, hi = np.minimum(lo, curved.bounds[0]), np.maximum(hi, curved.bounds[1])
    corners = np.array(
        [[x, y, z, 1.0] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    )
    entry.corners = corners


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


def _outside_many(corners: np.ndarray, view_proj: np.ndarray, clip_planes) -> np.ndarray:
    """(N,) True where a box (8 homogeneous corners) is entirely outside one frustum or clipping plane."""
    clip = corners @ view_proj.T
    x, y, z, w = clip[..., 0], clip[..., 1], clip[..., 2], clip[..., 3]
    out = np.zeros(corners.shape[0], dtype=bool)
    for side in (x < -w, x > w, y < -w, y > w, z < -w, z > w):
        out |= side.all(axis=1)
    for plane in clip_planes:
        out |= (corners @ plane < 0.0).all(axis=1)
    return out


# ---------------------------------------------------------------------------
# Drawing
# ---------------------------------------------------------------------------


def _region_target(key, size: tuple[int, int]) -> _RegionTarget:
    target = _state.targets.get(key)
    if target is None or target.size != size:
        colors = [gpu.types.GPUTexture(size, format="RGBA32F") for _ in shaders.INTERVAL_OUTPUTS]
        depth = gpu.types.GPUTexture(size, format="DEPTH_COMPONENT32F")
        framebuffer = gpu.types.GPUFrameBuffer(depth_slot=depth, color_slots=colors)
        target = _RegionTarget(size, colors, depth, framebuffer)
        _state.targets[key] = target
    return target


def _draw_group(surfaces: list[Surface], view: View, settings: MethodSettings, region_key) -> None:
    intervals = None
    if settings.uses_interval:
        size = passes.coarse_size(view, settings.block)
        target = _region_target((region_key, settings.block), size)
        with target.framebuffer.bind():
            target.framebuffer.clear(color=(0.0, 0.0, -1.0, 0.0), depth=1.0)
            with passes.GPUState():
                passes.draw_interval_pass(surfaces, view, settings)
        intervals = target.colors[0]
    with passes.GPUState():
        passes.draw_march_pass(surfaces, view, settings, full_outputs=False, intervals=intervals)


def visible_entries(view: View, depsgraph, *, space=None, clip_planes=()) -> list[_Entry]:
    """Sync caches with the scene and return the entries to draw for this view (frustum-culled)."""
    _sync(depsgraph)
    view_proj = view.view_projection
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
            _update_entry(entry, obj, mat, depsgraph, signature)
        except Exception as error:  # never raise per frame: skip this object, say why once
            entry.surface = None
            _record_error(entry, f"{type(error).__name__}: {error}")
            continue
        if entry.surface is not None and entry.corners is not None:
            kept.append(entry)
    if not kept:
        return []
    # One batched frustum test: (N, 8, 4) corners against the view-projection and the clipping planes.
    corners = np.stack([e.corners for e in kept])
    inside = ~_outside_many(corners, view_proj, clip_planes)
    return [e for e, keep in zip(kept, inside) if keep]


def region_view(
    region_size: tuple[int, int], view_matrix, projection_matrix, clip_planes=None
) -> View | None:
    """The View of one 3D-view region from plain values (what the draw callback reads); None if empty.

    The matrices are anything numpy reads as 4x4 (mathutils.Matrix: RegionView3D.view_matrix and
    window_matrix); ``clip_planes`` are world-space planes (a, b, c, d), inside where
    a x + b y + c z + d >= 0 (RegionView3D.clip_planes when use_clip_planes), or None.
    """
    width, height = int(region_size[0]), int(region_size[1])
    if width < 1 or height < 1:
        return None
    planes = tuple(tuple(float(x) for x in plane) for plane in (clip_planes or ()))
    # The planes travel with the view: the march pass clips the shell and the hits against them.
    return View(
        np.array(view_matrix, dtype=np.float64),
        np.array(projection_matrix, dtype=np.float64),
        width,
        height,
        clip_planes=planes,
    )


def draw_view(
    view_matrix,
    projection_matrix,
    region_size: tuple[int, int],
    depsgraph,
    target=None,
    *,
    space=None,
    region_key="offscreen",
    clip_planes=(),
) -> int:
    """Draw every visible enabled surface for one view; returns the number of surfaces drawn.

    ``target`` is a GPUOffScreen or GPUFrameBuffer to bind, or None for the
    framebuffer bound now (the viewport's, with its depth buffer, in POST_VIEW).
    ``clip_planes`` as region_view takes them.
    """
    view = region_view(region_size, view_matrix, projection_matrix, clip_planes)
    if view is None:
        return 0
    return draw_region_view(view, depsgraph, target, space=space, region_key=region_key)


def draw_region_view(view: View, depsgraph, target=None, *, space=None, region_key="offscreen") -> int:
    """draw_view for a View made by region_view (``space``: the SpaceView3D whose local view applies)."""
    _state.frames += 1
    planes = [np.asarray(p, dtype=np.float64) for p in view.clip_planes]
    entries = visible_entries(view, depsgraph, space=space, clip_planes=planes)
    _state.legends.pop(region_key, None)
    if not entries:
        return 0
    # Surfaces with the same settings and debug view are drawn together; SHADED is the lean fast path.
    groups: dict[tuple[MethodSettings, str], list[_Entry]] = {}
    for entry in entries:
        mode = entry.debug_view if entry.debug_view in debug_views.DEBUG_MODES else "SHADED"
        settings = entry.settings
        if settings.automatic:  # the cheapest setting for this view (the map's profile: once per map)
            key = (
                settings,
                id(entry.surface),
                view.view_matrix.tobytes(),
                view.projection.tobytes(),
                view.width,
                view.height,
            )
            if key != entry.chosen_key:  # a redraw of an unchanged view keeps its pick (about 10 ms each)
                try:
                    entry.chosen = method_choice.settings_for_view(settings, [entry.surface], view)
                except Exception as error:  # keep the exact fallback, say why once
                    _record_error(entry, f"automatic method: {type(error).__name__}: {error}")
                    entry.chosen = settings
                entry.chosen_key = key
            settings = entry.chosen
        groups.setdefault((settings, mode), []).append(entry)
    drawn = 0
    legends: list[str] = []

    def run() -> int:
        count = 0
        for (settings, mode), members in groups.items():
            try:
                surfaces = [e.surface for e in members]
                if mode == "SHADED":
                    _draw_group(surfaces, view, settings, region_key)
                else:
                    corners = np.stack([e.corners for e in members])
                    line = debug_views.draw(
                        surfaces,
                        view,
                        settings,
                        mode,
                        region_key=(region_key, mode, settings),
                        corners=corners,
                    )
                    if line not in legends:
                        legends.append(line)
                count += len(members)
            except Exception as error:  # a permutation that does not compile here, a bad upload
                for entry in members:
                    _record_error(entry, f"{type(error).__name__}: {error}")
        return count

    if target is None:
        drawn = run()
    else:
        with target.bind():
            drawn = run()
    if legends:
        _state.legends[region_key] = legends
    return drawn


def legend_lines(region_key="offscreen") -> list[str]:
    """What the debug views drawn last in a region mean (the POST_PIXEL handler writes these)."""
    return list(_state.legends.get(region_key, ()))


def free_all() -> None:
    """Drop every cached entry and target (unregister, file load); GPU caches are freed by gpu_resources."""
    _state.__init__()
    debug_views.free_all()


# ---------------------------------------------------------------------------
# Handlers
# ---------------------------------------------------------------------------

_handle = None


def _draw_callback() -> None:
    context = bpy.context
    region, rv3d = context.region, context.region_data
    if region is None or rv3d is None:
        return
    try:
        view = region_view(
            (region.width, region.height),
            rv3d.view_matrix,
            rv3d.window_matrix,
            rv3d.clip_planes if rv3d.use_clip_planes else None,
        )
        if view is not None:
            draw_region_view(
                view,
                context.evaluated_depsgraph_get(),
                space=context.space_data,
                region_key=region.as_pointer(),
            )
    except Exception as error:  # the handler must never raise into Blender's draw loop
        message = f"{type(error).__name__}: {error}"
        if _state.errors.get("viewport") != message:
            _state.errors["viewport"] = message
            print(f"Pixel Displacement: viewport: {message}", file=sys.stderr)


_legend_handle = None


def _legend_callback() -> None:
    """POST_PIXEL: the debug views' legends of this region, bottom left, in the UI's text size."""
    context = bpy.context
    region = context.region
    if region is None:
        return
    lines = _state.legends.get(region.as_pointer())
    if not lines:
        return
    try:
        import blf

        scale = context.preferences.system.ui_scale
        font = 0
        blf.size(font, 11.0 * scale)
        blf.color(font, 1.0, 1.0, 1.0, 1.0)
        blf.enable(font, blf.SHADOW)
        blf.shadow(font, 3, 0.0, 0.0, 0.0, 0.8)
        step = 16.0 * scale
        for index, line in enumerate(reversed(lines)):
            # Right of the toolbar (it overlaps the region), above the navigation gizmos' bottom row.
            blf.position(font, 60.0 * scale, 12.0 * scale + index * step, 0.0)
            blf.draw(font, line)
        blf.disable(font, blf.SHADOW)
    except Exception as error:  # text is a nicety: never raise into the draw loop
        message = f"{type(error).__name__}: {error}"
        if _state.errors.get("legend") != message:
            _state.errors["legend"] = message
            print(f"Pixel Displacement: legend: {message}", file=sys.stderr)


@bpy.app.handlers.persistent
def _depsgraph_handler(scene, depsgraph) -> None:
    try:
        on_depsgraph_update(depsgraph)
    except Exception as error:  # a handler that raises is reported by Blender on every update
        _state.candidates_dirty = True
        _mark(lambda e: True, geometry=True, source=True)
        print(f"Pixel Displacement: depsgraph update: {error}", file=sys.stderr)


@bpy.app.handlers.persistent
def _load_pre_handler(*_args) -> None:
    free_all()
    gpu_resources.free_all()


def handler_installed() -> bool:
    return _handle is not None and _legend_handle is not None


def register() -> None:
    global _handle, _legend_handle
    if _handle is None:
        _handle = bpy.types.SpaceView3D.draw_handler_add(_draw_callback, (), "WINDOW", "POST_VIEW")
    if _legend_handle is None:
        _legend_handle = bpy.types.SpaceView3D.draw_handler_add(_legend_callback, (), "WINDOW", "POST_PIXEL")
    if _depsgraph_handler not in bpy.app.handlers.depsgraph_update_post:
        bpy.app.handlers.depsgraph_update_post.append(_depsgraph_handler)
    if _load_pre_handler not in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.append(_load_pre_handler)


def unregister() -> None:
    global _handle, _legend_handle
    if _handle is not None:
        bpy.types.SpaceView3D.draw_handler_remove(_handle, "WINDOW")
        _handle = None
    if _legend_handle is not None:
        bpy.types.SpaceView3D.draw_handler_remove(_legend_handle, "WINDOW")
        _legend_handle = None
    while _depsgraph_handler in bpy.app.handlers.depsgraph_update_post:
        bpy.app.handlers.depsgraph_update_post.remove(_depsgraph_handler)
    while _load_pre_handler in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.remove(_load_pre_handler)
    if bpy.app.timers.is_registered(flush_reports):
        bpy.app.timers.unregister(flush_reports)
    free_all()
    gpu_resources.free_all()


__all__ = [
    "draw_view",
    "region_view",
    "draw_region_view",
    "settings_from_material",
    "material_settings",
    "free_all",
    "errors",
    "stats",
    "pending_reports",
    "flush_reports",
    "register",
    "unregister",
    "visible_entries",
    "legend_lines",
]
