# SPDX-License-Identifier: GPL-3.0-or-later
"""GPU resources kept between frames, keyed by what they are built from.

Height textures and their derived maps are keyed by the height field's
content fingerprint, shell batches by the shell's fingerprint, render targets
by size.  A changed image or mesh gives a new key, so stale resources are
never drawn; ``trim`` drops what the last frames did not use and ``free_all``
drops everything (unregister, file load).  Nothing is created at import.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import gpu
import numpy as np
from gpu_extras.batch import batch_for_shader

from ..core import curved_shell
from ..core import methods as method_catalogue
from ..core.heightfield import HeightField
from ..core.records import curved_key, fingerprint, height_key, shell_key  # noqa: F401 (re-exported)
from ..core.shell import Shell
from . import shaders


def float_texture(data: np.ndarray, fmt: str) -> gpu.types.GPUTexture:
    """Upload an (H, W[, C]) float array as-is (row 0 at the bottom, as GL and Blender store it)."""
    data = np.ascontiguousarray(data, dtype=np.float32)
    height, width = data.shape[:2]
    buf = gpu.types.Buffer("FLOAT", data.size, data.reshape(-1))
    return gpu.types.GPUTexture((width, height), format=fmt, data=buf)


@dataclass
class HeightResources:
    height: gpu.types.GPUTexture
    maps: dict[str, tuple] = field(default_factory=dict)  # map name -> (textures..., build info)
    build_seconds: dict[str, float] = field(default_factory=dict)
    nbytes: dict[str, int] = field(default_factory=dict)
    map_params: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)  # see u_map_params


_heights: dict[str, HeightResources] = {}
_batches: dict[tuple[str, str], gpu.types.GPUBatch] = {}
_textures: dict[str, gpu.types.GPUTexture] = {}
_used: set = set()


def _build_map(field_: HeightField, map_name: str) -> tuple[tuple, float, int, tuple | None]:
    start = time.perf_counter()
    if map_name == method_catalogue.MAP_MINMAX_PYRAMID:
        from ..core import pyramids

        pyr = pyramids.build_minmax_pyramid(field_)
        table = np.zeros((2, 16, 4), dtype=np.float32)
        for level, rect in enumerate(pyr.levels[:16]):
            table[0, level] = rect
        table[1, 0] = (min(len(pyr.levels), 16), min(pyr.max_level_repeat, 15), pyr.cell_offset, 0.0)
        table[1, 1] = (float(pyr.atlas[..., 0].min()), float(pyr.atlas[..., 1].max()), 0.0, 0.0)
        textures = (float_texture(pyr.atlas, "RG32F"), float_texture(table, "RGBA32F"))
        nbytes = int(pyr.atlas.nbytes)
    elif map_name in (method_catalogue.MAP_CONE, method_catalogue.MAP_RELAXED_CONE):
        from ..core import cone_maps

        build = (
            cone_maps.build_cone_map
            if map_name == method_catalogue.MAP_CONE
            else cone_maps.build_relaxed_cone_map
        )
        cones = build(field_)
        textures = (float_texture(cones.data, "RG32F"),)
        nbytes = int(cones.data.nbytes)
    elif map_name == method_catalogue.MAP_DISTANCE:
        from ..core import distance_map

        dmap = distance_map.build_distance_map(field_, size=distance_map_size(field_))
        data = np.ascontiguousarray(dmap.data, dtype=np.float32)
        nz, ny, nx = data.shape
        textures = (
            gpu.types.GPUTexture(
                (nx, ny, nz), format="R32F", data=gpu.types.Buffer("FLOAT", data.size, data.reshape(-1))
            ),
        )
        nbytes = int(data.nbytes)
        return textures, time.perf_counter() - start, nbytes, (float(dmap.z_scale), 0.0, 0.0, 0.0)
    elif map_name == method_catalogue.MAP_CELLS:
        return (), 0.0, 0, None  # a shader library, nothing to build
    else:
        raise ValueError(f"no GPU upload for map {map_name!r}")
    return textures, time.perf_counter() - start, nbytes, None


def distance_map_size(field_: HeightField) -> tuple[int, int, int]:
    """Voxels of the sphere-tracing map: up to 128 per side, 16 in height (Donnelly used 16 slices)."""
    return (min(field_.width, 128), min(field_.height, 128), 16)


def height_resources(field_: HeightField, key: str, maps: tuple[str, ...] = ()) -> HeightResources:
    """Height texture and derived maps of a field; `key` identifies its content (see height_key)."""
    res = _heights.get(key)
    if res is None:
        res = HeightResources(height=float_texture(field_.normalized, "R32F"))
        # textureGather (lib_height.glsl) reads a cell's four texels through the sampler, which wraps them
        # as the image does (CLIP filters like EXTEND); nothing samples the heights filtered.
        if shaders.GATHER:  # the shaders gather through the sampler
            res.height.filter_mode(False)
            res.height.extend_mode("REPEAT" if field_.wrap == "REPEAT" else "EXTEND")
        _heights[key] = res
    for map_name in maps:
        if map_name not in res.maps:
            textures, seconds, nbytes, params = _build_map(field_, map_name)
            res.maps[map_name], res.build_seconds[map_name], res.nbytes[map_name] = textures, seconds, nbytes
            if params is not None:
                res.map_params = params
    _used.add(("height", key))
    return res


# id(shader) -> (the shader, the vertex inputs its compiled program reads): kept with the shader itself, so
# the id cannot be reused while the entry stands (callers pass one shader_key for many permutations).
_attributes: dict[int, tuple[gpu.types.GPUShader, frozenset]] = {}


def _active_attributes(shader: gpu.types.GPUShader) -> frozenset:
    """The inputs the compiled shader kept (asked once per shader, not once per draw)."""
    known = _attributes.get(id(shader))
    if known is None or known[0] is not shader:
        known = _attributes[id(shader)] = (shader, frozenset(name for name, _type in shader.attrs_info_get()))
    return known[1]


def shell_batch(
    shell: Shell, key_: str, shader: gpu.types.GPUShader, shader_key: str, floor: bool = True
) -> gpu.types.GPUBatch:
    """The shell's triangle batch for one shader; `key_` identifies the shell (see shell_key).  Without
    `floor` the floor's triangles are left out (they start rays only when the near plane is in the shell)."""
    # The GLSL compiler drops inputs a permutation never reads (the lean march
    # pass without intervals never reads tri_id), and batch_for_shader rejects
    # attributes the shader lacks: fill only the active ones, keyed by that set.
    active = _active_attributes(shader)
    key = (key_, shader_key, active, floor)
    batch = _batches.get(key)
    if batch is None:
        tw, wt = shell.tex_from_world, shell.world_from_tex
        attributes = {
            "pos": shell.position,
            "tex_row0": tw[:, 0],
            "tex_row1": tw[:, 1],
            "tex_row2": tw[:, 2],
            "world_row0": wt[:, 0],
            "world_row1": wt[:, 1],
            "world_row2": wt[:, 2],
            "tri_id": shell.tri_id,
            "floor": shell.floor,
        }
        keep = slice(None) if floor else shell.floor < 0.5  # per vertex; a triangle's three agree
        batch = batch_for_shader(shader, "TRIS", {k: v[keep] for k, v in attributes.items() if k in active})
        _batches[key] = batch
    _used.add(("batch", key))
    return batch


