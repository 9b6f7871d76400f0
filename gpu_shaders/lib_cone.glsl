/* SPDX-License-Identifier: GPL-3.0-or-later */
/* Cone step mapping (Dummer 2006) on per-cell cones of the bilinear surface
 * (core/cone_maps.py).  u_cone: RG32F, R = cone ratio r (texels per unit z),
 * G = apex height a (the cell's max).  From a point of cell k at z >= a the
 * ray stays above the surface for dt = r (z - a) / (s_xy - r dz). */

/* Step of the cone rule; 0 where the cone gives none (z under the apex). */
float cone_step(sampler2D cones, vec3 o, vec3 d, float t, inout SearchStats st)
{
  float t_exit;
  ivec2 cell = ray_cell(o, d, t, t_exit);
  st.fetches += 1.0;
  vec2 ra = texelFetch(cones, map_cell(cell, textureSize(cones, 0)), 0).rg;
  float z = o.z + t * d.z;
  if (z < ra.y) {
    return 0.0;
  }
  float s_xy = length(d.xy * vec2(textureSize(u_height, 0)));
  float denom = s_xy - ra.x * d.z;
  return denom > 0.0 ? ra.x * (z - ra.y) / denom : PD_HUGE;
}
