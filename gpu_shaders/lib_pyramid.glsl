/* SPDX-License-Identifier: GPL-3.0-or-later */
/* The min/max pyramid over bilinear cells (core/pyramids.py builds it).
 * u_pyramid: RG32F atlas, R = min, G = max of each node.
 * u_pyramid_levels: RGBA32F table, row 0 texel l = (ox, oy, w, h) of level l,
 * row 1 texel 0 = (levels, max level usable with REPEAT, cell offset, 0),
 * row 1 texel 1 = (global min, global max, 0, 0). */

ivec4 pyramid_level(int level)
{
  return ivec4(texelFetch(u_pyramid_levels, ivec2(level, 0), 0));
}

/* Levels a traversal may use: all of them, or with REPEAT only those whose
 * node boundaries repeat with the tile. */
int pyramid_top_level()
{
  vec4 meta = texelFetch(u_pyramid_levels, ivec2(0, 1), 0);
  return int(u_wrap == WRAP_REPEAT ? meta.y : meta.x - 1.0);
}

float pyramid_cell_offset()
{
  return texelFetch(u_pyramid_levels, ivec2(0, 1), 0).z;
}

/* (min, max) of node `n` at `level`, wrapped or clamped like the texels. */
vec2 pyramid_node(int level, ivec2 n, inout SearchStats st)
{
  st.fetches += 1.0;
  ivec4 lv = pyramid_level(level);
  ivec2 m = ivec2(wrap_index(n.x, lv.z), wrap_index(n.y, lv.w));
  return texelFetch(u_pyramid, lv.xy + m, 0).rg;
}

/* Cell-space coordinate of a uv: cell k spans [k, k + 1). */
vec2 cell_coord(vec2 uv)
{
  return uv * vec2(textureSize(u_height, 0)) - 0.5 + pyramid_cell_offset();
}

/* Conservative (min, max) of the bilinear surface over a uv rectangle: the
 * finest level at which it spans at most `nodes` x `nodes` nodes (2 or 4:
 * 4 or 16 reads), so the bound is never looser than that level's nodes.
 * The table's constants are read once per call, and 2 x 2 nodes are read
 * without a loop (the second row or column repeats the first when the box
 * spans one node): fewer table reads and no divergent loop per call. */
vec2 pyramid_range_n(vec2 uv_min, vec2 uv_max, int nodes, inout SearchStats st)
{
  vec4 meta = texelFetch(u_pyramid_levels, ivec2(0, 1), 0); /* as pyramid_top_level, pyramid_cell_offset */
  int top = int(u_wrap == WRAP_REPEAT ? meta.y : meta.x - 1.0);
  vec2 size = vec2(textureSize(u_height, 0));
  ivec2 c0 = ivec2(floor(uv_min * size - 0.5 + meta.z)); /* cell_coord */
  ivec2 c1 = ivec2(floor(uv_max * size - 0.5 + meta.z));
  int level = 0;
  while (level < top && any(greaterThan((c1 >> level) - (c0 >> level), ivec2(nodes - 1)))) {
    level += 1;
  }
  ivec2 n0 = c0 >> level, n1 = c1 >> level;
  if (any(greaterThan(n1 - n0, ivec2(nodes - 1)))) {
    st.fetches += 1.0;
    return texelFetch(u_pyramid_levels, ivec2(1, 1), 0).xy; /* the whole image */
  }
  ivec4 lv = pyramid_level(level);
  if (nodes == 2) {
    st.fetches += float((n1.x - n0.x + 1) * (n1.y - n0.y + 1));
    ivec2 m0 = lv.xy + ivec2(wrap_index(n0.x, lv.z), wrap_index(n0.y, lv.w));
    ivec2 m1 = lv.xy + ivec2(wrap_index(n1.x, lv.z), wrap_index(n1.y, lv.w));
    vec2 a = texelFetch(u_pyramid, m0, 0).rg;
    vec2 b = texelFetch(u_pyramid, ivec2(m1.x, m0.y), 0).rg;
    vec2 c = texelFetch(u_pyramid, ivec2(m0.x, m1.y), 0).rg;
    vec2 d = texelFetch(u_pyramid, m1, 0).rg;
    return vec2(min(min(a.x, b.x), min(c.x, d.x)), max(max(a.y, b.y), max(c.y, d.y)));
  }
  vec2 mm = vec2(PD_HUGE, -PD_HUGE);
  for (int y = n0.y; y <= n1.y; ++y) {
    for (int x = n0.x; x <= n1.x; ++x) {
      st.fetches += 1.0;
      vec2 v = texelFetch(u_pyramid, lv.xy + ivec2(wrap_index(x, lv.z), wrap_index(y, lv.w)), 0).rg;
      mm = vec2(min(mm.x, v.x), max(mm.y, v.y));
    }
  }
  return mm;
}

vec2 pyramid_range(vec2 uv_min, vec2 uv_max, inout SearchStats st)
{
  return pyramid_range_n(uv_min, uv_max, 2, st);
}
