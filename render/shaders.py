# SPDX-License-Identifier: GPL-3.0-or-later
"""Shader interfaces (GPUShaderCreateInfo) and the compiled-shader cache.

The GLSL lives in ``gpu_shaders/``; ``gpu_shaders.assemble`` picks the files
of a permutation.  This module declares what the sources may use, compiles a
permutation the first time it is drawn and keeps it until ``free_all``.
Nothing here runs at import time or in ``register()``.
"""

from __future__ import annotations

import gpu

from ..core import methods as method_catalogue
from ..gpu_shaders import assemble, interface
from ..gpu_shaders.assemble import (
    PASS_CURVED,
    PASS_DEBUG_VIEW,
    PASS_INTERVAL,
    PASS_MARCH,
    PASS_RASTER,
    ShaderSpec,
)

# Whether a texture's wrap mode can be set from Python (Blender 5.x, not 4.5): the shaders then gather a
# cell's four heights in one fetch (PD_GATHER in lib_height.glsl; render/gpu_resources.py sets the wrap).
GATHER = hasattr(gpu.types.GPUTexture, "extend_mode")

# Colour attachments of each pass, in slot order (render/passes.py allocates them).
MARCH_OUTPUTS_FULL = ("color", "surface", "position", "normal", "stats", "ray_dir")
MARCH_OUTPUTS_LEAN = ("color",)
INTERVAL_OUTPUTS = ("interval", "block_stats")
IDS_OUTPUTS = ("ids",)
# The debug view's inputs: full march outputs, the interval grid's two targets and the error texture.
DEBUG_VIEW_SAMPLERS = ("u_color", "u_position", "u_stats", "u_intervals", "u_block_stats", "u_error")

# One uniform block per draw, generated from gpu_shaders/interface.PASS_PARAMS (std140, no hidden padding):
# the struct, the u_* #defines that keep the GLSL reading like plain uniforms, and the packing.
PARAMS_TYPEDEF = interface.params_typedef()
PARAMS_DEFINES = interface.params_defines()
MAX_CLIP_PLANES = interface.MAX_CLIP_PLANES
pack_params = interface.pack_params
# The flags, wrap codes, debug modes and sentinels, as #defines (declared once in gpu_shaders/interface.py).
INTERFACE_DEFINES = interface.glsl_defines()


MAP_SAMPLERS = {
    method_catalogue.MAP_MINMAX_PYRAMID: (("FLOAT_2D", "u_pyramid"), ("FLOAT_2D", "u_pyramid_levels")),
    method_catalogue.MAP_CONE: (("FLOAT_2D", "u_cone"),),
    method_catalogue.MAP_RELAXED_CONE: (("FLOAT_2D", "u_relaxed_cone"),),
    method_catalogue.MAP_DISTANCE: (("FLOAT_3D", "u_distance"),),
    method_catalogue.MAP_CELLS: (),
}


class ShaderCompileError(RuntimeError):
    """A permutation failed to compile on this backend; the message names it."""


def output_names(spec: ShaderSpec) -> tuple[str, ...]:
    if spec.pass_name == PASS_INTERVAL:
        return INTERVAL_OUTPUTS
    if spec.pass_name == assemble.PASS_IDS:
        return IDS_OUTPUTS
    return MARCH_OUTPUTS_FULL if spec.full_outputs else MARCH_OUTPUTS_LEAN


def sampler_names(spec: ShaderSpec) -> list[tuple[str, str]]:
    samplers = [("FLOAT_2D", "u_height")]
    for map_name in spec.maps:
        samplers.extend(MAP_SAMPLERS[map_name])
    if spec.pass_name == PASS_MARCH and spec.interval:
        samplers.append(("FLOAT_2D", "u_intervals"))
    if spec.pass_name == PASS_CURVED:
        samplers.append(("FLOAT_2D", "u_faces"))
    if spec.albedo:
        samplers.append(("FLOAT_2D", "u_albedo"))
    return samplers


def _debug_view_info(spec: ShaderSpec) -> gpu.types.GPUShaderCreateInfo:
    """The debug view (render/debug_views.py): push constants, not the passes' uniform block."""
    info = gpu.types.GPUShaderCreateInfo()
    info.vertex_in(0, "VEC2", "pos")
    for slot, name in enumerate(DEBUG_VIEW_SAMPLERS):
        info.sampler(slot, "FLOAT_2D", name)
    info.push_constant("MAT4", "u_view_proj")
    info.push_constant("VEC2", "u_depth_range")
    info.push_constant("FLOAT", "u_scale")
    info.push_constant("INT", "u_mode")
    info.push_constant("INT", "u_block")
    info.fragment_out(0, "VEC4", "out_color")
    info.depth_write("ANY")
    for name, value in INTERFACE_DEFINES.items():
        info.define(name, value)
    info.vertex_source(assemble.vertex_source(spec))
    info.fragment_source(assemble.fragment_source(spec))
    return info


