# SPDX-License-Identifier: GPL-3.0-or-later
"""Assemble shader sources from the .glsl files: no Blender needed.

Blender's Python API has no ``#include``, so a shader is its library files
concatenated in dependency order, then the method's search function, then the
pass's ``main``.  A permutation is a :class:`ShaderSpec`; the interface
(inputs, samplers, push constants) is declared in ``render/shaders.py``.
Only what a permutation uses is compiled: the pyramid library only where a
pyramid is read, the interval sampler only in the interval grid's pass 2.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property, lru_cache
from pathlib import Path

from ..core import curved_shell
from ..core import methods as method_catalogue

SHADER_DIR = Path(__file__).resolve().parent

PASS_MARCH = "march"  # full resolution: search and shade
PASS_INTERVAL = "interval"  # interval grid pass 1: one fragment per block
PASS_RASTER = "raster"  # ground truth: a real (subdivided) mesh through the same shading
PASS_IDS = "ids"  # evaluation: the map id of the shell each pixel's ray enters
PASS_CURVED = "curved"  # full resolution on curved meshes: one polytope per face, traced in chords
PASS_DEBUG_VIEW = "debug_view"  # a debug view: one full-region triangle turns a march buffer into colour


@dataclass(frozen=True)
class ShaderSpec:
    pass_name: str
    method_id: str = "POM"  # the search method (the inner one when interval is on)
    interval: bool = False  # pass 2 reads an interval texture
    bounds: str = "PYRAMID"  # interval pass 1: PYRAMID or NONE
    full_outputs: bool = True  # all debug buffers, or colour and depth only
    albedo: bool = False
    far_bound: bool = True  # interval pass 1: compute z_far (exact inner walks do not need it)
    clip: bool = False  # march pass of a view with a clipping region: shell vertices write gl_ClipDistance
    # Curved march where the near plane may be inside a face polytope: back faces start rays there, so the
    # hit can lie in front of the fragment and the conservative-depth promise (GREATER) does not hold.
    near_inside: bool = False
    # Curved march, evaluation only: instead of shading, every fragment adds (1, traced, hit, chords) to the
    # colour target (additive blending, no depth test): the fragments each pixel runs, counted by the shader.
    count_fragments: bool = False
    # Curved march: a ray entering a face under its sheet meets the sheet's back side where it rises
    # through it (as Cycles renders it), instead of missing (the rule for closed meshes seen from outside).
    back_sides: bool = False
    # Compile-time u_flags and u_wrap (constant per draw: folding them drops the untaken branches, which a
    # SIMD software rasteriser otherwise runs for every pixel); -1 reads them from the uniform block.
    flags: int = -1
    wrap: int = -1

    @cached_property
    def key(self) -> str:
        """The permutation's name (every draw asks: made once per spec)."""
        parts = [self.pass_name]
        if self.pass_name in (PASS_MARCH, PASS_CURVED):
            parts.append(self.method_id)
            if self.interval and self.pass_name == PASS_MARCH:
                parts.append("interval")
        if self.pass_name == PASS_INTERVAL:
            parts.append(self.bounds)
            if not self.far_bound:
                parts.append("nofar")
        if self.pass_name == PASS_DEBUG_VIEW:
            return self.pass_name  # one shader: the mode is a push constant
        parts.append("full" if self.full_outputs else "lean")
        if self.albedo:
            parts.append("albedo")
        if self.clip and self.pass_name in (PASS_MARCH, PASS_CURVED):
            parts.append("clip")
        if self.near_inside and self.pass_name == PASS_CURVED:
            parts.append("inside")
        if self.count_fragments and self.pass_name == PASS_CURVED:
            parts.append("count")
        if self.back_sides and self.pass_name == PASS_CURVED:
            parts.append("back")
        if self.flags >= 0:
            parts.append(f"f{self.flags}")
        if self.wrap >= 0:
            parts.append(f"w{self.wrap}")
        return "_".join(parts)

    @property
    def generic_key(self) -> str:
        """The key without the compile-time constants: a permutation that fails to compile fails in every
        specialisation, so failures are remembered under it too (render/shaders.get)."""
        return replace(self, flags=-1, wrap=-1).key

    @property
    def needs_pyramid(self) -> bool:
        if self.pass_name == PASS_INTERVAL:
            return self.bounds == "PYRAMID"
        if self.pass_name in (PASS_MARCH, PASS_CURVED):
            return method_catalogue.MAP_MINMAX_PYRAMID in method_catalogue.method(self.method_id).maps
        return False

    @property
    def maps(self) -> tuple[str, ...]:
        if self.pass_name not in (PASS_MARCH, PASS_CURVED):
            return (method_catalogue.MAP_MINMAX_PYRAMID,) if self.needs_pyramid else ()
        return method_catalogue.method(self.method_id).maps


