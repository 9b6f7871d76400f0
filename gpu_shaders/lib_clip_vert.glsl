/* SPDX-License-Identifier: GPL-3.0-or-later */
/* Vertex side of the view's clipping region (lib_clip.glsl is the hit's side):
 * the shells' vertices are clipped by its planes as Blender's clipped shaders
 * clip geometry.  Only the first u_clip_count distances are enabled
 * (clip_distances_set); the others are written as inside.  Constant indices,
 * as in Blender's own clipped shaders: gl_ClipDistance is implicitly sized,
 * which GLSL allows only for constant indexing. */
#ifdef PD_CLIP
void write_clip_distances(vec3 world)
{
  vec4 p = vec4(world, 1.0);
  gl_ClipDistance[0] = (0 < u_clip_count) ? dot(u_clip_planes[0], p) : 1.0;
  gl_ClipDistance[1] = (1 < u_clip_count) ? dot(u_clip_planes[1], p) : 1.0;
  gl_ClipDistance[2] = (2 < u_clip_count) ? dot(u_clip_planes[2], p) : 1.0;
  gl_ClipDistance[3] = (3 < u_clip_count) ? dot(u_clip_planes[3], p) : 1.0;
  gl_ClipDistance[4] = (4 < u_clip_count) ? dot(u_clip_planes[4], p) : 1.0;
  gl_ClipDistance[5] = (5 < u_clip_count) ? dot(u_clip_planes[5], p) : 1.0;
}
#endif
