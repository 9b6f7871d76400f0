# SPDX-License-Identifier: GPL-3.0-or-later
"""The two passes, drawn into whatever framebuffer the caller binds.

Data flows one way: scene reading builds ``Surface`` records (core/records.py,
pure numpy data), the caller gives a ``View`` and ``MethodSettings``, and this
module binds shaders, resources and uniforms and draws.  The offscreen API,
the viewport and the benchmark all draw through ``draw_interval_pass`` and
``draw_march_pass``.
"""

from __future__ import annotations

import collections
from dataclasses import dataclass, field

import gpu
import numpy as np

from ..core import camera, curved_shell, hooks
from ..core import methods as method_catalogue
from ..core.records import MethodSettings, Surface, View  # noqa: F401 (re-exported: the records' old home)
from ..gpu_shaders.assemble import PASS_CURVED, PASS_IDS, PASS_INTERVAL, PASS_MARCH, ShaderSpec
from ..gpu_shaders.interface import FLAG, WRAP_CODES, param_offsets, write_param
from . import gpu_resources, shaders


@dataclass
class _FrameUniforms:
    view_proj: np.ndarray
    inv_view_proj: np.ndarray
    view: np.ndarray
    target: tuple[float, float, float, float]
    near_box: tuple  # see near_plane_box; as two tuples of floats once frame_uniforms made it
    rays: camera.RaySetup  # the view's pixel rays from the near plane, in float64
    clip_planes: tuple = ()
    # rays.rows() as six lists of three floats, once per view (every surface's block starts from them)
    ray_values: list = field(default_factory=list)
    view_axis: tuple = ()  # view[2] as four floats: view depth is -(axis . x + view[2, 3])


# The last view's frame uniforms: every group and pass of a frame (and a redraw of an unchanged view)
# shares them; their ray set-up and inverses were most of a draw's fixed cost (bench/viewport_python_cost).
_last_frame: list = [None, None]


def frame_uniforms(view: View) -> _FrameUniforms:
    key = (
        view.view_matrix.tobytes(),
        view.projection.tobytes(),
        view.width,
        view.height,
        view.clip_planes,
    )
    if _last_frame[0] == key:
        return _last_frame[1]
    frame = _frame_uniforms(view)
    frame.ray_values = frame.rays.rows().tolist()
    frame.view_axis = tuple(frame.view[2].tolist())
    frame.near_box = _float_box(frame.near_box)
    _last_frame[:] = [key, frame]
    return frame


def _frame_uniforms(view: View) -> _FrameUniforms:
    vp = view.view_projection
    inv_vp = np.linalg.inv(vp)
    return _FrameUniforms(
        view_proj=vp,
        inv_view_proj=inv_vp,
        view=np.asarray(view.view_matrix, dtype=np.float64),
        target=(float(view.width), float(view.height), 1.0 / view.width, 1.0 / view.height),
        near_box=near_plane_box(view, inv_vp),
        rays=camera.ray_setup(view.view_matrix, view.projection, view.width, view.height),
        clip_planes=tuple(tuple(float(c) for c in p) for p in view.clip_planes[: shaders.MAX_CLIP_PLANES]),
    )


# Rays of a draw start this far (a fraction of its shell's bounding-box diagonal) in front of the box, so
# that float32 rounding of the origin cannot put it past the shell's cap; far more than that rounding.
RAY_START_MARGIN = 0.01


