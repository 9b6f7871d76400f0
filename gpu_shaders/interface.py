# SPDX-License-Identifier: GPL-3.0-or-later
"""The shaders' interface facts, declared once: Python reads these tables and the GLSL gets #defines
generated from them (render/shaders.py adds them to every create-info), so the two cannot disagree.

* ``FLAGS``: the bits of ``u_flags`` (GLSL ``FLAG_<NAME>``);
* ``WRAPS``: the codes of ``u_wrap`` (GLSL ``WRAP_<NAME>``) and ``WRAP_CODES`` per image extension;
* ``DEBUG_MODES``: the codes of the debug view's ``u_mode`` (GLSL ``DEBUG_<NAME>``);
* ``PIXEL_MARKS``: the bits the flat march writes per pixel in its stats buffer's z (GLSL ``MARK_<NAME>``),
  read back by render/offscreen.py;
* ``SENTINELS``: the numbers the GLSL uses as "zero" and "never" guards, each with its reason
  (as Filament's ``PREVENT_DIV0`` is);
* ``PASS_PARAMS``: the uniform block every pass reads, one line per parameter.  The std140 struct
  (``params_typedef``), the ``u_<name>`` #defines (``params_defines``) and the bytes
  (``pack_params``) are generated from it, so a new parameter is one line here.

Pure Python and numpy: no bpy, no gpu.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

# ---- Flags, wrap codes, debug modes ------------------------------------------------------------

# Bits of u_flags, in bit order (FLAG_SILHOUETTES = 1, FLAG_SHADOW = 2, ...): (name, meaning).
FLAGS = (
    ("SILHOUETTES", "rays that leave the UV domain are misses"),
    ("SHADOW", "trace a shadow ray through the height field"),
    ("FLIP_U", "flip the tangent (mirror the ray's u motion)"),
    ("FLIP_V", "flip the bitangent"),
    ("ALBEDO", "u_albedo holds the material's base-colour image"),
    ("AUTO_STEPS", "step counts follow the ray's texel footprint"),
)
FLAG = {name: 1 << bit for bit, (name, _meaning) in enumerate(FLAGS)}

# Codes of u_wrap: (name, code, meaning).
WRAPS = (
    ("REPEAT", 0, "the image tiles"),
    ("EXTEND", 1, "edge texels extend; CLIP filters like EXTEND and the domain ends the surface"),
)
WRAP = {name: code for name, code, _meaning in WRAPS}
# Per image extension (the height image node's Extension).
WRAP_CODES = {"REPEAT": WRAP["REPEAT"], "EXTEND": WRAP["EXTEND"], "CLIP": WRAP["EXTEND"]}

# The debug views (render/debug_views.py, debug_view_frag.glsl): (name, meaning); code = index.
DEBUG_VIEWS = (
    ("STEPS", "height fetches of pass 2 plus pass 1's amortised over its block"),
    ("INTERVALS", "width z_near - z_far of the pixel's block"),
    ("DEPTH", "view depth"),
    ("ERROR", "uv error in texels against the exact hit"),
)
DEBUG_MODES = {name: code for code, (name, _meaning) in enumerate(DEBUG_VIEWS)}

# Bits of the flat march's per-pixel marks (full outputs: stats.z, as a float), in bit order: (name, meaning).
# The curved march writes 0 there (its own data in stats.w).
PIXEL_MARKS = (
    ("USED_INTERVAL", "pass 2 searched inside its block's interval"),
    ("FLAT_ORIGIN", "the flat march: normal.w and stats.w hold the ray origin's x and y"),
    # A walk that runs out of iterations before its range ends has not searched the whole ray: it reports a
    # miss (never a hit), and the pixel is written with alpha 0 at the ray's entry so it can be counted and
    # shown (the error debug view) instead of vanishing as an ordinary miss.
    ("BUDGET_END", "a walk ran out of iterations before the end of its range: a miss, counted"),
)
MARK = {name: 1 << bit for bit, (name, _meaning) in enumerate(PIXEL_MARKS)}

# Guards in the GLSL: (value, reason).
SENTINELS = {
    # Far above float32's smallest normal (1.2e-38), so dividing by it (or 1.0 / PD_TINY) stays finite and
    # is never a denormal flushed to zero; far below any real length, slope or weight the shaders divide by.
    "PD_TINY": ("1e-30", "the smallest magnitude a divisor is clamped to (prevents division by zero)"),
    # Finite (IEEE inf is not guaranteed under GLSL's relaxed float rules), and beyond any ray parameter,
    # height or texel distance a search meets: min/max with it are identities, comparisons stay ordered.
    "PD_HUGE": ("1e30", 'a distance or parameter no ray reaches ("never", "empty" min/max bounds)'),
}


# ---- The uniform block ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Param:
    """One parameter of the block: GLSL ``u_<name>``, of ``type`` (float, vec2..4, int, ivec2..4, mat4,
    or vec4[N])."""

    name: str
    type: str
    doc: str = ""


PASS_PARAMS = (
    Param("view_proj", "mat4", "world -> clip"),
    Param("inv_view_proj", "mat4", "clip -> world"),
    Param("view", "mat4", "world -> view"),
    Param("target", "vec4", "full-resolution width, height, 1/width, 1/height"),
    Param("uv_domain", "vec4", "the shell's UV rectangle (u0, v0, u1, v1)"),
    Param("light_dir", "vec4", "unit world direction to the light, 0"),
    Param("ndc_scale", "vec2", "pass 1: the coarse target's NDC scale (blocks cover whole pixels)"),
    Param("step_density", "float", "linear steps per texel of travel (FLAG_AUTO_STEPS)"),
    Param("base_z", "float", "texture-space z of displacement 0 (bump mapping's surface)"),
    Param("map_params", "vec4", "x: the distance map's z scale (texels per unit z)"),
    Param("flags", "int", "FLAG_* bits"),
    Param("wrap", "int", "WRAP_* code"),
    Param("steps", "int", "linear steps (fixed) or their cap (auto); MAXMIP's traversal budget"),
    Param("refine", "int", "refinement iterations"),
    Param("shadow_steps", "int", "steps of the shadow ray"),
    Param("block", "int", "interval grid block size in pixels"),
    Param("max_slabs", "int", "interval pass 1's budget per block"),
    Param("clip_planes", "vec4[6]", "world-space planes of the view's clipping region (lib_clip.glsl)"),
    Param("clip_count", "int", "how many of them are set (0: no clipping region)"),
    Param("fade_distance", "float", "view distance where the relief has faded to normal mapping (0: never)"),
    Param("ray", "vec4[6]", "the draw's pixel rays, affine in the pixel (core/camera.RaySetup.rows)"),
)
MAX_CLIP_PLANES = 6  # a clipping region (Alt+B) is a box: six planes

_LANES = {
    "float": ("float", 1),
    "vec2": ("float", 2),
    "vec3": ("float", 3),
    "int": ("int", 1),
    "ivec2": ("int", 2),
    "ivec3": ("int", 3),
    "ivec4": ("int", 4),
}
_SWIZZLE = "xyzw"


@dataclass(frozen=True)
class _Slot:
    param: Param
    member: str  # the struct member holding it
    offset: int  # in 4-byte words from the block's start
    components: int  # words it fills
    kind: str  # "float" or "int"
    swizzle: str = ""  # ".xy" where it shares a vec4 / ivec4


def _layout(params: tuple[Param, ...]) -> tuple[list[tuple[str, str, int]], list[_Slot], int]:
    """std140 members (GLSL declaration, name, offset), where each parameter lives, and the size in words.

    Matrices, vec4s and arrays of vec4 are members of their own; scalars and short vectors share vec4 /
    ivec4 members in declaration order (a vector never straddles two), so every member is 16-byte
    aligned and the struct has no hidden padding."""
    members: list[tuple[str, str, int]] = []
    slots: list[_Slot] = []
    words = 0
    open_lane: dict[str, list] = {}  # kind -> [member name, offset, used components]
    counts = {"float": 0, "int": 0}
    for p in params:
        if p.type in _LANES:
            kind, n = _LANES[p.type]
            lane = open_lane.get(kind)
            if lane is None or lane[2] + n > 4:
                name = f"{'f' if kind == 'float' else 'i'}{counts[kind]}"
                counts[kind] += 1
                members.append((f"{'vec4' if kind == 'float' else 'ivec4'} {name};", name, words))
                lane = open_lane[kind] = [name, words, 0]
                words += 4
            swizzle = "." + _SWIZZLE[lane[2] : lane[2] + n]
            slots.append(_Slot(p, lane[0], lane[1] + lane[2], n, kind, swizzle))
            lane[2] += n
        elif p.type in ("vec4", "mat4"):
            n = 4 if p.type == "vec4" else 16
            members.append((f"{p.type} {p.name};", p.name, words))
            slots.append(_Slot(p, p.name, words, n, "float"))
            words += n
        elif p.type.startswith("vec4[") and p.type.endswith("]"):
            count = int(p.type[5:-1])
            members.append((f"vec4 {p.name}[{count}];", p.name, words))
            slots.append(_Slot(p, p.name, words, 4 * count, "float"))
            words += 4 * count
        else:
            raise ValueError(f"uniform block parameter {p.name}: unsupported type {p.type!r}")
    return members, slots, words


_MEMBERS, _SLOTS, PARAMS_WORDS = _layout(PASS_PARAMS)
_SLOT_BY_NAME = {s.param.name: s for s in _SLOTS}


def params_typedef(struct: str = "PassParams") -> str:
    """The std140 struct of the block."""
    lines = [f"struct {struct} {{"] + [f"  {decl}" for decl, _name, _offset in _MEMBERS] + ["};"]
    return "\n" + "\n".join(lines) + "\n"


def params_defines(block: str = "pd") -> dict[str, str]:
    """``u_<name>`` -> its place in the block (the GLSL reads them like plain uniforms)."""
    return {f"u_{s.param.name}": f"{block}.{s.member}{s.swizzle}" for s in _SLOTS}


def _slot_values(slot, value) -> np.ndarray:
    """A parameter's value as the words its slot holds (matrices column-major, as GLSL reads them)."""
    if slot.param.type == "mat4":
        data = np.asarray(value, dtype=np.float32).reshape(4, 4).T.reshape(-1)
    elif slot.kind == "int":
        data = np.atleast_1d(np.asarray(value, dtype=np.int64)).astype(np.int32)
    else:
        data = np.atleast_1d(np.asarray(value, dtype=np.float32)).reshape(-1)
    if data.size > slot.components:
        raise ValueError(f"u_{slot.param.name}: {data.size} values, the block holds {slot.components}")
    return data


