/* SPDX-License-Identifier: GPL-3.0-or-later */
/* Exact first intersection of a ray segment with one bilinear cell.
 * Along the ray the bilinear height is quadratic in t, so the crossing is the
 * first root of a quadratic: no sampling error, only float rounding.  The
 * reference in core/reference.py solves the same equation in float64. */

/* A step, in cells, that moves a point at cell coordinate `pc` off a cell
 * boundary whatever its magnitude: 1e-4 cell, or a few float32 ulps of
 * |pc| when that is more (far from the origin, a fixed nudge would round to
 * nothing and a traversal would stall on the boundary). */
#define LEAF_SLIVER_ULPS 4.0
#define PATCH_END_ULPS 4.0

vec2 boundary_nudge(vec2 pc)
{
  return max(vec2(1e-4), abs(pc) * 5e-7);
}

/* A bilinear patch lies within its corners' range; its evaluation (nested mixes of values in [0, 1])
 * rounds past the corners' max by an ulp or two at most.  A segment above max + this cannot touch it. */
#define PATCH_BOUND_MARGIN 1e-6

/* Whether the segment [ta, tb] (with patch_hit's allowance past tb) may touch a patch whose corner
 * heights are h: false only where the ray stays above all four corners, so patch_hit would find
 * nothing there.  The cheap test the walks run per cell, before the exact one. */
bool patch_may_hit(vec4 h, vec3 o, vec3 d, float ta, float tb)
{
  float z_ta = fma(ta, d.z, o.z);
  float reach = max(tb - ta, 0.0) + PATCH_END_ULPS * 1.2e-7 * abs(tb);
  return min(z_ta, fma(reach, d.z, z_ta)) <= max(max(h.x, h.y), max(h.z, h.w)) + PATCH_BOUND_MARGIN;
}

/* One axis of cell_span: the s range where f0 + s a is in [0, 1] (all s where a = 0 and f0 is inside). */
vec2 cell_span_axis(float f0, float a)
{
  if (abs(a) > PD_TINY) {
    float s0 = -f0 / a, s1 = (1.0 - f0) / a;
    return vec2(min(s0, s1), max(s0, s1));
  }
  return (f0 < 0.0 || f0 > 1.0) ? vec2(PD_HUGE, -PD_HUGE) : vec2(-PD_HUGE, PD_HUGE);
}

/* The part [s_in, s_out] of the ray f0 + s a (cell-local coordinates) inside the unit cell, in s; empty
 * (s_in > s_out) where the line misses it.  Local to the segment's start, s keeps float32's precision
 * where t cannot: an ulp of t is 1e-3 cell where the ray crosses 680,000 cells per unit of t.  No loop
 * here: llvmpipe stops every loop of an invocation once it has run 65,535 iterations in all, and a loop
 * over the two axes cut so would leave the segment uncut, solving the patch past its cell. */
vec2 cell_span(vec2 f0, vec2 a)
{
  vec2 x = cell_span_axis(f0.x, a.x), y = cell_span_axis(f0.y, a.y);
  return vec2(max(x.x, y.x), min(x.y, y.y));
}

/* Exact first hit of the segment [ta, tb], which must lie in the cell whose lower-left texel is `c`,
 * with the patch whose corner heights are h = height_cell(c, size). */