def _create_info(spec: ShaderSpec) -> gpu.types.GPUShaderCreateInfo:
    if spec.pass_name == PASS_DEBUG_VIEW:
        return _debug_view_info(spec)
    iface = gpu.types.GPUStageInterfaceInfo(f"pd_iface_{spec.key}")
    info = gpu.types.GPUShaderCreateInfo()
    if spec.pass_name == PASS_RASTER:
        info.vertex_in(0, "VEC3", "pos")
        info.vertex_in(1, "VEC3", "nor")
        info.vertex_in(2, "VEC3", "uvz")
        info.vertex_in(3, "FLOAT", "tri_id")
        iface.smooth("VEC3", "v_normal")
        iface.smooth("VEC3", "v_uvz")
        iface.smooth("VEC3", "v_world")
        iface.flat("FLOAT", "v_tri")
    elif spec.pass_name == PASS_CURVED:
        info.vertex_in(0, "VEC3", "pos")
        info.vertex_in(1, "FLOAT", "face_id")
        iface.flat("FLOAT", "v_face")
        for name in assemble.face_texel_inputs():
            iface.flat("VEC4", name)
        # Per surface: world -> displacement space, and (d at z = 0, d at z = 1, first id, 0).
        info.push_constant("MAT4", "u_disp_from_world")
        info.push_constant("VEC4", "u_curved")
        info.define("u_d_range", "u_curved.xy")
    else:
        info.vertex_in(0, "VEC3", "pos")
        for slot, name in enumerate(
            ("tex_row0", "tex_row1", "tex_row2", "world_row0", "world_row1", "world_row2")
        ):
            info.vertex_in(1 + slot, "VEC4", name)
        info.vertex_in(7, "FLOAT", "tri_id")
        info.vertex_in(8, "FLOAT", "floor")
        for name in ("v_tex0", "v_tex1", "v_tex2", "v_world0", "v_world1", "v_world2"):
            iface.flat("VEC4", name)
        iface.flat("FLOAT", "v_tri")
        iface.flat("FLOAT", "v_floor")
    info.vertex_out(iface)
    info.typedef_source(PARAMS_TYPEDEF)
    info.uniform_buf(0, "PassParams", "pd")
    for slot, (kind, name) in enumerate(sampler_names(spec)):
        info.sampler(slot, kind, name)
    for slot, name in enumerate(output_names(spec)):
        info.fragment_out(slot, "VEC4", f"out_{name}")
    if spec.pass_name == PASS_MARCH:
        info.depth_write("ANY")
    if spec.pass_name == PASS_CURVED:
        # A hit lies behind its polytope's front face: with that promise the depth test can run before the
        # fragment is shaded (hidden faces cost no trace). Not when back faces start rays.
        info.depth_write("ANY" if spec.near_inside else "GREATER")
    constants = {}
    if spec.flags >= 0:
        constants["u_flags"] = f"({spec.flags})"
    if spec.wrap >= 0:
        constants["u_wrap"] = f"({spec.wrap})"
    if GATHER:
        constants["PD_GATHER"] = ""
    for name, value in {**INTERFACE_DEFINES, **PARAMS_DEFINES, **constants, **assemble.defines(spec)}.items():
        info.define(name, value)
    info.vertex_source(assemble.vertex_source(spec))
    info.fragment_source(assemble.fragment_source(spec))
    return info


_cache: dict[str, gpu.types.GPUShader] = {}
# Permutations that failed, with their message: the viewport asks for its shaders every frame, and
# recompiling a failing one each time would cost a compile (and a compiler log) per frame.
_failed: dict[str, str] = {}


def compile_info(info: gpu.types.GPUShaderCreateInfo, name: str) -> gpu.types.GPUShader:
    """Compile one create-info; a failure becomes a ShaderCompileError naming ``name``, remembered under it."""
    try:
        return gpu.shader.create_from_info(info)
    except Exception as error:  # Blender raises a bare Exception with the compiler log
        message = f"shader {name} failed to compile on this GPU backend: {error}"
        _failed[name] = message
        raise ShaderCompileError(message) from error


def get(spec: ShaderSpec) -> gpu.types.GPUShader:
    """The compiled shader of a permutation, compiled on first use."""
    shader = _cache.get(spec.key)
    if shader is None:
        for key in (spec.key, spec.generic_key):
            if key in _failed:
                raise ShaderCompileError(_failed[key])
        try:
            shader = compile_info(_create_info(spec), spec.key)
        except ShaderCompileError:
            _failed.setdefault(spec.generic_key, _failed[spec.key])
            raise
        _cache[spec.key] = shader
    return shader


def compiled_keys() -> tuple[str, ...]:
    return tuple(_cache)


def failed_keys() -> tuple[str, ...]:
    return tuple(_failed)


def free_all() -> None:
    _cache.clear()
    _failed.clear()  # a new context (file load, re-register) may compile what failed before


__all__ = [
    "PASS_DEBUG_VIEW",
    "PASS_INTERVAL",
    "PASS_MARCH",
    "PASS_RASTER",
    "ShaderSpec",
    "ShaderCompileError",
    "compile_info",
    "get",
    "failed_keys",
    "free_all",
    "output_names",
]