def pack_params(values: Mapping[str, object]) -> bytes:
    """The block as bytes, std140 (matrices column-major, as GLSL reads them).  ``values`` by parameter
    name (without ``u_``); a parameter left out is zero, an array given fewer rows is zero-padded."""
    unknown = set(values) - set(_SLOT_BY_NAME)
    if unknown:
        raise KeyError(f"not in the uniform block: {sorted(unknown)}")
    words = np.zeros(PARAMS_WORDS, dtype=np.int32)
    for s in _SLOTS:
        value = values.get(s.param.name)
        if value is not None:
            write_param(words, s.param.name, value)
    return words.tobytes()


def write_param(words: np.ndarray, name: str, value) -> None:
    """Write one parameter into a packed block's int32 words, as pack_params packs it (the words past the
    value's end are left as they are: write into a copy of a block that lacks the parameter)."""
    slot = _SLOT_BY_NAME[name]
    data = _slot_values(slot, value)
    target = words if slot.kind == "int" else words.view(np.float32)
    target[slot.offset : slot.offset + data.size] = data


def param_offsets() -> dict[str, tuple[int, int, str]]:
    """Each parameter's place in the block: (offset in words, words it fills, "float" or "int"), for a
    caller that writes a few parameters into many copies of one packed block."""
    return {s.param.name: (s.offset, s.components, s.kind) for s in _SLOTS}


def glsl_defines() -> dict[str, str]:
    """The #defines of the flags, wrap codes, debug modes, pixel marks and sentinels."""
    out = {f"FLAG_{name}": str(FLAG[name]) for name, _meaning in FLAGS}
    out.update({f"WRAP_{name}": str(code) for name, code, _meaning in WRAPS})
    out.update({f"DEBUG_{name}": str(code) for name, code in DEBUG_MODES.items()})
    out.update({f"MARK_{name}": str(bit) for name, bit in MARK.items()})
    out.update({name: value for name, (value, _reason) in SENTINELS.items()})
    return out


__all__ = [
    "DEBUG_MODES",
    "DEBUG_VIEWS",
    "FLAG",
    "FLAGS",
    "MARK",
    "MAX_CLIP_PLANES",
    "PASS_PARAMS",
    "PIXEL_MARKS",
    "Param",
    "SENTINELS",
    "WRAP",
    "WRAPS",
    "WRAP_CODES",
    "glsl_defines",
    "pack_params",
    "write_param",
    "param_offsets",
    "params_defines",
    "params_typedef",
]
