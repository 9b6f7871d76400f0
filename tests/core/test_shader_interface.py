# SPDX-License-Identifier: GPL-3.0-or-later
"""The shaders' interface facts are declared once (gpu_shaders/interface.py) and generated everywhere else:
the GLSL defines none of them by hand, and the uniform block's bytes land where its struct says."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from pixel_displacement.gpu_shaders import interface

SHADER_DIR = Path(interface.__file__).resolve().parent
GLSL = sorted(SHADER_DIR.rglob("*.glsl"))


def test_no_glsl_file_defines_a_flag_wrap_code_debug_mode_or_sentinel_itself():
    generated = set(interface.glsl_defines())
    assert {"FLAG_SILHOUETTES", "WRAP_REPEAT", "DEBUG_ERROR", "PD_TINY", "PD_HUGE"} <= generated
    for path in GLSL:
        defined = set(re.findall(r"^\s*#\s*define\s+(\w+)", path.read_text(encoding="utf-8"), re.M))
        assert not defined & generated, (path.name, defined & generated)


def test_the_glsl_names_its_zero_and_infinity_guards():
    for path in GLSL:
        code = re.sub(r"/\*.*?\*/", "", path.read_text(encoding="utf-8"), flags=re.S)
        assert not re.findall(r"(?<![\w.])1(?:\.0*)?e[+]?-?30\b", code), path.name


def test_flags_are_distinct_bits_and_clip_extends_like_extend():
    bits = list(interface.FLAG.values())
    assert all(b & (b - 1) == 0 for b in bits) and len(set(bits)) == len(bits)
    assert interface.WRAP_CODES["CLIP"] == interface.WRAP_CODES["EXTEND"] != interface.WRAP_CODES["REPEAT"]
    assert sorted(interface.DEBUG_MODES.values()) == list(range(len(interface.DEBUG_MODES)))


def _std140_offsets(typedef: str) -> dict[str, tuple[str, int, int]]:
    """Member -> (type, word offset, words), read from the generated struct by std140's rules for the
    types it uses (each 16-byte aligned: vec4/ivec4 4 words, mat4 16, vec4[N] 4 N)."""
    out, words = {}, 0
    for kind, name, count in re.findall(r"^\s*(\w+)\s+(\w+)(?:\[(\d+)\])?;", typedef, re.M):
        size = {"vec4": 4, "ivec4": 4, "mat4": 16}[kind] * (int(count) if count else 1)
        out[name] = (kind, words, size)
        words += size
    return out


def test_each_parameter_is_packed_where_its_define_reads_it():
    members = _std140_offsets(interface.params_typedef())
    defines = interface.params_defines()
    rng = np.random.default_rng(7)
    values, expected = {}, {}
    for p in interface.PASS_PARAMS:
        if p.type == "mat4":
            v = rng.normal(size=(4, 4))
            values[p.name], expected[p.name] = v, v.T.reshape(-1)  # column-major, as GLSL reads a mat4
        elif p.type.startswith("vec4["):
            v = rng.normal(size=(int(p.type[5:-1]), 4))
            values[p.name], expected[p.name] = v, v.reshape(-1)
        else:
            n = int(p.type[-1]) if p.type[-1].isdigit() else 1
            v = rng.integers(-1000, 1000, size=n) if "int" in p.type else rng.normal(size=n)
            values[p.name], expected[p.name] = v, v
    data = interface.pack_params(values)
    floats, ints = np.frombuffer(data, dtype=np.float32), np.frombuffer(data, dtype=np.int32)
    assert floats.size == sum(size for _, _, size in members.values())
    for p in interface.PASS_PARAMS:
        block, member, *swizzle = defines[f"u_{p.name}"].split(".")
        assert block == "pd"
        kind, offset, size = members[member]
        lanes = ["xyzw".index(c) for c in swizzle[0]] if swizzle else list(range(size))
        got = (ints if kind == "ivec4" else floats)[[offset + lane for lane in lanes]]
        np.testing.assert_allclose(got, np.asarray(expected[p.name], dtype=got.dtype), err_msg=p.name)


def test_pack_params_refuses_names_it_does_not_hold_and_zero_pads_arrays():
    with pytest.raises(KeyError):
        interface.pack_params({"not_a_parameter": 1.0})
    data = np.frombuffer(interface.pack_params({"clip_planes": [(1.0, 2.0, 3.0, 4.0)]}), dtype=np.float32)
    _, offset, size = _std140_offsets(interface.params_typedef())["clip_planes"]
    assert data[offset : offset + 4].tolist() == [1.0, 2.0, 3.0, 4.0]
    assert not data[offset + 4 : offset + size].any()
