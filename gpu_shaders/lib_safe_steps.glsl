/* SPDX-License-Identifier: GPL-3.0-or-later */
/* The loop of the safe-step methods (cone step mapping, sphere tracing):
 * each step comes from a preprocessed map and never passes the surface;
 * where the map gives no step (the ray is at the surface within the map's
 * resolution) the cell is tested exactly and the ray moves to its exit.
 * Safe, and exact within the budget u_steps.  The method's file defines
 * safe_step (only one such method is compiled into a shader). */
float safe_step(vec3 o, vec3 d, float t, inout SearchStats st);

float search_safe_steps(vec3 o, vec3 d, float t_lo, float t_hi, bool bracketed, inout SearchStats st,
                        out bool hit)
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
    float dt = safe_step(o, d, t, st);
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
