/* SPDX-License-Identifier: GPL-3.0-or-later */
/* Ground truth: shade the rasterised micro-triangles with the same shade() as
 * the per-pixel methods, and write the same buffers (displace_frag.glsl's
 * output block), so every difference in the comparison is geometric.  Depth
 * is the rasterised depth; the search statistics are zero (there is none). */
void main()
{
  vec3 n_world = normalize(v_normal);
  vec3 rgb = shade(n_world, v_uvz.xy, 1.0);
#ifdef PD_FULL_OUTPUTS
  out_color = vec4(rgb, max(-(u_view * vec4(v_world, 1.0)).z, PD_TINY));
  out_surface = vec4(v_uvz, 0.0);
  out_position = vec4(v_world, v_tri);
  out_normal = vec4(n_world, 0.0);
  out_stats = vec4(0.0);
  out_ray_dir = vec4(0.0);
#else
  out_color = vec4(rgb, 1.0);
#endif
}