def curved_batch(
    curved, key_: str, shader: gpu.types.GPUShader, shader_key: str, floors: bool = True
) -> gpu.types.GPUBatch:
    """The face polytopes of a CurvedShell (core/curved_shell.py) for one shader; without ``floors``, the
    polytopes' floor triangles left out (curved_shell.floor_triangles)."""
    active = _active_attributes(shader)
    key = (key_, shader_key, active, floors)
    batch = _batches.get(key)
    if batch is None:
        position, face_id = curved_shell.drawn_triangles(curved, floors)
        attributes = {"pos": position, "face_id": face_id}
        batch = batch_for_shader(shader, "TRIS", {k: v for k, v in attributes.items() if k in active})
        _batches[key] = batch
    _used.add(("batch", key))
    return batch


def image_texture(key: str, pixels: np.ndarray) -> gpu.types.GPUTexture:
    tex = _textures.get(key)
    if tex is None:
        tex = float_texture(pixels, "RGBA32F")
        _textures[key] = tex
    _used.add(("texture", key))
    return tex


def stats() -> dict[str, int]:
    return {
        "heights": len(_heights),
        "batches": len(_batches),
        "textures": len(_textures),
        "shaders": len(shaders.compiled_keys()),
    }


def trim() -> None:
    """Drop resources not used since the last trim (the viewport calls it per redraw)."""
    for key in [k for k in _heights if ("height", k) not in _used]:
        del _heights[key]
    for key in [k for k in _batches if ("batch", k) not in _used]:
        del _batches[key]
    for key in [k for k in _textures if ("texture", k) not in _used]:
        del _textures[key]
    _used.clear()


# Modules that keep GPU objects of their own (render/passes.py: the last view's uniform buffers) add their
# free function here, so that this one call frees them all.
on_free_all: list = []


def free_all() -> None:
    """Free every GPU resource of the add-on (unregister, file load, interpreter exit while registered)."""
    for free in list(on_free_all):
        free()
    _heights.clear()
    _batches.clear()
    _textures.clear()
    _used.clear()
    _attributes.clear()
    shaders.free_all()