def surface_ray_values(frame: _FrameUniforms, surface: Surface) -> list[float]:
    """The draw's ray set-up (camera_ray): the view's rays moved from the near plane to just in front of the
    surface's shell box, in float64, as the 24 values of the block's u_ray rows (6 rows of 4, row-major).
    Nothing the draw shows lies before that depth, and an origin near the surface keeps its float32
    texture-space coordinates small, whatever the clip range or camera distance.  In Python floats (the
    same float64 products as numpy's, a dozen small numpy calls cost more per object and view)."""
    rays = frame.rays
    (cx, cy, cz), (hx, hy, hz), diagonal = _box(surface)
    # The box's nearest view depth: its centre's depth less the half extents along the view axis (view
    # depth is -(axis . x + view[2, 3])).
    ax, ay, az, aw = frame.view_axis
    nearest = -(ax * cx + ay * cy + az * cz + aw) - (abs(ax) * hx + abs(ay) * hy + abs(az) * hz)
    start = nearest - RAY_START_MARGIN * diagonal
    rows = frame.ray_values  # origin0, origin_dx, origin_dy, direction0, direction_dx, direction_dy
    if start > rays.start_depth:
        k = start - rays.start_depth  # unit view depth: t is the depth travelled
        moved = [[o + k * d for o, d in zip(rows[i], rows[i + 3])] for i in range(3)]
        # The shaders still start rays on the near plane (near_point): row 0's w is how far they moved.
        out = [*moved[0], start - rays.near_depth, *moved[1], 0.0, *moved[2], 0.0]
    else:
        out = [*rows[0], 0.0, *rows[1], 0.0, *rows[2], 0.0]
    for row in rows[3:]:
        out += [*row, 0.0]
    return out


def surface_ray_rows(frame: _FrameUniforms, surface: Surface) -> np.ndarray:
    """surface_ray_values as a (6, 4) float64 array."""
    return np.array(surface_ray_values(frame, surface)).reshape(6, 4)


# What a surface's draws need that no view changes, kept by the surface's keys (views come and go, the
# surfaces stay): its box's centre, half extents and diagonal, and its words of the uniform block.
_STATIC_KEPT = 4096
_boxes: collections.OrderedDict = collections.OrderedDict()
_static_words: collections.OrderedDict = collections.OrderedDict()
_draw_constants: collections.OrderedDict = collections.OrderedDict()
_march_specs: collections.OrderedDict = collections.OrderedDict()
_settings_words: collections.OrderedDict = collections.OrderedDict()
_bounds: collections.OrderedDict = collections.OrderedDict()
_curved_specs: collections.OrderedDict = collections.OrderedDict()
_curved_statics: collections.OrderedDict = collections.OrderedDict()


def _kept(table: collections.OrderedDict, key, make):
    value = table.get(key)
    if value is None:
        value = table[key] = make()
        if len(table) > _STATIC_KEPT:
            table.popitem(last=False)
    return value


def _box(surface: Surface) -> tuple[tuple, tuple, float]:
    """(centre, half extents, diagonal) of the surface's shell box, its curved polytopes included."""

    def make():
        lo, hi = (np.asarray(b, dtype=np.float64) for b in surface.shell.bounds)
        curved = getattr(surface, "curved", None)  # a curved surface's face polytopes (issue 12) count too
        if curved is not None:
            lo, hi = np.minimum(lo, curved.bounds[0]), np.maximum(hi, curved.bounds[1])
        return (
            tuple(((lo + hi) / 2.0).tolist()),
            tuple(((hi - lo) / 2.0).tolist()),
            float(np.linalg.norm(hi - lo)),
        )

    return _kept(_boxes, (surface.shell_key, surface.curved_key), make)


def _flags(settings: MethodSettings, surface: Surface, albedo: bool) -> int:
    on = {
        "SILHOUETTES": settings.silhouettes and surface.wrap_domain,
        "SHADOW": settings.shadow,
        "FLIP_U": settings.flip_u,
        "FLIP_V": settings.flip_v,
        "ALBEDO": albedo,
        "AUTO_STEPS": settings.auto_steps,
    }
    return sum(FLAG[name] for name, value in on.items() if value)


# Specialise the shaders on the flags and wrap mode of each draw (ShaderSpec.flags / wrap).
SPECIALISE_CONSTANTS = True


def _constants(settings: MethodSettings, surface: Surface, albedo: bool) -> dict[str, int]:
    """The draw's compile-time flags and wrap mode (kept per settings and surface: asked for every draw)."""
    if not SPECIALISE_CONSTANTS:
        return {}
    key = (settings, albedo, surface.wrap_domain, surface.field.wrap)
    return _kept(
        _draw_constants,
        key,
        lambda: {"flags": _flags(settings, surface, albedo), "wrap": WRAP_CODES[surface.field.wrap]},
    )


