/* SPDX-License-Identifier: GPL-3.0-or-later */
/* Height samples, filtered by hand from an R32F texture so that filtering
 * is full-float bilinear (hardware filtering keeps only ~8 bits of sub-texel
 * weight on many GPUs) and the wrap mode is exactly Blender's: one
 * textureGather reads a cell's four texels, wrapped by the sampler (REPEAT or
 * EXTEND, set on the texture by render/gpu_resources.py; PD_GATHER where
 * Blender's Python API can set it, else four texelFetch).
 * Conventions: core/heightfield.py. */

/* WRAP_REPEAT, WRAP_EXTEND (CLIP filters like EXTEND; the domain ends the
 * surface): #defines from gpu_shaders/interface.WRAPS. */

/* i mod n for any sign, with no integer division (slow where it is emulated,
 * as on llvmpipe; GLSL's % is undefined for negative operands anyway).  The
 * float quotient can be off by one next to a multiple of n: fixed up after. */
int wrap_index(int i, int n)
{
  if (u_wrap == WRAP_REPEAT) {
    int r = i - n * int(floor(float(i) / float(n)));
    r += r < 0 ? n : 0;
    return r >= n ? r - n : r;
  }
  return clamp(i, 0, n - 1);
}

float height_texel(ivec2 ij, ivec2 size)
{
  return texelFetch(u_height, ivec2(wrap_index(ij.x, size.x), wrap_index(ij.y, size.y)), 0).r;
}

/* The four texels around the cell whose lower-left texel is `c`, as
 * (c, c + (1, 0), c + (0, 1), c + (1, 1)).  Gathered at the cell's centre,
 * (c + 1) / size, the hardware's texel selection floor(u * size - 0.5) = c is
 * half a texel from any rounding boundary, so its low sub-texel precision
 * cannot pick another cell.  Gather order: x (0, 1), y (1, 1), z (1, 0), w (0, 0). */
vec4 height_cell(ivec2 c, ivec2 size)
{
#ifdef PD_GATHER
  vec4 g = textureGather(u_height, (vec2(c) + 1.0) / vec2(size), 0);
  return vec4(g.w, g.z, g.x, g.y);
#else
  /* Blender 4.5 cannot set a texture's wrap mode from Python: four fetches. */
  return vec4(height_texel(c, size),
              height_texel(c + ivec2(1, 0), size),
              height_texel(c + ivec2(0, 1), size),
              height_texel(c + ivec2(1, 1), size));
#endif
}

float height_at(vec2 uv, inout SearchStats st)
{
  st.fetches += 1.0;
  ivec2 size = textureSize(u_height, 0);
  vec2 x = uv * vec2(size) - 0.5;
  vec2 i0 = floor(x);
  vec2 f = x - i0;
  vec4 h = height_cell(ivec2(i0), size);
  return mix(mix(h.x, h.y, f.x), mix(h.z, h.w, f.x), f.y);
}

/* Gradient dh/d(u, v) of the bilinear surface, for shading normals. */
vec2 height_gradient(vec2 uv)
{
  ivec2 size = textureSize(u_height, 0);
  vec2 x = uv * vec2(size) - 0.5;
  vec2 i0 = floor(x);
  vec2 f = x - i0;
  vec4 h = height_cell(ivec2(i0), size);
  float du = mix(h.y - h.x, h.w - h.z, f.y);
  float dv = mix(h.z - h.x, h.w - h.y, f.x);
  return vec2(du, dv) * vec2(size);
}

/* Signed vertical distance of p above the surface (> 0: above, <= 0: hit). */
float above_surface(vec3 p, inout SearchStats st)
{
  return p.z - height_at(p.xy, st);
}
