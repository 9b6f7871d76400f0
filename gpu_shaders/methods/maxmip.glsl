/* SPDX-License-Identifier: GPL-3.0-or-later */
/* Maximum-mipmap traversal (Oh, Ki & Lee 2006; Tevs, Ihrke & Seidel 2008):
 * descend the max pyramid where the ray can touch a node, skip the node where
 * it passes above, go back up after leaving a node; at a leaf cell the
 * bilinear patch is intersected exactly (lib_patch.glsl).  Exact by
 * construction: the only errors are float rounding.  The iteration budget
 * follows the range: each crossed cell costs at most a descent, a leaf test
 * and an ascent, plus the climbs between levels. */
float search_maxmip(vec3 o, vec3 d, float t_lo, float t_hi, bool bracketed, inout SearchStats st, out bool hit)
{
  hit = false;
  vec2 size = vec2(textureSize(u_height, 0));
  float offset = pyramid_cell_offset();
  vec2 co = o.xy * size - 0.5 + offset; /* the ray in cell space */
  vec2 cd = d.xy * size;
  vec2 dir_sign = vec2(cd.x >= 0.0 ? 1.0 : -1.0, cd.y >= 0.0 ? 1.0 : -1.0);
  /* 1 / cd with zero components sent far away: they never bound a node. */
  vec2 inv = vec2(abs(cd.x) > PD_TINY ? 1.0 / cd.x : PD_HUGE, abs(cd.y) > PD_TINY ? 1.0 / cd.y : PD_HUGE);
  int top = pyramid_top_level();
  /* Start at the level whose nodes match the range's travel: the whole
   * pyramid for the full shell, a few cells inside an interval-grid block. */
  vec2 travel = abs(cd) * max(t_hi - t_lo, 0.0);
  int level = clamp(int(ceil(log2(max(max(travel.x, travel.y), 1.0)))), 0, top);
  float t = t_lo;
  int budget = int(min(3.0 * cells_crossed(d, t_lo, t_hi) + 4.0 * float(top) + 16.0, 65536.0));
  for (int it = 0; it < budget; ++it) {
    st.iterations += 1.0;
    if (t > t_hi) {
      hit = bracketed;
      return t_hi;
    }
    /* The node the ray is entering: a nudge along the ray keeps a point on a
     * node boundary from being assigned to the node behind it. */
    vec2 pc = co + t * cd;
    vec2 probe = pc + dir_sign * boundary_nudge(pc);
    float scale = exp2(float(level));
    vec2 node = floor(probe / scale);
    vec2 mm = pyramid_node(level, ivec2(node), st);
    vec2 far_side = (node + max(dir_sign, 0.0)) * scale;
    vec2 t_side = (far_side - co) * inv;
    t_side = mix(t_side, vec2(PD_HUGE), lessThan(abs(cd), vec2(PD_TINY)));
    float t_exit = min(min(t_side.x, t_side.y), t_hi);
    float t_top = o.z - mm.y; /* where the ray has dropped to the node's max */
    if (t_top > t_exit) {
      t = max(t_exit, t);
      if (t_exit >= t_hi) {
        hit = bracketed;
        return t_hi;
      }
      level = min(level + 1, top);
      continue;
    }
    t = max(t, t_top);
    if (level > 0) {
      level -= 1;
      continue;
    }
    float th;
    if (leaf_hit(ivec2(node), offset, o, d, co, cd, dir_sign, t, t_exit, st, th)) {
      hit = true;
      return th;
    }
    if (t_exit >= t_hi) {
      hit = bracketed;
      return t_hi;
    }
    t = t_exit;
    level = min(level + 1, top);
  }
  return finish_linear(o, d, t, t_hi, bracketed, st, hit);
}
