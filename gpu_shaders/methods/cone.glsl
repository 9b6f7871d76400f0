/* SPDX-License-Identifier: GPL-3.0-or-later */
/* Cone step mapping (Dummer 2006) with conservative cones: a step to the
 * cone under the ray's cell never crosses the surface (lib_safe_steps.glsl). */
float safe_step(vec3 o, vec3 d, float t, inout SearchStats st)
{
  return cone_step(u_cone, o, d, t, st);
}

float search_cone(vec3 o, vec3 d, float t_lo, float t_hi, bool bracketed, inout SearchStats st, out bool hit)
{
  return search_safe_steps(o, d, t_lo, t_hi, bracketed, st, hit);
}