def _march_spec(
    settings: MethodSettings,
    surface: Surface,
    *,
    interval: bool,
    full_outputs: bool,
    albedo: bool,
    clip: bool,
) -> ShaderSpec:
    """The flat march's permutation for a surface (kept: a frozen spec built and hashed per draw was a
    tenth of a still frame's Python on ten objects)."""
    key = (settings, surface.wrap_domain, surface.field.wrap, interval, full_outputs, albedo, clip)
    return _kept(
        _march_specs,
        key,
        lambda: ShaderSpec(
            PASS_MARCH,
            method_id=settings.search_method,
            interval=interval,
            full_outputs=full_outputs,
            albedo=albedo,
            clip=clip,
            **_constants(settings, surface, albedo),
        ),
    )


class _Blocks:
    """The uniform blocks of the current view (frame_uniforms' object): the view-level words packed once
    per settings, each surface's block once; a redraw of an unchanged view binds the same buffers."""

    def __init__(self) -> None:
        self.frame = None
        self.common: dict = {}
        self.ubos: dict = {}


_blocks = _Blocks()


def free_all() -> None:
    """Drop the uniform buffers of the last view and every kept per-draw value (gpu_resources.free_all calls
    it: unregister, file load): a buffer left to the interpreter's exit would be freed after the GPU module
    is gone."""
    _blocks.__init__()
    _last_frame[:] = [None, None]
    for table in (
        _boxes,
        _static_words,
        _draw_constants,
        _march_specs,
        _settings_words,
        _bounds,
        _curved_specs,
        _curved_statics,
    ):
        table.clear()


hooks.add_once(gpu_resources.on_free_all, free_all)


def frame_params(frame: _FrameUniforms) -> dict:
    """The block's parameters that the view sets."""
    return {
        "view_proj": frame.view_proj,
        "inv_view_proj": frame.inv_view_proj,
        "view": frame.view,
        "target": frame.target,
        "clip_planes": frame.clip_planes or None,
        "clip_count": len(frame.clip_planes),
    }


def settings_params(settings: MethodSettings, ndc_scale) -> dict:
    """The block's parameters that the settings (and the pass's NDC scale) set."""
    light = np.asarray(settings.light_dir, dtype=np.float64)
    return {
        "light_dir": (*(light / np.linalg.norm(light)), 0.0),
        "ndc_scale": ndc_scale,
        "step_density": float(settings.step_density),
        "steps": max(int(settings.steps), 1),
        "refine": max(int(settings.refine), 0),
        "shadow_steps": max(int(settings.shadow_steps), 1),
        "block": max(int(settings.block), 1),
        "max_slabs": max(int(settings.max_slabs), 1),
        "fade_distance": max(float(settings.fade_distance), 0.0),
    }


def view_params(frame: _FrameUniforms, settings: MethodSettings, ndc_scale) -> dict:
    """The block's parameters that the view and the settings set (the same for every surface drawn)."""
    return {**frame_params(frame), **settings_params(settings, ndc_scale)}


def surface_params(settings: MethodSettings, surface: Surface, albedo: bool, map_params) -> dict:
    """The block's parameters of one surface that no view changes (its rows of the ray set-up aside)."""
    return {
        "uv_domain": surface.shell.uv_domain,
        "base_z": float(surface.base_z),
        "map_params": map_params,
        "flags": _flags(settings, surface, albedo),
        "wrap": WRAP_CODES[surface.field.wrap],
    }


