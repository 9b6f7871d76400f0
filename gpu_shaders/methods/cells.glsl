/* SPDX-License-Identifier: GPL-3.0-or-later */
/* Exact cell walk: the ray visits every bilinear cell it crosses, in order
 * (Amanatides & Woo 1987, walk_cells in lib_cells.glsl), and intersects each
 * cell's patch analytically (lib_patch.glsl) -- the GPU twin of the reference
 * in core/reference.py.  Exact with no preprocessing; its cost is the number
 * of cells crossed, which makes it slow over a whole shell at grazing angles
 * and cheap inside an interval-grid block's interval.  Its budget is the
 * number of cells the range crosses (the walk visits at most that many), up
 * to the shader's cap; a range longer than the cap is a budget end: a miss,
 * counted, never a hit. */
/* Below llvmpipe's 65,535 loop iterations per invocation (all loops together, LP_MAX_TGSI_LOOP_ITERATIONS),
 * so that there too a walk too long for the cap ends by its own count, the same in every permutation. */
#define CELLS_MAX_BUDGET 49152

/* The walk from above (the surface's front) or from below (its back side, `from_below`). */
float search_cells_side(vec3 o, vec3 d, float t_lo, float t_hi, bool bracketed, bool from_below, inout SearchStats st,
                        out bool hit)
{
  float t = t_lo;
  int budget = int(min(cells_crossed(d, t_lo, t_hi) + 2.0, float(CELLS_MAX_BUDGET)));
  if (walk_cells(o, d, t, t_hi, budget, bracketed, from_below, st, hit)) {
    return t;
  }
  st.budget_ends += 1.0;
  hit = false;
  return t_hi;
}

float search_cells(vec3 o, vec3 d, float t_lo, float t_hi, bool bracketed, inout SearchStats st, out bool hit)
{
  return search_cells_side(o, d, t_lo, t_hi, bracketed, false, st, hit);
}
