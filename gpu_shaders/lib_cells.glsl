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

/* The cell containing cell-space point `pc`, and where it lies on a boundary
 * the cell a ray moving along `dir_sign` is entering (floor, or ceil - 1 on
 * an axis it moves down). */
ivec2 entered_cell(vec2 pc, vec2 dir_sign)
{
  return ivec2(mix(floor(pc), ceil(pc) - 1.0, lessThan(dir_sign, vec2(0.0))));
}

/* Parameter where the ray (cell space: co + t cd) crosses its cell's far side
 * on one axis; PD_HUGE on an axis it does not move along. */
float far_side_t(int cell, float dir_sign, float co, float cd)
{
  return abs(cd) > PD_TINY ? (float(cell) + max(dir_sign, 0.0) - co) / cd : PD_HUGE;
}

/* Step to the neighbour across the nearer far side, and that side's new crossing. */
void step_cell(inout ivec2 cell, inout vec2 t_side, vec2 dir_sign, vec2 co, vec2 cd)
{
  if (t_side.x <= t_side.y) {
    cell.x += int(dir_sign.x);
    t_side.x = far_side_t(cell.x, dir_sign.x, co.x, cd.x);
  }
  else {
    cell.y += int(dir_sign.y);
    t_side.y = far_side_t(cell.y, dir_sign.y, co.y, cd.y);
  }
}

/* The exact cell walk over [t, t_hi], at most `max_cells` cells (Amanatides &
 * Woo 1987).  The cell is an integer pair stepped to one neighbour per
 * crossing, and each crossing's parameter is computed afresh from the ray's
 * origin: nothing accumulates over thousands of cells, and rounding cannot
 * keep the walk in a cell it has left.  (Locating the cell anew from a nudged
 * point, as ray_cell does, stalls once the rounding of t times the travel, which
 * grows with the cells crossed, exceeds the nudge: on 4096^2 maps at grazing
 * angles it stalled until its budget ran out.)  Where rounding swaps two
 * crossings at a corner the walk spends a rounding-length segment in the
 * diagonal neighbour, whose patch meets the others at that corner.
 * Returns true when the walk is over (a hit, or the range's end: `hit` as
 * `bracketed`), false when `max_cells` ran out first, with `t` at the cell
 * boundary where it stopped.  `from_below`: the first rise through the sheet
 * of a ray that starts under it. */
bool walk_cells(vec3 o, vec3 d, inout float t, float t_hi, int max_cells, bool bracketed, bool from_below,
                inout SearchStats st, out bool hit)
{
  hit = false;
  /* From below (a ray under the sheet rising through its back side) the sheet is met as its mirror image
   * from above: heights and z negated, so one walk serves both sides. */
  float side = from_below ? -1.0 : 1.0;
  o.z *= side;
  d.z *= side;
  ivec2 size = textureSize(u_height, 0);
  float offset = cell_offset_for_wrap();
  vec2 co = o.xy * vec2(size) - 0.5 + offset;
  vec2 cd = d.xy * vec2(size);
  vec2 dir_sign = vec2(cd.x >= 0.0 ? 1.0 : -1.0, cd.y >= 0.0 ? 1.0 : -1.0);
  ivec2 cell = entered_cell(fma(vec2(t), cd, co), dir_sign);
  vec2 t_side = vec2(far_side_t(cell.x, dir_sign.x, co.x, cd.x), far_side_t(cell.y, dir_sign.y, co.y, cd.y));
  /* Two loops (Aila & Laine 2009's while-while): the inner one only reads each cell's corners and steps
   * past cells the ray passes above, the outer one runs the exact test where it stopped.  Lanes of a
   * SIMD group run a loop's whole body each iteration, so keeping the quadratic out of the stepping
   * loop makes each step cost a fetch and a compare, not a patch solve. */
  int i = 0;
  while (i < max_cells) {
    float t_exit;
    vec4 h;
    bool candidate = false;
    for (; i < max_cells; ++i) {
      st.iterations += 1.0;
      if (t >= t_hi) {
        hit = bracketed;
        t = t_hi;
        return true;
      }
      t_exit = max(min(t_side.x, t_side.y), t);
      st.fetches += 1.0;
      h = side * height_cell(cell - ivec2(offset), size);
      if (patch_may_hit(h, o, d, t, min(t_exit, t_hi))) {
        candidate = true;
        break;
      }
      t = t_exit;
      step_cell(cell, t_side, dir_sign, co, cd);
    }
    if (!candidate) {
      break;
    }
    float th;
    if (patch_hit_heights(h, size, cell - ivec2(offset), o, d, t, min(t_exit, t_hi), th)) {
      hit = true;
      t = th;
      return true;
    }
    t = t_exit;
    step_cell(cell, t_side, dir_sign, co, cd);
    ++i;
  }
  return false;
}

/* Texel of a per-cell map (cone maps) for the cell the ray is in. */
ivec2 map_cell(ivec2 cell, ivec2 map_size)
{
  return ivec2(wrap_index(cell.x, map_size.x), wrap_index(cell.y, map_size.y));
}