bool patch_hit_heights(vec4 h, ivec2 size, ivec2 c, vec3 o, vec3 d, float ta, float tb, out float t_hit)
{
  /* The ray's point at ta relative to the cell, without forming the absolute
   * cell coordinate: the origin in cells (exact for power-of-two sizes) is
   * split into its whole part, whose distance to the cell is an exact
   * integer, and its fraction; the fused product adds the travel to the
   * first with one rounding of a number in [-1, 1], the fraction comes last.
   * The absolute coordinate would carry ulps of 3e-5 to 1e-4 cell a few
   * hundred cells out and 1e-3 cell ten thousand out (o.xy * size - (c + 0.5)
   * does, formed before the travel is added), which, where neighbouring
   * texels differ by a good part of the range, moves the height by as much
   * and turns a ray grazing a ridge at a cell edge into a hit, or a ray
   * touching one into a miss (issue 26: 8192^2 maps at 3 degrees). */
  vec2 a = d.xy * vec2(size);
  vec2 o_cells = o.xy * vec2(size);
  vec2 o_whole = floor(o_cells);
  vec2 f0 = fma(vec2(ta), a, o_whole - (vec2(c) + 0.5)) + (o_cells - o_whole);
  float z_ta = fma(ta, d.z, o.z);
  float e = h.x - h.y - h.z + h.w;
  float L = max(tb - ta, 0.0);
  /* A root inside the cell counts up to PATCH_END_ULPS of t past the segment's end: the end is a cell
   * exit rounded to float32 t, which, where the ray crosses thousands of cells per unit of t, falls up
   * to half an ulp of t (4e-4 cell on an 8192^2 map at 3 degrees) short of the edge, and a ray touching
   * the surface in that last sliver would otherwise be lost to both cells (issue 26). */
  float L_end = L + PATCH_END_ULPS * 1.2e-7 * abs(tb);
  /* The segment's ends come from rounded exit times, so they can lie an ulp of t (up to 1e-3 cell on
   * the longest rays) outside the cell.  There the patch would be extrapolated, and over a ridge between
   * texels a range apart it rises above the edge that both neighbours share: a ray passing just above
   * the ridge would hit it.  So the segment is cut to the cell in s, local to ta, where that rounding
   * does not reach (a ray touching a crest across a cell edge for less than an ulp of t is found: issue
   * 26, a photograph-like 8192^2 map seen from inside), and the patch is solved from the cut's start.
   * Where rounding leaves no part of the segment in the cell (at a corner) the start and end heights
   * are read at the cell's edge; what lies past it is the neighbour's to test. */
  vec2 span = cell_span(f0, a);
  /* Roots count from s0 to s_root, the end's sign is read at s_end (the cell's exit, or the segment's
   * end where the cell goes on past it). */
  float s0 = max(span.x, 0.0), s_root = min(span.y, L_end), s_end = min(span.y, L);
  bool inside = s0 <= s_root;
  if (!inside) {
    s0 = 0.0;
    s_root = L_end;
    s_end = L;
  }
  s_end = max(s_end, s0);
  vec2 fa = f0 + s0 * a;
  vec2 fa_in = clamp(fa, 0.0, 1.0);
  float h0 = mix(mix(h.x, h.y, fa_in.x), mix(h.z, h.w, fa_in.x), fa_in.y);
  float h1 = (h.y - h.x) * a.x + (h.z - h.x) * a.y + e * (fa.x * a.y + fa.y * a.x);
  float h2 = e * a.x * a.y;
  /* f(s) = z(s) - h(s) = C + B s + A s^2 on s in [0, L] from the cut's start. */
  float C = fma(s0, d.z, z_ta) - h0;
  float B = d.z - h1;
  float A = -h2;
  L = s_end - s0;
  t_hit = ta + s0;
  if (C <= 0.0) {
    return true;
  }
  float s = -1.0;
  if (abs(A) * L <= 1e-7 * (abs(B) + abs(C) / max(L, PD_TINY))) {
    if (B < 0.0) {
      s = -C / B;
    }
  }
  else {
    float disc = B * B - 4.0 * A * C;
    if (disc >= 0.0) {
      /* Stable roots: q = -(B + sign(B) sqrt(disc)) / 2, roots q / A and C / q. */
      float q = -0.5 * (B + (B >= 0.0 ? 1.0 : -1.0) * sqrt(disc));
      float r1 = q / A;
      float r2 = (q != 0.0) ? C / q : -1.0;
      float lo = min(r1, r2), hi = max(r1, r2);
      s = (lo >= 0.0) ? lo : hi;
    }
  }
  vec2 f_s = fa + s * a;
  /* Cut to the cell, a root up to s_root lies in it up to rounding; uncut, it must lie in the cell. */
  bool in_cell = inside || (all(greaterThanEqual(f_s, vec2(0.0))) && all(lessThanEqual(f_s, vec2(1.0))));
  if (s >= 0.0 && s <= s_root - s0 && in_cell) {
    t_hit = ta + (s0 + s);
    return true;
  }
  /* Rounding can lose a root that touches the far end: the sign decides, at the end inside the cell. */
  vec2 f1 = clamp(fa + L * a, 0.0, 1.0);
  float f_end = fma(s_end, d.z, z_ta) - mix(mix(h.x, h.y, f1.x), mix(h.z, h.w, f1.x), f1.y);
  if (f_end <= 0.0) {
    t_hit = ta + s_end;
    return true;
  }
  return false;
}

