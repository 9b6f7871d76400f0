/* SPDX-License-Identifier: GPL-3.0-or-later */
/* Maximum-mipmap traversal (Oh, Ki & Lee 2006; Tevs, Ihrke & Seidel 2008):
 * descend the max pyramid where the ray can touch a node, skip the node where
 * it passes above, go back up after leaving a node; at a leaf cell the
 * bilinear patch is intersected exactly (lib_patch.glsl).  Exact by
 * construction: the only errors are float rounding.
 *
 * The leaf cell the ray is in is kept as integers, as the cell walk keeps it:
 * leaving a node steps it past the node's side on the axis the ray leaves by,
 * and only the other axis is read from the ray's point, clamped into the node
 * and never behind where the ray was.  So the traversal always moves on.
 * (Locating the node afresh from a nudged point stalled on long rays: the
 * rounding of t times thousands of cells of travel outgrew the nudge, the ray
 * re-entered the node it had left until the budget ran out.)
 *
 * The budget follows the range: every node left moves the cell on by one at
 * least, and every descent is paid for by a climb, so a range crossing N cells
 * takes at most 2 N + the top level visits (3 N + 4 top + 16 allowed).  Should
 * it run out (the cap, on a range longer than the shader accepts), the walk
 * reports a miss and counts a budget end: never a hit. */
#define MAXMIP_MAX_BUDGET 65536
/* A node is skipped only where the ray passes above its max by more than rounding: t_top (rounded from
 * o.z, which is up to 1) and t_exit (a few roundings of t) are each a few float32 ulps off, and a ray
 * touching a peak texel at a node's corner has t_top within two ulps of t_exit (issue 26: 8192^2 maps at
 * 3 degrees, a touch 2e-4 cell long skipped).  Descending instead is always safe: the leaf decides. */
#define MAXMIP_SKIP_ULPS 8.0

/* Per axis, whichever of two cells lies further along the ray's motion. */
ivec2 further_cell(ivec2 a, ivec2 b, ivec2 step)
{
  return ivec2(step.x > 0 ? max(a.x, b.x) : min(a.x, b.x), step.y > 0 ? max(a.y, b.y) : min(a.y, b.y));
}

/* The cell a ray at cell-space point `pc` enters on leaving the node [first, last]: past the node on the
 * axis it leaves by (the nearer far side, t_side), and on the other axis where the point lies, clamped
 * into the node and never behind `cell`. */
ivec2 cell_past_node(ivec2 cell, ivec2 first, ivec2 last, ivec2 step, vec2 t_side, vec2 pc, vec2 dir_sign)
{
  ivec2 here = further_cell(clamp(entered_cell(pc, dir_sign), first, last), cell, step);
  if (t_side.x <= t_side.y) {
    here.x = step.x > 0 ? last.x + 1 : first.x - 1;
  }
  else {
    here.y = step.y > 0 ? last.y + 1 : first.y - 1;
  }
  return here;
}

/* Leave the node [first, last] at t_exit: on past it (t, the cell entered, one level up), or false where
 * that is the range's end. */
bool leave_node(float t_exit, float t_hi, ivec2 first, ivec2 last, ivec2 step, vec2 t_side, vec2 co, vec2 cd,
                vec2 dir_sign, int top, inout float t, inout ivec2 cell, inout int level)
{
  if (t_exit >= t_hi) {
    return false;
  }
  t = max(t, t_exit);
  cell = cell_past_node(cell, first, last, step, t_side, fma(vec2(t), cd, co), dir_sign);
  level = min(level + 1, top);
  return true;
}

float search_maxmip(vec3 o, vec3 d, float t_lo, float t_hi, bool bracketed, inout SearchStats st, out bool hit)
{
  hit = false;
  vec2 size = vec2(textureSize(u_height, 0));
  float offset = pyramid_cell_offset();
  vec2 co = o.xy * size - 0.5 + offset; /* the ray in cell space */
  vec2 cd = d.xy * size;
  vec2 dir_sign = vec2(cd.x >= 0.0 ? 1.0 : -1.0, cd.y >= 0.0 ? 1.0 : -1.0);
  ivec2 step = ivec2(dir_sign);
  bvec2 still = lessThan(abs(cd), vec2(PD_TINY)); /* axes the ray does not move along: never bound a node */
  vec2 inv = vec2(still.x ? PD_HUGE : 1.0 / cd.x, still.y ? PD_HUGE : 1.0 / cd.y);
  int top = pyramid_top_level();
  /* Start at the level whose nodes match the range's travel: the whole
   * pyramid for the full shell, a few cells inside an interval-grid block. */
  vec2 travel = abs(cd) * max(t_hi - t_lo, 0.0);
  int level = clamp(int(ceil(log2(max(max(travel.x, travel.y), 1.0)))), 0, top);
  float t = t_lo;
  ivec2 cell = entered_cell(fma(vec2(t), cd, co), dir_sign);
  int budget = int(min(3.0 * cells_crossed(d, t_lo, t_hi) + 4.0 * float(top) + 16.0, float(MAXMIP_MAX_BUDGET)));
  /* Two loops, as the cell walk (walk_cells): the inner one traverses nodes until the ray may touch a
   * leaf cell, the outer one runs the exact patch test there.  A SIMD group runs a loop's whole body
   * each iteration, so the patch solve stays out of the traversal's steps. */
  int it = 0;
  while (it < budget) {
    bool leaf = false;
    ivec2 first, last;
    vec2 t_side;
    float t_exit;
    for (; it < budget; ++it) {
      st.iterations += 1.0;
      if (t > t_hi) {
        hit = bracketed;
        return t_hi;
      }
      ivec2 node = cell >> level;
      vec2 mm = pyramid_node(level, node, st);
      first = node << level; /* the node's first and last cells */
      last = first + ((1 << level) - 1);
      vec2 far_side = vec2(step.x > 0 ? last.x + 1 : first.x, step.y > 0 ? last.y + 1 : first.y);
      t_side = mix((far_side - co) * inv, vec2(PD_HUGE), still);
      t_exit = min(min(t_side.x, t_side.y), t_hi);
      float t_top = o.z - mm.y; /* where the ray has dropped to the node's max */
      if (t_top <= t_exit + MAXMIP_SKIP_ULPS * 1.2e-7 * max(abs(o.z), abs(t_exit))) {
        /* The ray may touch the node: drop to its max, then descend, or test the leaf. */
        if (t_top > t) {
          t = t_top;
          cell = further_cell(clamp(entered_cell(fma(vec2(t), cd, co), dir_sign), first, last), cell, step);
        }
        if (level > 0) {
          level -= 1;
          continue;
        }
        leaf = true;
        break;
      }
      if (!leave_node(t_exit, t_hi, first, last, step, t_side, co, cd, dir_sign, top, t, cell, level)) {
        hit = bracketed;
        return t_hi;
      }
    }
    if (!leaf) {
      break;
    }
    float th;
    if (patch_hit(cell - ivec2(offset), o, d, t, t_exit, st, th)) {
      hit = true;
      return th;
    }
    if (!leave_node(t_exit, t_hi, first, last, step, t_side, co, cd, dir_sign, top, t, cell, level)) {
      hit = bracketed;
      return t_hi;
    }
    ++it;
  }
  st.budget_ends += 1.0;
  hit = false;
  return t_hi;
}
