/* SPDX-License-Identifier: GPL-3.0-or-later */
/* Walking the bilinear cell grid (the cells of core/pyramids.py): cell k
 * spans [k, k + 1) in cell space x = u W - 0.5 + offset, with offset 0 for
 * REPEAT and 1 for EXTEND / CLIP (whose border half-cells are cells 0 and W).
 * Its lower-left texel is k - offset. */

float cell_offset_for_wrap()
{
  return u_wrap == WRAP_REPEAT ? 0.0 : 1.0;
}

/* The cell a ray is in at t, nudged along the ray so a point on a boundary
 * belongs to the cell the ray is entering; and where it leaves it. */
ivec2 ray_cell(vec3 o, vec3 d, float t, out float t_exit)
{
  vec2 size = vec2(textureSize(u_height, 0));
  float offset = cell_offset_for_wrap();
  vec2 co = o.xy * size - 0.5 + offset;
  vec2 cd = d.xy * size;
  vec2 dir_sign = vec2(cd.x >= 0.0 ? 1.0 : -1.0, cd.y >= 0.0 ? 1.0 : -1.0);
  vec2 pc = co + t * cd;
  vec2 cell = floor(pc + dir_sign * boundary_nudge(pc));
  vec2 far_side = cell + max(dir_sign, 0.0);
  vec2 t_side = vec2(abs(cd.x) > PD_TINY ? (far_side.x - co.x) / cd.x : PD_HUGE,
                     abs(cd.y) > PD_TINY ? (far_side.y - co.y) / cd.y : PD_HUGE);
  t_exit = max(min(t_side.x, t_side.y), t);
  return ivec2(cell);
}

/* Exact test of the cell the ray is in, from t to the cell's exit. */
bool ray_cell_hit(vec3 o, vec3 d, inout float t, float t_hi, inout SearchStats st)
{
  float t_exit;
  ivec2 cell = ray_cell(o, d, t, t_exit);
  float th;
  vec2 size = vec2(textureSize(u_height, 0));
  float offset = cell_offset_for_wrap();
  vec2 cd = d.xy * size;
  vec2 dir_sign = vec2(cd.x >= 0.0 ? 1.0 : -1.0, cd.y >= 0.0 ? 1.0 : -1.0);
  if (leaf_hit(cell, offset, o, d, o.xy * size - 0.5 + offset, cd, dir_sign, t, min(t_exit, t_hi), st, th)) {
    t = th;
    return true;
  }
  t = t_exit;
  return false;
}

/* Texel of a per-cell map (cone maps) for the cell the ray is in. */
ivec2 map_cell(ivec2 cell, ivec2 map_size)
{
  return ivec2(wrap_index(cell.x, map_size.x), wrap_index(cell.y, map_size.y));
}