/* `c`: lower-left texel of the cell; the segment [ta, tb] must lie in it. */
bool patch_hit(ivec2 c, vec3 o, vec3 d, float ta, float tb, inout SearchStats st, out float t_hit)
{
  st.fetches += 1.0;
  ivec2 size = textureSize(u_height, 0);
  return patch_hit_heights(height_cell(c, size), size, c, o, d, ta, tb, t_hit);
}

/* Exact test of the leaf cell `cell` (cell space, as the walks index it) from
 * t to t_end, with shared cell edges tested on both sides, for the tracers
 * that locate a cell from a point after a jump (cone and sphere tracing,
 * ray_cell in lib_cells.glsl; the cell walk and max-mip step their cell as
 * integers and need none of this).  They pick a
 * cell by nudging the point at t across the boundaries it is near
 * (boundary_nudge), which is what keeps them moving; but a point the nudge
 * carried across an axis the ray has not crossed yet (it left its last cell
 * through the other axis, within the nudge of this one) still lies in the
 * neighbour behind that edge.  Evaluating the leaf's patch there would
 * extrapolate it past its edge: over a ridge between texels a whole range
 * apart that raises the surface by up to twice the nudge and makes a grazing
 * ray hit where it passes (or miss in a valley).  So the leaf is tested from
 * where the ray enters it, and a sliver before that, when longer than
 * rounding, against the neighbour it lies in. */
bool leaf_hit(ivec2 cell, float offset, vec3 o, vec3 d, vec2 co, vec2 cd, vec2 dir_sign, float t, float t_end,
              inout SearchStats st, out float t_hit)
{
  vec2 near_side = vec2(cell) + max(-dir_sign, 0.0);
  vec2 t_near = vec2(abs(cd.x) > PD_TINY ? (near_side.x - co.x) / cd.x : -PD_HUGE,
                     abs(cd.y) > PD_TINY ? (near_side.y - co.y) / cd.y : -PD_HUGE);
  float t_enter = min(max(t_near.x, t_near.y), t_end);
  if (t_enter > t) {
    /* LEAF_SLIVER_ULPS float32 ulps of the travel in cells: shorter is rounding of t itself. */
    float travel = t_enter * max(abs(cd.x), abs(cd.y));
    if ((t_enter - t) * max(abs(cd.x), abs(cd.y)) > LEAF_SLIVER_ULPS * 1.2e-7 * travel + 1e-6) {
      /* The neighbour across the near side of the axis entered last. */
      ivec2 behind = cell - ivec2(t_near.x >= t_near.y ? dir_sign.x : 0.0, t_near.x >= t_near.y ? 0.0 : dir_sign.y);
      if (patch_hit(behind - ivec2(offset), o, d, t, t_enter, st, t_hit)) {
        return true;
      }
    }
    t = t_enter;
  }
  return patch_hit(cell - ivec2(offset), o, d, t, t_end, st, t_hit);
}