# Libraries each preprocessed map brings, in dependency order.
MAP_LIBRARIES = {
    method_catalogue.MAP_MINMAX_PYRAMID: ("lib_pyramid.glsl",),
    method_catalogue.MAP_CONE: ("lib_cells.glsl", "lib_cone.glsl"),
    method_catalogue.MAP_RELAXED_CONE: ("lib_cells.glsl", "lib_cone.glsl"),
    method_catalogue.MAP_DISTANCE: ("lib_cells.glsl", "lib_distance.glsl"),
    method_catalogue.MAP_CELLS: ("lib_cells.glsl",),
}


# Libraries each preprocessed map brings after lib_search.glsl (they call its searches), in order.
MAP_SEARCH_LIBRARIES = {
    method_catalogue.MAP_CONE: ("lib_safe_steps.glsl",),
    method_catalogue.MAP_DISTANCE: ("lib_safe_steps.glsl",),
}


# Methods whose search calls another method's: that file comes first.
METHOD_DEPENDENCIES = {"CELLS_MAXMIP": ("MAXMIP",)}


@lru_cache(maxsize=None)
def read(name: str) -> str:
    return (SHADER_DIR / name).read_text(encoding="utf-8")


def method_file(method_id: str) -> str:
    return f"methods/{method_catalogue.method(method_id).glsl}.glsl"


def search_function(method_id: str) -> str:
    return f"search_{method_catalogue.method(method_id).glsl}"


def face_texel_inputs() -> tuple[str, ...]:
    """The curved march's flat inputs carrying its face's texels, in texel order: render/shaders.py declares
    them, the defines below read and write them.  All but the last (the faces across the edges, read only
    across a UV seam), which the fragment fetches itself: 15 vec4 and the face id stay within the 64
    vertex output components OpenGL 4.5 guarantees."""
    return tuple(f"v_face_texel{k}" for k in range(curved_shell.FACE_TEXELS - 1))


def defines(spec: ShaderSpec) -> dict[str, str]:
    out: dict[str, str] = {}
    if spec.pass_name == PASS_DEBUG_VIEW:
        return out
    if spec.full_outputs:
        out["PD_FULL_OUTPUTS"] = ""
    if spec.albedo:
        out["PD_ALBEDO"] = ""
    if spec.pass_name == PASS_MARCH:
        out["PD_SEARCH"] = search_function(spec.method_id)
        if spec.interval:
            out["PD_INTERVAL"] = ""
        if spec.clip:
            out["PD_CLIP"] = ""
    if spec.pass_name == PASS_CURVED:
        out["PD_SEARCH"] = search_function(spec.method_id)
        out["PD_STEPS_PER_HEIGHT"] = ""
        # The face texture's layout and the chord budget, declared once in core/curved_shell.py.
        out["CURVED_FACE_TEXELS"] = str(curved_shell.FACE_TEXELS)
        out["CURVED_FACES_PER_ROW"] = str(curved_shell.FACES_PER_ROW)
        out["CURVED_MAX_CHORDS"] = str(curved_shell.MAX_CHORDS)
        # The face's texels: fetched per vertex into the flat inputs, and those (with the last texel,
        # fetched here) as one array per fragment.
        inputs = face_texel_inputs()
        out["CURVED_WRITE_FACE_TEXELS(base)"] = " ".join(
            f"{name} = texelFetch(u_faces, (base) + ivec2({k}, 0), 0);" for k, name in enumerate(inputs)
        )
        last = f"texelFetch(u_faces, face_texel_origin(face) + ivec2({len(inputs)}, 0), 0)"
        out["CURVED_FACE_INPUTS(face)"] = f"vec4[CURVED_FACE_TEXELS]({', '.join(inputs)}, {last})"
        if spec.method_id == "BUMP":
            out["PD_BUMP_ONLY"] = ""
        if spec.count_fragments:
            out["PD_COUNT_FRAGMENTS"] = ""
        if spec.back_sides:
            out["PD_BACK_SIDES"] = ""
        if spec.clip:
            out["PD_CLIP"] = ""
    if spec.pass_name == PASS_INTERVAL:
        out["PD_BOUNDS_PYRAMID" if spec.bounds == "PYRAMID" else "PD_BOUNDS_NONE"] = ""
        if not spec.far_bound:
            out["PD_NO_FAR_BOUND"] = ""
    return out


