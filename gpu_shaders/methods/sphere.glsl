/* SPDX-License-Identifier: GPL-3.0-or-later */
/* Sphere tracing (Hart 1996) on a 3D distance map (Donnelly 2005): each step
 * is the distance to the nearest solid, so it never passes the surface
 * (lib_safe_steps.glsl). */
float safe_step(vec3 o, vec3 d, float t, inout SearchStats st)
{
  return distance_step(o, d, t, st);
}

float search_sphere(vec3 o, vec3 d, float t_lo, float t_hi, bool bracketed, inout SearchStats st, out bool hit)
{
  return search_safe_steps(o, d, t_lo, t_hi, bracketed, st, hit);
}
