/* SPDX-License-Identifier: GPL-3.0-or-later */
/* Face polytopes of the curved march (core/curved_shell.py): world positions
 * and the face each vertex belongs to; clipping as in displace_vert.glsl. */
void main()
{
  v_face = face_id;
  gl_Position = u_view_proj * vec4(pos, 1.0);
#ifdef PD_CLIP
  vec4 p = vec4(pos, 1.0);
  gl_ClipDistance[0] = (0 < u_clip_count) ? dot(u_clip_planes[0], p) : 1.0;
  gl_ClipDistance[1] = (1 < u_clip_count) ? dot(u_clip_planes[1], p) : 1.0;
  gl_ClipDistance[2] = (2 < u_clip_count) ? dot(u_clip_planes[2], p) : 1.0;
  gl_ClipDistance[3] = (3 < u_clip_count) ? dot(u_clip_planes[3], p) : 1.0;
  gl_ClipDistance[4] = (4 < u_clip_count) ? dot(u_clip_planes[4], p) : 1.0;
  gl_ClipDistance[5] = (5 < u_clip_count) ? dot(u_clip_planes[5], p) : 1.0;
#endif
}
