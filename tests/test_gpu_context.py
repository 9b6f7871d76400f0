# SPDX-License-Identifier: GPL-3.0-or-later
"""The headless GPU context exists and really runs shaders."""

from __future__ import annotations

import gpu
import numpy as np
import pytest
from gpu_extras.batch import batch_for_shader
from pixel_displacement.render import gpu_context

WIDTH, HEIGHT = 13, 7  # odd sizes: a transposed or flipped read-back cannot match
GAIN = 3.0

VERTEX = """
void main()
{
  gl_Position = vec4(pos, 0.0, 1.0);
}
"""

FRAGMENT = """
void main()
{
  ivec2 texel = ivec2(gl_FragCoord.xy);
  float h = texelFetch(height_tex, texel, 0).r;
  frag_color = vec4(gl_FragCoord.x, gl_FragCoord.y, gain * h, 1.0 - h);
}
"""


def test_context_info_is_filled(gpu_info):
    for field in ("backend", "vendor", "renderer", "version", "blender_version"):
        assert getattr(gpu_info, field).strip(), field
    assert gpu_context.ensure_gpu_context() is gpu_info  # idempotent
    assert gpu_info.renderer in gpu_context.describe()


def _shader() -> gpu.types.GPUShader:
    info = gpu.types.GPUShaderCreateInfo()
    info.vertex_in(0, "VEC2", "pos")
    info.sampler(0, "FLOAT_2D", "height_tex")
    info.push_constant("FLOAT", "gain")
    info.fragment_out(0, "VEC4", "frag_color")
    info.vertex_source(VERTEX)
    info.fragment_source(FRAGMENT)
    return gpu.shader.create_from_info(info)


@pytest.mark.compat
def test_offscreen_float_render_reads_back(gpu_info):
    # Distinct, non-trivial values per texel; R32F stores float32 exactly.
    rng = np.random.default_rng(7)
    heights = rng.random((HEIGHT, WIDTH), dtype=np.float32)
    data = gpu.types.Buffer("FLOAT", WIDTH * HEIGHT, heights.ravel().tolist())
    height_tex = gpu.types.GPUTexture((WIDTH, HEIGHT), format="R32F", data=data)
    target = gpu.types.GPUTexture((WIDTH, HEIGHT), format="RGBA32F")
    framebuffer = gpu.types.GPUFrameBuffer(color_slots=(target,))

    shader = _shader()
    # One triangle covering the whole viewport.
    batch = batch_for_shader(shader, "TRIS", {"pos": ((-1.0, -1.0), (3.0, -1.0), (-1.0, 3.0))})
    with framebuffer.bind():
        framebuffer.clear(color=(-1.0, -1.0, -1.0, -1.0))
        gpu.state.viewport_set(0, 0, WIDTH, HEIGHT)
        shader.bind()
        shader.uniform_sampler("height_tex", height_tex)
        shader.uniform_float("gain", GAIN)
        batch.draw(shader)
        pixels = framebuffer.read_color(0, 0, WIDTH, HEIGHT, 4, 0, "FLOAT")
    pixels.dimensions = WIDTH * HEIGHT * 4
    image = np.array(pixels.to_list(), dtype=np.float32).reshape(HEIGHT, WIDTH, 4)

    cols, rows = np.meshgrid(np.arange(WIDTH), np.arange(HEIGHT))
    np.testing.assert_array_equal(image[..., 0], cols + 0.5)  # gl_FragCoord is the pixel centre
    np.testing.assert_array_equal(image[..., 1], rows + 0.5)
    np.testing.assert_allclose(image[..., 2], GAIN * heights, rtol=1e-6)
    np.testing.assert_allclose(image[..., 3], 1.0 - heights, rtol=1e-6, atol=1e-7)
