/* SPDX-License-Identifier: GPL-3.0-or-later */
/* Sphere tracing (Hart 1996) on a 3D distance map (Donnelly 2005): each step
 * is the distance to the nearest solid, so it never passes the surface;
 * where the map says 0 the cell is tested exactly (lib_cells.glsl).  Safe,
 * and exact within the budget u_steps. */
float search_sphere(vec3 o, vec3 d, float t_lo, float t_hi, bool bracketed, inout SearchStats st, out bool hit)
{
  float t = t_lo;
  float min_step = 1e-3 / max(length(d.xy * vec2(textureSize(u_height, 0))), PD_TINY);
  for (int i = 0; i < u_steps; ++i) {
    st.iterations += 1.0;
    if (t >= t_hi) {
      hit = bracketed;
      return t_hi;
    }
    float dt = distance_step(o, d, t, st);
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
