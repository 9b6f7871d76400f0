/* SPDX-License-Identifier: GPL-3.0-or-later */
/* Cell walk, then max-mip: the interval grid's inner walk chosen by the
 * length of what is left to search.  Both walks are exact, and the switch
 * happens at a cell boundary, so the composition is exact too.
 *
 * Why the switch point (a ski-rental argument on fetches, the counters'
 * unit).  Cell walk: one fetch per cell crossed, so a hit k cells in costs k.
 * Max-mip over a range of T cells starts at level l = ceil(log2 T) and needs
 * at least l node reads to descend to its first leaf plus the leaf's patch
 * and its node: l + 2 fetches, however close the hit.  So walk cells while
 * the cells walked are fewer than that floor, N = l + 2, then hand the rest
 * to max-mip: a hit within N cells is found at the cell walk's cost, which
 * max-mip could not beat; a hit further in costs at most N plus max-mip's
 * cost over the rest, and max-mip alone pays at least N, so at most twice
 * max-mip's.  N comes from the range (the block's interval, or the shell),
 * not from the scene.  Pixels outside their block's interval search the
 * whole shell the same way (a few cells, then max-mip from the top level).
 *
 * Fetches are not time: on llvmpipe (bench/stages.py, 9 scenes) the
 * interval grid over this walk takes about 1.1-1.2x its frame over the cell
 * walk alone, whose fetches are twice these; but on long grazing ranges
 * (fbm 2048^2-4096^2 at 3-10 degrees) the cell walk alone takes 10-30x
 * this one's time.  Longer prefixes (2, 4, 8, 16 x (level + 2) cells) moved
 * the first within noise and slowed the second by up to 2x. */
float search_cells_maxmip(vec3 o, vec3 d, float t_lo, float t_hi, bool bracketed, inout SearchStats st, out bool hit)
{
  vec2 travel = abs(d.xy) * vec2(textureSize(u_height, 0)) * max(t_hi - t_lo, 0.0);
  int level = clamp(int(ceil(log2(max(max(travel.x, travel.y), 1.0)))), 0, pyramid_top_level());
  float t = t_lo;
  if (walk_cells(o, d, t, t_hi, level + 2, bracketed, false, st, hit)) {
    return t;
  }
  return search_maxmip(o, d, t, t_hi, bracketed, st, hit);
}
