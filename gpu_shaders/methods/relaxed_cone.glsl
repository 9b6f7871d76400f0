/* SPDX-License-Identifier: GPL-3.0-or-later */
/* Relaxed cone stepping (Policarpo & Oliveira 2007): relaxed cones may cross
 * the surface once, so a step that ends under it is refined by bisection
 * between its two ends (u_refine iterations). */

/* The shortest step, in texels of travel.  A relaxed cone's apex lies on the
 * surface, so its steps shrink towards zero as the ray nears the surface and
 * without a floor the budget u_steps would be spent crawling there.  A step
 * is already allowed to cross the surface once (then it is bisected), so the
 * floor only costs relief thinner than a quarter texel along the ray, which
 * can be stepped over: a quarter of the one-texel cell a bilinear bump spans.
 * (cone.glsl takes 1e-3 instead: its steps must never cross the surface.)
 * The README's error table measures the method with this floor. */
#define RELAXED_MIN_STEP_TEXELS 0.25
float search_relaxed_cone(vec3 o, vec3 d, float t_lo, float t_hi, bool bracketed, inout SearchStats st,
                          out bool hit)
{
  float t = t_lo;
  if (above_surface(o + t * d, st) <= 0.0) {
    hit = true;
    return t;
  }
  float min_step = RELAXED_MIN_STEP_TEXELS / max(length(d.xy * vec2(textureSize(u_height, 0))), PD_TINY);
  for (int i = 0; i < u_steps; ++i) {
    st.iterations += 1.0;
    float dt = max(cone_step(u_relaxed_cone, o, d, t, st), min_step);
    float t_next = min(t + dt, t_hi);
    if (above_surface(o + t_next * d, st) <= 0.0) {
      hit = true;
      return refine_binary(o, d, t, t_next, u_refine, st);
    }
    if (t_next >= t_hi) {
      hit = false;
      return t_hi;
    }
    t = t_next;
  }
  hit = bracketed;
  return t_hi;
}