def _common_words(frame: _FrameUniforms, settings: MethodSettings, ndc_scale) -> np.ndarray:
    """The block's view- and settings-level words (the per-surface ones zero), as int32: the settings'
    words packed once per settings (kept across views), the view's written into a copy of them per view."""
    key = (settings, ndc_scale)
    words = _blocks.common.get(key)
    if words is None:
        template = _kept(
            _settings_words,
            key,
            lambda: np.frombuffer(shaders.pack_params(settings_params(settings, ndc_scale)), dtype=np.int32),
        )
        words = template.copy()
        for name, value in frame_params(frame).items():
            if value is not None:
                write_param(words, name, value)
        _blocks.common[key] = words
    return words


# Where the per-surface parameters sit in the block: each surface's block is the view's words with these
# written in (a few slice assignments, not a full pack_params per draw).
_OFFSETS = param_offsets()


def block_words(
    frame: _FrameUniforms, settings: MethodSettings, surface: Surface, ndc_scale, albedo: bool, map_params
) -> np.ndarray:
    """One draw's uniform block as int32 words: what shaders.pack_params makes of all its parameters."""
    words = _common_words(frame, settings, tuple(ndc_scale)).copy()
    where, values = _surface_words(settings, surface, albedo, tuple(map_params), words.size)
    words[where] = values
    write_param(words, "ray", surface_ray_values(frame, surface))
    return words


def _surface_words(settings: MethodSettings, surface: Surface, albedo: bool, map_params, size: int):
    """(word indices, int32 words) of a surface's parameters no view changes, written once per surface."""

    def make():
        scratch = np.zeros(size, dtype=np.int32)
        params = surface_params(settings, surface, albedo, map_params)
        for name, values in params.items():
            write_param(scratch, name, values)
        where = np.concatenate(
            [np.arange(_OFFSETS[name][0], _OFFSETS[name][0] + _OFFSETS[name][1]) for name in params]
        )
        return where, scratch[where]

    key = (
        settings,
        albedo,
        map_params,
        surface.shell_key,
        surface.height_key,
        surface.base_z,
        surface.wrap_domain,
    )
    return _kept(_static_words, key, make)


def _bind_common(
    shader,
    frame: _FrameUniforms,
    settings: MethodSettings,
    surface: Surface,
    ndc_scale,
    albedo: bool,
    map_params=(0.0, 0.0, 0.0, 0.0),
):
    if _blocks.frame is not frame:
        _blocks.__init__()
        _blocks.frame = frame
    ndc_scale, map_params = tuple(ndc_scale), tuple(map_params)
    key = (
        settings,
        ndc_scale,
        albedo,
        map_params,
        surface.shell_key,
        surface.curved_key,
        surface.height_key,
        surface.base_z,
        surface.wrap_domain,
    )
    ubo = _blocks.ubos.get(key)
    if ubo is None:
        words = block_words(frame, settings, surface, ndc_scale, albedo, map_params)
        ubo = _blocks.ubos[key] = gpu.types.GPUUniformBuf(words.tobytes())
    shader.uniform_block("pd", ubo)
    return ubo


class _Binding:
    """What a run of draws has bound: the shader and map samplers stay bound while the next surface draws
    with the same permutation and height map (objects sharing a material), so only its uniform block is
    set again.  One per pass call."""

    def __init__(self) -> None:
        self.key = None
        self.shader = None
        self.res = None


def _bound_shader(
    spec: ShaderSpec,
    frame: _FrameUniforms,
    settings: MethodSettings,
    surface: Surface,
    ndc_scale=(1.0, 1.0),
    albedo: bool = False,
    binding: _Binding | None = None,
):
    """The permutation ``spec`` compiled, bound, with the surface's maps and the uniform block set; returns
    (shader, uniform buffer): the buffer must stay alive until the draw.  With ``binding``, a shader and
    maps bound for the previous surface are kept when they are the same."""
    key = (spec, surface.height_key)
    if binding is not None and binding.key == key:
        shader, res = binding.shader, binding.res
    else:
        shader = shaders.get(spec)
        shader.bind()
        res = _bind_maps(shader, spec, surface)
        if binding is not None:
            binding.key, binding.shader, binding.res = key, shader, res
    ubo = _bind_common(shader, frame, settings, surface, ndc_scale, albedo, map_params=res.map_params)
    return shader, ubo


