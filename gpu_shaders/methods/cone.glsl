/* SPDX-License-Identifier: GPL-3.0-or-later */
/* Cone step mapping (Dummer 2006) with conservative cones: each step stays
 * above the surface; where a cone gives no step (the ray is under the cell's
 * apex) the cell is tested exactly and the ray moves to its exit.  Safe and,
 * with the exact cell test, exact within the budget u_steps. */
float search_cone(vec3 o, vec3 d, float t_lo, float t_hi, bool bracketed, inout SearchStats st, out bool hit)
{
  float t = t_lo;
  /* Steps shorter than this (in t; ~1/1000 texel of travel) would crawl. */
  float min_step = 1e-3 / max(length(d.xy * vec2(textureSize(u_height, 0))), PD_TINY);
  for (int i = 0; i < u_steps; ++i) {
    st.iterations += 1.0;
    if (t >= t_hi) {
      hit = bracketed;
      return t_hi;
    }
    float dt = cone_step(u_cone, o, d, t, st);
    if (dt > min_step) {
      t += dt;
      continue;
    }
    if (ray_cell_hit(o, d, t, t_hi, st)) {
      hit = true;
      return t;
    }
  }
  return finish_linear(o, d, t, t_hi, bracketed, st, hit);
}
