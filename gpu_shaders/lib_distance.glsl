/* SPDX-License-Identifier: GPL-3.0-or-later */
/* 3D distance map for sphere tracing (Donnelly 2005; core/distance_map.py).
 * u_distance: R32F voxels, a lower bound of the distance (texel units, z
 * scaled by u_map_params.x) from any point of the voxel to the solid. */

float distance_step(vec3 o, vec3 d, float t, inout SearchStats st)
{
  ivec3 size = textureSize(u_distance, 0);
  vec3 p = o + t * d;
  ivec3 v = ivec3(floor(p * vec3(size)));
  v.x = wrap_index(v.x, size.x);
  v.y = wrap_index(v.y, size.y);
  v.z = clamp(v.z, 0, size.z - 1);
  st.fetches += 1.0;
  float dist = texelFetch(u_distance, v, 0).r;
  vec2 tex = vec2(textureSize(u_height, 0));
  float speed = length(vec3(d.xy * tex, d.z * u_map_params.x));
  return dist / max(speed, PD_TINY);
}