def fragment_files(spec: ShaderSpec) -> list[str]:
    if spec.pass_name == PASS_IDS:
        return ["shell_ids_frag.glsl"]
    if spec.pass_name == PASS_DEBUG_VIEW:
        return ["debug_view_frag.glsl"]
    files = ["lib_common.glsl", "lib_height.glsl"]
    if spec.pass_name == PASS_RASTER:
        return files + ["lib_shading.glsl", "raster_frag.glsl"]
    if spec.pass_name != PASS_CURVED:
        files.append("lib_shell.glsl")
    files.append("lib_patch.glsl")
    for map_name in spec.maps:
        files.extend(f for f in MAP_LIBRARIES[map_name] if f not in files)
    files.append("lib_search.glsl")
    for map_name in spec.maps:
        files.extend(f for f in MAP_SEARCH_LIBRARIES.get(map_name, ()) if f not in files)
    if spec.pass_name == PASS_INTERVAL:
        if spec.bounds == "NONE":
            files.append(method_file("SECANT"))
        return files + ["interval_frag.glsl"]
    # Rays that do not descend (entering through a side wall, or from a camera in the shell) are
    # walked cell by cell exactly, whatever the method: they are few and the fast methods assume descent.
    if "lib_cells.glsl" not in files:
        files.insert(files.index("lib_search.glsl"), "lib_cells.glsl")
    if spec.pass_name == PASS_CURVED:
        # Chords that do not descend take the exact cell walk, whatever the method.
        for method_id in ("CELLS", *METHOD_DEPENDENCIES.get(spec.method_id, ()), spec.method_id):
            if method_file(method_id) not in files:
                files.append(method_file(method_id))
        return files + [
            "lib_shading.glsl",
            "lib_clip.glsl",
            "lib_face_texels.glsl",
            "lib_curved.glsl",
            "curved_frag.glsl",
        ]
    # The exact walk for rays that do not descend; bump for the fade.
    for method_id in ("CELLS", "BUMP", *METHOD_DEPENDENCIES.get(spec.method_id, ()), spec.method_id):
        if method_file(method_id) not in files:
            files.append(method_file(method_id))
    # lib_clip in every march permutation: its hit test reads u_clip_count, 0 without a clipping region.
    return files + ["lib_shading.glsl", "lib_clip.glsl", "displace_frag.glsl"]


def vertex_file(spec: ShaderSpec) -> str:
    if spec.pass_name == PASS_CURVED:
        return "curved_vert.glsl"
    if spec.pass_name == PASS_DEBUG_VIEW:
        return "debug_view_vert.glsl"
    return "raster_vert.glsl" if spec.pass_name == PASS_RASTER else "displace_vert.glsl"


def fragment_source(spec: ShaderSpec) -> str:
    return "\n".join(f"/* ---- {name} ---- */\n{read(name)}" for name in fragment_files(spec))


def vertex_source(spec: ShaderSpec) -> str:
    name = vertex_file(spec)
    if name in ("raster_vert.glsl", "debug_view_vert.glsl"):
        return read(name)
    # The shells' vertex stages share the clipping region's distances (lib_clip_vert.glsl); the curved
    # march's reads its face's texels (lib_face_texels.glsl).
    files = ["lib_clip_vert.glsl", *(["lib_face_texels.glsl"] if spec.pass_name == PASS_CURVED else []), name]
    return "\n".join(f"/* ---- {n} ---- */\n{read(n)}" for n in files)