def _bind_maps(shader, spec: ShaderSpec, surface: Surface):
    res = gpu_resources.height_resources(surface.field, surface.height_key, spec.maps)
    shader.uniform_sampler("u_height", res.height)
    for map_name in spec.maps:
        names = [name for _, name in shaders.MAP_SAMPLERS[map_name]]
        for name, tex in zip(names, res.maps[map_name]):
            shader.uniform_sampler(name, tex)
    return res


# The near plane's corners in normalised device coordinates (homogeneous).
_NEAR_PLANE_NDC = np.array([[x, y, -1.0, 1.0] for x in (-1, 1) for y in (-1, 1)])


def near_plane_box(view: View, inv_view_proj: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """World-space bounding box of where the view's rays start: the near plane's corners (and, in
    perspective, the eye: rays from the eye's side of the near plane are not drawn, but the box
    stays conservative)."""
    vm = np.asarray(view.view_matrix, dtype=np.float64)
    proj = np.asarray(view.projection, dtype=np.float64)
    inv = np.linalg.inv(proj @ vm) if inv_view_proj is None else inv_view_proj
    corners = _NEAR_PLANE_NDC @ inv.T
    points = corners[:, :3] / corners[:, 3:]
    if proj[3, 3] == 0.0:
        points = np.vstack([points, np.linalg.inv(vm)[:3, 3]])
    return points.min(axis=0), points.max(axis=0)


def _boxes_overlap(box, near_box) -> bool:
    """Whether two axis-aligned boxes ((lo, hi) of 3 floats each) overlap, in Python floats (two 3-element
    numpy comparisons and an all() cost ~7 us a draw)."""
    (lo, hi), (near_lo, near_hi) = box, near_box
    return all(a >= b for a, b in zip(near_hi, lo)) and all(a <= b for a, b in zip(near_lo, hi))


def _float_box(bounds) -> tuple[tuple[float, ...], tuple[float, ...]]:
    return tuple(np.asarray(bounds[0], dtype=np.float64).tolist()), tuple(
        np.asarray(bounds[1], dtype=np.float64).tolist()
    )


def near_plane_reaches(surface: Surface, near_box: tuple[np.ndarray, np.ndarray]) -> bool:
    """Whether the view's near plane may lie inside the surface's shell.  Then rays can start inside
    the shell, where the cap is seen from behind, so its back faces must be drawn too; elsewhere they
    are culled (a closed mesh's far side)."""
    box = _kept(_bounds, ("shell", surface.shell_key), lambda: _float_box(surface.shell.bounds))
    return _boxes_overlap(box, _float_box(near_box) if isinstance(near_box[0], np.ndarray) else near_box)


def _set_culling(surface: Surface, frame: "_FrameUniforms") -> bool:
    """Cull back faces unless the near plane may be inside the shell; returns whether it may (then the
    shell's floor is drawn too: elsewhere each floor fragment would only be discarded, after a full
    fragment's work, as writing gl_FragDepth disables early depth rejection)."""
    reaches = near_plane_reaches(surface, frame.near_box)
    gpu.state.face_culling_set("NONE" if reaches else "BACK")
    return reaches


def coarse_size(view: View, block: int) -> tuple[int, int]:
    block = max(int(block), 1)  # a block of 0 (a bad setting) is drawn as 1, as _bind_common passes it
    return (-(-view.width // block), -(-view.height // block))


def draw_interval_pass(surfaces: list[Surface], view: View, settings: MethodSettings) -> None:
    """Pass 1 into the bound coarse framebuffer (size ``coarse_size``): one fragment per block."""
    block = max(int(settings.block), 1)
    cw, ch = coarse_size(view, block)
    ndc_scale = (view.width / (block * cw), view.height / (block * ch))
    # An exact inner walk stops at the first hit, so only z_near buys it anything.
    far_bound = not method_catalogue.method(settings.inner).exact
    frame = frame_uniforms(view)
    binding = _Binding()
    for surface in surfaces:
        if surface.curved is not None:
            continue  # no block bounds on curved faces yet: pass 2 searches their whole polytope
        spec = ShaderSpec(
            PASS_INTERVAL,
            bounds=settings.bounds,
            full_outputs=True,
            far_bound=far_bound,
            **_constants(settings, surface, albedo=False),
        )
        shader, ubo = _bound_shader(spec, frame, settings, surface, ndc_scale, binding=binding)  # noqa: F841 (ubo: kept alive)
        floor = _set_culling(surface, frame)
        gpu_resources.shell_batch(surface.shell, surface.shell_key, shader, "shell", floor).draw(shader)


def draw_march_pass(
    surfaces: list[Surface],
    view: View,
    settings: MethodSettings,
    *,
    full_outputs: bool,
    intervals: gpu.types.GPUTexture | None = None,
) -> None:
    """Pass 2 into the bound full-resolution framebuffer (with depth).

    With ``view.clip_planes`` the shell is clipped per vertex (gl_ClipDistance,
    the PD_CLIP permutation); pass 1 is not: its bounds hold for every pixel
    ray whatever is clipped, and pass 2 ignores a block whose map differs.
    """
    frame = frame_uniforms(view)
    clip = len(frame.clip_planes)
    if clip:
        gpu.state.clip_distances_set(clip)
    binding = _Binding()
    try:
        for surface in surfaces:
            if surface.curved is not None:
                _draw_curved(
                    surface, frame, settings, full_outputs=full_outputs, clip=bool(clip), binding=binding
                )
                continue
            albedo = surface.albedo is not None
            spec = _march_spec(
                settings,
                surface,
                interval=intervals is not None,
                full_outputs=full_outputs,
                albedo=albedo,
                clip=bool(clip),
            )
            shader, ubo = _bound_shader(spec, frame, settings, surface, albedo=albedo, binding=binding)  # noqa: F841 (ubo: kept alive)
            floor = _set_culling(surface, frame)
            if intervals is not None:
                shader.uniform_sampler("u_intervals", intervals)
            if albedo:
                shader.uniform_sampler(
                    "u_albedo", gpu_resources.image_texture(surface.albedo_key, surface.albedo)
                )
            gpu_resources.shell_batch(surface.shell, surface.shell_key, shader, "shell", floor).draw(shader)
    finally:
        if clip:
            gpu.state.clip_distances_set(0)  # Blender draws unclipped unless it sets them itself


def _draw_curved(
    surface: Surface,
    frame: _FrameUniforms,
    settings: MethodSettings,
    *,
    full_outputs: bool,
    clip: bool,
    binding: _Binding | None = None,
    count_fragments: bool = False,
) -> None:
    """One curved surface's face polytopes, each fragment tracing its face (gpu_shaders/curved_frag.glsl).
    ``count_fragments``: the counting permutation (ShaderSpec.count_fragments) into a lean target."""
    curved = surface.curved
    albedo = surface.albedo is not None
    box = _kept(_bounds, ("curved", surface.curved_key), lambda: _float_box(curved.bounds))
    near_inside = _boxes_overlap(box, frame.near_box)
    static = _kept(
        _curved_statics, (surface.curved_key, surface.shell.id_offset), lambda: _curved_static(surface)
    )
    # Seen from outside its shell, a closed mesh is met from outside first: its sheets' back sides and its
    # polytopes' floors (entered only by rays under every sheet, curved_shell.floor_triangles: about a
    # quarter of the fragments) can be left out.  Open meshes, and any mesh from inside its shell, show
    # their back sides as Cycles does.
    back_sides = near_inside or not curved_shell.is_closed(curved)
    key = (settings, surface.wrap_domain, surface.field.wrap, full_outputs, albedo, clip, near_inside)
    spec = _kept(
        _curved_specs,
        (key, count_fragments, back_sides),
        lambda: ShaderSpec(
            PASS_CURVED,
            method_id=settings.search_method,
            full_outputs=full_outputs and not count_fragments,
            albedo=albedo,
            clip=clip,
            near_inside=near_inside,
            count_fragments=count_fragments,
            back_sides=back_sides,
            **_constants(settings, surface, albedo),
        ),
    )
    shader, ubo = _bound_shader(spec, frame, settings, surface, albedo=albedo, binding=binding)  # noqa: F841 (ubo: kept alive)
    shader.uniform_float("u_disp_from_world", static.disp_from_world)
    shader.uniform_float("u_curved", static.curved)
    shader.uniform_sampler("u_faces", gpu_resources.image_texture(surface.curved_key, curved.face_data))
    if albedo:
        shader.uniform_sampler("u_albedo", gpu_resources.image_texture(surface.albedo_key, surface.albedo))
    gpu.state.face_culling_set("NONE" if near_inside else "BACK")
    gpu_resources.curved_batch(curved, surface.curved_key, shader, spec.key, floors=back_sides).draw(shader)


@dataclass(frozen=True)
class _CurvedStatic:
    """What a curved surface's draws set that no view changes (kept by its curved key and id offset)."""

    disp_from_world: list  # u_disp_from_world, column-major float32 values
    curved: tuple  # u_curved: the displacement range and the surface's id offset


def _curved_static(surface: Surface) -> _CurvedStatic:
    curved = surface.curved
    return _CurvedStatic(
        disp_from_world=np.asarray(curved.disp_from_world, dtype=np.float32).T.reshape(-1).tolist(),
        curved=(curved.d_range[0], curved.d_range[1], float(surface.shell.id_offset), 0.0),
    )


def draw_curved_fragment_counts(surfaces: list[Surface], view: View, settings: MethodSettings) -> None:
    """Evaluation: the curved surfaces' polytopes with the counting permutation, into the bound target (one
    RGBA32F colour slot) with additive blending and no depth test: per pixel (fragments run, fragments that
    traced their face, fragments with a hit, chords walked), summed over every fragment drawn there."""
    frame = frame_uniforms(view)
    gpu.state.depth_test_set("NONE")
    gpu.state.depth_mask_set(False)
    gpu.state.blend_set("ADDITIVE_PREMULT")
    for surface in surfaces:
        if surface.curved is not None:
            _draw_curved(surface, frame, settings, full_outputs=False, clip=False, count_fragments=True)


def draw_ids_pass(surfaces: list[Surface], view: View, settings: MethodSettings) -> None:
    """The map id of the nearest shell face at each pixel (evaluation only)."""
    spec = ShaderSpec(PASS_IDS, full_outputs=True)
    shader = shaders.get(spec)
    frame = frame_uniforms(view)
    shader.bind()
    for surface in surfaces:
        if surface.curved is not None:
            continue  # curved faces have no texture-space maps to name; their ids come from the march
        ubo = _bind_common(shader, frame, settings, surface, (1.0, 1.0), albedo=False)  # noqa: F841
        floor = _set_culling(surface, frame)
        gpu_resources.shell_batch(surface.shell, surface.shell_key, shader, "shell", floor).draw(shader)


@dataclass
class GPUState:
    """Set and restore the state the passes need, leaving it as found."""

    depth_test: str = "LESS_EQUAL"
    culling: str = "BACK"
    saved: dict = field(default_factory=dict)

    def __enter__(self):
        self.saved = {
            "depth_test": gpu.state.depth_test_get(),
            "depth_mask": gpu.state.depth_mask_get(),
            "blend": gpu.state.blend_get(),
        }
        gpu.state.depth_test_set(self.depth_test)
        gpu.state.depth_mask_set(True)
        gpu.state.blend_set("NONE")
        gpu.state.face_culling_set(self.culling)
        return self

    def __exit__(self, *exc):
        gpu.state.depth_test_set(self.saved["depth_test"])
        gpu.state.depth_mask_set(self.saved["depth_mask"])
        gpu.state.blend_set(self.saved["blend"])
        gpu.state.face_culling_set("NONE")
        return False
