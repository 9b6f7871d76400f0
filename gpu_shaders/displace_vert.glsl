/* SPDX-License-Identifier: GPL-3.0-or-later */
/* Shell vertices carry their triangle's texture-space maps as flat data.
 * u_ndc_scale aligns a coarse target with whole blocks of the full-resolution
 * one (pass 1); it is 1 for full-resolution passes.
 * PD_CLIP (a view with a clipping region, march pass only): the shell is
 * clipped by the view's planes as Blender's clipped shaders clip geometry;
 * only the first u_clip_count distances are enabled (clip_distances_set), the
 * others are written as inside.  The hit itself is tested in the fragment
 * shader (lib_clip.glsl). */
void main()
{
  v_tex0 = tex_row0;
  v_tex1 = tex_row1;
  v_tex2 = tex_row2;
  v_world0 = world_row0;
  v_world1 = world_row1;
  v_world2 = world_row2;
  v_tri = tri_id;
  v_floor = floor;
  vec4 clip = u_view_proj * vec4(pos, 1.0);
  clip.xy = clip.xy * u_ndc_scale + clip.w * (u_ndc_scale - 1.0);
  gl_Position = clip;
#ifdef PD_CLIP
  write_clip_distances(pos);
#endif
}
